"""The ``collide`` stage: each grasp against the rest of the scene, once its opening is final.

Reads the grasps and the scene's obstacles (``Scene.obstacles``: every point not the target's,
voxelised here, the one stage that reads them) and support plane; drops every grasp whose palm,
fingers, closing volume or approach corridor holds an obstacle point
(``scene_collision.scene_collisions``), counted by the hand volume that struck first.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from icgrasp_ros.planning.scene_collision import (
    CLEAR,
    DROPPED,
    REASONS,
    scene_collisions,
    voxel_centres,
)
from icgrasp_ros.planning.stages.state import PlanState
from icgrasp_ros.planning.trace import StageRecord


@dataclass(frozen=True)
class Collide:
    corridor: float
    clearance: float
    name: str = "collide"

    def __call__(self, state: PlanState, record: StageRecord) -> None:
        scene = state.scene
        centres = voxel_centres(scene.obstacles)
        reasons = scene_collisions(
            centres, state.poses, state.widths, self.corridor, self.clearance, scene.plane
        )
        for k, reason in enumerate(REASONS):
            record.drop(DROPPED[reason], int((reasons == k).sum()))
        state.keep(np.flatnonzero(reasons == CLEAR))
