"""Context transfer between single camera views on the sim's table (``icgrasp bench view-pairs``).

Per object and seeded resting pose: a camera view, and the first verified grasp on the task
region above the table (the grasp a user would show); then a fresh view of the same pose
(*unmoved*: the object was not touched, the camera looks again from elsewhere) and a view of a
new resting pose (*moved*). The grasp is carried from the first view onto each (``transfer_grasps``
on a support, with registration seed 0; the planner passes its plan's seed and stores at most
2048 points of a cloud, the views here are used whole) and judged by the sim's truth: the share
of carried grasps on the region, and on it and turnable off the table; and the share of pairs
whose grasp, carried by the true motion, is turnable off the table at all (*allowed*: a handle
grasp shown from one side may point into the table in the new pose), with the on-region-off-table
share over those (a symmetric object's twin of a grasp the true motion does not allow may still
be executable, so the share over all pairs can be the higher). With ``visibility`` off
the support's normal is not given, so points one view could not see count against a motion
like any other. The poses are seeded by (seed, the object's place in ``names``, pose index),
so another object list draws other poses.
"""

from __future__ import annotations

from pathlib import Path
from typing import Iterator, NamedTuple

import numpy as np

from icgrasp_ros.geometry import random_rotations
from icgrasp_ros.planning.context_transfer import transfer_grasps
from icgrasp_ros.planning.refinement import above_plane, turnable_above_plane
from icgrasp_ros.sim.camera import DepthCamera, capture_cloud
from icgrasp_ros.sim.dataset import file_for, load_object_grasps
from icgrasp_ros.sim.executor import TABLE_PLANE, GraspExecutor, Scene, settle_on_table
from icgrasp_ros.sim.objects import load_object, object_family
from icgrasp_ros.sim.regions import grasp_hits, task_region_mask

NOISE = 0.001  # m, depth noise of the views
# object-frame samples the region and the hits are judged on
SURFACE_POINTS = 2048
TASK_OBJECTS = ",".join(
    f"proc/{f}_{i:03d}" for f in ("mug", "hammer", "dumbbell") for i in range(10)
)


Pair = tuple[str, np.ndarray, np.ndarray]  # kind, cloud (world frame), the object's pose in it


class Shown(NamedTuple):
    """A region grasp shown on one resting pose, and the views it is carried onto."""

    surface: np.ndarray  # object-frame samples the region and the hits are judged on
    in_region: np.ndarray  # their region mask
    grasp: np.ndarray  # (4, 4) the grasp, object frame
    width: float
    pose: np.ndarray  # the object's pose it was shown on
    view: np.ndarray  # the first view of that pose (world frame)
    pairs: tuple[Pair, Pair]  # the unmoved and the moved view


def _pose_pairs(
    name: str, index: int, poses: int, views: int, region: str, dataset_dir: Path, seed: int
) -> Iterator[Shown]:
    """For each seeded resting pose of ``name`` with a region grasp above the table, the first
    such grasp shown (``Shown``). The new pose is drawn from the rng the views drew from, so runs
    with another number of views move the object to other poses."""
    obj = load_object(name)
    surface, _ = obj.sample_surface(SURFACE_POINTS, np.random.default_rng([seed]))
    in_region = task_region_mask(obj, surface, region)
    grasps = load_object_grasps(file_for(dataset_dir, name)).grasps
    on = np.flatnonzero(grasp_hits(surface, in_region, grasps.poses, grasps.widths))
    camera = DepthCamera(noise_std=NOISE)
    for k in range(poses):
        rng = np.random.default_rng([seed, index, k])
        pose = settle_on_table(obj, random_rotations(1, rng)[0])
        world = pose @ grasps.poses[on]
        above = np.flatnonzero(above_plane(world, grasps.widths[on], TABLE_PLANE))
        if not len(above):
            continue
        scene = GraspExecutor(Scene(obj, pose, table=True))
        first = capture_cloud(scene, views, rng, camera)
        unmoved = capture_cloud(scene, views, rng, camera)
        new_pose = settle_on_table(obj, random_rotations(1, rng)[0])
        moved = capture_cloud(GraspExecutor(Scene(obj, new_pose, table=True)), views, rng, camera)
        yield Shown(
            surface,
            in_region,
            grasps.poses[on][above[0]],
            float(grasps.widths[on][above[0]]),
            pose,
            first,
            (("unmoved", unmoved, pose), ("moved", moved, new_pose)),
        )


def bench_view_pairs(
    names: list[str],
    poses: int = 6,
    views: int = 1,
    region: str = "handle",
    dataset_dir: str | Path = "data/grasps",
    seed: int = 7,
    visibility: bool = True,
    progress: bool = True,
) -> dict:
    """Figures per family and pair kind (module docstring): pairs, on-region share, on-region
    and turnable-off-the-table share, the share the true motion allows and the on-region and
    turnable share over those."""
    from tqdm import tqdm

    feasible = lambda P, W: turnable_above_plane(P, W, TABLE_PLANE)
    up = np.array(TABLE_PLANE[:3]) if visibility else None
    rows: dict[str, list[tuple[float, float, bool]]] = {}
    for index, name in enumerate(
        tqdm(names, desc="view pairs", unit="object", disable=not progress)
    ):
        for shown in _pose_pairs(name, index, poses, views, region, Path(dataset_dir), seed):
            width = np.array([shown.width])
            for tag, cloud, pose in shown.pairs:
                carried, widths = transfer_grasps(
                    cloud, [shown.view], (shown.pose @ shown.grasp)[None], width, 0, feasible, up
                )
                hit = grasp_hits(
                    shown.surface, shown.in_region, np.linalg.inv(pose) @ carried, widths
                )
                allowed = bool(feasible((pose @ shown.grasp)[None], width)[0])
                rows.setdefault(f"{object_family(name)} {tag}", []).append(
                    (float(hit.mean()), float((hit & feasible(carried, widths)).mean()), allowed)
                )
    return {
        "seed": seed,
        "poses": poses,
        "views": views,
        "region": region,
        "visibility": visibility,
        "pairs": {key: _figures(v) for key, v in sorted(rows.items())},
    }


def _figures(rows: list[tuple[float, float, bool]]) -> dict:
    """One family's and pair kind's figures (module docstring) from its pairs' (on region, on
    region and turnable off the table, allowed)."""
    on, off, allowed = (np.array(c) for c in zip(*rows))
    return {
        "count": len(rows),
        "on_region": float(on.mean()),
        "on_region_off_table": float(off.mean()),
        "allowed": float(allowed.mean()),
        "on_region_off_table_allowed": float(off[allowed].mean()) if allowed.any() else None,
    }
