"""The planner and the sim node in one process, driven episode by episode (demo and experiment).

Everything goes through the nodes' topics as it would between two machines: the sim
publishes the cloud, the planner plans on it and publishes grasps, the sim executes the best
``execute_top_k`` and publishes each outcome, the planner stores it. An episode ends when the
planner has handled all of its outcomes, so the next plan sees them in its context. Grasps
planned on a cloud of an earlier episode (a plan that outlasted its episode's ``timeout``) are
dropped by the sim (``match_cloud_stamp``), so they never count in a later episode.
Demonstrations are published on ``grasp_success`` by a third node, as a user would.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass

import numpy as np
import rclpy
from geometry_msgs.msg import PoseStamped
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from std_msgs.msg import Header

from icgrasp_ros.planning.stages.avoid import near_any
from icgrasp_ros.ros.conversions import matrix_to_pose
from icgrasp_ros.ros.planner_node import PlannerNode
from icgrasp_ros.ros.sim_node import FRAME, SimNode
from icgrasp_ros.sim.executor import TABLE_PLANE

REPEAT_RADIUS, REPEAT_ANGLE = 0.01, 15.0  # m, degrees: a grasp this near a failure repeats it
# s without grasps after which a received cloud is published again
REPUBLISH_AFTER = 15.0
SPIN_SLICE = 2.0  # s the loop spins before it checks whether to publish the cloud again


@dataclass
class EpisodeRow:
    episode: int
    object: str
    context: int  # context entries the planner used for this episode's plan
    executed: int
    lift_success: float
    task_hit: float  # share of executed grasps in the task region (1.0 in plain mode)
    task_success: float
    latency_ms: float
    # set by the experiment: some verified region grasp holds in this pose
    task_reachable: bool | None = None
    late_plans: int = 0  # plans of an earlier episode's cloud the sim dropped meanwhile
    # executed grasps within REPEAT_RADIUS / REPEAT_ANGLE of a failure executed before them,
    # in the object's frame
    repeats: int = 0


class ClosedLoop:
    """Context manager owning an rclpy context, both nodes and an executor."""

    def __init__(self, planner_params: dict, sim_params: dict, timeout: float = 60.0):
        self.planner_params = {
            "support_plane": list(TABLE_PLANE),
            "context_db": "",
            **planner_params,
        }
        self.sim_params = sim_params
        self.timeout = timeout
        self.failures: dict[str, np.ndarray] = {}  # per object, executed failures in its frame
        self.repeated: list[bool] = []  # per executed grasp, in order: it repeated a failure

    def __enter__(self) -> "ClosedLoop":
        # keep off other graphs
        os.environ.setdefault("ROS_DOMAIN_ID", str(40 + os.getpid() % 50))
        self.ctx = rclpy.context.Context()
        rclpy.init(context=self.ctx)
        as_params = lambda d: [Parameter(k, value=v) for k, v in d.items()]
        self.planner = PlannerNode(
            context=self.ctx, parameter_overrides=as_params(self.planner_params)
        )
        self.sim = SimNode(context=self.ctx, parameter_overrides=as_params(self.sim_params))
        self.user = rclpy.create_node("icgrasp_demonstrator", context=self.ctx)
        self.pub_demo = self.user.create_publisher(PoseStamped, "grasp_success", 10)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        for node in (self.planner, self.sim, self.user):
            self.executor.add_node(node)
        return self

    def __exit__(self, *exc) -> None:
        self.executor.shutdown()
        for node in (self.user, self.sim, self.planner):
            node.destroy_node()
        rclpy.shutdown(context=self.ctx)

    def _spin_until(self, done, deadline: float) -> bool:
        while not done() and time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.05)
        return done()

    def episode(
        self, number: int, object_name: str | None = None, new_pose: bool = True
    ) -> EpisodeRow:
        """One plan → execute (the best ``execute_top_k`` of one PoseArray) → feed back; a new
        resting pose (and object, if named) first."""
        seen = self.planner.planner.latest
        if new_pose:
            self.sim.reset(object_name)
        deadline = time.monotonic() + self.timeout
        batches, outcomes, stale = self.sim.batches, self.planner.outcomes, self.sim.stale_batches
        published = answered = -np.inf
        plans = self.planner.plans
        while self.sim.batches == batches and time.monotonic() < deadline:
            # again while the planner has no cloud of this episode (discovery may drop one), or
            # long after it last planned (its grasps were lost); never while its grasps are in
            # flight: a second cloud would be planned too, executed as well and shift every
            # later flow seed
            now = time.monotonic()
            if self.planner.plans != plans:
                plans, answered = self.planner.plans, now
            if (
                self.planner.planner.latest == seen
                or now - max(published, answered) > REPUBLISH_AFTER
            ):
                self.sim.publish_cloud()
                published = now
            self._spin_until(
                lambda: self.sim.batches > batches, min(time.monotonic() + SPIN_SLICE, deadline)
            )
        executed = len(self.sim.episode.executed)
        self._spin_until(lambda: self.planner.outcomes - outcomes >= executed, deadline)
        ep = self.sim.episode
        repeats = self._count_repeats(ep)
        return EpisodeRow(
            number,
            ep.object,
            self.planner.last_context_size,
            executed,
            ep.success_rate,
            ep.hit_rate if ep.task_region else 1.0,
            ep.task_success_rate,
            self.planner.last_latency_ms,
            late_plans=self.sim.stale_batches - stale,
            repeats=repeats,
        )

    def _count_repeats(self, ep) -> int:
        """Mark each executed grasp of ``ep`` that lies near a failure executed before it (on
        the same object), and keep its failures; returns how many repeated one."""
        repeats = 0
        failed = self.failures.get(ep.object, np.zeros((0, 4, 4)))
        for local, result in zip(ep.local, ep.executed):
            near = bool(near_any(local[None], failed, REPEAT_RADIUS, REPEAT_ANGLE)[0])
            self.repeated.append(near)
            repeats += near
            if not result.success:
                failed = np.concatenate([failed, local[None]])
        self.failures[ep.object] = failed
        return repeats

    @property
    def longest_repeat_run(self) -> int:
        """The most executed grasps in a row that each repeated a failure."""
        run = best = 0
        for near in self.repeated:
            run = run + 1 if near else 0
            best = max(best, run)
        return best

    def clear_context(self) -> None:
        """Forget every stored outcome (and the failures repeats are counted against)."""
        self.planner.planner.store.clear()
        self.failures.clear()

    def demonstrate(self, poses: np.ndarray) -> int:
        """Publish world-frame grasps on ``grasp_success`` for the current cloud, as a user would;
        the planner sees the cloud first but does not plan on it. Returns how many it stored."""
        stored = self.planner.planner.store.count()
        seen = self.planner.planner.latest
        self.planner.set_parameters([Parameter("plan_on_cloud", value=False)])
        self.sim.publish_cloud()
        self._spin_until(
            lambda: self.planner.planner.latest != seen, time.monotonic() + self.timeout
        )
        self.planner.set_parameters([Parameter("plan_on_cloud", value=True)])
        outcomes = self.planner.outcomes
        for T in poses:
            self.pub_demo.publish(
                PoseStamped(header=Header(frame_id=FRAME), pose=matrix_to_pose(T))
            )
        self._spin_until(
            lambda: self.planner.outcomes - outcomes >= len(poses), time.monotonic() + self.timeout
        )
        return self.planner.planner.store.count() - stored
