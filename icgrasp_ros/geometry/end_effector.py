"""The user's gripper link against the planner's gripper frame.

The planner plans the pose of its own gripper frame (+z approach, fingers closing along ±x,
fingertip centre at ``gripper.TCP_Z``). A robot's URDF names another link: ``offset(name)``
is that link's pose in the planner's gripper frame, so a planned pose ``P`` becomes
``to_link(P, T) = P @ T`` for the robot and an outcome reported in the robot's link becomes
``from_link(Q, T) = Q @ T⁻¹`` again. Both links of a pair put their fingertip centres at the
same point.

- ``design``: the planner's frame itself.
- ``franka_hand``: Franka's ``fr3_hand`` / ``panda_hand`` (fingers along its ±y, the same
  fingertip centre): a quarter turn about z.
- ``robotiq_2f85``: the base link of the Robotiq 2F-85 (``robotiq_arg2f_base_link``; +z
  approach, fingers along ±x, fingertip centre 0.1303 m out): a shift along z.
- ``custom``: ``ee_offset`` = [x, y, z, qx, qy, qz, qw] given by the user.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from icgrasp_ros.geometry.gripper import TCP_Z
from icgrasp_ros.geometry.transforms import make_pose, pose_inverse, quat_xyzw_to_matrix

EE_FRAMES = ("design", "franka_hand", "robotiq_2f85", "custom")
ROBOTIQ_2F85_TCP_Z = 0.130324  # m from robotiq_arg2f_base_link to the fingertip centre
_QUARTER_TURN_Z = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])


def pose_from_xyz_quat(values: Sequence[float]) -> np.ndarray:
    """A 4x4 pose from [x, y, z, qx, qy, qz, qw] (metres; the quaternion normalised).
    Raises ValueError for a wrong length or a zero quaternion."""
    values = np.asarray(values, float)
    if values.shape != (7,) or not np.all(np.isfinite(values)):
        raise ValueError("a pose needs 7 finite numbers: x, y, z, qx, qy, qz, qw")
    q = values[3:]
    if np.linalg.norm(q) < 1e-9:
        raise ValueError("the pose's quaternion is zero")
    return make_pose(quat_xyzw_to_matrix(q / np.linalg.norm(q)), values[:3])


def offset(name: str, custom: Sequence[float] = (0, 0, 0, 0, 0, 0, 1)) -> np.ndarray:
    """(4, 4): the pose of link ``name`` in the planner's gripper frame (module docstring)."""
    if name == "design":
        return np.eye(4)
    if name == "franka_hand":
        return make_pose(_QUARTER_TURN_Z, np.zeros(3))
    if name == "robotiq_2f85":
        return make_pose(np.eye(3), np.array([0.0, 0.0, TCP_Z - ROBOTIQ_2F85_TCP_Z]))
    if name == "custom":
        return pose_from_xyz_quat(custom)
    raise ValueError(f"ee_frame must be one of {EE_FRAMES}, got {name!r}")


def to_link(poses: np.ndarray, link: np.ndarray) -> np.ndarray:
    """Planned gripper-frame poses (..., 4, 4) as poses of the user's link."""
    return poses @ link


def from_link(poses: np.ndarray, link: np.ndarray) -> np.ndarray:
    """Poses of the user's link (..., 4, 4) as planner gripper-frame poses."""
    return poses @ pose_inverse(link)
