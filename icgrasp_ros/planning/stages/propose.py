"""The propose stages: where the grasps come from.

- ``transfer``: the chosen successes carried onto the cloud by registration
  (``context_transfer.transfer_start``), where the flow starts (none without a context); with a
  learned locator too, the one steering decision (``steering_decision.decide``): where the fit is
  poor or ambiguous the locator steers and the flow starts from noise, else registration.
- ``flow``: the flow's samples (paper eq. 2, integrated by ``flow_sampler``), started on the
  carried grasps at ``transfer_t`` if there are any, else from noise; with a support plane each
  grasp through it is turned about its jaw axis off it or dropped, and more batches are sampled
  while fewer than half the batch is left (``ranking.sample_above_plane``).
- ``steer``: with the learned steering and a context, the best of the samples by the learned
  comparison, and rounds of the flow restarted next to the best (``learned_steering.resample``).
- ``hold``: the carried grasps that the registration left where they held, planned again as
  they were (``ranking.held_in_place``).

Poses are (N, 4, 4) gripper-base poses in the cloud's frame, widths (N,) in metres.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from icgrasp_ros.planning.context_transfer import transfer_start
from icgrasp_ros.planning.learned_steering import STEER_SEED_STRIDE, SteeringCache, resample
from icgrasp_ros.planning.ranking import held_in_place, sample_above_plane
from icgrasp_ros.planning.stages.avoid import near_any
from icgrasp_ros.planning.stages.state import PlanState
from icgrasp_ros.planning.steering_decision import LOCATOR, NO_RIVAL, decide
from icgrasp_ros.planning.trace import StageRecord

THROUGH_PLANE = "through the support plane, no turn clears it"
NOT_STEERED = "ranked below the kept ones by the learned steering"
FAILED_HERE = "carried success near a carried failure: not a start"


@dataclass(frozen=True)
class Transfer:
    """``transfer``: reads the chosen successes, the carried failures and the candidate learned
    locator; writes the flow's start grasps and time, without the carried successes within
    ``radius`` (m) and ``angle`` (degrees) of a carried failure (``avoid``; none left: the flow
    starts from noise), and, with a locator, the decision (``max_residual`` m, ``min_rival``;
    noted as ``decision`` in the record): the locator keeps steering and nothing is carried,
    or registration steers and the locator is dropped."""

    transfer_t: float
    radius: float
    angle: float
    max_residual: float
    min_rival: float
    name: str = "transfer"

    def __call__(self, state: PlanState, record: StageRecord) -> None:
        scene = state.scene
        state.start, state.start_t, fit = transfer_start(
            scene.points, state.chosen, scene.seed, self.transfer_t, scene.plane, checked=True
        )
        if fit is not None:  # a context was carried
            record.note("residual_mm", round(1000 * fit.residual, 3))
            # JSON has no infinity: a fit without a rival is noted as NO_RIVAL
            record.note("rival", round(min(fit.rival, NO_RIVAL), 3))
            choice = decide(fit, state.steering is not None, self.max_residual, self.min_rival)
            record.note("decision", f"{choice.kind}: {choice.reason}")
            if choice.kind == LOCATOR:
                state.start = None
                return
            state.steering = None
        if state.start is None or not len(state.failures):
            return
        keep = ~near_any(state.start[0], state.failures, self.radius, self.angle)
        record.drop(FAILED_HERE, int((~keep).sum()))
        state.start = (state.start[0][keep], state.start[1][keep]) if keep.any() else None


@dataclass(frozen=True)
class Draw:
    """One batch of ``count`` flow samples on the encoded scene, through the support plane's
    turn and top-up; returns the poses and widths kept, and counts in ``record`` the samples it
    made and those it dropped through the plane."""

    policy: object
    sampler: str
    topup: int
    turn: bool

    def __call__(
        self,
        state: PlanState,
        record: StageRecord,
        count: int,
        start: tuple[np.ndarray, np.ndarray] | None,
        start_t: float,
        seed: int,
    ) -> tuple[np.ndarray, np.ndarray]:
        scene = state.scene
        sample = lambda s: self.policy.plan(
            scene.seen,
            count,
            seed=s,
            steps=scene.steps,
            context=state.context if self.policy.context_encoder is not None else None,
            encoded=state.encoded,
            start=start,
            start_t=start_t,
            sampler=self.sampler,
        )
        poses, widths, dropped = sample_above_plane(
            scene.points, sample, count, seed, scene.plane, self.topup, self.turn
        )
        record.add(len(widths) + dropped)
        record.drop(THROUGH_PLANE, dropped)
        return poses, widths


@dataclass(frozen=True)
class Flow:
    """``flow``: ``num_grasps`` × ``sample_factor`` samples (× ``explore_factor`` while
    exploring, if more; × ``steer_factor`` with active steering); drops those through the
    support plane that no turn clears."""

    draw: Draw
    sample_factor: int
    explore_factor: int
    steer_factor: int
    name: str = "flow"

    def __call__(self, state: PlanState, record: StageRecord) -> None:
        factor = max(self.sample_factor, self.explore_factor if state.exploring else 1)
        factor *= self.steer_factor if state.steering is not None else 1
        state.batch = state.scene.num_grasps * factor
        state.poses, state.widths = self.draw(
            state, record, state.batch, state.start, state.start_t, state.scene.seed
        )


@dataclass(frozen=True)
class Steer:
    """``steer``: with an active learned steering, keeps the ``num_grasps`` it ranks best over
    ``rounds`` rounds, each further round adding a batch restarted at ``restart_t`` on the paths
    to the best ``seeds`` grasps; does nothing without a context."""

    draw: Draw
    cache: SteeringCache
    rounds: int
    restart_t: float
    seeds: int
    name: str = "steer"

    def __call__(self, state: PlanState, record: StageRecord) -> None:
        if state.steering is None:
            return
        scene = state.scene

        def regenerate(best: tuple[np.ndarray, np.ndarray], r: int):
            seed = scene.seed + STEER_SEED_STRIDE * r
            return self.draw(state, record, state.batch, best, self.restart_t, seed)

        poses, widths = resample(
            self.draw.policy,
            state.steering,
            state.encoded,
            self.cache.get(self.draw.policy, state.chosen),
            (state.poses, state.widths),
            regenerate,
            scene.num_grasps,
            self.rounds,
            self.seeds,
        )
        made = record.grasps_in - sum(record.dropped.values())
        record.drop(NOT_STEERED, made - len(widths))
        state.poses, state.widths = poses, widths


@dataclass(frozen=True)
class Hold:
    """``hold``: with a support plane, puts the carried grasps equal to a chosen success
    (``held_in_place``) first; they rank above every other clear grasp (``score``). Without a
    plane the object need not rest where it was, and the registration has no unmoved motion."""

    name: str = "hold"

    def __call__(self, state: PlanState, record: StageRecord) -> None:
        start, plane = state.start, state.scene.plane
        if start is None or plane is None:
            return
        held = held_in_place(start[0], np.stack([e.pose for e in state.chosen]))
        poses, widths = start[0][held], start[1][held]
        record.add(len(widths))
        state.poses = np.concatenate([poses, state.poses])
        state.widths = np.concatenate([widths, state.widths])
        state.held = np.arange(len(state.widths)) < len(widths)
