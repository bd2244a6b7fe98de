"""What the planner computes once per stored context entry and policy (it does not depend on
the flow state): the entry's context joint queries (``ContextCache``), or any other per-entry
encoding (``EntryCache``).

Each entry is encoded once, by the policy it was encoded with; a new policy (another
checkpoint) empties the cache, and entries no longer asked for are forgotten."""

from __future__ import annotations

from typing import Any, Callable

import numpy as np

from icgrasp_ros.model.context_encoder import ContextQueries
from icgrasp_ros.planning.context_store import ContextEntry

Encode = Callable[[Any, list[ContextEntry]], list]  # (policy, entries) -> one item per entry
Combine = Callable[[Any, list], Any]  # (policy, items in the asked order) -> the result


class EntryCache:
    """Items ``encode`` computes per entry, cached by entry id for one policy; ``get`` joins the
    asked ones with ``combine``. An entry without an id (not stored) is encoded every time."""

    def __init__(self, encode: Encode, combine: Combine):
        self.encode, self.combine = encode, combine
        self.policy = None
        self.items: dict[int, Any] = {}

    def __len__(self) -> int:
        return len(self.items)

    def get(self, policy, entries: list[ContextEntry]):
        """The combined items of ``entries`` in their order; encodes only the ones not cached
        for ``policy`` and forgets entries no longer asked for."""
        if policy is not self.policy:
            self.policy, self.items = policy, {}
        missing = [e for e in entries if e.id is None or e.id not in self.items]
        fresh = dict(zip(map(id, missing), self.encode(policy, missing))) if missing else {}
        self.items.update({e.id: fresh[id(e)] for e in missing if e.id is not None})
        wanted = {e.id for e in entries}
        self.items = {k: v for k, v in self.items.items() if k in wanted}
        return self.combine(policy, [fresh.get(id(e), self.items.get(e.id)) for e in entries])


def _encode_queries(policy, entries: list[ContextEntry]) -> list[ContextQueries]:
    q = policy.encode_context(
        [e.cloud for e in entries],
        np.stack([e.pose for e in entries]),
        np.array([e.width for e in entries]),
    )
    return [q.select([i]) for i in range(len(entries))]


def _join_queries(policy, items: list[ContextQueries]) -> ContextQueries:
    return ContextQueries.cat(items) if items else policy.empty_context()


class ContextCache(EntryCache):
    """Context queries (``GraspPolicy.encode_context``) of stored entries."""

    def __init__(self):
        super().__init__(_encode_queries, _join_queries)
