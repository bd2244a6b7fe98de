"""The stages of a plan, in pipeline order (``planner.GraspPlanner.stages`` builds the list).

Each stage is a small frozen dataclass with a ``name`` and a call ``stage(state, record)`` that
reads and writes one ``PlanState`` and counts in its ``trace.StageRecord`` the grasps it made,
dropped (by reason) or flagged; each module's docstring states what its stages read, write and
may drop, and why.
"""

from typing import Protocol

from icgrasp_ros.planning.stages.avoid import Avoid, Recall
from icgrasp_ros.planning.stages.clear import Clear
from icgrasp_ros.planning.stages.collide import Collide
from icgrasp_ros.planning.stages.context import ChooseContext, choose_context, explores
from icgrasp_ros.planning.stages.encode import Encode
from icgrasp_ros.planning.stages.order import Rank, Select, Spread, Stroke
from icgrasp_ros.planning.stages.propose import Draw, Flow, Hold, Steer, Transfer
from icgrasp_ros.planning.stages.score import Score
from icgrasp_ros.planning.stages.state import PlanState, Scene
from icgrasp_ros.planning.trace import StageRecord


class Stage(Protocol):
    name: str

    def __call__(self, state: PlanState, record: StageRecord) -> None: ...


__all__ = [
    "Avoid",
    "ChooseContext",
    "Clear",
    "Collide",
    "Draw",
    "Encode",
    "Flow",
    "Hold",
    "PlanState",
    "Rank",
    "Recall",
    "Scene",
    "Score",
    "Select",
    "Spread",
    "Stage",
    "Steer",
    "Stroke",
    "Transfer",
    "choose_context",
    "explores",
]
