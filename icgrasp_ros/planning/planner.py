"""The planning service behind the ROS planner node (no ROS here): clouds in, ranked grasps out,
outcomes in as context.

It keeps a bounded history of recent clouds so an outcome can name the cloud its grasp was
planned on, validates outcomes before they reach the persistent context store, picks the
context from the stored successes (``context_selection``), clears each grasp against the
cloud (``grasp_refinement``) and ranks grasps by their score (below).

With a support plane (an object on a table) most flow samples go through the table: of 32,
often under 8 could be turned off it, and fewer than 4 in many plans, so the robot had
little to choose from. While fewer than half are left, the planner samples more batches
(``sample_above_plane``); the closed loop's round-0 lift success rose from 0.51 to 0.68 on
the task objects and from 0.60 to 0.73 on unseen ones (README). And where the context's
grasps, carried onto the cloud, all go through the table and no turn about the jaw axis gets
one off it (a bar that lay on its side now pinched from above and below), the flow starts on
them at FALLBACK_T instead of 0.99: far enough back to find a grasp nearby that clears the
table, close enough to stay near them.

The score:

    score = P(success)                                 with a success scorer,
    score = (P(success) + (1 + affinity) / 2) / 2      and with context (``context_affinity``);
    score = (consensus + contact) / 2                  without a scorer,
    score = (consensus + (1 + affinity) / 2) / 2       and with context,
    with -aversion in affinity's place                 while exploring,
    minus 1 for grasps that still collide with the cloud, or cross the support plane (score < 0),
    plus 1 for a clear stored success the registration left where it held (``held_in_place``),

where P(success) is the checkpoint's fitted success scorer (``success_scorer``: ϕ's joint
queries at the cleared grasp and the clearance cues); consensus is the share of the other
planned grasps that agree with it (fingertip centre within 2 cm, approach and jaw axes within
20°, fingers swapped or not): a flow that lands many samples on one grasp marks a
well-supported mode; contact is the number of cloud points between the pads relative to the
plan's largest (more surface under the pads holds better); affinity is the grasp's best feature
similarity to the context's successes; aversion is the same similarity to the newest stored
failures. While the planner explores (failures stored, no success yet) it samples
``explore_factor`` times as many grasps (a small part is rare among the flow's samples: a mug's
handle got 0-13 of 128 on 19 resting poses, so a plan of 32 published a clear grasp on it in a
quarter of them), the grasps least like what failed rank first, and a clear one whose
fingertip centre lies within 3 cm of a better-ranked clear grasp's (itself not halved) has its
score halved (``spread_out``), so the executed grasps move on over the object and lie apart (a
hammer's handle after its head held but missed the task) instead of repeating one mode. With a
context the context says where to grasp, and contact favours the bulky parts of an object (a
mug's body, a hammer's head): with it in that score, handle hits fell by 7–10 points; the
scorer in consensus' place kept them and lifted success (README).
"""

from __future__ import annotations

import time
from collections import OrderedDict
from dataclasses import dataclass
from typing import Callable

import numpy as np
import torch

from icgrasp_ros.geometry import gripper
from icgrasp_ros.geometry.point_cloud import downsample, validate_cloud
from icgrasp_ros.model.context_encoder import ContextQueries
from icgrasp_ros.model.policy import EncodedCloud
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
from icgrasp_ros.planning.context_transfer import TRANSFER_T, transfer_grasps
from icgrasp_ros.planning.refinement import (
    Refined,
    clearance_cues,
    refine_against_cloud,
    turn_above_plane,
    turnable_above_plane,
)

CONSENSUS_RADIUS = 0.02  # m between fingertip centres
CONSENSUS_ANGLE = np.radians(20.0)  # between approach axes and between jaw axes
MAX_CONTEXT_DISTANCE = 0.10  # m from the fingertip centre to the nearest cloud point
CONTEXT_CLOUD_POINTS = 2048  # points of a cloud stored with a context entry
CLEARANCE_POINTS = 1024  # cloud points the clearance check uses
# stored grasps whose mean may centre descriptors before any plan
MIN_POOL_FOR_CENTRE = 8
# default of the more flow batches while fewer than half clear the support plane
TOPUP_BATCHES = 3
TOPUP_SEED_STRIDE = 1_000_003  # between the flow seeds of those batches
# flow start on the carried grasps when no turn gets one off the support plane
FALLBACK_T = 0.5
# m between fingertip centres of grasps executed apart while exploring
SPREAD_RADIUS = 0.03
# default of how many times num_grasps the flow samples while exploring
EXPLORE_FACTOR = 4
# newest stored failures the ranking moves away from while no success is stored
AVERSION_FAILURES = 16
# m, and largest |R - R'| entry: this close to its stored pose, a grasp did not move
HELD_TOLERANCE = (1e-4, 1e-3)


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


def consensus_scores(poses: np.ndarray) -> np.ndarray:
    """Fraction of the other grasps agreeing with each grasp (see module docstring)."""
    n = len(poses)
    if n < 2:
        return np.ones(n)
    close = (
        np.linalg.norm(
            gripper.tcp_positions(poses)[:, None] - gripper.tcp_positions(poses)[None], axis=-1
        )
        < CONSENSUS_RADIUS
    )
    cos = np.cos(CONSENSUS_ANGLE)
    approach = poses[:, :3, 2] @ poses[:, :3, 2].T > cos
    jaw = np.abs(poses[:, :3, 0] @ poses[:, :3, 0].T) > cos  # ±x: the jaw is symmetric
    agree = close & approach & jaw
    return (agree.sum(1) - 1) / (n - 1)


def sample_above_plane(
    points: np.ndarray,
    sample: Callable[[int], tuple[np.ndarray, np.ndarray]],
    num_grasps: int,
    seed: int,
    plane: np.ndarray | None,
    topup: int = TOPUP_BATCHES,
) -> tuple[np.ndarray, np.ndarray, int]:
    """Grasps from ``sample(seed)`` (poses, widths), with a ``plane`` turned off it about their jaw
    axis and those no turn clears dropped; while fewer than half of ``num_grasps`` are left, up to
    ``topup`` more batches (new seeds) are sampled and added. Returns poses, widths and how many
    were dropped."""
    poses, widths = sample(seed)
    if plane is None:
        return poses, widths, 0
    kept_p, kept_w, dropped = [], [], 0
    for batch in range(topup + 1):
        if batch:
            if sum(map(len, kept_w)) >= num_grasps / 2:
                break
            poses, widths = sample(seed + TOPUP_SEED_STRIDE * batch)
        turned, keep = turn_above_plane(
            points, poses, widths, plane, np.random.default_rng(seed + batch)
        )
        kept_p.append(turned[keep])
        kept_w.append(widths[keep])
        dropped += int((~keep).sum())
    return np.concatenate(kept_p), np.concatenate(kept_w), dropped


# (poses, widths, cues) -> P(success)
SuccessOf = Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]


def clear_against_cloud(
    points: np.ndarray,
    poses: np.ndarray,
    widths: np.ndarray,
    seed: int,
    plane: np.ndarray | None = None,
) -> tuple[Refined, np.ndarray]:
    """The clearance step on a seeded subset of the cloud (above ``plane`` if given), and the
    clearance cues of the cleared grasps (``success_scorer.CUES``)."""
    check = downsample(points, CLEARANCE_POINTS, np.random.default_rng(seed))
    refined = refine_against_cloud(check, poses, widths, plane)
    return refined, clearance_cues(poses, widths, refined, consensus_scores(refined.poses))


def scorer_of(policy, encoded: EncodedCloud) -> SuccessOf | None:
    """The policy's success scorer on one encoded cloud, or None if its checkpoint has none."""
    if policy.success_scorer is None:
        return None
    return lambda poses, widths, cues: policy.success_probability(encoded, poses, widths, cues)


def rank_against_cloud(
    points: np.ndarray,
    poses: np.ndarray,
    widths: np.ndarray,
    seed: int,
    affinity_of: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
    plane: np.ndarray | None = None,
    success_of: SuccessOf | None = None,
    held: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Clear grasps against (a seeded subset of) the cloud, above ``plane`` if given, and sort
    them best first by score (module docstring; with ``affinity_of(poses, widths)`` of the
    cleared grasps if given, else ``success_of`` if given; plus 1 where the mask ``held`` is set
    and the grasp is clear). Returns poses, widths, scores and the clear mask, in that order."""
    refined, cues = clear_against_cloud(points, poses, widths, seed, plane)
    contact, consensus = cues[:, 0], cues[:, 2]
    success = (
        success_of(refined.poses, refined.widths, cues)
        if success_of is not None and len(cues)
        else None
    )
    if affinity_of is not None and len(refined.poses):
        support = success if success is not None else consensus
        scores = 0.5 * (support + 0.5 * (1.0 + affinity_of(refined.poses, refined.widths)))
    else:
        scores = success if success is not None else 0.5 * (consensus + contact)
    scores = scores - (~refined.clear) + (refined.clear & held if held is not None else 0)
    order = np.argsort(-scores, kind="stable")
    return refined.poses[order], refined.widths[order], scores[order], refined.clear[order]


def held_in_place(carried: np.ndarray, stored: np.ndarray) -> np.ndarray:
    """Mask of carried grasps (K, 4, 4) equal to one of the stored grasps (B, 4, 4) within
    HELD_TOLERANCE: the registration found the object where it lay when that grasp held (its
    unmoved motion won, ``context_transfer._stay``), so the grasp is planned again as it was;
    the flow would move it by up to 2 cm (a mug's handle, seen anew from another side). Both
    are in the planner's one frame, as the support plane is."""
    if not len(carried) or not len(stored):
        return np.zeros(len(carried), dtype=bool)
    shift = np.linalg.norm(carried[:, None, :3, 3] - stored[None, :, :3, 3], axis=-1)
    turn = np.abs(carried[:, None, :3, :3] - stored[None, :, :3, :3]).max((-1, -2))
    return ((shift <= HELD_TOLERANCE[0]) & (turn <= HELD_TOLERANCE[1])).any(1)


def spread_out(
    poses: np.ndarray, widths: np.ndarray, scores: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ranked grasps with the score of each clear one (score ≥ 0) whose fingertip centre lies
    within SPREAD_RADIUS of a better-ranked clear grasp whose score was not halved, halved; best
    first again: the first grasps executed lie apart."""
    tcp = gripper.tcp_positions(poses)
    leaders: list[int] = []
    scores = scores.copy()
    for i in np.flatnonzero(scores >= 0):
        if leaders and np.linalg.norm(tcp[leaders] - tcp[i], axis=1).min() < SPREAD_RADIUS:
            scores[i] *= 0.5
        else:
            leaders.append(i)
    order = np.argsort(-scores, kind="stable")
    return poses[order], widths[order], scores[order]


class GraspPlanner:
    """Policy + cloud history + context store (+ the cached context queries of its entries).
    ``context_size`` successes chosen by ``selection`` steer the flow (if the policy has a
    context encoder) and, with ``rank_by_context``, the ranking; with ``transfer_t`` > 0 the
    flow starts at that time on the paths to the chosen successes carried onto the cloud
    (``context_transfer``; 0: from pure noise); ``topup``: the most flow batches added while a
    support plane leaves too few (``sample_above_plane``); ``explore_factor``: how many times
    the asked number of grasps the flow samples while the planner explores (module docstring)."""

    def __init__(
        self,
        policy,
        store: ContextStore,
        history: int = 16,
        context_size: int = 16,
        selection: str = "diverse",
        rank_by_context: bool = True,
        transfer_t: float = TRANSFER_T,
        topup: int = TOPUP_BATCHES,
        explore_factor: int = EXPLORE_FACTOR,
    ):
        self.policy = policy
        self.transfer_t = transfer_t
        self.topup = topup
        self.explore_factor = explore_factor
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
        ``num_grasps`` (of ``explore_factor`` times as many sampled while exploring)."""
        start = time.perf_counter()
        pts = validate_cloud(points)
        chosen, context = self.context()
        steer = context if self.policy.context_encoder is not None else None
        encoded = self.policy.encode_cloud(pts, seed)  # once, for the flow and the affinity
        start_grasps, start_t = self._start(pts, chosen, seed, support_plane)
        exploring = self._exploring(chosen)
        sampled = num_grasps * (self.explore_factor if exploring else 1)
        sample = lambda s: self.policy.plan(
            pts,
            sampled,
            seed=s,
            steps=steps,
            context=steer,
            encoded=encoded,
            start=start_grasps,
            start_t=start_t,
        )
        poses, widths, dropped = sample_above_plane(
            pts, sample, sampled, seed, support_plane, self.topup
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
        )
        if exploring:
            poses, widths, scores = spread_out(poses, widths, scores)
        poses, widths, scores = poses[:num_grasps], widths[:num_grasps], scores[:num_grasps]
        size = len(context) if context is not None else 0
        return PlanResult(
            poses, widths, scores, 1000 * (time.perf_counter() - start), size, dropped
        )

    def _start(
        self,
        points: np.ndarray,
        chosen: list[ContextEntry],
        seed: int,
        support_plane: np.ndarray | None,
    ) -> tuple[tuple[np.ndarray, np.ndarray] | None, float]:
        """The grasps the flow starts on and its start time: the chosen successes carried onto the
        cloud (``context_transfer``) at ``transfer_t``, turned off the support plane if given; if
        none can be, all of them at FALLBACK_T; None (pure noise) without a context or transfer."""
        if not chosen or self.transfer_t <= 0:
            return None, self.transfer_t
        feasible = (
            None
            if support_plane is None
            else lambda P, W: turnable_above_plane(P, W, support_plane)
        )
        carried = transfer_grasps(
            points,
            [e.cloud for e in chosen],
            np.stack([e.pose for e in chosen]),
            np.array([e.width for e in chosen]),
            seed,
            feasible,
            None if support_plane is None else support_plane[:3],
        )
        if support_plane is None:
            return carried, self.transfer_t
        turned, keep = turn_above_plane(
            points, *carried, support_plane, np.random.default_rng(seed)
        )
        if not keep.any():
            return carried, min(FALLBACK_T, self.transfer_t)
        return (turned[keep], carried[1][keep]), self.transfer_t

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
