"""Which stored successes enter the context (the paper's stated limitation: regions that hold
both successes and failures need a more informed choice).

All policies pick up to ``size`` of the stored successes, newest first where they tie:
- ``fifo``: the newest successes (the plain rolling buffer).
- ``clean``: like fifo, but a success whose nearest stored grasps in ϕ's feature space
  (``context_affinity``) are mostly failures is left out: it sits in a region that also fails.
- ``diverse``: greedy farthest-point choice in feature space from the newest success on, so
  the context spreads over the modes that worked instead of repeating one.
"""

from __future__ import annotations

import numpy as np

SELECTIONS = ("fifo", "clean", "diverse")
NEIGHBOURS = 3  # stored grasps a success is judged by (clean)
NEIGHBOUR_SIMILARITY = 0.8  # centred cosine above which a stored grasp counts as a neighbour
# (below the usual nearest-neighbour similarity among an object's verified grasps)


def select(method: str, successes: np.ndarray, failures: np.ndarray, size: int) -> np.ndarray:
    """Indices (into ``successes``, oldest first; newest chosen first) of the context, from
    descriptors of the stored successes (S, D) and failures (F, D)."""
    if method not in SELECTIONS:
        raise ValueError(f"context selection must be one of {SELECTIONS}, got {method!r}")
    newest_first = np.arange(len(successes))[::-1]
    if method == "clean":
        newest_first = newest_first[~sits_among_failures(successes, failures)[newest_first]]
    if method == "diverse":
        return _farthest(successes, newest_first, size)
    return newest_first[:size]


def sits_among_failures(successes: np.ndarray, failures: np.ndarray) -> np.ndarray:
    """(S,) whether most of a success's close neighbours (other successes and failures, the
    NEIGHBOURS most similar above NEIGHBOUR_SIMILARITY) are failures."""
    if not len(failures):
        return np.zeros(len(successes), dtype=bool)
    refs = np.concatenate([successes, failures])
    failed = np.r_[np.zeros(len(successes), bool), np.ones(len(failures), bool)]
    sim = successes @ refs.T
    sim[np.arange(len(successes)), np.arange(len(successes))] = -np.inf  # not its own neighbour
    out = np.zeros(len(successes), dtype=bool)
    for i, row in enumerate(sim):
        near = np.argsort(-row)[:NEIGHBOURS]
        near = near[row[near] > NEIGHBOUR_SIMILARITY]
        out[i] = len(near) > 0 and failed[near].mean() > 0.5
    return out


def _farthest(desc: np.ndarray, candidates: np.ndarray, size: int) -> np.ndarray:
    if not len(candidates) or size <= 0:
        return candidates[:0]
    chosen = [0]
    best = desc[candidates] @ desc[candidates[0]]  # similarity to the nearest chosen one
    best[0] = np.inf
    while len(chosen) < min(size, len(candidates)):
        k = int(np.argmin(best))
        chosen.append(k)
        best = np.maximum(best, desc[candidates] @ desc[candidates[k]])
        best[chosen] = np.inf
    return candidates[chosen]
