"""The everyday-shape steering protocol: context made on another shape, regions a user would name.

Each task is a ``context.RegionTask``:

- objects: the household families and random_urdfs OOD, none of them in training;
- the context source: the scene shows a stretched twin of the object (each axis scaled in
  STRETCH) with the context made on the original, or (``instance``, household families) another
  instance of the family; each context entry in its own random pose (``RegionTask.context``);
- regions (``REGION_KINDS``): ``half``, the side of a random plane through the object's centroid;
  ``patch``, Table I's random compact patch (``regions.sample_region``); ``named``, a family's
  named part (a pan's handle); drawn on the source and carried to the scene's object by the
  stretch (the same surface points, scaled), or for an instance by the same object-frame plane
  or part;
- the context grasps: antipodal candidates on the source (``sim.antipodal``) that hit its
  region, executed in the twin on the floating source, the successes kept (no dataset needed,
  so shapes outside it have contexts too);
- symmetric shapes: a task whose scene object has a turn that lands it on itself
  (``geometry.symmetry``) and moves the region off itself keeps those images of the region
  (``RegionTask.turned``), so a hit on one of them is counted apart.
"""

from __future__ import annotations

import zlib

import numpy as np

from icgrasp_ros.evaluation.base import floating_scene
from icgrasp_ros.evaluation.context import SURFACE_POINTS, RegionTask
from icgrasp_ros.geometry.symmetry import self_turns, turned_regions
from icgrasp_ros.sim.antipodal import sample_antipodal
from icgrasp_ros.sim.executor import GraspExecutor, Scene
from icgrasp_ros.sim.objects import BrokenMeshError, GraspObject, load_object, stretched
from icgrasp_ros.sim.procedural import parse_procedural_name, procedural_name
from icgrasp_ros.sim.regions import grasp_hits, named_region_mask, sample_region

REGION_KINDS = ("half", "patch", "named")
CONTEXT_FROM = ("stretch", "instance")
STRETCH = (0.9, 1.1)  # per-axis scale of a stretched twin
INSTANCES = range(0, 20)  # household instances a scene and its source are drawn from
CANDIDATE_PAIRS = 128  # antipodal contact pairs sampled on the source per task
EXECUTED = 24  # of those hitting the region, how many are executed for the context
MIN_CONTEXT = 2  # successes a task needs


def half_region(points: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A random plane through the centroid of ``points`` (P, 3): the mask of its positive side
    and the plane (unit normal n, offset d; the side n·x ≥ d)."""
    n = rng.normal(size=3)
    n /= np.linalg.norm(n)
    d = float(points.mean(0) @ n)
    return points @ n >= d, np.append(n, d)


def executed_context(
    obj: GraspObject, surface: np.ndarray, region: np.ndarray, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Object-frame grasps (poses (H, 4, 4), widths (H,)) on ``obj`` that hit ``region`` (a mask
    of its ``surface`` samples) and held in the twin: up to EXECUTED antipodal candidates that
    hit it, executed on ``obj`` floating at the origin."""
    cands = sample_antipodal(obj, CANDIDATE_PAIRS, rng)
    hit = np.flatnonzero(grasp_hits(surface, region, cands.poses, cands.widths))
    pick = rng.permutation(hit)[:EXECUTED]
    executor = GraspExecutor(Scene(obj, np.eye(4), table=False))
    held = [r.success for r in executor.execute_many(cands.poses[pick], cands.widths[pick])]
    keep = pick[np.array(held, bool)] if len(pick) else pick
    return cands.poses[keep], cands.widths[keep]


def _source_of(name: str, context_from: str, rng: np.random.Generator) -> tuple[str, np.ndarray]:
    """The context's object name and the scene's stretch (ones for another instance)."""
    if context_from == "stretch":
        return name, rng.uniform(*STRETCH, 3)
    family, index = parse_procedural_name(name)
    other = [i for i in INSTANCES if i != index]
    return procedural_name(family, int(rng.choice(other))), np.ones(3)


def _patch_about(points: np.ndarray, centre: np.ndarray, share: float) -> np.ndarray:
    """Mask of the ``share`` of ``points`` nearest ``centre``."""
    k = max(1, int(round(share * len(points))))
    mask = np.zeros(len(points), bool)
    mask[np.argsort(np.linalg.norm(points - centre, axis=1))[:k]] = True
    return mask


def region_pair(
    kind: str, scene_obj: GraspObject, source: GraspObject, scene_pts, source_pts, rng
) -> tuple[np.ndarray, np.ndarray] | None:
    """One region of ``kind`` as masks of the scene object's and the source's surface samples
    (object frames): the same plane normal through each centroid (``half``), the same share
    about the same object-frame point (``patch``), the same named part (``named``); None when
    the source has no named part or either shape shows none of the region."""
    if kind == "half":
        source_mask, plane = half_region(source_pts, rng)
        masks = (scene_pts - scene_pts.mean(0)) @ plane[:3] >= 0, source_mask
    elif kind == "patch":
        source_mask = sample_region(source_pts, rng)
        centre = source_pts[source_mask].mean(0)
        share = float(source_mask.mean())
        masks = _patch_about(scene_pts, centre, share), _patch_about(source_pts, centre, share)
    elif kind == "named":
        names = sorted(source.regions)
        if not names:
            return None
        part = names[rng.integers(len(names))]
        masks = (
            named_region_mask(scene_obj, scene_pts, part),
            named_region_mask(source, source_pts, part),
        )
    else:
        raise ValueError(f"region kind must be one of {REGION_KINDS}, got {kind!r}")
    return masks if all(m.any() and not m.all() for m in masks) else None


def everyday_task(
    name: str, seed: int, region: str = "half", context_from: str = "stretch"
) -> RegionTask | None:
    """One seeded task on ``name`` (module docstring), None where its source shows no region or
    fewer than MIN_CONTEXT of its executed grasps hit the region and held."""
    rng = np.random.default_rng(seed)
    source_name, scale = _source_of(name, context_from, rng)
    source = load_object(source_name)
    shown = None if context_from == "stretch" else load_object(name)
    return cross_shape_task(source, shown, scale, region, seed, rng)


def cross_shape_task(
    source: GraspObject,
    shown: GraspObject | None,
    scale: np.ndarray,
    region: str,
    seed: int,
    rng: np.random.Generator,
) -> RegionTask | None:
    """A task whose context is executed on ``source`` and whose scene (posed by ``seed``) shows
    ``shown``, or with None the twin of ``source`` stretched by ``scale`` (3,); None as for
    ``everyday_task``."""
    scene_obj = stretched(source, scale) if shown is None else shown
    source_pts, _ = source.sample_surface(SURFACE_POINTS, rng)
    scene_pts = source_pts * scale
    if shown is not None:
        scene_pts, _ = scene_obj.sample_surface(SURFACE_POINTS, rng)
    masks = region_pair(region, scene_obj, source, scene_pts, source_pts, rng)
    if masks is None:
        return None
    poses, widths = executed_context(source, source_pts, masks[1], rng)
    if len(widths) < MIN_CONTEXT:
        return None
    scene, _ = floating_scene(scene_obj, seed + 1)
    resampled, _ = scene_obj.sample_surface(SURFACE_POINTS, rng)
    turned = turned_regions(scene_pts, masks[0], self_turns(scene_pts, resampled))
    return RegionTask(scene, scene_pts, masks[0], poses, widths, source, turned)


def make_everyday_tasks(
    names: list[str],
    num_tasks: int,
    seed: int,
    region: str = "half",
    context_from: str = "stretch",
) -> list[RegionTask]:
    """``num_tasks`` tasks over a seeded permutation of ``names`` (cycled), each seeded by its
    draw; ``context_from`` ``instance`` needs household (procedural) names, ``mixed`` alternates
    stretch and instance where the name has instances. Draws that make no task, and objects
    whose mesh cannot be used, are skipped."""
    if context_from not in (*CONTEXT_FROM, "mixed"):
        raise ValueError(f"context source must be one of {CONTEXT_FROM} or mixed")
    order = list(np.random.default_rng(seed).permutation(names))
    tasks: list[RegionTask] = []
    for k in range(4 * num_tasks):
        if len(tasks) == num_tasks or not order:
            break
        name = str(order[k % len(order)])
        source = context_from
        if context_from == "mixed":
            source = "instance" if k % 2 and name.startswith("proc/") else "stretch"
        try:
            task = everyday_task(name, zlib.crc32(f"{seed}:everyday:{k}".encode()), region, source)
        except BrokenMeshError:  # an unusable mesh of the selection makes no task
            continue
        if task is not None:
            tasks.append(task)
    return tasks
