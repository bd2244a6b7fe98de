"""The ``score`` stage: how likely each cleared grasp is to hold, and how well it fits the
context (the formula is ``ranking``'s module docstring).

Reads the cleared grasps, their cues, the encoded cloud and the context; writes ``scores``
(N,). With the checkpoint's success scorer (``use_scorer``) its P(success), else consensus and
contact; with a context (``rank_by_context``) averaged with the affinity to the chosen
successes, while exploring with the aversion to the newest failures; minus 1 if not clear, plus
1 for a clear grasp held in place. Drops no grasp.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from icgrasp_ros.planning.context_affinity import DescriptorCentre, entry_shapes, grasp_affinity
from icgrasp_ros.planning.context_cache import ContextCache
from icgrasp_ros.planning.context_store import ContextEntry, ContextStore
from icgrasp_ros.planning.ranking import combined_scores, scorer_of
from icgrasp_ros.planning.stages.state import PlanState
from icgrasp_ros.planning.trace import StageRecord

# newest stored failures the ranking moves away from while no success is stored
AVERSION_FAILURES = 16

Affinity = Callable[[np.ndarray, np.ndarray], np.ndarray]


@dataclass(frozen=True)
class Score:
    policy: object
    store: ContextStore
    cache: ContextCache
    centre: DescriptorCentre
    rank_by_context: bool
    use_scorer: bool = True
    name: str = "score"

    def __call__(self, state: PlanState, record: StageRecord) -> None:
        success_of = scorer_of(self.policy, state.encoded) if self.use_scorer else None
        state.scores = combined_scores(
            state.refined, state.cues, self._affinity(state), success_of, state.held
        )

    def _affinity(self, state: PlanState) -> Affinity | None:
        """The affinity term: to the chosen successes, minus that to the newest failures while
        exploring, or None (no ranking by context)."""
        if state.chosen and self.rank_by_context and state.context is not None:
            return lambda P, W: self._to(state, P, W, state.chosen, state.context)
        if not state.exploring:
            return None
        failures = self.store.entries(success=False)[-AVERSION_FAILURES:]
        queries = self.cache.get(self.policy, failures)
        return lambda P, W: -self._to(state, P, W, failures, queries)

    def _to(self, state: PlanState, poses, widths, entries: list[ContextEntry], queries):
        """Affinity of grasps to ``entries`` (``context_affinity``); updates the centre."""
        shapes = entry_shapes([e.cloud for e in entries], np.stack([e.pose for e in entries]))
        aff, raw = grasp_affinity(
            self.policy,
            state.scene.points,
            state.encoded,
            poses,
            widths,
            state.scene.seed,
            queries,
            shapes,
            self.centre.get(self.policy),
        )
        self.centre.update(self.policy, raw)
        return aff
