"""ROS 2 sim node ``icgrasp_sim``: the MuJoCo twin that shows an object and executes grasps.

It publishes the object's cloud (simulated depth camera, frame ``world``, the table at z = 0),
executes the best ``execute_top_k`` of each received PoseArray in the executor and publishes
each outcome on ``grasp_success`` / ``grasp_failure`` with the PoseArray's header, so the
planner's context fills by itself. ``~/reset`` starts a new episode (a new resting pose),
``~/next_object`` moves on in the ``objects`` list.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from geometry_msgs.msg import PoseArray, PoseStamped
from rcl_interfaces.msg import IntegerRange, ParameterDescriptor
from rclpy.node import Node
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import Float32MultiArray, Header
from std_srvs.srv import Trigger

from icgrasp_ros.camera import DepthCamera, capture_cloud
from icgrasp_ros.executor import GraspExecutor, GraspResult, Scene, settle_on_table
from icgrasp_ros.geometry import random_rotations
from icgrasp_ros.objects import BrokenMeshError, load_object
from icgrasp_ros.ros.entry import spin_node
from icgrasp_ros.ros.conversions import matrix_to_pose, pose_to_matrix, xyz_to_cloud

FRAME = "world"


@dataclass
class Episode:
    number: int
    object: str
    executed: list[GraspResult] = field(default_factory=list)

    @property
    def success_rate(self) -> float:
        return float(np.mean([r.success for r in self.executed])) if self.executed else 0.0


class SimNode(Node):
    def __init__(self, **kwargs):
        super().__init__("icgrasp_sim", **kwargs)
        self.declare_parameter("object", "proc/mug_000", ParameterDescriptor(
            description="catalogue name (proc/<family>_<i>, rand/<i>) or a mesh path"))
        self.declare_parameter("objects", [""], ParameterDescriptor(
            description="objects ~/next_object cycles through (empty: just 'object')"))
        self.declare_parameter("seed", 0, ParameterDescriptor(description="seed of the resting poses and camera"))
        self.declare_parameter("execute_top_k", 4, ParameterDescriptor(
            description="grasps executed per received PoseArray (best first)",
            integer_range=[IntegerRange(from_value=1, to_value=128, step=1)]))
        self.declare_parameter("camera_views", 1, ParameterDescriptor(
            description="camera viewpoints merged into the cloud (1 = one depth camera)",
            integer_range=[IntegerRange(from_value=1, to_value=8, step=1)]))
        self.declare_parameter("noise_std", 0.001, ParameterDescriptor(description="depth noise of the camera (m)"))
        self.pub_points = self.create_publisher(PointCloud2, "points", 10)
        self.pub_success = self.create_publisher(PoseStamped, "grasp_success", 10)
        self.pub_failure = self.create_publisher(PoseStamped, "grasp_failure", 10)
        self.create_subscription(PoseArray, "grasps", self._on_grasps, 10)
        self.create_subscription(Float32MultiArray, "grasps/widths", self._on_widths, 10)
        self.create_service(Trigger, "~/reset", self._srv_reset)
        self.create_service(Trigger, "~/next_object", self._srv_next)
        self.object_index = 0
        self.episode: Episode | None = None
        self.history: list[Episode] = []
        self._pending: PoseArray | None = None
        self._widths: list[float] | None = None
        self.executor_: GraspExecutor | None = None
        self.reset(self.get_parameter("object").value)

    # -- episodes --------------------------------------------------------------------
    def _object_list(self) -> list[str]:
        names = [n for n in self.get_parameter("objects").value if n]
        return names or [self.get_parameter("object").value]

    def reset(self, name: str | None = None) -> str:
        """New episode: the object (default: the current one) settles in a new random pose."""
        name = name or (self.episode.object if self.episode else self._object_list()[0])
        number = len(self.history) + (self.episode is not None)
        try:
            obj = load_object(name)
        except BrokenMeshError as err:
            self.get_logger().error(str(err))
            return f"failed: {err}"
        rng = np.random.default_rng([self.get_parameter("seed").value, number])
        pose = settle_on_table(obj, random_rotations(1, rng)[0])
        self.executor_ = GraspExecutor(Scene(obj, pose, table=True))
        cam = DepthCamera(noise_std=self.get_parameter("noise_std").value)
        self.cloud = capture_cloud(self.executor_, self.get_parameter("camera_views").value, rng, cam)
        if self.episode is not None:
            self.history.append(self.episode)
        self.episode = Episode(number, name)
        self.publish_cloud()
        return f"episode {number}: {name}, {len(self.cloud)} points"

    def publish_cloud(self) -> None:
        header = Header(frame_id=FRAME, stamp=self.get_clock().now().to_msg())
        self.pub_points.publish(xyz_to_cloud(self.cloud, header))

    def _srv_reset(self, request, response):
        response.message = self.reset()
        response.success = not response.message.startswith("failed")
        return response

    def _srv_next(self, request, response):
        names = self._object_list()
        self.object_index = (self.object_index + 1) % len(names)
        response.message = self.reset(names[self.object_index])
        response.success = not response.message.startswith("failed")
        return response

    # -- execution -------------------------------------------------------------------
    def _on_widths(self, msg: Float32MultiArray) -> None:
        self._widths = list(msg.data)
        self._try_execute()

    def _on_grasps(self, msg: PoseArray) -> None:
        self._pending = msg
        self._try_execute()

    def _try_execute(self) -> None:
        """Pair a PoseArray with the widths of equal length (they travel on two topics)."""
        if self._pending is None or self._widths is None or len(self._widths) != len(self._pending.poses):
            return
        msg, widths = self._pending, self._widths
        self._pending = self._widths = None
        k = self.get_parameter("execute_top_k").value
        for pose_msg, width in list(zip(msg.poses, widths))[:k]:
            try:
                T = pose_to_matrix(pose_msg)
            except ValueError as err:
                self.get_logger().warning(f"skipped a grasp: {err}")
                continue
            result = self.executor_.execute(T, float(width))
            self.episode.executed.append(result)
            out = PoseStamped(header=msg.header, pose=matrix_to_pose(T))
            (self.pub_success if result.success else self.pub_failure).publish(out)
        ep = self.episode
        self.get_logger().info(f"episode {ep.number} ({ep.object}): {len(ep.executed)} executed, "
                               f"success rate {ep.success_rate:.2f}")


def main(args: list[str] | None = None) -> int:
    return spin_node(SimNode, args)
