"""From what a robot's camera gives to what the policy plans on, and back (no ROS here).

``object_cloud`` takes a cloud (N, 3) in its sensor frame with the pose of that frame in the
planning frame, moves it there, crops and segments it (``geometry.segmentation``) and bounds its
size; the grasps are then planned, and published, in the planning frame. ``for_link`` and
``from_link`` map the planner's gripper poses onto the user's gripper link and back
(``geometry.end_effector``); the planner's ``stroke`` stage drops grasps wider than the gripper
opens.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from icgrasp_ros.geometry import end_effector
from icgrasp_ros.geometry.segmentation import Segmented, segment
from icgrasp_ros.geometry.transforms import transform_points
from icgrasp_ros.planning.config import PlannerConfig

MAX_COORDINATE = 1e3  # m: points farther out are sensor garbage, dropped like NaN


@dataclass(frozen=True)
class SceneCloud:
    """The cloud a plan sees: ``points`` (M, 3) in the planning frame, the support plane of
    this plan (4,) or None, ``reason`` why nothing is left ('' if something is), and how many
    points the size bound dropped."""

    points: np.ndarray
    plane: np.ndarray | None
    reason: str
    downsampled_from: int = 0


def object_cloud(
    points: np.ndarray, sensor_pose: np.ndarray, config: PlannerConfig, seed: int = 0
) -> SceneCloud:
    """The object cloud in the planning frame for a sensor cloud ``points`` (N, 3; rows with
    NaN, inf or coordinates beyond ``MAX_COORDINATE`` are dropped) whose frame has pose
    ``sensor_pose`` (4, 4) in the planning frame. The support plane is the one segmentation
    found, else ``config.support_plane`` (all zero: none)."""
    finite = points[np.all(np.isfinite(points) & (np.abs(points) < MAX_COORDINATE), axis=1)]
    moved = transform_points(sensor_pose, finite) if len(finite) else finite.reshape(0, 3)
    seg: Segmented = segment(
        moved, config.segmentation, config.crop_box, config.target_point, seed=seed
    )
    plane = seg.plane if seg.plane is not None else _configured_plane(config)
    kept, dropped = _bounded(seg.points, config.max_points, seed)
    return SceneCloud(kept, plane, seg.reason, dropped)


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
