"""From what a robot's camera gives to what the policy plans on, and back (no ROS here).

``object_clouds`` takes a cloud (N, 3) in its sensor frame with the pose of that frame in the
planning frame, moves it there, crops it and removes the support (``geometry.segmentation``),
picks the target or targets and what else stands around each (``geometry.targets``) and bounds
their size; the grasps are then planned, and published, in the planning frame. ``for_link`` and
``from_link`` map the planner's gripper poses onto the user's gripper link and back
(``geometry.end_effector``); the planner's ``stroke`` stage drops grasps wider than the gripper
opens.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from icgrasp_ros.geometry import end_effector
from icgrasp_ros.geometry.segmentation import remove_support
from icgrasp_ros.geometry.targets import TargetSettings, choose_targets
from icgrasp_ros.geometry.transforms import transform_points
from icgrasp_ros.planning.config import PlannerConfig

MAX_COORDINATE = 1e3  # m: points farther out are sensor garbage, dropped like NaN


@dataclass(frozen=True)
class SceneCloud:
    """The cloud a plan sees: ``points`` (M, 3) in the planning frame, the support plane of
    this plan (4,) or None, ``reason`` why nothing is left ('' if something is), how many
    points the size bound dropped, ``obstacles`` (K, 3) the rest of the scene above the plane
    (what the ``collide`` stage keeps the grasps clear of), ``cluster`` which target of the
    scene this is (0 the first) and ``warning`` ('' unless a cluster looks like several
    objects, ``geometry.targets``)."""

    points: np.ndarray
    plane: np.ndarray | None
    reason: str
    downsampled_from: int = 0
    obstacles: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    cluster: int = 0
    warning: str = ""


def target_settings(config: PlannerConfig) -> TargetSettings:
    """The ``geometry.targets`` settings of ``config``."""
    return TargetSettings(
        config.target,
        config.target_point,
        config.target_label,
        config.target_box,
        config.max_object_size,
    )


def object_clouds(
    points: np.ndarray,
    sensor_pose: np.ndarray,
    config: PlannerConfig,
    seed: int = 0,
    labels: np.ndarray | None = None,
) -> list[SceneCloud]:
    """The target clouds in the planning frame for a sensor cloud ``points`` (N, 3; rows with
    NaN, inf or coordinates beyond ``MAX_COORDINATE`` are dropped) whose frame has pose
    ``sensor_pose`` (4, 4) in the planning frame, one per target (``config.target``; one
    empty cloud with the reason when there is none); ``labels`` (N,) the cloud's per-point
    labels, for ``target: label``. The support plane is the one segmentation found, else
    ``config.support_plane`` (all zero: none). The targets' size is bounded by
    ``config.max_points``, their obstacles' is not (the ``collide`` stage voxelises them).
    ValueError for a bad cloud or settings."""
    finite = np.all(np.isfinite(points) & (np.abs(points) < MAX_COORDINATE), axis=1)
    kept = points[finite]
    moved = transform_points(sensor_pose, kept) if len(kept) else kept.reshape(0, 3)
    support = remove_support(moved, config.segmentation, config.crop_box, seed=seed)
    plane = support.plane if support.plane is not None else _configured_plane(config)
    found = choose_targets(
        support,
        config.segmentation == "plane_cluster",
        target_settings(config),
        labels=None if labels is None else np.asarray(labels)[finite],
    )
    if found.reason:
        return [SceneCloud(np.zeros((0, 3)), plane, found.reason, warning=found.warning)]
    out = []
    for k in range(len(found.members)):
        target, dropped = _bounded(found.points(k), config.max_points, seed)
        out.append(SceneCloud(target, plane, "", dropped, found.obstacles(k), k, found.warning))
    return out


def _configured_plane(config: PlannerConfig) -> np.ndarray | None:
    plane = np.asarray(config.support_plane, float)
    return plane if np.any(plane) else None


def _bounded(points: np.ndarray, max_points: int, seed: int) -> tuple[np.ndarray, int]:
    """At most ``max_points`` of ``points`` (a seeded random subset), and how many it had."""
    if len(points) <= max_points:
        return points, 0
    rng = np.random.default_rng(seed)
    return points[rng.choice(len(points), max_points, replace=False)], len(points)


def link_offset(config: PlannerConfig) -> np.ndarray:
    """(4, 4): the user's gripper link in the planner's gripper frame (``ee_frame``)."""
    return end_effector.offset(config.ee_frame, config.ee_offset)


def for_link(poses: np.ndarray, config: PlannerConfig) -> np.ndarray:
    """Planned gripper-frame poses (K, 4, 4) as poses of the user's link."""
    return end_effector.to_link(poses, link_offset(config))


def from_link(pose: np.ndarray, config: PlannerConfig) -> np.ndarray:
    """A pose of the user's link (4, 4) as the planner's gripper-frame pose."""
    return end_effector.from_link(pose, link_offset(config))
