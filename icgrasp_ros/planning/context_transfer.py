"""Context transfer: context grasps carried into the current scene by registering their clouds.

A context entry is a grasp that held on the same object seen in another pose, so the rigid
motion that maps the entry's cloud onto the current cloud (``registration``) maps its grasp onto
the current object, at the same place. The planner starts the flow late on the paths to those
transferred grasps (``GraspPolicy.plan(start=...)``): the learned flow (with the context
encoder) finishes them on the current cloud. Symmetric objects stay ambiguous, as for any shape
matching; with several entries, the transferred grasps vote (``carry_grasps``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from icgrasp_ros.geometry import gripper
from icgrasp_ros.planning.context_store import ContextEntry
from icgrasp_ros.planning.refinement import turn_above_plane, turnable_above_plane
from icgrasp_ros.planning.registration import (
    Feasible,
    Registration,
    feasible_choice,
    register_entries,
)
from icgrasp_ros.planning.steering_decision import TransferFit, transfer_fit

MAX_ENTRIES = 8  # entries transferred per plan (the newest; each costs one registration)
RESIDUAL_SLACK = 2.0  # entries whose residual is within this factor of the best one are kept
VOTE_RADIUS = 0.04  # m: of 3+ transferred grasps, those with the most others this close are kept
# flow start on the carried grasps when no turn gets one off the support plane
FALLBACK_T = 0.5


def transferred_entries(count: int) -> range:
    """Indices of the entries a transfer registers, of ``count``: the newest MAX_ENTRIES."""
    return range(max(0, count - MAX_ENTRIES), count)


def kept_entries(regs: list[Registration]) -> list[int]:
    """Indices of the registrations that fit about as well as the best one (RESIDUAL_SLACK)."""
    best = min(r.residual for r in regs)
    return [i for i, r in enumerate(regs) if r.residual <= RESIDUAL_SLACK * best + 1e-6]


def carry_grasps(
    regs: list[Registration],
    poses: np.ndarray,
    widths: np.ndarray,
    feasible: Feasible | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The grasps (B, 4, 4) and widths (B,) of registered entries carried by their motions
    (``regs``, one each; with ``feasible``, each its ``feasible_choice``): those that fit about
    as well as the best one kept; of three or more, only those with the most others within
    VOTE_RADIUS (fingertip centres), since a registration that mistook a symmetric object's side
    lands alone."""
    if feasible is not None:
        regs = [feasible_choice(r, P, float(w), feasible) for r, P, w in zip(regs, poses, widths)]
    keep = kept_entries(regs)
    P, W = np.stack([regs[i].T @ poses[i] for i in keep]), widths[keep]
    if len(P) > 2:
        tcp = gripper.tcp_positions(P)
        support = (np.linalg.norm(tcp[:, None] - tcp[None], axis=-1) < VOTE_RADIUS).sum(1)
        agree = support >= support.max()
        P, W = P[agree], W[agree]
    return P, W


@dataclass(frozen=True)
class Carried:
    """Context grasps carried onto a cloud: poses (K, 4, 4) in its frame, widths (K,), and the
    registrations' fit (``steering_decision.transfer_fit``; None without an entry)."""

    poses: np.ndarray
    widths: np.ndarray
    fit: TransferFit | None


def carry(
    cloud: np.ndarray,
    entry_clouds: list[np.ndarray],
    poses: np.ndarray,
    widths: np.ndarray,
    seed: int = 0,
    feasible: Feasible | None = None,
    up: np.ndarray | None = None,
    checked: bool = False,
) -> Carried:
    """The context grasps (poses (B, 4, 4) in their clouds' frames, widths (B,)) carried onto
    ``cloud``: the ``transferred_entries`` registered (``register_entries``; with ``feasible``
    and ``up``, as on a support; ``cloud`` validated unless ``checked``) and carried
    (``carry_grasps``, with ``feasible`` if given), K ≥ 1 if B ≥ 1, with their fit."""
    chosen = list(transferred_entries(len(entry_clouds)))
    if not chosen:
        return Carried(np.zeros((0, 4, 4)), np.zeros(0), None)
    widths = np.asarray(widths)[chosen]
    regs = register_entries(
        cloud,
        [entry_clouds[i] for i in chosen],
        poses[chosen],
        seed,
        chosen,
        widths,
        feasible,
        up,
        checked,
    )
    P, W = carry_grasps(regs, poses[chosen], widths, feasible)
    return Carried(P, W, transfer_fit(regs, poses[chosen], kept_entries(regs)))


def transfer_grasps(*args, **kwargs) -> tuple[np.ndarray, np.ndarray]:
    """``carry``'s poses (K, 4, 4) and widths (K,) alone; the same arguments."""
    carried = carry(*args, **kwargs)
    return carried.poses, carried.widths


def transfer_start(
    points: np.ndarray,
    chosen: list[ContextEntry],
    seed: int,
    transfer_t: float,
    support_plane: np.ndarray | None = None,
    checked: bool = False,
) -> tuple[tuple[np.ndarray, np.ndarray] | None, float, TransferFit | None]:
    """The grasps the planner's flow starts on, its start time and the registrations' fit: the
    chosen successes carried onto ``points`` (``carry``) at ``transfer_t``, turned off the
    support plane (a, b, c, d) if given; if none can be, all of them at FALLBACK_T; None (pure
    noise, no fit) without a context or with ``transfer_t`` 0. ``checked``: ``points`` already
    passed ``validate_cloud``."""
    if not chosen or transfer_t <= 0:
        return None, transfer_t, None
    feasible = (
        None if support_plane is None else lambda P, W: turnable_above_plane(P, W, support_plane)
    )
    moved = carry(
        points,
        [e.cloud for e in chosen],
        np.stack([e.pose for e in chosen]),
        np.array([e.width for e in chosen]),
        seed,
        feasible,
        None if support_plane is None else support_plane[:3],
        checked,
    )
    carried = moved.poses, moved.widths
    if support_plane is None:
        return carried, transfer_t, moved.fit
    turned, keep = turn_above_plane(points, *carried, support_plane, np.random.default_rng(seed))
    if not keep.any():
        return carried, min(FALLBACK_T, transfer_t), moved.fit
    return (turned[keep], carried[1][keep]), transfer_t, moved.fit
