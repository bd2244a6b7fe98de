"""Learned context steering without registration: keep the planned grasps a learned comparison
with the context ranks best (``model.context_scorer``).

The flow samples ``steer_factor`` times as many grasps as asked; each grasp's ϕ features in its
own frame, under both jaw orientations, are scored against the chosen context entries' (each
entry encoded once on its own cloud, in its own grasp frame, both jaw twins; cached by entry
id), and the best are kept. All features are grasp-frame invariants, so the logits do not
change when the current scene moves with its grasps or a context scene with its grasp, and the
kept grasps move with the cloud. Poses are (N, 4, 4) in the current cloud's frame, widths (N,)
in metres.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from icgrasp_ros.model.context_encoder import raw_descriptors
from icgrasp_ros.model.context_scorer import ContextScorer, phi_fingerprint
from icgrasp_ros.model.policy import CHECKPOINT_DIR, EncodedCloud
from icgrasp_ros.planning.context_affinity import HALF_TURN, planned_descriptors
from icgrasp_ros.planning.context_cache import EntryCache
from icgrasp_ros.planning.context_store import ContextEntry

SHIPPED = CHECKPOINT_DIR / "steering.pt"


def shipped_steering(policy, path: str | Path = SHIPPED) -> ContextScorer | None:
    """The shipped scorer if the file exists and was trained on ``policy``'s ϕ, else None
    (also without a policy)."""
    path = Path(path)
    if policy is None or not path.exists():
        return None
    scorer = ContextScorer.load(path)
    return scorer if scorer.fingerprint == phi_fingerprint(policy) else None


def entry_features(policy, entries: list[ContextEntry]) -> np.ndarray:
    """(B, 2, D) ϕ features of B context entries at their grasps, as stored and half-turned,
    each on its own cloud and in its own grasp frame (float32)."""
    if not entries:
        return np.zeros((0, 2, 0), np.float32)
    clouds = [e.cloud for e in entries] * 2
    poses = np.stack([e.pose for e in entries])
    widths = np.array([e.width for e in entries])
    q = policy.encode_context(
        clouds, np.concatenate([poses, poses @ HALF_TURN]), np.concatenate([widths, widths])
    )
    d = raw_descriptors(q).astype(np.float32)
    return d.reshape(2, len(entries), -1).transpose(1, 0, 2)


class SteeringCache(EntryCache):
    """Context features (``entry_features``) per stored entry id, for one policy: ``get`` gives
    (B, 2, D) features of the entries in their order."""

    def __init__(self):
        super().__init__(
            lambda policy, entries: list(entry_features(policy, entries)),
            lambda policy, items: np.stack(items) if items else np.zeros((0, 2, 0), np.float32),
        )


def steering_logits(
    policy,
    scorer: ContextScorer,
    encoded: EncodedCloud,
    poses: np.ndarray,
    widths: np.ndarray,
    context: np.ndarray,
) -> np.ndarray:
    """(N,) hit logits of grasps planned on ``encoded`` against the context features (B, 2, D),
    the mean over the grasp's two jaw orientations (so a half turn does not change it)."""
    both = planned_descriptors(policy, encoded, poses, widths).astype(np.float32)  # (2, N, D)
    flat = both.reshape(-1, both.shape[-1])
    return scorer.scores(flat, context).reshape(2, -1).mean(0)


def keep_best(
    poses: np.ndarray, widths: np.ndarray, logits: np.ndarray, count: int
) -> tuple[np.ndarray, np.ndarray]:
    """The ``count`` grasps with the highest logits (ties: the earlier sample), best first."""
    order = np.argsort(-logits, kind="stable")[:count]
    return poses[order], widths[order]
