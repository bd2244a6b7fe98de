"""One plan for a robot cell from a cloud and the planner's settings, as the planner node makes
it (no ROS here).

``plan_points`` takes a sensor cloud and a ``PlannerConfig``: the cloud is moved into the
planning frame, cropped and segmented into its targets (``scene.object_clouds``), planned on by
a planner with the config's settings (its ``stroke`` stage drops grasps wider than
``max_width``, its ``collide`` stage those that strike the rest of the scene) and the grasps
are mapped onto the user's gripper link (``scene.for_link``). ``make_planner`` and
``plan_targets`` are its two halves, for a caller that keeps one planner across clouds (the
planner node builds its planner with ``planner_settings`` and plans with ``plan_targets``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from icgrasp_ros.geometry.end_effector import pose_from_xyz_quat
from icgrasp_ros.model.policy import DEFAULT_CHECKPOINT, GraspPolicy
from icgrasp_ros.planning import scene
from icgrasp_ros.planning.config import PLANNER_ATTRIBUTES, PlannerConfig
from icgrasp_ros.planning.context_store import ContextStore
from icgrasp_ros.planning.planner import GraspPlanner, PlanResult


@dataclass(frozen=True)
class CellPlan:
    """A plan's grasps, best first, in the planning frame: ``result`` the planner's (``poses``
    (K, 4, 4) of its gripper frame, ``widths`` (K,) openings in metres, ``scores`` (K,) and the
    ``trace``), ``link_poses`` (K, 4, 4) of the user's link (``ee_frame``), ``ids`` (K,)
    0..K-1; ``cloud`` what was planned on; ``clusters`` (K,) which target of the scene each
    grasp is on (``SceneCloud.cluster``; all 0 but with ``target: any``)."""

    cloud: scene.SceneCloud
    result: PlanResult
    link_poses: np.ndarray
    ids: np.ndarray
    clusters: np.ndarray

    @property
    def poses(self) -> np.ndarray:
        return self.result.poses

    @property
    def widths(self) -> np.ndarray:
        return self.result.widths

    @property
    def scores(self) -> np.ndarray:
        return self.result.scores


def planner_settings(config: PlannerConfig) -> dict:
    """``GraspPlanner`` keyword arguments of ``config`` (``PLANNER_ATTRIBUTES``)."""
    return {attr: getattr(config, name) for name, attr in PLANNER_ATTRIBUTES.items()}


def make_planner(config: PlannerConfig, policy: GraspPolicy | None = None) -> GraspPlanner:
    """A planner with ``config``'s settings and an empty in-memory context; ``policy`` defaults
    to ``config.checkpoint`` (empty: the shipped default). ValueError if it does not load."""
    if policy is None:
        policy = GraspPolicy.load(config.checkpoint or DEFAULT_CHECKPOINT)
    return GraspPlanner(
        policy,
        ContextStore(None),
        learned_steering=config.learned_steering,
        **planner_settings(config),
    )


def plan_cloud(
    planner: GraspPlanner, cloud: scene.SceneCloud, config: PlannerConfig, count: int = 0
) -> CellPlan:
    """Plan on ``cloud`` (from ``scene.object_clouds``), ``count`` plans after the first (the
    flow's seed is ``config.seed + count``), keeping the grasps clear of its obstacles with
    ``scene_collision``. ValueError for a cloud it cannot plan on."""
    if not len(cloud.points):
        raise ValueError(f"no points left to plan on: {cloud.reason or 'no finite points'}")
    result = planner.plan(
        cloud.points,
        config.num_grasps,
        config.flow_steps,
        config.seed + count,
        cloud.plane,
        cloud.obstacles,
    )
    k = len(result.widths)
    return CellPlan(
        cloud,
        result,
        scene.for_link(result.poses, config),
        np.arange(k),
        np.full(k, cloud.cluster),
    )


def plan_targets(
    planner: GraspPlanner, clouds: list[scene.SceneCloud], config: PlannerConfig, count: int = 0
) -> CellPlan:
    """One plan per target of ``clouds`` and the best ``config.num_grasps`` grasps over all of
    them, each with its cluster (``target: any``); one cloud is ``plan_cloud``. The result's
    trace and cloud are those of the first target's plan. ValueError if no cloud can be
    planned on."""
    plans = [plan_cloud(planner, c, config, count) for c in clouds if len(c.points)]
    if not plans:
        return plan_cloud(planner, clouds[0], config, count)
    if len(plans) == 1:
        return plans[0]
    scores = np.concatenate([p.scores for p in plans])
    best = np.argsort(-scores, kind="stable")[: config.num_grasps]
    joined = lambda key: np.concatenate([getattr(p, key) for p in plans])[best]
    first = plans[0].result
    result = PlanResult(
        joined("poses"),
        joined("widths"),
        scores[best],
        sum(p.result.latency_ms for p in plans),
        first.context_size,
        first.trace,
    )
    return CellPlan(
        plans[0].cloud, result, joined("link_poses"), np.arange(len(best)), joined("clusters")
    )


def plan_points(
    points: np.ndarray,
    config: PlannerConfig,
    sensor_pose: np.ndarray | None = None,
    policy: GraspPolicy | None = None,
) -> CellPlan:
    """The first plan of a fresh planner on ``points`` (N, 3) in metres in the sensor frame,
    whose pose in the planning frame is ``sensor_pose`` (4, 4; default ``config.camera_pose``).
    ValueError for a cloud it cannot plan on (none left after cropping and segmentation) or a
    checkpoint that does not load."""
    if sensor_pose is None:
        sensor_pose = pose_from_xyz_quat(config.camera_pose)
    clouds = scene.object_clouds(np.asarray(points, dtype=float), sensor_pose, config, seed=0)
    return plan_targets(make_planner(config, policy), clouds, config)
