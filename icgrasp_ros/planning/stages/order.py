"""The stages after scoring: the order in which the grasps are published, and how many.

- ``rank``: best first by score (stable: ties keep the flow's order).
- ``spread``: while exploring, the score of a clear grasp next to a better-ranked one halved,
  so the first grasps executed lie apart (``ranking.spread_out``).
- ``select``: the best ``num_grasps``; drops the rest.
- ``stroke``: drops grasps wider than the user's gripper opens (``max_width``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from icgrasp_ros.planning.ranking import spread_out
from icgrasp_ros.planning.stages.state import PlanState
from icgrasp_ros.planning.trace import StageRecord

BEYOND_COUNT = "ranked below the num_grasps best"
TOO_WIDE = "wider than max_width"


@dataclass(frozen=True)
class Rank:
    name: str = "rank"

    def __call__(self, state: PlanState, record: StageRecord) -> None:
        state.keep(np.argsort(-state.scores, kind="stable"))


@dataclass(frozen=True)
class Spread:
    name: str = "spread"

    def __call__(self, state: PlanState, record: StageRecord) -> None:
        if state.exploring:
            state.scores, order = spread_out(state.poses, state.scores)
            state.keep(order)


@dataclass(frozen=True)
class Select:
    name: str = "select"

    def __call__(self, state: PlanState, record: StageRecord) -> None:
        count = state.scene.num_grasps
        record.drop(BEYOND_COUNT, max(0, len(state.widths) - count))
        state.keep(np.arange(min(count, len(state.widths))))


@dataclass(frozen=True)
class Stroke:
    max_width: float
    name: str = "stroke"

    def __call__(self, state: PlanState, record: StageRecord) -> None:
        keep = state.widths <= self.max_width + 1e-9
        record.drop(TOO_WIDE, int((~keep).sum()))
        state.keep(np.flatnonzero(keep))
