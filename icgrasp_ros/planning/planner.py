"""The planning service behind the ROS planner node (no ROS here): clouds in, ranked grasps out,
outcomes in as context.

``GraspPlanner`` keeps a bounded history of recent clouds so that an outcome can name the cloud
its grasp was planned on, validates outcomes before they reach the persistent context store,
picks the context from the stored successes (``context_selection``), starts the flow near the
context's grasps carried onto the cloud (``context_transfer``), clears each grasp against the
cloud (``refinement``) and ranks the grasps (``ranking``). With a support plane, grasps through
it are turned about their jaw axis or dropped, and more flow batches are sampled while too few
are left; where every carried grasp goes through the plane, the flow starts on them at
``context_transfer.FALLBACK_T``. While only failures are stored (exploring) the flow samples
``explore_factor`` times as many grasps, the ranking moves away from the failures and the best
grasps are spread apart (``ranking.spread_out``). With a learned ``steering`` scorer, a context
and no transfer (``transfer_t`` 0), the flow samples ``steer_factor`` times as many grasps, the
ones the scorer ranks best are kept, and further rounds restart the flow near the best and keep
the best of old and new, before the clearance and ranking (``learned_steering``); with transfer
on, the scorer is not used. Defaults: ``config.PlannerConfig``. Poses are (N, 4, 4)
gripper-base poses in the cloud's frame, widths (N,) in metres.
"""

from __future__ import annotations

import time
from collections import OrderedDict
from dataclasses import dataclass
from functools import partial
from typing import Callable

import numpy as np
import torch

from icgrasp_ros.geometry import gripper
from icgrasp_ros.geometry.point_cloud import downsample, validate_cloud
from icgrasp_ros.geometry.support import with_support
from icgrasp_ros.model.context_encoder import ContextQueries
from icgrasp_ros.model.context_scorer import ContextScorer
from icgrasp_ros.model.policy import EncodedCloud
from icgrasp_ros.planning.config import DEFAULTS
from icgrasp_ros.planning.context_affinity import (
    DescriptorCentre,
    entry_shapes,
    grasp_affinity,
    raw_descriptors,
    unit,
)
from icgrasp_ros.planning.context_cache import ContextCache
from icgrasp_ros.planning.context_selection import select
from icgrasp_ros.planning.context_store import ContextEntry, ContextStore
from icgrasp_ros.planning.context_transfer import transfer_start
from icgrasp_ros.planning.learned_steering import (
    STEER_SEED_STRIDE,
    SteeringCache,
    resample,
    shipped_steering,
)
from icgrasp_ros.planning.ranking import (
    held_in_place,
    rank_against_cloud,
    sample_above_plane,
    scorer_of,
    spread_out,
)

MAX_CONTEXT_DISTANCE = 0.10  # m from the fingertip centre to the nearest cloud point
CONTEXT_CLOUD_POINTS = 2048  # points of a cloud stored with a context entry
# stored grasps whose mean may centre descriptors before any plan
MIN_POOL_FOR_CENTRE = 8
# newest stored failures the ranking moves away from while no success is stored
AVERSION_FAILURES = 16


@dataclass
class PlanResult:
    poses: np.ndarray  # (N, 4, 4) best first, the cloud's frame
    widths: np.ndarray  # (N,)
    # (N,) descending; in [0, 1] (module docstring), -1 if not clear of the cloud, +1 if held
    scores: np.ndarray
    latency_ms: float
    context_size: int
    # grasps through the support plane that no turn cleared, summed over the batches
    dropped_by_plane: int = 0


class GraspPlanner:
    """Policy + cloud history + context store (+ the cached context queries of its entries).
    ``context_size`` successes chosen by ``selection`` steer the flow (if the policy has a
    context encoder) and, with ``rank_by_context``, the ranking; with ``transfer_t`` > 0 the
    flow starts at that time on the paths to the chosen successes carried onto the cloud
    (``context_transfer``; 0: from pure noise); ``topup``: the most flow batches added while a
    support plane leaves too few (``sample_above_plane``); ``explore_factor``: how many times
    the asked number of grasps the flow samples while the planner explores (module docstring);
    ``sample_factor``: how many times the asked number it samples always, for the ranking to
    choose from; ``learned_steering``: start with the shipped ``steering`` scorer if it fits
    the policy, and ``steer_factor``: how many times the asked number the flow samples for it
    to choose from, ``steer_rounds``, ``steer_restart_t``, ``steer_seeds``: its resampling
    rounds, the flow time each further round restarts at and on the paths to how many of the
    best grasps so far (``learned_steering.resample``);
    ``sampler``: the flow's integrator (``flow_matching.SAMPLERS``); ``turn``: turn grasps
    through the support plane off it (False: drop them, the stage's ablation); ``refine``:
    publish the grasps as the clearance step moved them (False: as the flow made them, ranked
    the same, the stage's ablation)."""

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
        learned_steering: bool = DEFAULTS.learned_steering,
        sampler: str = DEFAULTS.flow_sampler,
        turn: bool = True,
        refine: bool = True,
    ):
        self.policy = policy
        self.sampler = sampler
        self.turn = turn
        self.refine = refine
        self.steer_factor = steer_factor
        self.steer_rounds = steer_rounds
        self.steer_restart_t = steer_restart_t
        self.steer_seeds = steer_seeds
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
        self.clouds: OrderedDict[int, tuple[str, np.ndarray]] = OrderedDict()
        self.latest: int | None = None

    def remember(self, key: int, frame_id: str, points: np.ndarray) -> None:
        """Keep a (downsampled) copy of a cloud under ``key`` (its stamp in nanoseconds)."""
        rng = np.random.default_rng(key & 0xFFFFFFFF)
        self.clouds[key] = (
            frame_id,
            downsample(points, CONTEXT_CLOUD_POINTS, rng).astype(np.float32),
        )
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
    ) -> PlanResult:
        """Plan (steered by the stored successes if the policy has a context encoder), turn grasps
        through the support plane (if given) about their jaw axis or drop those no turn clears
        (``sample_above_plane``, which samples more while too few are left), rank by the success
        scorer, or consensus and contact (with a context: and affinity to it), and return the best
        ``num_grasps`` (of ``sample_factor`` times as many, or ``explore_factor`` times while
        exploring if more; with
        learned steering, of the ``num_grasps`` the scorer ranks best of ``steer_factor`` times
        as many and ``steer_rounds`` − 1 batches more restarted near the best,
        ``learned_steering.resample``)."""
        start = time.perf_counter()
        pts = validate_cloud(points)
        chosen, context = self.context()
        steer = context if self.policy.context_encoder is not None else None
        # the policy sees the table under the object if it was trained so
        seen = with_support(pts, support_plane, self.policy.config.support_margin, seed)
        encoded = self.policy.encode_cloud(seen, seed)  # once, for the flow and the affinity
        start_grasps, start_t = transfer_start(pts, chosen, seed, self.transfer_t, support_plane)
        exploring = self._exploring(chosen)
        steering = self._active_steering(chosen)
        sampled = num_grasps * max(self.sample_factor, self.explore_factor if exploring else 1)
        sampled *= self.steer_factor if steering is not None else 1

        flow = partial(self._flow, pts, seen, encoded, steer, sampled, steps, support_plane)
        poses, widths, dropped = flow(start_grasps, start_t, seed)
        if steering is not None:
            poses, widths = resample(
                self.policy,
                steering,
                encoded,
                self.steering_cache.get(self.policy, chosen),
                (poses, widths),
                lambda best, r: flow(best, self.steer_restart_t, seed + STEER_SEED_STRIDE * r)[:2],
                num_grasps,
                self.steer_rounds,
                self.steer_seeds,
            )
        held_poses, held_widths = self._held(start_grasps, chosen, support_plane)
        poses, widths = np.concatenate([held_poses, poses]), np.concatenate([held_widths, widths])
        held = np.arange(len(poses)) < len(held_poses)
        poses, widths, scores, _ = rank_against_cloud(
            pts,
            poses,
            widths,
            seed,
            self._ranking(pts, encoded, seed, chosen, context, exploring),
            support_plane,
            scorer_of(self.policy, encoded),
            held,
            self.refine,
        )
        if exploring:
            poses, widths, scores = spread_out(poses, widths, scores)
        poses, widths, scores = poses[:num_grasps], widths[:num_grasps], scores[:num_grasps]
        size = len(context) if context is not None else 0
        return PlanResult(
            poses, widths, scores, 1000 * (time.perf_counter() - start), size, dropped
        )

    def _flow(
        self,
        points: np.ndarray,
        seen: np.ndarray,
        encoded: EncodedCloud,
        context: ContextQueries | None,
        count: int,
        steps: int,
        support_plane: np.ndarray | None,
        first: tuple[np.ndarray, np.ndarray] | None,
        first_t: float,
        seed: int,
    ) -> tuple[np.ndarray, np.ndarray, int]:
        """``count`` flow samples on ``seen`` (encoded), started at ``first_t`` on the paths to
        ``first`` if given, through ``sample_above_plane`` against ``points``' support plane."""
        sample = lambda s: self.policy.plan(
            seen,
            count,
            seed=s,
            steps=steps,
            context=context,
            encoded=encoded,
            start=first,
            start_t=first_t,
            sampler=self.sampler,
        )
        return sample_above_plane(
            points, sample, count, seed, support_plane, self.topup, self.turn
        )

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

    def _active_steering(self, chosen: list[ContextEntry]) -> ContextScorer | None:
        """The scorer if it steers this plan (a context, no transfer), else None; re-checked
        against a replaced policy (ValueError if it does not fit)."""
        if self._steering is None or not chosen or self.transfer_t > 0:
            return None
        if self.policy is not self._steering_policy:
            self.steering = self._steering
        return self._steering

    @staticmethod
    def _held(
        start: tuple[np.ndarray, np.ndarray] | None,
        chosen: list[ContextEntry],
        support_plane: np.ndarray | None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """The carried grasps (and widths) that are ``held_in_place``; none without a start or
        a support plane (without one the object need not rest where it was, and the registration
        has no unmoved motion)."""
        if start is None or support_plane is None:
            return np.zeros((0, 4, 4)), np.zeros(0)
        held = held_in_place(start[0], np.stack([e.pose for e in chosen]))
        return start[0][held], start[1][held]

    def _exploring(self, chosen: list[ContextEntry]) -> bool:
        """Whether the planner explores (module docstring): failures are stored, no success is."""
        return (
            not chosen
            and self.rank_by_context
            and self.context_size > 0
            and self.store.count(success=False) > 0
        )

    def _ranking(
        self,
        points: np.ndarray,
        encoded: EncodedCloud,
        seed: int,
        chosen: list[ContextEntry],
        context: ContextQueries | None,
        exploring: bool,
    ) -> Callable[[np.ndarray, np.ndarray], np.ndarray] | None:
        """The ranking's affinity term (module docstring): to the context's successes, minus the
        aversion to the newest failures while ``exploring``, or None (no ranking by context)."""
        if chosen and self.rank_by_context and context is not None:
            return lambda P, W: self._affinity(points, encoded, P, W, seed, chosen, context)
        if not exploring:
            return None
        failures = self.store.entries(success=False)[-AVERSION_FAILURES:]
        queries = self.cache.get(self.policy, failures)
        return lambda P, W: -self._affinity(points, encoded, P, W, seed, failures, queries)

    def _affinity(
        self,
        points: np.ndarray,
        encoded: EncodedCloud,
        poses: np.ndarray,
        widths: np.ndarray,
        seed: int,
        entries: list[ContextEntry],
        context: ContextQueries,
    ) -> np.ndarray:
        """Affinity of planned grasps to the context (``context_affinity``); updates the centre."""
        shapes = entry_shapes([e.cloud for e in entries], np.stack([e.pose for e in entries]))
        aff, raw = grasp_affinity(
            self.policy,
            points,
            encoded,
            poses,
            widths,
            seed,
            context,
            shapes,
            self.centre.get(self.policy),
        )
        self.centre.update(self.policy, raw)
        return aff

    def context(self) -> tuple[list[ContextEntry], ContextQueries | None]:
        """The chosen successes and their context queries (none if there are none or
        context_size is 0)."""
        successes = self.store.entries(success=True)
        if not successes or self.context_size == 0:
            return [], None
        failures = self.store.entries(success=False) if self.selection == "clean" else []
        q = self.cache.get(self.policy, successes + failures)
        raw = raw_descriptors(q)
        centre = self.centre.get(self.policy)
        if centre is None and len(raw) >= MIN_POOL_FOR_CENTRE:
            centre = raw.mean(0)
        # without a centre, similarities say little: clean cannot judge yet and keeps the newest
        method = "fifo" if centre is None and self.selection == "clean" else self.selection
        d = unit(raw, centre)
        chosen = select(method, d[: len(successes)], d[len(successes) :], self.context_size)
        idx = torch.as_tensor(chosen.copy())
        return [successes[i] for i in chosen], q.select(idx)

    def outcome(
        self, key: int, frame_id: str, pose: np.ndarray, width: float, success: bool
    ) -> ContextEntry:
        """Validate and store an executed grasp. ``key`` 0 means the latest cloud. ValueError
        with the reason if the cloud is unknown, the frame differs or the pose is far off."""
        key = self.latest if key == 0 else key
        if key is None or key not in self.clouds:
            raise ValueError(f"no cloud with stamp {key} in the last {self.history} clouds")
        cloud_frame, cloud = self.clouds[key]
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
