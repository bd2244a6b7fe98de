"""Stored failures steer away, so the closed loop tries something else.

- ``recall`` reads the store's newest ``count`` failures and writes ``failures``: each carried
  onto the cloud as the ``transfer`` stage carries successes (its cloud registered onto this one
  with the failed grasp's fingertip centre as the focus, ``registration.register_entries``, and
  the motion applied to its grasp).
- ``transfer`` (``propose``) leaves out the carried successes within one kernel width of a
  carried failure, so the flow does not start on a grasp that has failed there since.
- ``avoid`` reads the scored grasps and ``failures`` and writes ``scores``: a grasp loses
  ``PENALTY`` times the largest kernel

    k = exp(-½ (d / radius)² - ½ (θ / angle)²)

over the carried failures, with d (m) the distance between the fingertip centres and θ the
rotation angle between the two grasps, the smaller under the jaw's half-turn symmetry: a grasp
that repeats a failure (k ≈ 1) ranks below every grasp that does not, and one a few kernel
widths away keeps its score. Flags the grasps within one width (k > e^-1); drops none. A
failure that the registration carries to the wrong place (a symmetric object) pushes grasps
away from a place that did not fail, which costs a choice, never a grasp.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from icgrasp_ros.geometry.gripper import tcp_positions
from icgrasp_ros.planning.context_store import ContextStore
from icgrasp_ros.planning.registration import register_entries
from icgrasp_ros.planning.stages.state import PlanState
from icgrasp_ros.planning.trace import StageRecord

PENALTY = 1.0  # the score a grasp on a failure loses: as much as the scorer's whole range
NEAR = "near a stored failure, ranked lower"


def pose_gaps(poses: np.ndarray, others: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(N, F) distances (m) between the fingertip centres of N grasps (N, 4, 4) and F others
    (F, 4, 4) in one frame, and (N, F) the rotation angles between them (rad), the smaller
    under the jaw's half turn."""
    d = np.linalg.norm(tcp_positions(poses)[:, None] - tcp_positions(others)[None], axis=-1)
    rel = np.einsum("nji,fjk->nfik", poses[:, :3, :3], others[:, :3, :3])
    cos = (np.trace(rel, axis1=-2, axis2=-1) - 1) / 2
    # the half turn about the approach axis flips the signs of the first two columns
    turned = (rel[..., 2, 2] - rel[..., 0, 0] - rel[..., 1, 1] - 1) / 2
    return d, np.arccos(np.clip(np.maximum(cos, turned), -1.0, 1.0))


def failure_kernel(
    poses: np.ndarray, failures: np.ndarray, radius: float, angle_deg: float
) -> np.ndarray:
    """(N,) the largest kernel (module docstring) of N grasps (N, 4, 4) to F failed grasps
    (F, 4, 4), both in one frame; zeros if F is 0."""
    if not len(failures) or not len(poses):
        return np.zeros(len(poses))
    d, theta = pose_gaps(poses, failures)
    k = np.exp(-0.5 * (d / radius) ** 2 - 0.5 * (theta / np.radians(angle_deg)) ** 2)
    return k.max(axis=1)


def near_any(poses: np.ndarray, others: np.ndarray, radius: float, angle_deg: float) -> np.ndarray:
    """(N,) whether each grasp lies within ``radius`` (m) and ``angle_deg`` of one of
    ``others``."""
    if not len(others) or not len(poses):
        return np.zeros(len(poses), bool)
    d, theta = pose_gaps(poses, others)
    return ((d < radius) & (theta < np.radians(angle_deg))).any(axis=1)


@dataclass(frozen=True)
class Recall:
    """``recall``: the store's newest ``count`` failures carried onto the cloud (``failures``)."""

    store: ContextStore
    count: int
    name: str = "recall"

    def __call__(self, state: PlanState, record: StageRecord) -> None:
        entries = self.store.entries(success=False)[-self.count :]
        if not entries:
            return
        poses = np.stack([e.pose for e in entries])
        up = None if state.scene.plane is None else state.scene.plane[:3]
        regs = register_entries(
            state.scene.points,
            [e.cloud for e in entries],
            poses,
            state.scene.seed,
            up=up,
            checked=True,
        )
        state.failures = np.stack([r.T @ P for r, P in zip(regs, poses)])


@dataclass(frozen=True)
class Avoid:
    """``avoid``: every scored grasp loses PENALTY times its kernel to the carried failures."""

    radius: float
    angle: float
    name: str = "avoid"

    def __call__(self, state: PlanState, record: StageRecord) -> None:
        if not len(state.refined.poses) or not len(state.failures):
            return
        k = failure_kernel(state.refined.poses, state.failures, self.radius, self.angle)
        state.scores = state.scores - PENALTY * k
        record.flag(NEAR, int((k > np.exp(-1)).sum()))
