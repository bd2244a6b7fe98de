"""One steering decision per plan: registration or the learned locator.

Registration carries the context's grasps exactly where the context's shape and the scene's are
the same rigid shape; where they are not (a stretched shape, another instance), or where the
shape lands on itself turned (a symmetric one), the carried grasps may sit on the wrong part. The
fit says which: its residual (the two-way distance of the best motion, ``registration._decide``)
grows with the shape's difference, and a *rival* (another distinct motion that carries the
grasp elsewhere, ``RIVAL_DISTANCE`` away, and fits nearly as well) marks a turn of a symmetric
shape. ``decide`` takes the locator (``learned_steering``) when the residual passes
``max_residual`` (> 0) or a rival's residual is within ``min_rival`` (> 1) times the best, else
registration. The thresholds are measured (``bench.steering_rule``): a handover must buy hits.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from icgrasp_ros.geometry import gripper
from icgrasp_ros.planning.registration import Registration

RIVAL_DISTANCE = 0.02  # m between fingertip centres: a rival carries the grasp elsewhere
REGISTRATION, LOCATOR = "registration", "locator"
NO_RIVAL = 99.0  # a rival ratio this large (or none, inf) is noted as none


@dataclass(frozen=True)
class TransferFit:
    """How well the kept entries' registrations fit: the best ``residual`` (m) and, for the
    median kept entry, its best rival's residual over its own (``rival``; inf without one)."""

    residual: float
    rival: float


@dataclass(frozen=True)
class Decision:
    """What steers a plan (``REGISTRATION`` or ``LOCATOR``) and why, in words."""

    kind: str
    reason: str


def rival_ratio(reg: Registration, pose: np.ndarray) -> float:
    """The least residual ratio, to ``reg``'s own, of its alternatives that carry the grasp
    ``pose`` (4, 4) more than RIVAL_DISTANCE from where ``reg`` carries it; inf if none does."""
    tcp = lambda T: gripper.tcp_positions((T @ pose)[None])[0]
    here = tcp(reg.T)
    ratios = [
        a.residual / max(reg.residual, 1e-9)
        for a in reg.alternatives
        if np.linalg.norm(tcp(a.T) - here) > RIVAL_DISTANCE
    ]
    return min(ratios, default=float("inf"))


def transfer_fit(regs: list[Registration], poses: np.ndarray, kept: list[int]) -> TransferFit:
    """The fit of the entries registered as ``regs`` (grasps ``poses`` (B, 4, 4) in their
    clouds' frames), of which ``kept`` carried their grasps."""
    rivals = sorted(rival_ratio(regs[i], poses[i]) for i in kept)
    return TransferFit(min(regs[i].residual for i in kept), rivals[(len(rivals) - 1) // 2])


def decide(fit: TransferFit, has_locator: bool, max_residual: float, min_rival: float) -> Decision:
    """Registration unless a locator is there and the fit is poor (``fit.residual`` above
    ``max_residual``, m, if that is > 0) or ambiguous (``fit.rival`` below ``min_rival``)."""
    if not has_locator:
        return Decision(REGISTRATION, "no learned locator for this policy")
    rival = f"rival {fit.rival:.2f}" if fit.rival < NO_RIVAL else "no rival"
    mm = f"residual {1000 * fit.residual:.1f} mm, {rival}"
    if 0 < max_residual < fit.residual:
        return Decision(LOCATOR, f"poor fit ({mm})")
    if fit.rival < min_rival:
        return Decision(LOCATOR, f"ambiguous fit ({mm})")
    return Decision(REGISTRATION, f"fit holds ({mm})")
