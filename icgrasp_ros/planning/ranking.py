"""How the planner scores and orders grasps, and samples more while a support plane drops them.

The score of a cleared grasp (docs/how_it_works.md, "Ranking"):

    score = P(success)                                 with a success scorer,
    score = (P(success) + (1 + affinity) / 2) / 2      and with context (``context_affinity``);
    score = (consensus + contact) / 2                  without a scorer,
    score = (consensus + (1 + affinity) / 2) / 2       and with context,
    with -aversion in affinity's place                 while exploring,
    minus 1 for grasps that still collide with the cloud, or cross the support plane (score < 0),
    plus 1 for a clear stored success the registration left where it held (``held_in_place``).

P(success) is the checkpoint's success scorer (``model.success_scorer``); consensus is the
share of the other planned grasps that agree with a grasp (``consensus_scores``); contact is the
number of cloud points between the pads relative to the plan's largest; affinity is the grasp's
best feature similarity to the context's successes, aversion the same to the newest failures.
Poses are (N, 4, 4) gripper-base poses in the cloud's frame, widths (N,) in metres.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from icgrasp_ros.geometry import gripper
from icgrasp_ros.geometry.point_cloud import downsample
from icgrasp_ros.model.policy import EncodedCloud
from icgrasp_ros.planning.config import DEFAULTS
from icgrasp_ros.planning.refinement import (
    Refined,
    above_plane,
    clearance_cues,
    refine_against_cloud,
    turn_above_plane,
)

CONSENSUS_RADIUS = 0.02  # m between fingertip centres
CONSENSUS_ANGLE = np.radians(20.0)  # between approach axes and between jaw axes
CLEARANCE_POINTS = 1024  # cloud points the clearance check uses
TOPUP_SEED_STRIDE = 1_000_003  # between the flow seeds of the top-up batches
# m between fingertip centres of grasps executed apart while exploring
SPREAD_RADIUS = 0.03
# m, and largest |R - R'| entry: this close to its stored pose, a grasp did not move
HELD_TOLERANCE = (1e-4, 1e-3)

SuccessOf = Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]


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
    topup: int = DEFAULTS.plane_topup,
    turn: bool = True,
) -> tuple[np.ndarray, np.ndarray, int]:
    """Grasps from ``sample(seed)`` (poses, widths), with a ``plane`` turned off it about their jaw
    axis and those no turn clears dropped (``turn`` False: every grasp through it dropped, the
    ablation of the turn); while fewer than half of ``num_grasps`` are left, up to ``topup`` more
    batches (new seeds) are sampled and added. Returns poses, widths and how many were dropped."""
    poses, widths = sample(seed)
    if plane is None:
        return poses, widths, 0
    kept_p, kept_w, dropped = [], [], 0
    for batch in range(topup + 1):
        if batch:
            if sum(map(len, kept_w)) >= num_grasps / 2:
                break
            poses, widths = sample(seed + TOPUP_SEED_STRIDE * batch)
        turned, keep = (
            turn_above_plane(points, poses, widths, plane, np.random.default_rng(seed + batch))
            if turn
            else (poses, above_plane(poses, widths, plane))
        )
        kept_p.append(turned[keep])
        kept_w.append(widths[keep])
        dropped += int((~keep).sum())
    return np.concatenate(kept_p), np.concatenate(kept_w), dropped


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


def combined_scores(
    refined: Refined,
    cues: np.ndarray,
    affinity_of: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
    success_of: SuccessOf | None = None,
    held: np.ndarray | None = None,
) -> np.ndarray:
    """(N,) scores of cleared grasps (module docstring): ``success_of(poses, widths, cues)`` if
    given, else consensus and contact; with ``affinity_of(poses, widths)`` averaged with the
    affinity; minus 1 where not clear, plus 1 where the mask ``held`` is set and it is clear."""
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
    return scores - (~refined.clear) + (refined.clear & held if held is not None else 0)


def rank_against_cloud(
    points: np.ndarray,
    poses: np.ndarray,
    widths: np.ndarray,
    seed: int,
    affinity_of: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
    plane: np.ndarray | None = None,
    success_of: SuccessOf | None = None,
    held: np.ndarray | None = None,
    refine: bool = True,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Clear grasps against (a seeded subset of) the cloud, above ``plane`` if given, and sort
    them best first by ``combined_scores``. Returns poses, widths, scores and the clear mask, in
    that order: the grasps as cleared, or with ``refine`` False as given (scored as cleared).
    The planner runs the same steps as its ``clear``, ``score`` and ``rank`` stages."""
    refined, cues = clear_against_cloud(points, poses, widths, seed, plane)
    scores = combined_scores(refined, cues, affinity_of, success_of, held)
    order = np.argsort(-scores, kind="stable")
    out = (refined.poses, refined.widths) if refine else (poses, widths)
    return out[0][order], out[1][order], scores[order], refined.clear[order]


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


def spread_out(poses: np.ndarray, scores: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Ranked grasps' scores with that of each clear one (score ≥ 0) whose fingertip centre lies
    within SPREAD_RADIUS of a better-ranked clear grasp whose score was not halved, halved; and
    the order that puts them best first again: the first grasps executed lie apart."""
    tcp = gripper.tcp_positions(poses)
    leaders: list[int] = []
    scores = scores.copy()
    for i in np.flatnonzero(scores >= 0):
        if leaders and np.linalg.norm(tcp[leaders] - tcp[i], axis=1).min() < SPREAD_RADIUS:
            scores[i] *= 0.5
        else:
            leaders.append(i)
    return scores, np.argsort(-scores, kind="stable")
