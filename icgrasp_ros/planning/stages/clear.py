"""The ``clear`` stage: each grasp against the observed cloud (and the support plane).

Reads the grasps and the scene; writes the clearance step's variant of each grasp (the smallest
wider opening or short retreat whose palm and fingers hold no cloud point and stay above the
plane, ``refinement.refine_against_cloud``) and its clearance cues. Drops no grasp: one with no
clear variant is flagged and ranked last (``score``). With ``refine`` off the grasps go on as
the flow made them (the stage's ablation); they are scored as cleared either way.
"""

from __future__ import annotations

from dataclasses import dataclass

from icgrasp_ros.planning.ranking import clear_against_cloud
from icgrasp_ros.planning.stages.state import PlanState
from icgrasp_ros.planning.trace import StageRecord

NOT_CLEAR = "collides with the cloud or the support plane: ranked last"


@dataclass(frozen=True)
class Clear:
    refine: bool = True
    name: str = "clear"

    def __call__(self, state: PlanState, record: StageRecord) -> None:
        scene = state.scene
        refined, state.cues = clear_against_cloud(
            scene.points, state.poses, state.widths, scene.seed, scene.plane
        )
        state.refined, state.clear = refined, refined.clear
        record.flag(NOT_CLEAR, int((~refined.clear).sum()))
        if self.refine:
            state.poses, state.widths = refined.poses, refined.widths
