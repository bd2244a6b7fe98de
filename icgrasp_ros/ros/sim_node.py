"""ROS 2 sim node ``icgrasp_sim``: the MuJoCo twin that shows an object and executes grasps.

It publishes the object's cloud (simulated depth camera, frame ``world``, the table at z = 0;
with ``clutter`` neighbours around the object, the whole scene with a ``label`` field),
executes the best ``execute_top_k`` of each received PoseArray in the executor and publishes
each outcome on ``grasp_success`` / ``grasp_failure`` with the PoseArray's header, so the
planner's context fills by itself. A PoseArray whose stamp is not that of a cloud of the
current episode was planned for an object pose that is gone (a slow plan finishing after a
reset): it is dropped with a warning (``match_cloud_stamp``). ``~/reset`` starts a new
episode (a new resting pose), ``~/next_object`` moves on in the ``objects`` list.

Task mode (parameter ``task_region``, see ``regions.task_region_mask``): a grasp succeeds for
the task only if it holds *and* hits the region (the one hit definition); only such grasps are
published on ``grasp_success``. Episodes keep lift success and task success apart.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from geometry_msgs.msg import PoseArray, PoseStamped
from rcl_interfaces.msg import IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.node import Node
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import Float32MultiArray, Header
from std_srvs.srv import Trigger

from icgrasp_ros.geometry import random_rotations
from icgrasp_ros.ros.conversions import (
    matrix_to_pose,
    pose_to_matrix,
    stamp_ns,
    xyz_to_cloud,
)
from icgrasp_ros.ros.entry import spin_node
from icgrasp_ros.sim.camera import DepthCamera, capture_labelled_cloud
from icgrasp_ros.sim.clutter import ClutterSettings, Placed, cluttered, place_neighbours
from icgrasp_ros.sim.executor import (
    NEIGHBOUR,
    GraspExecutor,
    GraspResult,
    Scene,
    settle_on_table,
)
from icgrasp_ros.sim.objects import BrokenMeshError, load_object, resolve_objects
from icgrasp_ros.sim.regions import grasp_hits, task_region_mask

FRAME = "world"
SURFACE_POINTS = 2048  # object-frame surface samples the task region and the hits are judged on


@dataclass
class Episode:
    number: int
    object: str
    executed: list[GraspResult] = field(default_factory=list)
    # per executed grasp: in the task region (task mode)
    hits: list[bool] = field(default_factory=list)
    # per executed grasp: its pose (4, 4) in the object's frame
    local: list[np.ndarray] = field(default_factory=list)
    task_region: str = ""
    # stamps (ns) of the clouds published for this episode: grasps answer one of them
    cloud_stamps: set[int] = field(default_factory=set)
    planner_has_cloud: bool = False  # the planner echoed one of them: its grasps are coming

    @property
    def success_rate(self) -> float:
        """Lift success: the object held through lift and shake."""
        return float(np.mean([r.success for r in self.executed])) if self.executed else 0.0

    @property
    def hit_rate(self) -> float:
        return float(np.mean(self.hits)) if self.hits else 0.0

    @property
    def task_success_rate(self) -> float:
        """Held and in the task region (equals lift success without a task region)."""
        if not self.task_region:
            return self.success_rate
        ok = [r.success and h for r, h in zip(self.executed, self.hits)]
        return float(np.mean(ok)) if ok else 0.0


class SimNode(Node):
    def __init__(self, **kwargs):
        super().__init__("icgrasp_sim", **kwargs)
        self.declare_parameter(
            "object",
            "proc/mug_000",
            ParameterDescriptor(
                description="catalogue name (proc/<family>_<i>, rand/<i>) or a mesh path"
            ),
        )
        self.declare_parameter(
            "objects",
            [""],
            ParameterDescriptor(
                description="objects ~/next_object cycles through (empty: just 'object')"
            ),
        )
        self.declare_parameter(
            "seed", 0, ParameterDescriptor(description="seed of the resting poses and camera")
        )
        self.declare_parameter(
            "execute_top_k",
            4,
            ParameterDescriptor(
                description="grasps executed per received PoseArray (best first)",
                integer_range=[IntegerRange(from_value=1, to_value=128, step=1)],
            ),
        )
        self.declare_parameter(
            "camera_views",
            1,
            ParameterDescriptor(
                description="camera viewpoints merged into the cloud (1 = one depth camera)",
                integer_range=[IntegerRange(from_value=1, to_value=8, step=1)],
            ),
        )
        self.declare_parameter(
            "noise_std", 0.001, ParameterDescriptor(description="depth noise of the camera (m)")
        )
        self.declare_parameter(
            "task_region",
            "",
            ParameterDescriptor(
                description="task mode: a named region (handle on mugs, head on hammers), "
                "sphere:x,y,z,r or halfspace:nx,ny,nz,d in the object frame (m); a grasp succeeds "
                "only if it holds and hits it; empty: plain mode"
            ),
        )
        self.declare_parameter(
            "clutter",
            0,
            ParameterDescriptor(
                description="neighbours stood around the object each episode, 1-5 cm from it "
                "(objects drawn from 'objects', else the catalogue's training families); with "
                "any, the cloud is the whole scene, table included, with a 'label' field (0 the "
                "object, k a neighbour, -1 the table), and touching a neighbour fails a grasp",
                integer_range=[IntegerRange(from_value=0, to_value=6, step=1)],
            ),
        )
        self.declare_parameter(
            "republish_after",
            0.0,
            ParameterDescriptor(
                description="publish the episode's cloud again when no grasps came this many "
                "seconds after it (a planner that subscribed late missed it); 0: never (s)"
            ),
        )
        self.declare_parameter(
            "planner_cloud_topic",
            "/icgrasp_planner/planned_cloud",
            ParameterDescriptor(
                description="where the planner echoes each cloud it received; once it echoed "
                "one of this episode, the cloud is not published again however long the plan "
                "takes (empty: republish_after alone decides)",
                read_only=True,
            ),
        )
        self.declare_parameter(
            "match_cloud_stamp",
            True,
            ParameterDescriptor(
                description="execute only grasps stamped with a cloud of the current episode "
                "(the planner echoes the cloud's stamp); false: execute any PoseArray"
            ),
        )
        self.pub_points = self.create_publisher(PointCloud2, "points", 10)
        self.pub_success = self.create_publisher(PoseStamped, "grasp_success", 10)
        self.pub_failure = self.create_publisher(PoseStamped, "grasp_failure", 10)
        self.create_subscription(PoseArray, "grasps", self._on_grasps, 10)
        self.create_subscription(Float32MultiArray, "grasps/widths", self._on_widths, 10)
        if self.get_parameter("planner_cloud_topic").value:
            self.create_subscription(
                PointCloud2,
                self.get_parameter("planner_cloud_topic").value,
                self._on_planner_cloud,
                10,
            )
        self.create_service(Trigger, "~/reset", self._srv_reset)
        self.create_service(Trigger, "~/next_object", self._srv_next)
        self.object_index = 0
        self.episode: Episode | None = None
        self.history: list[Episode] = []
        self._pending: PoseArray | None = None
        self._widths: list[float] | None = None
        self.executor_: GraspExecutor | None = None
        self.region: np.ndarray | None = None
        self.batches = 0  # PoseArrays executed (each its best execute_top_k grasps)
        self.stale_batches = 0  # PoseArrays dropped: planned for a cloud of another episode
        self.add_on_set_parameters_callback(self._on_set)
        self.published_at, self._batches_at_publish = time.monotonic(), 0
        self.create_timer(0.5, self._republish)
        self.reset(self.get_parameter("object").value)

    # -- episodes --------------------------------------------------------------------
    def _object_list(self) -> list[str]:
        names = [n for n in self.get_parameter("objects").value if n]
        return names or [self.get_parameter("object").value]

    def reset(self, name: str | None = None, keep_pose: bool = False) -> str:
        """New episode: the object (default: the current one) settles in a new random pose, or
        with ``keep_pose`` stays as it lies and the camera takes a fresh view (another object
        than the current one is always put down anew)."""
        name = name or (self.episode.object if self.episode else self._object_list()[0])
        number = len(self.history) + (self.episode is not None)
        rng = np.random.default_rng([self.get_parameter("seed").value, number])
        if not keep_pose or self.executor_ is None or name != self.episode.object:
            try:
                obj = load_object(name)
            except BrokenMeshError as err:
                self.get_logger().error(str(err))
                return f"failed: {err}"
            pose = settle_on_table(obj, random_rotations(1, rng)[0])
            self.obj, self.object_pose = obj, pose
            self.surface, _ = obj.sample_surface(
                SURFACE_POINTS, np.random.default_rng([self.get_parameter("seed").value])
            )
            self.region = self._region(self.get_parameter("task_region").value)
            self.executor_ = GraspExecutor(cluttered(Scene(obj, pose), self._neighbours(obj, rng)))
        cam = DepthCamera(noise_std=self.get_parameter("noise_std").value)
        self.cloud, self.labels = capture_labelled_cloud(
            self.executor_,
            self.get_parameter("camera_views").value,
            rng,
            cam,
            scene=bool(self.executor_.scene.neighbours),
        )
        if self.episode is not None:
            self.history.append(self.episode)
        self.episode = Episode(
            number,
            name,
            task_region=self.get_parameter("task_region").value if self.region is not None else "",
        )
        self.publish_cloud()
        return f"episode {number}: {name}, {len(self.cloud)} points"

    def _neighbours(self, obj, rng: np.random.Generator) -> list[Placed]:
        """``clutter`` neighbours drawn from the other ``objects`` (else the catalogue's
        training families) and placed around ``obj``; one whose mesh is broken is left out,
        logged."""
        count = self.get_parameter("clutter").value
        names = [n for n in self._object_list() if n != obj.name] or resolve_objects("proc:1")
        others = []
        for name in rng.choice(names, count) if count else ():
            try:
                others.append(load_object(str(name)))
            except BrokenMeshError as err:
                self.get_logger().error(f"neighbour left out: {err}")
        if not others:
            return []
        settings = ClutterSettings(neighbours=(count, count))
        return place_neighbours(obj, self.object_pose, others, settings, rng)

    def _region(self, spec: str) -> np.ndarray | None:
        """The task region's mask on the object's surface samples; None in plain mode or if the
        spec does not fit this object (logged; the episode runs in plain mode)."""
        if not spec:
            return None
        try:
            return task_region_mask(self.obj, self.surface, spec)
        except ValueError as err:
            self.get_logger().error(f"{err}; running in plain mode")
            return None

    def _on_set(self, params) -> SetParametersResult:
        for p in params:
            if p.name == "task_region" and p.value and self.executor_ is not None:
                try:
                    task_region_mask(self.obj, self.surface, p.value)
                except ValueError as err:
                    return SetParametersResult(successful=False, reason=str(err))
        return SetParametersResult(successful=True)

    def publish_cloud(self) -> None:
        header = Header(frame_id=FRAME, stamp=self.get_clock().now().to_msg())
        if not stamp_ns(header) and self.get_parameter("match_cloud_stamp").value:
            self.get_logger().warning(
                "the clock reads 0 (use_sim_time without /clock?): every cloud has the same "
                "stamp, so grasps of an earlier episode cannot be told apart",
                throttle_duration_sec=60.0,
            )
        self.episode.cloud_stamps.add(stamp_ns(header))
        labels = self.labels if self.executor_.scene.neighbours else None
        self.pub_points.publish(xyz_to_cloud(self.cloud, header, labels))
        self.published_at = time.monotonic()
        self._batches_at_publish = self.batches

    def _on_planner_cloud(self, msg: PointCloud2) -> None:
        if self.episode is not None and stamp_ns(msg.header) in self.episode.cloud_stamps:
            self.episode.planner_has_cloud = True

    def _republish(self) -> None:
        """The episode's cloud again while no grasps answered it for ``republish_after`` and
        the planner has not echoed it (a second cloud during a slow plan would be planned and
        executed too)."""
        after = self.get_parameter("republish_after").value
        if after <= 0 or self.episode is None or self.batches != self._batches_at_publish:
            return
        if self.episode.planner_has_cloud:
            return
        if time.monotonic() - self.published_at > after:
            self.get_logger().info("no grasps for the cloud: publishing it again")
            self.publish_cloud()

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
        if (
            self._pending is None
            or self._widths is None
            or len(self._widths) != len(self._pending.poses)
        ):
            return
        msg, widths = self._pending, self._widths
        self._pending = self._widths = None
        if self._stale(msg.header):
            return
        self.batches += 1
        k = self.get_parameter("execute_top_k").value
        for pose_msg, width in list(zip(msg.poses, widths))[:k]:
            try:
                T = pose_to_matrix(pose_msg)
            except ValueError as err:
                self.get_logger().warning(f"skipped a grasp: {err}")
                continue
            result = self.executor_.execute(T, float(width))
            hit = self._hits(T, float(width))
            self.episode.executed.append(result)
            self.episode.hits.append(hit)
            self.episode.local.append(np.linalg.inv(self.object_pose) @ T)
            out = PoseStamped(header=msg.header, pose=matrix_to_pose(T))
            (self.pub_success if result.success and hit else self.pub_failure).publish(out)
        ep = self.episode
        task = (
            f", task success {ep.task_success_rate:.2f} (hits {ep.hit_rate:.2f})"
            if ep.task_region
            else ""
        )
        struck = sum(r.reason == NEIGHBOUR for r in ep.executed)
        task += f", {struck} struck a neighbour" if self.executor_.scene.neighbours else ""
        self.get_logger().info(
            f"episode {ep.number} ({ep.object}): {len(ep.executed)} executed, "
            f"lift success {ep.success_rate:.2f}{task}"
        )

    def _stale(self, header: Header) -> bool:
        """Whether grasps with ``header`` answer no cloud of this episode (then counted and
        logged; never with ``match_cloud_stamp`` off)."""
        if not self.get_parameter("match_cloud_stamp").value:
            return False
        if stamp_ns(header) in self.episode.cloud_stamps:
            return False
        self.stale_batches += 1
        self.get_logger().warning(
            f"grasps stamped {stamp_ns(header)} ns answer no cloud of episode "
            f"{self.episode.number} (planned for an earlier pose?): not executed; a planner that "
            "does not echo the cloud's stamp needs match_cloud_stamp:=false",
            throttle_duration_sec=5.0,
        )
        return True

    def _hits(self, T: np.ndarray, width: float) -> bool:
        """Whether a world-frame grasp hits the task region (always true in plain mode)."""
        if self.region is None:
            return True
        local = np.linalg.inv(self.object_pose) @ T
        return bool(grasp_hits(self.surface, self.region, local[None], np.array([width]))[0])


def main(args: list[str] | None = None) -> int:
    return spin_node(SimNode, args)
