"""The SE(3)-equivariant flow-matching policy and the paper's context encoder.

Features are direct sums of SO(3) irreps up to ``l_max`` (``irreps``, ``wigner``); the scene
encoder is a farthest-point pyramid of SO(2)-convolution layers (``layers``, ``scene_encoder``);
gripper queries gather scene features (``gripper_encoder``) and the flow head reads velocities
off them (``flow_head``); ``flow_matching`` is the path and loss on SE(3); ``context_encoder``
implements the paper's eqs. 1-5; ``policy.GraspPolicy`` ties them together and loads the
shipped checkpoints; ``success_scorer`` ranks cleared grasps.
"""

from icgrasp_ros.model.context_encoder import ContextEncoder, ContextQueries
from icgrasp_ros.model.flow_matching import FlowState
from icgrasp_ros.model.policy import EncodedCloud, GraspPolicy, PolicyConfig, resolve_checkpoint
from icgrasp_ros.model.success_scorer import SuccessScorer

__all__ = [
    "ContextEncoder",
    "ContextQueries",
    "EncodedCloud",
    "FlowState",
    "GraspPolicy",
    "PolicyConfig",
    "SuccessScorer",
    "resolve_checkpoint",
]
