"""Geometry shared by every layer: rigid transforms on SO(3) and SE(3), the gripper model and
the user's gripper links, point clouds, scene segmentation, the support surface under an object
and what a single depth view saw.

Units are metres and radians, frames right-handed; 4x4 homogeneous poses; quaternions are
(x, y, z, w) as in ROS messages. The gripper frame: +z approach, fingers closing along ±x, the
fingertip centre at ``gripper.TCP_Z`` on +z (docs/how_it_works.md, "Conventions").
"""

from icgrasp_ros.geometry import (
    end_effector,
    gripper,
    point_cloud,
    segmentation,
    support,
    visibility,
)
from icgrasp_ros.geometry.transforms import (
    geodesic_interpolate,
    geodesic_interpolate_torch,
    hat,
    make_pose,
    matrix_to_quat_xyzw,
    matrix_to_quat_xyzw_torch,
    orthonormalize,
    pose_inverse,
    quat_xyzw_to_matrix,
    quat_xyzw_to_matrix_torch,
    random_rotations,
    random_rotations_torch,
    rotation_angle_between,
    so3_exp,
    so3_exp_torch,
    so3_log,
    so3_log_torch,
    transform_points,
)

__all__ = [
    "end_effector",
    "segmentation",
    "support",
    "geodesic_interpolate",
    "geodesic_interpolate_torch",
    "gripper",
    "hat",
    "make_pose",
    "matrix_to_quat_xyzw",
    "matrix_to_quat_xyzw_torch",
    "orthonormalize",
    "point_cloud",
    "pose_inverse",
    "quat_xyzw_to_matrix",
    "quat_xyzw_to_matrix_torch",
    "random_rotations",
    "random_rotations_torch",
    "rotation_angle_between",
    "so3_exp",
    "so3_exp_torch",
    "so3_log",
    "so3_log_torch",
    "transform_points",
    "visibility",
]
