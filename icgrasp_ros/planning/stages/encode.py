"""The ``encode`` stage: the scene encoder's features of what the policy sees, once per plan.

Reads the scene's ``seen`` cloud (validated at the plan's entry) and its seed; writes the
encoded cloud that the flow, the learned steering, the affinity and the success scorer read.
Drops no grasp.
"""

from __future__ import annotations

from dataclasses import dataclass

from icgrasp_ros.planning.stages.state import PlanState
from icgrasp_ros.planning.trace import StageRecord


@dataclass(frozen=True)
class Encode:
    policy: object
    name: str = "encode"

    def __call__(self, state: PlanState, record: StageRecord) -> None:
        scene = state.scene
        state.encoded = self.policy.encode_cloud(scene.seen, scene.seed, checked=True)
