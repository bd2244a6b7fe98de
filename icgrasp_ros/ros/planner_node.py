"""ROS 2 planner node ``icgrasp_planner``: PointCloud2 in, ranked grasps out, outcomes in as
context.

A thin shell over ``icgrasp_ros.planning.planner.GraspPlanner``: it converts messages, declares and
validates parameters, and logs why it rejects an input. No input can stop it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseArray, PoseStamped
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import Float32MultiArray
from std_srvs.srv import Trigger
from visualization_msgs.msg import MarkerArray

from icgrasp_ros.geometry import gripper
from icgrasp_ros.model.policy import GraspPolicy
from icgrasp_ros.planning.config import FIELDS, check
from icgrasp_ros.planning.context_store import ContextStore
from icgrasp_ros.planning.planner import GraspPlanner
from icgrasp_ros.ros.conversions import (
    cloud_to_xyz,
    floats,
    gripper_markers,
    pose_to_matrix,
    poses_to_array,
    quaternion_norm,
)
from icgrasp_ros.ros.entry import spin_node

DEFAULT_CHECKPOINT = "incontext"
# parameter -> GraspPlanner attribute, changed in place when the parameter is set
PLANNER_ATTRIBUTES = {
    "context_size": "context_size",
    "context_selection": "selection",
    "context_ranking": "rank_by_context",
    "context_transfer": "transfer_t",
    "plane_topup": "topup",
    "explore_factor": "explore_factor",
}


def descriptor(name: str) -> ParameterDescriptor:
    """The ROS descriptor of planner parameter ``name`` from its ``PlannerConfig`` field."""
    meta = FIELDS[name].metadata
    desc = ParameterDescriptor(description=meta["description"], read_only=meta["read_only"])
    if meta["lo"] is not None and FIELDS[name].type == "int":
        desc.integer_range = [IntegerRange(from_value=meta["lo"], to_value=meta["hi"], step=1)]
    elif meta["lo"] is not None:
        desc.floating_point_range = [
            FloatingPointRange(from_value=meta["lo"], to_value=meta["hi"], step=0.0)
        ]
    return desc


def ros_default(name: str):
    """A field's default as a ROS parameter value (tuples become lists)."""
    value = FIELDS[name].default
    return list(value) if isinstance(value, tuple) else value


class PlannerNode(Node):
    def __init__(self, **kwargs):
        super().__init__("icgrasp_planner", **kwargs)
        for name in FIELDS:
            self.declare_parameter(name, ros_default(name), descriptor(name))
        self.rejected = 0
        self.plans = 0
        self.last_latency_ms = float("nan")
        self.last_context_size = 0
        self.outcomes = 0  # outcome messages handled (stored or rejected)
        for name in FIELDS:
            check(name, self._p(name))
        self.planner = GraspPlanner(
            self._load_policy(self._p("checkpoint")),
            self._open_store(),
            context_size=self._p("context_size"),
            selection=self._p("context_selection"),
            rank_by_context=self._p("context_ranking"),
            transfer_t=self._p("context_transfer"),
            topup=self._p("plane_topup"),
            explore_factor=self._p("explore_factor"),
        )
        self._pending_policy: GraspPolicy | None = None
        self.add_on_set_parameters_callback(self._on_set)
        self.add_post_set_parameters_callback(self._post_set)
        reliability = self._p("reliability")
        # depth 1: a slow plan never builds a backlog, the next plan takes the latest cloud
        qos = QoSProfile(
            depth=1,
            durability=qos_profile_sensor_data.durability,
            reliability=ReliabilityPolicy.BEST_EFFORT
            if reliability == "best_effort"
            else ReliabilityPolicy.RELIABLE,
        )
        self.latest_cloud: PointCloud2 | None = None
        self.create_subscription(PointCloud2, "points", self._on_cloud, qos)
        self.create_subscription(
            PoseStamped, "grasp_success", lambda m: self._on_outcome(m, True), 10
        )
        self.create_subscription(
            PoseStamped, "grasp_failure", lambda m: self._on_outcome(m, False), 10
        )
        self.pub_grasps = self.create_publisher(PoseArray, "grasps", 10)
        self.pub_widths = self.create_publisher(Float32MultiArray, "grasps/widths", 10)
        self.pub_scores = self.create_publisher(Float32MultiArray, "grasps/scores", 10)
        self.pub_markers = self.create_publisher(MarkerArray, "grasps/markers", 10)
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.create_service(Trigger, "~/plan", self._srv_plan)
        self.create_service(Trigger, "~/clear_context", self._srv_clear)
        ranking = (
            "success scorer"
            if self.planner.policy.success_scorer is not None
            else "consensus and contact"
        )
        self.get_logger().info(
            f"ready: checkpoint {self._p('checkpoint') or DEFAULT_CHECKPOINT} (ranked by "
            f"{ranking}), "
            f"context {self.planner.store.count()} entries in {self._p('context_db') or 'memory'}"
        )

    # -- parameters ------------------------------------------------------------------
    def _p(self, name: str):
        return self.get_parameter(name).value

    def _load_policy(self, checkpoint: str) -> GraspPolicy:
        policy = GraspPolicy.load(checkpoint or DEFAULT_CHECKPOINT)
        # the policy runs on the CPU; cuda is accepted for configs shared with GPU hosts
        return policy

    def _open_store(self) -> ContextStore:
        path = self._p("context_db")
        return ContextStore(Path(path) if path else None, capacity=self._p("context_pool"))

    def _on_set(self, params) -> SetParametersResult:
        """Validate a whole batch of changes; nothing is applied unless all of them pass
        (applied in ``_post_set``). A new checkpoint is loaded here, to refuse one that fails."""
        self._pending_policy = None
        try:
            for p in params:
                check(p.name, p.value)
                if p.name == "checkpoint":
                    self._pending_policy = self._load_policy(p.value)
        except (ValueError, OSError) as err:
            self._pending_policy = None
            return SetParametersResult(successful=False, reason=str(err))
        return SetParametersResult(successful=True)

    def _post_set(self, params) -> None:
        """Apply a batch that ``_on_set`` accepted to the planner."""
        for p in params:
            if p.name == "checkpoint" and self._pending_policy is not None:
                self.planner.policy, self._pending_policy = self._pending_policy, None
            elif p.name == "context_pool":
                self.planner.store.set_capacity(p.value)
            elif p.name in PLANNER_ATTRIBUTES:
                value = float(p.value) if p.name == "context_transfer" else p.value
                setattr(self.planner, PLANNER_ATTRIBUTES[p.name], value)

    # -- clouds and plans ------------------------------------------------------------
    def _reject(self, what: str, why: str) -> None:
        self.rejected += 1
        self.get_logger().warning(f"rejected {what}: {why}")

    def _on_cloud(self, msg: PointCloud2) -> None:
        try:
            points = cloud_to_xyz(msg)
        except ValueError as err:
            return self._reject("cloud", str(err))
        finite = points[np.all(np.isfinite(points), axis=1)]
        if len(finite) > self._p("max_points"):
            self.get_logger().warning(
                f"cloud of {len(finite)} points downsampled to {self._p('max_points')}"
            )
            rng = np.random.default_rng(self.plans)
            finite = finite[rng.choice(len(finite), self._p("max_points"), replace=False)]
        if len(finite) == 0:
            return self._reject("cloud", "no finite points")
        self.planner.remember(_stamp_ns(msg.header), msg.header.frame_id, finite)
        self.latest_cloud = (msg.header, finite)
        if self._p("plan_on_cloud"):
            self._plan(msg.header, finite)

    def _plan(self, header, points: np.ndarray) -> str:
        plane = np.array(self._p("support_plane"), float)
        try:
            result = self.planner.plan(
                points,
                self._p("num_grasps"),
                self._p("flow_steps"),
                self._p("seed") + self.plans,
                plane if np.any(plane) else None,
            )
        except ValueError as err:
            self._reject("cloud", str(err))
            return f"rejected: {err}"
        self.plans += 1
        self.last_latency_ms = result.latency_ms
        self.last_context_size = result.context_size
        self.pub_widths.publish(floats(result.widths))
        self.pub_scores.publish(floats(result.scores))
        self.pub_grasps.publish(poses_to_array(result.poses, header))
        self.pub_markers.publish(
            gripper_markers(result.poses, result.widths, result.scores, header)
        )
        self._diagnostics(result.latency_ms, result.context_size)
        return f"planned {len(result.widths)} grasps in {result.latency_ms:.0f} ms"

    def _srv_plan(self, request, response):
        if self.latest_cloud is None:
            response.success, response.message = False, "no cloud received yet"
        else:
            response.message = self._plan(*self.latest_cloud)
            response.success = response.message.startswith("planned")
        return response

    def _diagnostics(self, latency_ms: float, context: int) -> None:
        status = DiagnosticStatus(
            level=DiagnosticStatus.OK,
            name="icgrasp_planner",
            message="planning",
            hardware_id=self.get_fully_qualified_name(),
        )
        status.values = [
            KeyValue(key="latency_ms", value=f"{latency_ms:.1f}"),
            KeyValue(key="context_size", value=str(context)),
            KeyValue(key="inputs_rejected", value=str(self.rejected)),
            KeyValue(key="plans", value=str(self.plans)),
        ]
        arr = DiagnosticArray(status=[status])
        arr.header.stamp = self.get_clock().now().to_msg()
        self.pub_diag.publish(arr)

    # -- context ---------------------------------------------------------------------
    def _on_outcome(self, msg: PoseStamped, success: bool) -> None:
        self.outcomes += 1
        kind = "success" if success else "failure"
        try:
            pose = pose_to_matrix(msg.pose)
            if abs(quaternion_norm(msg.pose) - 1.0) > 1e-3:
                self.get_logger().warning(
                    f"{kind} pose quaternion has norm {quaternion_norm(msg.pose):.3f}: normalised"
                )
            key = _stamp_ns(msg.header)
            width = _width_from_cloud(self.planner, key, pose)
            entry = self.planner.outcome(key, msg.header.frame_id, pose, width, success)
        except ValueError as err:
            return self._reject(kind, str(err))
        self.get_logger().info(
            f"{kind} stored (entry {entry.id}); context size {self.planner.store.count()}"
        )

    def _srv_clear(self, request, response):
        n = self.planner.store.clear()
        response.success, response.message = True, f"cleared {n} context entries"
        self.get_logger().info(response.message)
        return response

    def destroy_node(self):
        self.planner.store.close()
        return super().destroy_node()


def _stamp_ns(header) -> int:
    return header.stamp.sec * 1_000_000_000 + header.stamp.nanosec


def _width_from_cloud(planner: GraspPlanner, key: int, pose: np.ndarray) -> float:
    """The opening that encloses the cloud between the pads at ``pose`` (PoseStamped has no
    width): the span of the enclosed points along the jaw axis, or the maximum if none."""
    cloud = planner.clouds.get(planner.latest if key == 0 else key, ("", np.zeros((0, 3))))[1]
    local = (cloud - pose[:3, 3]) @ pose[:3, :3]
    inside = gripper.points_between_fingers(local, gripper.MAX_WIDTH)
    return (
        float(np.clip(2 * np.abs(local[inside, 0]).max(), 0.0, gripper.MAX_WIDTH))
        if inside.any()
        else gripper.MAX_WIDTH
    )


def main(args: list[str] | None = None) -> int:
    return spin_node(PlannerNode, args)
