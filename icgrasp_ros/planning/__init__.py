"""Planning around the policy: the planner, clearance against the cloud, the context store and
its cache, selection and affinity ranking, and context transfer by registration.

``planner.GraspPlanner`` is what the ROS node wraps: cloud in (N, 3) metres in its own frame,
grasps out as 4x4 gripper-base poses in that frame, best first, with widths and scores.
"""

from icgrasp_ros.planning.context_store import ContextEntry, ContextStore
from icgrasp_ros.planning.context_transfer import carry_grasps, transfer_grasps
from icgrasp_ros.planning.planner import GraspPlanner, PlanResult
from icgrasp_ros.planning.registration import Registration, register, register_entries

__all__ = [
    "ContextEntry",
    "ContextStore",
    "GraspPlanner",
    "PlanResult",
    "Registration",
    "carry_grasps",
    "register",
    "register_entries",
    "transfer_grasps",
]
