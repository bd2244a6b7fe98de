"""Evaluation on a cluttered table: a target among neighbours, one camera, the whole scene.

Each scene settles a target from the catalogue on the table (as ``evaluation.table``) and stands
2-4 neighbours from the same set around it at gaps of 1-5 cm (``sim.clutter``). One robot
camera view sees all of it, table included, and the planner gets that whole cloud with the
target's position as ``target_point``: it removes the table, segments the target and plans
with its settings (a ``PlannerConfig``, e.g. the table preset). The first ``top_k`` published
grasps are executed with every neighbour present; a grasp that strikes one fails as
``neighbour``. The same target is planned on again with the neighbours taken away (same pose,
same viewpoint), so the cost of the clutter is measured on the same targets.

Figures: first-grasp success with and without neighbours and how the first grasp ended, the
share of the first ``top_k`` grasps that strike a neighbour, the target segmentation's IoU
against the camera's own labels (by the smallest gap of the scene), and how often a merged
cluster was reported.
"""

from __future__ import annotations

import zlib
from dataclasses import replace

import numpy as np
from scipy.spatial import cKDTree

from icgrasp_ros.planning import cell, scene
from icgrasp_ros.planning.config import PlannerConfig
from icgrasp_ros.sim.camera import OBJECT, RobotView
from icgrasp_ros.sim.clutter import ClutterSettings, Placed, cluttered, place_neighbours
from icgrasp_ros.sim.executor import NEIGHBOUR, REASONS, GraspExecutor, Scene

from .base import EvalScene, load_objects, reason_shares
from .table import table_scene

CLUTTER = "clutter"  # the cloud kind of these scenes (``icgrasp eval --clouds clutter``)
GAP_BINS = ((0.01, 0.02), (0.02, 0.03), (0.03, 0.05))  # m, by the scene's smallest gap
IOU_GOOD = 0.9
EMPTY = "empty"  # a plan that published nothing
# how the first grasp of a cluttered scene ends (``first_reasons``)
FIRST_REASONS = (*REASONS, NEIGHBOUR, EMPTY)


def make_clutter_scenes(
    names: list[str], num_scenes: int, seed: int, settings: ClutterSettings = ClutterSettings()
) -> list[tuple[EvalScene, list[Placed]]]:
    """``num_scenes`` targets cycling over the loadable objects of ``names`` in a seeded order,
    each settled on the table with neighbours drawn from the same objects around it."""
    objs = load_objects(names)
    order = np.random.default_rng(zlib.crc32(f"{seed}:clutter".encode())).permutation(len(objs))
    out = []
    for k in range(num_scenes):
        scene_seed = zlib.crc32(f"{seed}:clutter:{k}".encode())
        target = table_scene(objs[order[k % len(objs)]], scene_seed)
        others = [o for o in objs if o.name != target.obj.name] or objs
        rng = np.random.default_rng(target.seed + 3)
        out.append((target, place_neighbours(target.obj, target.pose, others, settings, rng)))
    return out


def segmentation_iou(cloud: np.ndarray, labels: np.ndarray, target: np.ndarray) -> float:
    """IoU of the planner's ``target`` points (rows of ``cloud``, as the camera gave them)
    against the camera's OBJECT points of ``cloud`` (``labels`` (N,))."""
    chosen = np.zeros(len(cloud), dtype=bool)
    if len(target):
        distance, index = cKDTree(cloud).query(target, k=1)
        chosen[index[distance < 1e-9]] = True
    truth = labels == OBJECT
    union = np.count_nonzero(chosen | truth)
    return float(np.count_nonzero(chosen & truth) / union) if union else 0.0


def _plan_and_execute(planner, executor: GraspExecutor, cloud, config, top_k: int):
    """The plan on a whole-scene ``cloud`` and the executor's results of its first ``top_k``."""
    clouds = scene.object_clouds(cloud, np.eye(4), config)
    try:
        plan = cell.plan_targets(planner, clouds, config)
    except ValueError:
        return clouds[0], []
    return clouds[0], executor.execute_many(plan.poses[:top_k], plan.widths[:top_k])


def evaluate_clutter(
    policy,
    names: list[str],
    num_scenes: int,
    config: PlannerConfig,
    seed: int,
    top_k: int = 4,
    progress: bool = True,
    settings: ClutterSettings = ClutterSettings(),
    view: RobotView = RobotView(),
) -> dict:
    """The figures of the module docstring on ``num_scenes`` cluttered scenes of ``names``,
    planned with ``config`` (its ``target_point`` set to each target's position). A plan that
    publishes nothing counts as a failed first grasp (``empty``)."""
    from tqdm import tqdm

    planner = cell.make_planner(config, policy)
    acc: dict[str, list] = {
        k: [] for k in ("first", "alone", "reason", "strikes", "struck", "iou", "gap", "merged")
    }
    empty = 0
    scenes = make_clutter_scenes(names, num_scenes, seed, settings)
    for target, placed in tqdm(scenes, desc=CLUTTER, unit="scene", disable=not progress):
        cfg = replace(config, target_point=tuple(float(v) for v in target.pose[:3, 3]))
        busy = GraspExecutor(cluttered(Scene(target.obj, target.pose, True), placed))
        cloud, labels = view.capture_scene(busy, np.random.default_rng(target.seed + 1))
        planned, results = _plan_and_execute(planner, busy, cloud, cfg, top_k)
        empty += not results
        acc["first"].append(bool(results) and results[0].success)
        acc["reason"].append(results[0].reason if results else EMPTY)
        struck = [r.reason == NEIGHBOUR for r in results]
        acc["strikes"] += struck
        acc["struck"].append(any(struck))
        acc["iou"].append(segmentation_iou(cloud, labels, planned.points))
        acc["gap"].append(min((p.gap for p in placed), default=np.inf))
        acc["merged"].append(bool(planned.warning))
        alone = target.executor()
        cloud, _ = view.capture_scene(alone, np.random.default_rng(target.seed + 1))
        results = _plan_and_execute(planner, alone, cloud, cfg, 1)[1]
        acc["alone"].append(bool(results) and results[0].success)
    return _figures(acc, num_scenes, empty, top_k)


def _figures(acc: dict[str, list], num_scenes: int, empty: int, top_k: int) -> dict:
    mean = lambda xs: float(np.mean(xs)) if len(xs) else None
    iou, gap = np.asarray(acc["iou"]), np.asarray(acc["gap"])
    by_gap = {}
    for lo, hi in GAP_BINS:
        m = (gap >= lo) & (gap < hi)
        by_gap[f"{lo * 100:.0f}-{hi * 100:.0f} cm"] = {
            "scenes": int(m.sum()),
            "iou": mean(iou[m]),
            f"iou_at_least_{IOU_GOOD}": mean(iou[m] >= IOU_GOOD),
        }
    wide = gap >= 0.02
    return {
        "scenes": num_scenes,
        "first_success": mean(acc["first"]),
        "first_success_alone": mean(acc["alone"]),
        f"top{top_k}_neighbour_strikes": mean(acc["strikes"]),
        "scenes_with_a_strike": mean(acc["struck"]),
        "segmentation_iou": mean(iou),
        "segmentation_iou_gap_2cm_up": mean(iou[wide]),
        f"iou_at_least_{IOU_GOOD}_gap_2cm_up": mean(iou[wide] >= IOU_GOOD),
        "merged_reported": mean(acc["merged"]),
        "first_reasons": reason_shares(acc["reason"], FIRST_REASONS),
        "empty": empty,
        "by_smallest_gap": by_gap,
    }
