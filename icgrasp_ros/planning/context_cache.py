"""Context joint queries cached per stored entry (they do not depend on the flow state).

Each entry is encoded once, by the policy it was encoded with; a new policy (another
checkpoint) empties the cache."""

from __future__ import annotations

import numpy as np

from icgrasp_ros.model.context_encoder import ContextQueries
from icgrasp_ros.planning.context_store import ContextEntry


class ContextCache:
    def __init__(self):
        self.policy = None
        self.queries: dict[int, ContextQueries] = {}

    def __len__(self) -> int:
        return len(self.queries)

    def get(self, policy, entries: list[ContextEntry]) -> ContextQueries:
        """Context queries of ``entries`` (stored, so each has an id) in their order; encodes
        only the ones not cached for ``policy`` and forgets entries no longer asked for."""
        if policy is not self.policy:
            self.policy, self.queries = policy, {}
        missing = [e for e in entries if e.id not in self.queries]
        if missing:
            q = policy.encode_context(
                [e.cloud for e in missing],
                np.stack([e.pose for e in missing]),
                np.array([e.width for e in missing]),
            )
            self.queries.update({e.id: q.select([i]) for i, e in enumerate(missing)})
        wanted = {e.id for e in entries}
        self.queries = {k: v for k, v in self.queries.items() if k in wanted}
        if not entries:
            return policy.empty_context()
        return ContextQueries.cat([self.queries[e.id] for e in entries])
