"""ROS 2 planner node ``icgrasp_planner``: PointCloud2 in, ranked grasps out, outcomes in as
context.

A thin shell over ``planning.planner.GraspPlanner``, ``planning.scene`` and ``planning.cell``
(the same plan as ``icgrasp plan``): it moves each cloud into the planning frame, crops and
segments it into its target(s) and the rest of the scene, plans, maps the grasps onto the
user's gripper link and publishes them, one message per plan, or answers ``~/plan_grasps``
with them (``plan_service``); it declares and validates parameters, reports its health on
/diagnostics once a second and logs why it rejects an input. No input can stop it.
"""

from __future__ import annotations

import sqlite3
import time
from pathlib import Path

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseArray, PoseStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, qos_profile_sensor_data
from rclpy.qos_overriding_options import QoSOverridingOptions
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import Float32MultiArray, Header, String
from std_srvs.srv import Trigger
from visualization_msgs.msg import MarkerArray

from icgrasp_ros.geometry import end_effector, gripper
from icgrasp_ros.model.policy import DEFAULT_CHECKPOINT, GraspPolicy
from icgrasp_ros.planning import cell, scene
from icgrasp_ros.planning.config import FIELDS, check
from icgrasp_ros.planning.context_store import ContextStore
from icgrasp_ros.planning.learned_steering import shipped_steering
from icgrasp_ros.planning.planner import GraspPlanner
from icgrasp_ros.planning.trace import PlanTrace
from icgrasp_ros.ros import parameters, plan_service
from icgrasp_ros.ros.conversions import (
    cloud_labels,
    cloud_to_xyz,
    floats,
    gripper_markers,
    pose_to_matrix,
    poses_to_array,
    quaternion_norm,
    stamp_ns,
    xyz_to_cloud,
)
from icgrasp_ros.ros.entry import spin_node
from icgrasp_ros.ros.frames import FrameResolver
from icgrasp_ros.ros.outcomes import OutcomeInputs, PlanHistory
from icgrasp_ros.ros.plan_message import plan_to_cloud, stage_values, trace_json

WARN_EVERY = 5.0  # s between repeats of one kind of warning


class PlannerNode(Node):
    def __init__(self, **kwargs):
        super().__init__("icgrasp_planner", **kwargs)
        parameters.declare(self)
        for name in FIELDS:
            check(name, self._p(name))
        self.rejected = 0
        self.plans = 0
        self.outcomes = 0  # outcome messages handled (stored or rejected)
        self.last_latency_ms = float("nan")
        self.last_context_size = 0
        self.last_trace: PlanTrace | None = None
        self.last_cloud_time = time.monotonic()
        self.latest_cloud: tuple[Header, list[scene.SceneCloud]] | None = None
        self.segmentation_warning = ""
        self.model_error = ""
        self.planner = GraspPlanner(
            self._startup_policy(),
            self._open_store(),
            learned_steering=self._p("learned_steering"),
            **cell.planner_settings(parameters.current(self)),
        )
        self._pending_policy: GraspPolicy | None = None
        self.add_on_set_parameters_callback(self._on_set)
        self.add_post_set_parameters_callback(self._post_set)
        self.frames = FrameResolver(self)
        self.history = PlanHistory()
        # depth 1: a slow plan never builds a backlog, the next plan takes the latest cloud;
        # reliability and the rest can be overridden (qos_overrides./points.subscription.*)
        sensor = QoSProfile(
            depth=1,
            durability=qos_profile_sensor_data.durability,
            reliability=qos_profile_sensor_data.reliability,
        )
        self.create_subscription(
            PointCloud2,
            "points",
            self._on_cloud,
            sensor,
            qos_overriding_options=QoSOverridingOptions.with_default_policies(),
        )
        self.outcome_inputs = OutcomeInputs(self, self._on_outcome)
        latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.pub_grasps = self.create_publisher(PoseArray, "grasps", 10)
        self.pub_widths = self.create_publisher(Float32MultiArray, "grasps/widths", 10)
        self.pub_scores = self.create_publisher(Float32MultiArray, "grasps/scores", 10)
        self.pub_markers = self.create_publisher(MarkerArray, "grasps/markers", 10)
        self.pub_plan = self.create_publisher(PointCloud2, "grasps/plan", latched)
        self.pub_planned_cloud = self.create_publisher(PointCloud2, "~/planned_cloud", latched)
        self.pub_trace = self.create_publisher(String, "~/plan_trace", latched)
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.create_service(Trigger, "~/plan", self._srv_plan)
        self.create_service(Trigger, "~/clear_context", self._srv_clear)
        plan_service.offer(self)
        self._rejected_at_last_status = 0
        self.create_timer(1.0, self._diagnostics)
        self._log_ready()

    # -- parameters ------------------------------------------------------------------
    def _p(self, name: str):
        return self.get_parameter(name).value

    def _load_policy(self, checkpoint: str) -> GraspPolicy:
        """The policy, on the CPU (``device`` auto or cpu; cuda is refused where torch sees no
        CUDA device)."""
        if self._p("device") == "cuda":
            import torch

            if not torch.cuda.is_available():
                raise ValueError("device cuda: torch sees no CUDA device (use auto or cpu)")
        return GraspPolicy.load(checkpoint or DEFAULT_CHECKPOINT)

    def _startup_policy(self) -> GraspPolicy | None:
        """The configured policy, or None with ``model_error`` set: the node stays up and
        reports ERROR on /diagnostics until a checkpoint that loads is set."""
        try:
            return self._load_policy(self._p("checkpoint"))
        except (ValueError, OSError, RuntimeError) as err:
            self.model_error = f"model failed to load: {err}"
            self.get_logger().error(self.model_error)
            return None

    def _open_store(self) -> ContextStore:
        """The context store at ``context_db``; in memory, with an error logged, where the file
        cannot be opened (a read-only path, a full disk)."""
        path = self._p("context_db")
        try:
            return ContextStore(Path(path) if path else None, capacity=self._p("context_pool"))
        except (sqlite3.Error, OSError) as err:
            self.get_logger().error(
                f"context database {path} cannot be opened ({err}): keeping the context in "
                "memory only"
            )
            return ContextStore(None, capacity=self._p("context_pool"))

    def _on_set(self, params) -> SetParametersResult:
        """Validate a whole batch of changes; nothing is applied unless all of them pass
        (applied in ``_post_set``). A new checkpoint is loaded here, to refuse one that fails."""
        self._pending_policy = None
        try:
            for p in params:
                if p.name in FIELDS:
                    check(p.name, tuple(p.value) if isinstance(p.value, list) else p.value)
                if p.name == "checkpoint":
                    self._pending_policy = self._load_policy(p.value)
        except (ValueError, OSError, RuntimeError) as err:
            self._pending_policy = None
            return SetParametersResult(successful=False, reason=str(err))
        return SetParametersResult(successful=True)

    def _post_set(self, params) -> None:
        """Apply a batch that ``_on_set`` accepted to the planner."""
        for p in params:
            if p.name == "checkpoint" and self._pending_policy is not None:
                self.planner.policy, self._pending_policy = self._pending_policy, None
                self.model_error = ""
                self._refresh_steering()
            elif p.name == "learned_steering":
                self._refresh_steering(p.value)
            elif p.name == "context_pool":
                self.planner.store.set_capacity(p.value)
            elif p.name in parameters.PLANNER_ATTRIBUTES:
                value = float(p.value) if p.name == "context_transfer" else p.value
                setattr(self.planner, parameters.PLANNER_ATTRIBUTES[p.name], value)

    def _refresh_steering(self, on: bool | None = None) -> None:
        """The shipped learned steering for the current policy (None where it does not fit)."""
        on = self._p("learned_steering") if on is None else on
        self.planner.steering = shipped_steering(self.planner.policy) if on else None

    # -- clouds and plans ------------------------------------------------------------
    def reject(self, what: str, why: str) -> None:
        self.rejected += 1
        self.get_logger().warning(f"rejected {what}: {why}", throttle_duration_sec=WARN_EVERY)

    def _planning_frame(self, header: Header) -> str:
        return self._p("planning_frame") or header.frame_id

    def _on_cloud(self, msg: PointCloud2) -> None:
        self.last_cloud_time = time.monotonic()
        config = parameters.current(self)
        try:
            header, clouds = self.targets(msg, config)
        except ValueError as err:
            return self.reject("cloud", str(err))
        self.pub_planned_cloud.publish(xyz_to_cloud(_planned_points(clouds), header))
        if not len(clouds[0].points):
            return self.reject("cloud", clouds[0].reason or "no finite points")
        self.latest_cloud = (header, clouds)
        if self._p("plan_on_cloud"):
            self.plan_clouds(header, clouds)

    def targets(self, msg: PointCloud2, config) -> tuple[Header, list[scene.SceneCloud]]:
        """The plan's header and target clouds of ``msg`` (``scene.object_clouds`` with the
        cloud's labels where it has them), with the throttled warnings a user should see: a
        downsampled cloud, a merged cluster. The clouds are remembered for outcomes. ValueError
        for a cloud that cannot be read or segmented with these settings."""
        points = cloud_to_xyz(msg)
        labels = cloud_labels(msg) if config.target == "label" else None
        if config.target == "label" and labels is None:
            raise ValueError(
                "target is label, but the cloud has no 'label' field (publish one, or set the "
                "parameter target to point, box or any)"
            )
        self.frames.sensor_frames.add(msg.header.frame_id)
        pose = self.frames.pose(
            config.planning_frame,
            msg.header.frame_id,
            end_effector.pose_from_xyz_quat(config.camera_pose),
            msg.header.stamp,
        )
        clouds = scene.object_clouds(points, pose, config, self.plans, labels)
        if clouds[0].downsampled_from:
            self.get_logger().info(
                f"clouds of {clouds[0].downsampled_from} points are downsampled to "
                f"{config.max_points} (max_points)",
                throttle_duration_sec=60.0,
            )
        self.segmentation_warning = clouds[0].warning
        if clouds[0].warning:
            self.get_logger().warning(clouds[0].warning, throttle_duration_sec=WARN_EVERY)
        header = Header(stamp=msg.header.stamp, frame_id=self._planning_frame(msg.header))
        if len(clouds[0].points):
            self.planner.remember(stamp_ns(header), header.frame_id, *(c.points for c in clouds))
        return header, clouds

    def plan_clouds(
        self, header: Header, clouds: list[scene.SceneCloud], publish: bool = True, config=None
    ) -> tuple[str, cell.CellPlan | None, np.ndarray]:
        """Plan on ``clouds`` (``cell.plan_targets``) and publish the plan unless ``publish``
        is False; returns what happened, for a human, the plan (None if refused) and its ids."""
        none = np.zeros(0, dtype=np.uint32)
        if self.planner.policy is None:
            self.reject("cloud", self.model_error)
            return f"rejected: {self.model_error}", None, none
        config = config or parameters.current(self)
        try:
            plan = cell.plan_targets(self.planner, clouds, config, self.plans)
        except ValueError as err:
            self.reject("cloud", str(err))
            return f"rejected: {err}", None, none
        result, link = plan.result, plan.link_poses
        poses, widths, scores = result.poses, result.widths, result.scores
        self.plans += 1
        self.last_latency_ms, self.last_context_size = result.latency_ms, result.context_size
        self.last_trace = result.trace
        ids = self.history.add(stamp_ns(header), header.frame_id, poses, widths)
        if publish:
            self.pub_trace.publish(String(data=trace_json(result.trace, header)))
            self.pub_widths.publish(floats(widths))
            self.pub_scores.publish(floats(scores))
            self.pub_grasps.publish(poses_to_array(link, header))
            self.pub_plan.publish(plan_to_cloud(link, widths, scores, ids, header, plan.clusters))
            self.pub_markers.publish(gripper_markers(poses, widths, scores, header))
        return f"planned {len(widths)} grasps in {result.latency_ms:.0f} ms", plan, ids

    def _srv_plan(self, request, response):
        if self.latest_cloud is None:
            response.success, response.message = False, "no cloud received yet"
        else:
            response.message = self.plan_clouds(*self.latest_cloud)[0]
            response.success = response.message.startswith("planned")
        return response

    # -- health ----------------------------------------------------------------------
    def _diagnostics(self) -> None:
        """OK; WARN when no cloud came for ``cloud_timeout`` or inputs were rejected since the
        last status; ERROR while the model is not loaded."""
        silent = time.monotonic() - self.last_cloud_time
        rejecting = self.rejected > self._rejected_at_last_status
        self._rejected_at_last_status = self.rejected
        level, message = DiagnosticStatus.OK, "planning"
        if self.model_error:
            level, message = DiagnosticStatus.ERROR, self.model_error
        elif silent > self._p("cloud_timeout"):
            level, message = DiagnosticStatus.WARN, f"no cloud for {silent:.0f} s"
        elif rejecting:
            level, message = DiagnosticStatus.WARN, "rejecting inputs (see the log)"
        status = DiagnosticStatus(
            level=level,
            name="icgrasp_planner",
            message=message,
            hardware_id=self.get_fully_qualified_name(),
        )
        status.values = [
            KeyValue(key="latency_ms", value=f"{self.last_latency_ms:.1f}"),
            KeyValue(key="context_size", value=str(self.last_context_size)),
            KeyValue(key="inputs_rejected", value=str(self.rejected)),
            KeyValue(key="plans", value=str(self.plans)),
            KeyValue(key="seconds_since_cloud", value=f"{silent:.1f}"),
            KeyValue(key="context_db", value=str(self.planner.store.path or "memory")),
            KeyValue(key="segmentation", value=self.segmentation_warning or "ok"),
            *stage_values(self.last_trace),
        ]
        arr = DiagnosticArray(status=[status])
        arr.header.stamp = self.get_clock().now().to_msg()
        self.pub_diag.publish(arr)

    def _log_ready(self) -> None:
        policy = self.planner.policy
        ranking = (
            "none: no model"
            if policy is None
            else (
                "success scorer" if policy.success_scorer is not None else "consensus and contact"
            )
        )
        self.get_logger().info(
            f"ready: checkpoint {self._p('checkpoint') or DEFAULT_CHECKPOINT} (ranked by "
            f"{ranking}), context {self.planner.store.count()} entries in "
            f"{self.planner.store.path or 'memory'}"
        )

    # -- context ---------------------------------------------------------------------
    def _on_outcome(self, kind: str, success: bool, found) -> None:
        """Store one outcome; ``found()`` gives (cloud key, planning frame, gripper-frame pose,
        width) or raises ValueError saying why the message cannot be used."""
        self.outcomes += 1
        try:
            key, frame, pose, width = found()
            entry = self.planner.outcome(key, frame, pose, width, success)
        except ValueError as err:
            return self.reject(kind, str(err))
        except sqlite3.Error as err:
            return self.reject(kind, f"the context database failed ({err})")
        self.get_logger().info(
            f"{kind} stored (entry {entry.id}); context size {self.planner.store.count()}"
        )

    def pose_outcome(self, msg: PoseStamped):
        """An outcome as a PoseStamped of the user's link in any frame the node resolves."""
        if abs(quaternion_norm(msg.pose) - 1.0) > 1e-3:
            self.get_logger().warning(
                f"outcome pose quaternion has norm {quaternion_norm(msg.pose):.3f}: normalised",
                throttle_duration_sec=WARN_EVERY,
            )
        config = parameters.current(self)
        key = stamp_ns(msg.header)
        frame = config.planning_frame or msg.header.frame_id
        cam = end_effector.pose_from_xyz_quat(config.camera_pose)
        to_plan = self.frames.pose(
            config.planning_frame, msg.header.frame_id, cam, msg.header.stamp
        )
        pose = to_plan @ scene.from_link(pose_to_matrix(msg.pose), config)
        return key, frame, pose, _width_from_cloud(self.planner, key, pose)

    def _srv_clear(self, request, response):
        n = self.planner.store.clear()
        response.success, response.message = True, f"cleared {n} context entries"
        self.get_logger().info(response.message)
        return response

    def destroy_node(self):
        self.planner.store.close()
        return super().destroy_node()


def _planned_points(clouds: list[scene.SceneCloud]) -> np.ndarray:
    """Every target's points (the planned cloud; one target but with ``target: any``)."""
    return np.concatenate([c.points for c in clouds])


def _width_from_cloud(planner: GraspPlanner, key: int, pose: np.ndarray) -> float:
    """The opening that encloses the cloud between the pads at ``pose`` (PoseStamped has no
    width): the span of the enclosed points along the jaw axis, or the maximum if none."""
    try:
        cloud = planner.cloud_of(key, pose)[1]
    except ValueError:  # an unknown cloud: ``outcome`` says so
        cloud = np.zeros((0, 3))
    local = (cloud - pose[:3, 3]) @ pose[:3, :3]
    inside = gripper.points_between_fingers(local, gripper.MAX_WIDTH)
    return (
        float(np.clip(2 * np.abs(local[inside, 0]).max(), 0.0, gripper.MAX_WIDTH))
        if inside.any()
        else gripper.MAX_WIDTH
    )


def main(args: list[str] | None = None) -> int:
    return spin_node(PlannerNode, args)
