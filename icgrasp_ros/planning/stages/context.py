"""The ``context`` stage: which stored outcomes steer this plan.

Reads the context store; writes the chosen successes and their context queries, whether the
planner explores (failures stored, no success: it samples more, ranks away from the failures
and spreads the best grasps apart) and the learned steering scorer if it steers this plan.
Drops no grasp.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import torch

from icgrasp_ros.model.context_encoder import ContextQueries
from icgrasp_ros.model.context_scorer import ContextScorer
from icgrasp_ros.planning.context_affinity import DescriptorCentre, raw_descriptors, unit
from icgrasp_ros.planning.context_cache import ContextCache
from icgrasp_ros.planning.context_selection import select
from icgrasp_ros.planning.context_store import ContextEntry, ContextStore
from icgrasp_ros.planning.stages.state import PlanState
from icgrasp_ros.planning.trace import StageRecord

# stored grasps whose mean may centre descriptors before any plan
MIN_POOL_FOR_CENTRE = 8


def choose_context(
    policy,
    store: ContextStore,
    cache: ContextCache,
    centre: DescriptorCentre,
    size: int,
    selection: str,
) -> tuple[list[ContextEntry], ContextQueries | None]:
    """The ``size`` stored successes that ``selection`` (``context_selection``) chooses and
    their context queries; none if there are none or ``size`` is 0."""
    successes = store.entries(success=True)
    if not successes or size == 0:
        return [], None
    failures = store.entries(success=False) if selection == "clean" else []
    q = cache.get(policy, successes + failures)
    raw = raw_descriptors(q)
    known = centre.get(policy)
    if known is None and len(raw) >= MIN_POOL_FOR_CENTRE:
        known = raw.mean(0)
    # without a centre, similarities say little: clean cannot judge yet and keeps the newest
    method = "fifo" if known is None and selection == "clean" else selection
    d = unit(raw, known)
    chosen = select(method, d[: len(successes)], d[len(successes) :], size)
    return [successes[i] for i in chosen], q.select(torch.as_tensor(chosen.copy()))


def explores(store: ContextStore, chosen: list, size: int, rank_by_context: bool) -> bool:
    """Whether a plan explores: failures are stored, no success is chosen, and the ranking by
    context is on."""
    return not chosen and rank_by_context and size > 0 and store.count(success=False) > 0


@dataclass(frozen=True)
class ChooseContext:
    """``context``: the chosen successes, exploring, and the active steering (module docstring).
    ``steering()`` gives the learned scorer, checked against the policy, or None."""

    policy: object
    store: ContextStore
    cache: ContextCache
    centre: DescriptorCentre
    size: int
    selection: str
    rank_by_context: bool
    steering: Callable[[], ContextScorer | None]
    name: str = "context"

    def __call__(self, state: PlanState, record: StageRecord) -> None:
        state.chosen, state.context = choose_context(
            self.policy, self.store, self.cache, self.centre, self.size, self.selection
        )
        state.exploring = explores(self.store, state.chosen, self.size, self.rank_by_context)
        state.steering = self.steering() if state.chosen else None
