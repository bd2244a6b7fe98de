"""The planner node in a robot cell, for the ROS tests: a node with a camera publisher and a
probe that subscribes to what it publishes, and the cell's frames (the scene of ``scenes``
seen by a camera tilted 40 degrees over ``base_link``)."""

from __future__ import annotations

import numpy as np
import rclpy
from geometry_msgs.msg import PoseArray
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile
from ros_helpers import header, spin_until
from scenes import R, T
from std_msgs.msg import Float32MultiArray

from icgrasp_ros.geometry import make_pose, pose_inverse
from icgrasp_ros.ros.conversions import matrix_to_pose, pose_to_matrix, xyz_to_cloud
from icgrasp_ros.ros.planner_node import PlannerNode

# the camera frame is the scene's (its table tilted 40 degrees); base_link is the table's own
CAMERA_IN_BASE = pose_inverse(make_pose(R, T))
B_CENTRE = np.array([-0.15, 0.05, 0.03])  # object B (the box) in base_link
TABLE = np.array([0.0, 0.0, 1.0, 0.0])  # base_link: z = 0, up


def cell_params(**extra) -> list[Parameter]:
    values = (
        dict(
            checkpoint="base",
            context_db="",
            num_grasps=16,
            flow_steps=8,
            plane_topup=0,
            planning_frame="base_link",
            camera_pose=list(_xyz_quat(CAMERA_IN_BASE)),
            segmentation="plane_cluster",
            target_point=list(B_CENTRE),
            crop_box=[-0.6, 0.6, -0.6, 0.6, -0.05, 0.5],
        )
        | extra
    )
    return [Parameter(k, value=v) for k, v in values.items()]


def _xyz_quat(T4: np.ndarray) -> np.ndarray:
    pose = matrix_to_pose(T4)
    q = pose.orientation
    return np.array([pose.position.x, pose.position.y, pose.position.z, q.x, q.y, q.z, q.w])


class Cell:
    """A planner node with a camera publisher and a late subscriber to the plan message."""

    def __init__(self, context, **params):
        self.node = PlannerNode(context=context, parameter_overrides=cell_params(**params))
        self.probe = rclpy.create_node("cell_probe", context=context)
        self.grasps: list[PoseArray] = []
        self.widths: list = []
        self.scores: list = []
        self.probe.create_subscription(PoseArray, "grasps", self.grasps.append, 10)
        self.probe.create_subscription(Float32MultiArray, "grasps/widths", self.widths.append, 10)
        self.probe.create_subscription(Float32MultiArray, "grasps/scores", self.scores.append, 10)
        self.ex = SingleThreadedExecutor(context=context)
        self.ex.add_node(self.node)
        self.ex.add_node(self.probe)

    def plan(self, points: np.ndarray, sec: int = 10) -> PoseArray:
        before = len(self.grasps)
        self.node._on_cloud(xyz_to_cloud(points, header("camera", sec=sec)))
        assert spin_until(self.ex, lambda: len(self.grasps) > before, timeout=10)
        return self.grasps[-1]

    def close(self):
        self.ex.shutdown()
        self.probe.destroy_node()
        self.node.destroy_node()


def poses_of(msg: PoseArray) -> np.ndarray:
    return np.stack([pose_to_matrix(p) for p in msg.poses])


def latched(c: Cell, topic: str, kind):
    """The last message on a transient-local topic, as a subscriber that joins late gets it."""
    got: list = []
    qos = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    sub = c.probe.create_subscription(kind, topic, got.append, qos)
    assert spin_until(c.ex, lambda: bool(got), timeout=10), topic
    c.probe.destroy_subscription(sub)
    return got[-1]
