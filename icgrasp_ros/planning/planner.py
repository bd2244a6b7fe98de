"""The planning service behind the ROS planner node (no ROS here): clouds in, ranked grasps out,
outcomes in as context.

A plan is a list of named stages (``stages``), run in order on one ``stages.PlanState``:

    scene -> context -> encode -> recall -> transfer -> flow -> steer -> hold -> clear -> score
          -> avoid -> collide -> rank -> spread -> select -> stroke

``scene`` validates the cloud once into a ``stages.Scene``; every other stage is one small unit
of ``planning.stages`` with its contract in its docstring. The list, and the settings that take
a stage out of it, are ``pipeline.PIPELINE``. Each plan's ``PlanResult.trace`` records, per
stage, the grasps in and out, those dropped by reason and the milliseconds (``trace``).

``GraspPlanner`` also keeps a bounded history of recent clouds so that an outcome can name the
cloud its grasp was planned on, and validates outcomes before they reach the persistent context
store. Defaults: ``config.PlannerConfig``. Poses are (N, 4, 4) gripper-base poses in the cloud's
frame, widths (N,) in metres.
"""

from __future__ import annotations

import time
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

from icgrasp_ros.geometry import gripper
from icgrasp_ros.geometry.point_cloud import downsample, validate_cloud
from icgrasp_ros.geometry.support import with_support
from icgrasp_ros.model.context_encoder import ContextQueries
from icgrasp_ros.model.context_scorer import ContextScorer
from icgrasp_ros.planning import pipeline
from icgrasp_ros.planning import stages as st
from icgrasp_ros.planning.config import DEFAULTS
from icgrasp_ros.planning.context_affinity import DescriptorCentre
from icgrasp_ros.planning.context_cache import ContextCache
from icgrasp_ros.planning.context_store import ContextEntry, ContextStore
from icgrasp_ros.planning.learned_steering import SteeringCache, shipped_steering
from icgrasp_ros.planning.trace import PlanTrace

MAX_CONTEXT_DISTANCE = 0.10  # m from the fingertip centre to the nearest cloud point
CONTEXT_CLOUD_POINTS = 2048  # points of a cloud stored with a context entry


@dataclass
class PlanResult:
    poses: np.ndarray  # (N, 4, 4) best first, the cloud's frame
    widths: np.ndarray  # (N,)
    # (N,) descending; in [0, 1] (ranking's docstring), -1 if not clear of the cloud, +1 if held
    scores: np.ndarray
    latency_ms: float
    context_size: int
    trace: PlanTrace


class GraspPlanner:
    """Policy + cloud history + context store (+ the cached context queries of its entries).
    ``context_size`` successes chosen by ``selection`` steer the flow (if the policy has a
    context encoder) and, with ``rank_by_context``, the ranking; with ``transfer_t`` > 0 the
    flow starts at that time on the paths to the chosen successes carried onto the cloud
    (``context_transfer``; 0: from pure noise); ``topup``: the most flow batches added while a
    support plane leaves too few (``sample_above_plane``); ``explore_factor``: how many times
    the asked number of grasps the flow samples while the planner explores; ``sample_factor``:
    how many times the asked number it samples always, for the ranking to choose from;
    ``learned_steering``: start with the shipped ``steering`` scorer if it fits the policy, and
    ``steer_factor``: how many times the asked number the flow samples for it to choose from,
    ``steer_rounds``, ``steer_restart_t``, ``steer_seeds``: its resampling rounds, the flow
    time each further round restarts at and on the paths to how many of the best grasps so far
    (``learned_steering.resample``); ``steer_max_residual``, ``steer_min_rival``: where a
    registration fit hands the plan to the locator (``steering_decision``); ``sampler``: the
    flow's integrator (``flow_matching.SAMPLERS``); ``max_width``: the user's gripper stroke
    (m; None: no ``stroke`` stage); ``avoid_failures``, ``failure_radius``, ``failure_angle``:
    how many stored failures the ``avoid`` stage carries onto the cloud and how near one a
    grasp loses score; ``scene_collision``, ``approach_corridor``, ``scene_clearance``: whether
    the ``collide`` stage drops grasps that strike the rest of the scene (the obstacles given
    to ``plan``), how far back the approach is kept free and the margin (m). Ablations of a
    stage: ``turn`` False drops grasps through the support plane instead of turning them;
    ``refine`` False publishes the grasps as the flow made them (ranked the same);
    ``use_scorer`` False ranks by consensus and contact."""

    def __init__(
        self,
        policy,
        store: ContextStore,
        history: int = 16,
        context_size: int = DEFAULTS.context_size,
        selection: str = DEFAULTS.context_selection,
        rank_by_context: bool = DEFAULTS.context_ranking,
        transfer_t: float = DEFAULTS.context_transfer,
        topup: int = DEFAULTS.plane_topup,
        explore_factor: int = DEFAULTS.explore_factor,
        sample_factor: int = DEFAULTS.sample_factor,
        steer_factor: int = DEFAULTS.steer_factor,
        steer_rounds: int = DEFAULTS.steer_rounds,
        steer_restart_t: float = DEFAULTS.steer_restart_t,
        steer_seeds: int = DEFAULTS.steer_seeds,
        steer_max_residual: float = DEFAULTS.steer_max_residual,
        steer_min_rival: float = DEFAULTS.steer_min_rival,
        learned_steering: bool = DEFAULTS.learned_steering,
        sampler: str = DEFAULTS.flow_sampler,
        max_width: float | None = None,
        avoid_failures: int = DEFAULTS.avoid_failures,
        failure_radius: float = DEFAULTS.failure_radius,
        failure_angle: float = DEFAULTS.failure_angle,
        scene_collision: bool = DEFAULTS.scene_collision,
        approach_corridor: float = DEFAULTS.approach_corridor,
        scene_clearance: float = DEFAULTS.scene_clearance,
        turn: bool = True,
        refine: bool = True,
        use_scorer: bool = True,
    ):
        self.policy = policy
        self.sampler = sampler
        self.turn = turn
        self.refine = refine
        self.use_scorer = use_scorer
        self.max_width = max_width
        self.avoid_failures = avoid_failures
        self.failure_radius = failure_radius
        self.failure_angle = failure_angle
        self.scene_collision = scene_collision
        self.approach_corridor = approach_corridor
        self.scene_clearance = scene_clearance
        self.steer_factor = steer_factor
        self.steer_rounds = steer_rounds
        self.steer_restart_t = steer_restart_t
        self.steer_seeds = steer_seeds
        self.steer_max_residual = steer_max_residual
        self.steer_min_rival = steer_min_rival
        self.steering = shipped_steering(policy) if learned_steering else None
        self.steering_cache = SteeringCache()
        self.transfer_t = transfer_t
        self.topup = topup
        self.explore_factor = explore_factor
        self.sample_factor = sample_factor
        self.store = store
        self.context_size = context_size
        self.selection = selection
        self.rank_by_context = rank_by_context
        self.cache = ContextCache()
        self.centre = DescriptorCentre()
        self.history = history
        self.clouds: OrderedDict[int, tuple[str, list[np.ndarray]]] = OrderedDict()
        self.latest: int | None = None

    def remember(self, key: int, frame_id: str, *targets: np.ndarray) -> None:
        """Keep a (downsampled) copy of a cloud's targets (each (N, 3); one but with
        ``target: any``) under ``key`` (its stamp in nanoseconds)."""
        rng = np.random.default_rng(key & 0xFFFFFFFF)
        kept = [downsample(t, CONTEXT_CLOUD_POINTS, rng).astype(np.float32) for t in targets]
        self.clouds[key] = (frame_id, kept)
        self.clouds.move_to_end(key)
        self.latest = key
        while len(self.clouds) > self.history:
            self.clouds.popitem(last=False)

    def plan(
        self,
        points: np.ndarray,
        num_grasps: int,
        steps: int,
        seed: int,
        support_plane: np.ndarray | None = None,
        obstacles: np.ndarray | None = None,
    ) -> PlanResult:
        """Run the ``stages`` on ``points`` (N, 3; ValueError if ``validate_cloud`` refuses them)
        and return the best ``num_grasps`` grasps, best first, with the plan's trace;
        ``obstacles`` (K, 3): the rest of the scene, which the ``collide`` stage keeps the
        grasps clear of."""
        start = time.perf_counter()
        trace = PlanTrace()
        with trace.stage("scene"):
            scene = self.scene(points, num_grasps, steps, seed, support_plane, obstacles)
            state = st.PlanState(scene)
        for stage in self.stages():
            with trace.stage(stage.name) as record:
                record.grasps_in = len(state.widths)
                stage(state, record)
                record.grasps_out = len(state.widths)
        size = len(state.context) if state.context is not None else 0
        latency = 1000 * (time.perf_counter() - start)
        return PlanResult(state.poses, state.widths, state.scores, latency, size, trace)

    def scene(
        self,
        points: np.ndarray,
        num_grasps: int,
        steps: int,
        seed: int,
        support_plane: np.ndarray | None = None,
        obstacles: np.ndarray | None = None,
    ) -> st.Scene:
        """The plan's input, validated once: the points, the support patch the policy sees
        under them if it was trained so, and the obstacles (non-finite rows dropped)."""
        pts = validate_cloud(points)
        margin = self.policy.config.support_margin
        seen = with_support(pts, support_plane, margin, seed)
        rest = np.zeros((0, 3)) if obstacles is None else np.asarray(obstacles, float)
        rest = rest[np.all(np.isfinite(rest), axis=1)]
        return st.Scene(pts, support_plane, seen, seed, num_grasps, steps, rest)

    def stages(self) -> list[st.Stage]:
        """The stages after ``scene``, in order, for the current settings (``pipeline``)."""
        return pipeline.build(self)

    def draw(self) -> st.Draw:
        """One flow batch as this planner samples it (``stages.Draw``)."""
        return st.Draw(self.policy, self.sampler, self.topup, self.turn)

    @property
    def steering(self) -> ContextScorer | None:
        """The learned context scorer (``model.context_scorer.ContextScorer``) or None; setting
        one trained on other ϕ weights than the policy's raises ValueError."""
        return self._steering

    @steering.setter
    def steering(self, scorer: ContextScorer | None) -> None:
        if scorer is not None:
            scorer.check(self.policy)
        self._steering, self._steering_policy = scorer, self.policy

    def active_steering(self) -> ContextScorer | None:
        """The scorer that may steer a plan with a context (with transfer, where the fit
        decides for it, ``steering_decision``), else None; re-checked against a replaced policy
        (ValueError if it does not fit)."""
        if self._steering is None:
            return None
        if self.policy is not self._steering_policy:
            self.steering = self._steering
        return self._steering

    def exploring(self) -> bool:
        """Whether the next plan explores: failures are stored, no success is chosen."""
        chosen, _ = self.context()
        return st.explores(self.store, chosen, self.context_size, self.rank_by_context)

    def context(self) -> tuple[list[ContextEntry], ContextQueries | None]:
        """The chosen successes and their context queries (none if there are none or
        context_size is 0)."""
        return st.choose_context(
            self.policy, self.store, self.cache, self.centre, self.context_size, self.selection
        )

    def cloud_of(self, key: int, pose: np.ndarray) -> tuple[str, np.ndarray]:
        """The frame and the remembered target cloud (N, 3) a grasp at ``pose`` (4, 4) was
        planned on: of the cloud ``key`` (0: the latest), the target nearest its fingertip
        centre. ValueError if no cloud has that key."""
        key = self.latest if key == 0 else key
        if key is None or key not in self.clouds:
            raise ValueError(f"no cloud with stamp {key} in the last {self.history} clouds")
        frame, targets = self.clouds[key]
        tcp = gripper.tcp_positions(pose)
        gaps = [np.linalg.norm(t - tcp, axis=1).min(initial=np.inf) for t in targets]
        return frame, targets[int(np.argmin(gaps))]

    def outcome(
        self, key: int, frame_id: str, pose: np.ndarray, width: float, success: bool
    ) -> ContextEntry:
        """Validate and store an executed grasp. ``key`` 0 means the latest cloud. ValueError
        with the reason if the cloud is unknown, the frame differs or the pose is far off."""
        cloud_frame, cloud = self.cloud_of(key, pose)
        if frame_id and frame_id != cloud_frame:
            raise ValueError(
                f"frame '{frame_id}' does not match the cloud's frame '{cloud_frame}'"
            )
        gap = float(np.linalg.norm(cloud - gripper.tcp_positions(pose), axis=1).min())
        if gap > MAX_CONTEXT_DISTANCE:
            raise ValueError(
                f"grasp centre is {gap:.2f} m from the cloud (more than {MAX_CONTEXT_DISTANCE} m)"
            )
        entry = ContextEntry(
            cloud, pose, float(np.clip(width, 0.0, gripper.MAX_WIDTH)), cloud_frame, success
        )
        entry.id = self.store.add(entry)
        return entry
