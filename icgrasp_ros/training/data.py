"""Training samples for the policy: object clouds (full surface or single view) and their
verified grasps from the dataset, centred and scaled like ``GraspPolicy.prepare`` does."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from icgrasp_ros.geometry import gripper
from icgrasp_ros.geometry.support import with_support
from icgrasp_ros.model.flow_matching import FlowState
from icgrasp_ros.sim.camera import DepthCamera, RobotView, capture_cloud
from icgrasp_ros.sim.dataset import file_for, load_object_grasps
from icgrasp_ros.sim.executor import GraspExecutor, Scene
from icgrasp_ros.sim.objects import load_object
from icgrasp_ros.sim.regions import HIT_MAJORITY, enclosed_points, sample_region
from icgrasp_ros.training.free_targets import cached_free_depths, cached_free_widths
from icgrasp_ros.training.table_views import TableView, table_views

SURFACE_POINTS = 2048
VIEWS_PER_OBJECT = 4
MIN_GRASPS = 8


@dataclass
class ObjectSamples:
    name: str
    surface: np.ndarray  # (SURFACE_POINTS, 3) object frame
    views: list[np.ndarray]  # single-view partial clouds, object frame
    positions: np.ndarray  # (N, 3) grasp base positions, object frame (retreated: free depth)
    rotations: np.ndarray  # (N, 3, 3)
    widths: np.ndarray  # (N,)
    enclosed: list[np.ndarray]  # per grasp, indices of the surface points between its fingers
    # fixed target regions (surface masks); None: random ones
    regions: list[np.ndarray] | None = None
    # views on the table (``table_views``), each with the grasps allowed in its pose
    table: list[TableView] = field(default_factory=list)

    def hits(self, region: np.ndarray) -> np.ndarray:
        """The hit definition (regions.grasp_hits) on the cached enclosed points, vectorised."""
        return np.array(
            [len(e) > 0 and region[e].mean() > HIT_MAJORITY for e in self.enclosed], dtype=bool
        )


def load_samples(
    dataset_dir: Path,
    names: list[str],
    seed: int,
    progress: bool = True,
    table: int = 0,
    edge_mix: float = 0.0,
    free_width: bool = False,
    table_clearance: float = 0.0,
    free_depth: bool = False,
) -> list[ObjectSamples]:
    """Objects of ``names`` with at least MIN_GRASPS verified grasps, with their clouds.

    Partial views come from the simulated camera around the floating object (any direction,
    as the object may rest in any pose in front of a real camera); with ``table`` > 0 also that
    many views of it resting on a table (``table_views``, on their own seeded generator, so
    the other clouds do not change), their camera with ``edge_mix`` (``RobotView``). With
    ``free_width`` the grasps' widths are their ``free_widths`` on the floating object (the
    table views then allow only grasps whose wider opening stays above the table; the enclosed
    points keep the contact width, so regions and hits do not change). ``table_clearance`` (m):
    how far above the table an allowed grasp's palm and fingers stay. With ``free_depth`` each
    grasp is backed off along its approach by its ``free_depths`` first (its free width is then
    the one of the retreated grasp); the enclosed points stay those of the verified grasp.
    (``training.free_targets``)"""
    rng = np.random.default_rng(seed)
    out = []
    for name in tqdm(names, desc="clouds", unit="obj", disable=not progress):
        path = file_for(dataset_dir, name)
        if not path.exists():
            continue
        og = load_object_grasps(path)
        if og.error or len(og.grasps) < MIN_GRASPS:
            continue
        obj = load_object(name)
        surface, _ = obj.sample_surface(SURFACE_POINTS, rng)
        ex = GraspExecutor(Scene(obj, np.eye(4), table=False))
        cam = DepthCamera(noise_std=0.001)
        views = [capture_cloud(ex, 1, rng, cam) for _ in range(VIEWS_PER_OBJECT)]
        views = [v for v in views if len(v) >= 64]
        poses = og.grasps.poses
        enclosed = [
            np.flatnonzero(enclosed_points(surface, T, w)) for T, w in zip(poses, og.grasps.widths)
        ]
        widths = og.grasps.widths
        moved = b""
        if free_depth:
            depths = cached_free_depths(path, ex, poses, widths)
            poses, moved = gripper.retreated(poses, depths), depths.tobytes()
        if free_width:
            widths = cached_free_widths(path, ex, poses, widths, moved)
        sample = ObjectSamples(
            name, surface, views, poses[:, :3, 3], poses[:, :3, :3], widths, enclosed
        )
        if table:
            table_rng = np.random.default_rng([seed, len(out), 7])
            camera = RobotView(edge_mix=edge_mix)
            sample.table = table_views(
                obj, poses, widths, table, table_rng, camera, table_clearance
            )
        out.append(sample)
    return out


@dataclass
class Batch:
    """S scenes: clouds in network units, target grasps x1 (S * grasps per scene) and, for
    region steering, one context cloud per scene with up to B context grasps (masked)."""

    clouds: list[np.ndarray]
    x1: FlowState
    context_clouds: list[np.ndarray] | None = None
    context_x: FlowState | None = None  # (S * B, ...) relative to each context cloud
    context_mask: torch.Tensor | None = None  # (S, B) which context slots are used
    # per scene, the grasps its targets were drawn from (``model.posterior_target``)
    pools: list[FlowState] = field(default_factory=list)
    # (S * grasps per scene,) weight of each target in the loss (``flow_loss``); None: alike
    weights: torch.Tensor | None = None
    # the noise each target's path starts at and the flow time on it (reflow's pairs); None:
    # drawn by the loss, x0 from the prior and t uniform
    x0: FlowState | None = None
    t: torch.Tensor | None = None


def _cloud(
    s: ObjectSamples, num_points: int, partial_fraction: float, rng: np.random.Generator
) -> np.ndarray:
    cloud = (
        s.views[rng.integers(len(s.views))]
        if s.views and rng.random() < partial_fraction
        else s.surface
    )
    return _subset(cloud, num_points, rng)


def _table_view(s: ObjectSamples, fraction: float, rng: np.random.Generator) -> TableView | None:
    """One of the object's table views, for ``fraction`` of the scenes (None: a view that allows
    no grasp, or none drawn)."""
    if not fraction or not s.table or rng.random() >= fraction:
        return None
    view = s.table[rng.integers(len(s.table))]
    return view if view.allowed.any() else None


def _subset(cloud: np.ndarray, num_points: int, rng: np.random.Generator) -> np.ndarray:
    if len(cloud) <= num_points:
        return cloud
    return cloud[rng.choice(len(cloud), num_points, replace=False)]


def as_state(R: list, p: list, w: list) -> FlowState:
    """Rotations, positions and widths (lists of arrays, one per scene) as one float32
    ``FlowState``."""
    as_t = lambda xs: torch.as_tensor(np.concatenate(xs), dtype=torch.float32)
    return FlowState(as_t(R), as_t(p), as_t(w))


def draw_batch(
    samples: list[ObjectSamples],
    num_scenes: int,
    grasps_per_scene: int,
    num_points: int,
    pos_scale: float,
    partial_fraction: float,
    rng: np.random.Generator,
    max_context: int = 0,
    table_fraction: float = 0.0,
    support_margin: float = 0.0,
) -> Batch:
    """Clouds (centred, scaled) and target grasps, grouped by scene. With ``max_context`` > 0
    (paper §III-B): a random target region per scene (``regions.sample_region``), targets
    drawn from the grasps that hit it, and 0..max_context other hitting grasps as context,
    seen in another cloud of the same object (another view or point sampling).
    ``table_fraction`` of the scenes show the object on the table (one of its ``table`` views),
    their targets drawn from the grasps that stay above the table there, and with
    ``support_margin`` > 0 the table under it in the cloud (``geometry.support``). A context
    scene on the table whose region has no grasp above the table keeps no context."""
    clouds, R, p, w = [], [], [], []
    ctx_clouds, cR, cp, cw, mask, pools = [], [], [], [], [], []
    for i in rng.choice(len(samples), num_scenes):
        s = samples[i]
        view = _table_view(s, table_fraction, rng)
        if view is None:
            cloud = _cloud(s, num_points, partial_fraction, rng)
        else:
            seen = view.cloud
            if support_margin > 0:
                seen = with_support(seen, view.plane, support_margin, int(rng.integers(2**31)))
            cloud = _subset(seen, num_points, rng)
        c = cloud.mean(0)
        clouds.append((cloud - c) / pos_scale)
        pool = np.arange(len(s.widths)) if view is None else np.flatnonzero(view.allowed)
        if max_context:
            region, ctx = _region_pool(s, rng, max_context)
            # on the table only the region's grasps above it are targets
            seen_region = region if view is None else np.intersect1d(region, pool)
            pool, ctx = (seen_region, ctx) if len(seen_region) else (pool, ctx[:0])
            other = _cloud(s, num_points, partial_fraction, rng)
            oc = other.mean(0)
            ctx_clouds.append((other - oc) / pos_scale)
            # padding slots are masked
            slots = np.resize(ctx if len(ctx) else pool[:1], max_context)
            cR.append(s.rotations[slots])
            cp.append((s.positions[slots] - oc) / pos_scale)
            cw.append(s.widths[slots])
            mask.append(np.arange(max_context) < len(ctx))
            # targets are other grasps
            pool = np.setdiff1d(pool, ctx) if len(np.setdiff1d(pool, ctx)) else pool
        g = rng.choice(pool, grasps_per_scene)
        pools.append(
            as_state([s.rotations[pool]], [(s.positions[pool] - c) / pos_scale], [s.widths[pool]])
        )
        R.append(s.rotations[g])
        p.append((s.positions[g] - c) / pos_scale)
        w.append(s.widths[g])
    if not max_context:
        return Batch(clouds, as_state(R, p, w), pools=pools)
    return Batch(
        clouds,
        as_state(R, p, w),
        ctx_clouds,
        as_state(cR, cp, cw),
        torch.as_tensor(np.stack(mask)),
        pools,
    )


def _region_pool(
    s: ObjectSamples, rng: np.random.Generator, max_context: int, tries: int = 5
) -> tuple[np.ndarray, np.ndarray]:
    """Grasps hitting a region (targets: random, or one of the object's fixed ``regions``) and a
    random number of them as context; an object with no region holding two hitting grasps
    gives all grasps and no context."""
    for _ in range(tries):
        region = (
            s.regions[rng.integers(len(s.regions))] if s.regions else sample_region(s.surface, rng)
        )
        hits = np.flatnonzero(s.hits(region))
        if len(hits) >= 2:
            k = int(rng.integers(0, max_context + 1))
            return hits, rng.choice(hits, min(k, len(hits)), replace=False)
    return np.arange(len(s.widths)), np.zeros(0, dtype=int)
