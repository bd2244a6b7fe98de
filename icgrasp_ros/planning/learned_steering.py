"""Learned context steering without registration: particle resampling of the flow's
trajectories by a learned comparison with the context (``model.context_scorer``).

The flow samples ``steer_factor`` times as many grasps as asked; each grasp's ϕ features in its
own frame, under both jaw orientations, are scored against the chosen context entries' (each
entry encoded once on its own cloud, in its own grasp frame, both jaw twins; cached by entry
id), and the best are kept (``best_order``). Selection alone is bounded by what the flow samples
near the region, so ``resample`` then regenerates: each further round restarts the flow at a
time t on the paths to the best grasps so far (the flow-matching path x_t = t·x1 + (1 − t)·x0
with fresh noise, paper eq. 1's interpolant), so the new grasps are drawn from the flow near
them, and keeps the best of old and new. All features are grasp-frame invariants, so the logits
do not change when the current scene moves with its grasps or a context scene with its grasp,
and the kept grasps move with the cloud. Poses are (N, 4, 4) in the current cloud's frame,
widths (N,) in metres.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from icgrasp_ros.model.context_encoder import raw_descriptors
from icgrasp_ros.model.context_scorer import ContextScorer, phi_fingerprint
from icgrasp_ros.model.policy import CHECKPOINT_DIR, EncodedCloud
from icgrasp_ros.planning.context_affinity import HALF_TURN, planned_descriptors
from icgrasp_ros.planning.context_cache import EntryCache
from icgrasp_ros.planning.context_store import ContextEntry

STEER_SEED_STRIDE = 7919  # noise seed offset of each resampling round


def shipped_steering(policy, path: str | Path | None = None) -> ContextScorer | None:
    """The scorer in ``path`` (default: the first shipped ``checkpoints/steering*.pt``) that was
    trained on ``policy``'s ϕ, else None (also without a policy): each shipped context
    checkpoint has its own."""
    if policy is None:
        return None
    paths = [Path(path)] if path is not None else sorted(CHECKPOINT_DIR.glob("steering*.pt"))
    fingerprint = phi_fingerprint(policy)
    for candidate in paths:
        if candidate.exists():
            scorer = ContextScorer.load(candidate)
            if scorer.fingerprint == fingerprint:
                return scorer
    return None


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
    return twin_logits(scorer, planned_descriptors(policy, encoded, poses, widths), context)


def twin_logits(scorer: ContextScorer, both: np.ndarray, context: np.ndarray) -> np.ndarray:
    """(N,) logits of grasps with features (2, N, D) (as planned, half-turned), twin mean."""
    flat = both.astype(np.float32).reshape(-1, both.shape[-1])
    return scorer.scores(flat, context).reshape(2, -1).mean(0)


def best_order(logits: np.ndarray, count: int) -> np.ndarray:
    """Indices of the ``count`` highest logits, best first (ties: the earlier sample)."""
    return np.argsort(-logits, kind="stable")[:count]


def resample(
    policy,
    scorer: ContextScorer,
    encoded: EncodedCloud,
    context: np.ndarray,
    first: tuple[np.ndarray, np.ndarray],
    regenerate: Callable[[tuple[np.ndarray, np.ndarray], int], tuple[np.ndarray, np.ndarray]],
    count: int,
    rounds: int,
    seeds: int,
) -> tuple[np.ndarray, np.ndarray]:
    """The ``count`` grasps the scorer ranks best, best first, after ``rounds`` rounds: the
    first keeps the best of ``first`` (poses, widths); each further round ``r`` adds
    ``regenerate((poses, widths) of the best ``seeds`` so far, r)`` (the flow restarted near
    them) and keeps the best ``count`` of old and new. Logits are computed on the pooled set,
    since the scorer centres them over its query set; each grasp's features once."""
    poses, widths = first
    feats = planned_descriptors(policy, encoded, poses, widths)
    for r in range(rounds):
        if r:
            new_poses, new_widths = regenerate((poses[:seeds], widths[:seeds]), r)
            new_feats = planned_descriptors(policy, encoded, new_poses, new_widths)
            poses, widths = (
                np.concatenate([poses, new_poses]),
                np.concatenate([widths, new_widths]),
            )
            feats = np.concatenate([feats, new_feats], axis=1)
        order = best_order(twin_logits(scorer, feats, context), count)
        poses, widths, feats = poses[order], widths[order], feats[:, order]
    return poses, widths
