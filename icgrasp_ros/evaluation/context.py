"""The paper's in-context protocol (§IV-a): target-region hit rate (Table I) and grasp success
(Table II) by context size.

A *region task* is an evaluation scene (an object in an unseen random pose, full cloud) with a
random target region on the object's surface (``regions.sample_region``, the training
distribution) and its context source: the object's verified dataset grasps that hit the
region. Each context entry is one of those grasps on the same object under another random
pose and another point sampling, so the context only helps if it is truly invariant. Context
sets are nested (the first B of one seeded permutation), so a larger context contains the
smaller ones and the sizes differ only in what they add.

Planned grasps go through the planner's clearance and ranking (what the node publishes), then
the hit definition (``regions.grasp_hits``) and the executor. Table I and II count all of them
(the flow's own steering, as the paper does); the top-k figures count the best k by the
planner's score, which with context includes the affinity to it (``context_affinity``).
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from icgrasp_ros.evaluation.base import EvalScene, make_scenes
from icgrasp_ros.geometry import make_pose, random_rotations
from icgrasp_ros.model.context_encoder import ContextQueries
from icgrasp_ros.planning.context_affinity import entry_shapes, grasp_affinity
from icgrasp_ros.planning.context_transfer import transfer_grasps
from icgrasp_ros.planning.ranking import rank_against_cloud, scorer_of
from icgrasp_ros.sim.camera import DepthCamera, capture_cloud
from icgrasp_ros.sim.dataset import file_for, load_object_grasps
from icgrasp_ros.sim.executor import GraspExecutor, Scene
from icgrasp_ros.sim.objects import GraspObject
from icgrasp_ros.sim.regions import grasp_hits, sample_region

SURFACE_POINTS = 2048
REGION_TRIES = 20
DEFAULT_SIZES = (0, 2, 4, 10, 20, 40)
PAPER_HIT = {
    "id": {0: 0.66, 2: 0.83, 4: 0.84, 10: 0.86, 20: 0.88, 40: 0.90},
    "ood": {0: 0.63, 2: 0.90, 4: 0.89, 10: 0.90, 20: 0.90, 40: 0.90},
}


@dataclass
class RegionTask:
    scene: EvalScene
    surface: np.ndarray  # (P, 3) object frame
    region: np.ndarray  # (P,) target-region mask
    grasp_poses: np.ndarray  # (H, 4, 4) verified grasps hitting the region, object frame
    grasp_widths: np.ndarray  # (H,)
    # the object the context grasps were made on (another instance, a stretched twin); None:
    # the scene's own object
    source: GraspObject | None = None
    # (S, P) images of the region under turns that land the scene's object on itself
    # (``geometry.symmetry``); None or empty: the shape tells the region apart
    turned: np.ndarray | None = None

    @property
    def symmetric(self) -> bool:
        """Whether the shape cannot tell the region from one of its turned images."""
        return self.turned is not None and len(self.turned) > 0

    def world_cloud(self, view: bool = False) -> np.ndarray:
        """The scene's cloud: the task's surface points in the scene pose, or with ``view`` one
        camera view of the object (``EvalScene.cloud``'s partial cloud)."""
        if view:
            return self.scene.cloud("partial", self.scene.executor())
        P = self.scene.pose
        return self.surface @ P[:3, :3].T + P[:3, 3]

    def hits(self, poses: np.ndarray, widths: np.ndarray) -> np.ndarray:
        """Hit mask of world-frame grasps (the one hit definition, in the object frame)."""
        local = np.linalg.inv(self.scene.pose) @ poses
        return grasp_hits(self.surface, self.region, local, widths)

    def turned_hits(self, poses: np.ndarray, widths: np.ndarray) -> np.ndarray:
        """Hit mask of world-frame grasps on any of the region's turned images (all False for a
        shape that tells the region apart)."""
        local = np.linalg.inv(self.scene.pose) @ poses
        hit = np.zeros(len(widths), bool)
        for image in self.turned if self.symmetric else ():
            hit |= grasp_hits(self.surface, image, local, widths)
        return hit

    def context(
        self, size: int, view: bool = False
    ) -> tuple[list[np.ndarray], np.ndarray, np.ndarray]:
        """``size`` context entries (clouds, poses, widths), each in its own random pose and point
        sampling (with ``view``: one camera view of the floating object in that pose, 1 mm
        depth noise); nested over sizes, drawn with replacement only if the region has fewer
        grasps."""
        rng = np.random.default_rng(self.scene.seed + 3)
        h = len(self.grasp_widths)
        order = rng.permutation(h) if h >= size else rng.choice(h, size)
        clouds, poses = [], []
        source = self.source or self.scene.obj
        for k, i in enumerate(order[:size]):
            Q, r = self._entry_pose(k)
            if view:
                seen = GraspExecutor(Scene(source, Q, table=False))
                clouds.append(capture_cloud(seen, 1, r, DepthCamera(noise_std=0.001)))
            else:
                pts, _ = source.sample_surface(SURFACE_POINTS, r)
                clouds.append(pts @ Q[:3, :3].T + Q[:3, 3])
            poses.append(Q @ self.grasp_poses[i])
        return clouds, np.array(poses).reshape(-1, 4, 4), self.grasp_widths[order[:size]]

    def _entry_pose(self, k: int) -> tuple[np.ndarray, np.random.Generator]:
        """Context entry k's object pose, and the generator that then samples its points."""
        r = np.random.default_rng([self.scene.seed, k])
        return make_pose(random_rotations(1, r)[0], r.uniform(-0.3, 0.3, 3)), r

    def true_motions(self, size: int) -> np.ndarray:
        """(size, 4, 4): the rigid motion taking each context entry's cloud onto this scene's
        (what registration estimates; ``bench transfer`` measures it against them), for a task
        whose context is on the scene's own object."""
        return np.array(
            [self.scene.pose @ np.linalg.inv(self._entry_pose(k)[0]) for k in range(size)]
        ).reshape(-1, 4, 4)


def make_region_tasks(
    names: list[str], num_scenes: int, seed: int, dataset_dir: str | Path, min_hits: int = 40
) -> list[RegionTask]:
    """Scenes as ``evaluation.make_scenes`` over a seeded permutation of ``names`` (so a set's
    first objects do not dominate), each with a seeded target region: the first of up to
    REGION_TRIES random regions with at least ``min_hits`` hitting grasps, else the one with
    the most. Scenes whose object has no dataset grasps or fewer than two hitting grasps in
    every try are skipped, and further scenes are drawn until there are ``num_scenes``."""
    tasks, cache = [], {}
    # a seeded draw over the whole set
    names = list(np.random.default_rng(seed).permutation(names))
    # more than needed: some objects are skipped
    for scene in make_scenes(names, 2 * num_scenes, seed):
        if len(tasks) == num_scenes:
            break
        name = scene.obj.name
        if name not in cache:
            cache[name] = dataset_grasps(dataset_dir, name)
        grasps = cache[name]
        if grasps is None:
            continue
        rng = np.random.default_rng(zlib.crc32(f"region:{scene.seed}".encode()))
        surface, _ = scene.obj.sample_surface(SURFACE_POINTS, rng)
        region, hit = pick_region(surface, grasps, rng, min_hits)
        if len(hit) >= 2:
            tasks.append(RegionTask(scene, surface, region, grasps.poses[hit], grasps.widths[hit]))
    return tasks


def dataset_grasps(dataset_dir: str | Path, name: str):
    """The verified grasps of ``name`` in the dataset (``dataset.Grasps``), or None."""
    path = file_for(Path(dataset_dir), name)
    og = load_object_grasps(path) if path.exists() else None
    return og.grasps if og is not None and not og.error and len(og.grasps) else None


def pick_region(
    surface: np.ndarray, grasps, rng: np.random.Generator, min_hits: int
) -> tuple[np.ndarray, np.ndarray]:
    """The first of up to REGION_TRIES random regions on ``surface`` with ``min_hits`` of
    ``grasps`` hitting it, else the one with the most: (region mask, indices of its grasps)."""
    best = None
    for _ in range(REGION_TRIES):
        region = sample_region(surface, rng)
        hit = np.flatnonzero(grasp_hits(surface, region, grasps.poses, grasps.widths))
        if best is None or len(hit) > len(best[1]):
            best = (region, hit)
        if len(hit) >= min_hits:
            break
    return best


@dataclass
class EncodedContext:
    """A task's context entries with their cached queries and shape descriptors."""

    queries: ContextQueries  # (B, ...)
    shapes: np.ndarray  # (B, D)
    clouds: list[np.ndarray]
    poses: np.ndarray  # (B, 4, 4) in their clouds' frames
    widths: np.ndarray  # (B,)

    def first(self, size: int) -> "EncodedContext":
        return EncodedContext(
            self.queries.select(slice(size)),
            self.shapes[:size],
            self.clouds[:size],
            self.poses[:size],
            self.widths[:size],
        )


def encode_task_context(policy, task: RegionTask, size: int) -> EncodedContext:
    """The first ``size`` context entries of ``task``, encoded once (the sizes are nested)."""
    clouds, poses, widths = task.context(size)
    return EncodedContext(
        policy.encode_context(clouds, poses, widths),
        entry_shapes(clouds, poses),
        clouds,
        poses,
        widths,
    )


def run_task(
    policy,
    task: RegionTask,
    size: int,
    num_grasps: int,
    encoded: EncodedContext | None = None,
    transfer_t: float | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Published grasps (poses, widths; ranked as the planner does, ``ranking.rank_against_cloud``:
    by the success scorer, or consensus, with the affinity to the context centred on this
    plan's grasps), their hit mask and their success.
    ``encoded`` (at least ``size`` entries of this task, same policy) skips re-encoding."""
    cloud = task.world_cloud()
    ctx = (encoded or encode_task_context(policy, task, size)).first(size) if size else None
    steer = ctx.queries if ctx is not None and policy.context_encoder is not None else None
    seed = task.scene.seed
    encoded = policy.encode_cloud(cloud, seed)
    start = None
    if ctx is not None and transfer_t is not None:
        start = transfer_grasps(cloud, ctx.clouds, ctx.poses, ctx.widths, seed)
    poses, widths = policy.plan(
        cloud,
        num_grasps,
        seed=seed,
        context=steer,
        encoded=encoded,
        start=start,
        start_t=transfer_t or 0.0,
    )
    affinity_of = None
    if ctx is not None:
        affinity_of = lambda P, W: grasp_affinity(
            policy, cloud, encoded, P, W, seed, ctx.queries, ctx.shapes, None
        )[0]
    poses, widths, _, _ = rank_against_cloud(
        cloud, poses, widths, seed, affinity_of, success_of=scorer_of(policy, encoded)
    )
    ok = np.array([r.success for r in task.scene.executor().execute_many(poses, widths)], bool)
    return poses, widths, task.hits(poses, widths), ok


def evaluate_context(
    policy,
    baseline,
    names: list[str],
    sizes: tuple[int, ...],
    num_scenes: int,
    num_grasps: int,
    seed: int,
    dataset_dir: str | Path,
    progress: bool = True,
    top_k: int = 4,
    transfer_t: float = 0.0,
) -> dict:
    """Table I (hit rate mean/std over scenes) and Table II (success over all grasps) for one
    object set (``evaluate_tasks`` on ``make_region_tasks``)."""
    tasks = make_region_tasks(names, num_scenes, seed, dataset_dir, max(sizes))
    return evaluate_tasks(policy, baseline, tasks, sizes, num_grasps, progress, top_k, transfer_t)


def evaluate_tasks(
    policy,
    baseline,
    tasks: list[RegionTask],
    sizes: tuple[int, ...],
    num_grasps: int,
    progress: bool = True,
    top_k: int = 4,
    transfer_t: float = 0.0,
) -> dict:
    """Hit rate (mean/std over ``tasks``) and success over all grasps by context size, with the
    ``wo`` column from ``baseline`` (no context encoder) when given; also hit rate and success
    of the best ``top_k`` by the planner's ranking (what a robot runs), and each scene's object
    and hit rate by context size (``per_scene``).
    ``transfer_t`` > 0 plans with context transfer from that flow time, as the planner does."""
    from tqdm import tqdm

    hit, ok, top_hit, top_ok = ({b: [] for b in sizes} for _ in range(4))
    wo_ok, wo_hit, per_scene = [], [], []
    for task in tqdm(tasks, desc="context eval", unit="scene", disable=not progress):
        encoded = encode_task_context(policy, task, max(sizes))
        for b in sizes:
            _, _, h, s = run_task(policy, task, b, num_grasps, encoded, transfer_t or None)
            hit[b].append(h.mean() if len(h) else 0.0)
            ok[b] += list(s)
            top_hit[b] += list(h[:top_k])
            top_ok[b] += list(s[:top_k])
        per_scene.append(
            {
                "object": task.scene.obj.name,
                "seed": task.scene.seed,
                "hit": {str(b): round(float(hit[b][-1]), 4) for b in sizes},
            }
        )
        if baseline is not None:
            _, _, h, s = run_task(baseline, task, 0, num_grasps)
            wo_hit.append(h.mean() if len(h) else 0.0)
            wo_ok += list(s)
    mean = lambda xs: float(np.mean(xs)) if len(xs) else None
    out = {
        "scenes": len(tasks),
        "grasps_per_scene": num_grasps,
        "context_sizes": {
            str(b): {
                "hit_mean": mean(hit[b]),
                "hit_std": float(np.std(hit[b])) if hit[b] else None,
                "success": mean(ok[b]),
                f"top{top_k}_hit": mean(top_hit[b]),
                f"top{top_k}_success": mean(top_ok[b]),
            }
            for b in sizes
        },
    }
    if baseline is not None:
        out["wo_success"], out["wo_hit_mean"] = mean(wo_ok), mean(wo_hit)
    out["per_scene"] = per_scene
    return out


def tables_markdown(result: dict) -> str:
    """Table I and Table II of the paper as markdown, one row per object set."""
    sets = result["sets"]
    sizes = list(next(iter(sets.values()))["context_sizes"])
    head = "| set | scenes | " + " | ".join(sizes) + " |\n|---|---|" + "---|" * len(sizes) + "\n"
    t1 = "Target-region hit rate, mean (std) over scenes, by context size:\n\n" + head
    t2 = (
        "Grasp success rate by context size, and without a context encoder "
        "(`wo`, the base checkpoint):\n\n"
    )
    t2 += (
        "| set | scenes | "
        + " | ".join(sizes)
        + " | wo |\n|---|---|"
        + "---|" * (len(sizes) + 1)
        + "\n"
    )
    fmt = lambda v: "–" if v is None else f"{v:.2f}"
    for name, r in sets.items():
        cs = r["context_sizes"]
        t1 += (
            f"| {name} | {r['scenes']} | "
            + " | ".join(f"{fmt(cs[b]['hit_mean'])} ({fmt(cs[b]['hit_std'])})" for b in sizes)
            + " |\n"
        )
        t2 += f"| {name} | {r['scenes']} | " + " | ".join(fmt(cs[b]["success"]) for b in sizes)
        t2 += f" | {fmt(r.get('wo_success'))} |\n"
    t3 = ""
    top = [k for k in next(iter(sets.values()))["context_sizes"][sizes[0]] if k.endswith("_hit")]
    if top:
        k = top[0][: -len("_hit")]
        t3 = (
            f"\nHit rate / success of the best {k[3:]} by the planner's ranking "
            f"(the success scorer or consensus, with the affinity to the context):\n\n" + head
        )
        for name, r in sets.items():
            cs = r["context_sizes"]
            t3 += (
                f"| {name} | {r['scenes']} | "
                + " | ".join(
                    f"{fmt(cs[b][k + '_hit'])} / {fmt(cs[b][k + '_success'])}" for b in sizes
                )
                + " |\n"
            )
    return t1 + "\n" + t2 + t3
