"""The MuJoCo twin: objects, procedural shapes, the grasp executor, the depth camera, antipodal
sampling, target regions and the verified grasp dataset.

A grasp succeeds when, executed in MuJoCo, it lifts the object and holds it through a short
shake (``executor``); it hits a region when most object points between its fingers lie inside
it (``regions.grasp_hits``). Poses are 4x4 in the world frame, lengths in metres.
"""

from icgrasp_ros.sim.camera import DepthCamera, capture_cloud
from icgrasp_ros.sim.executor import GraspExecutor, GraspResult, Protocol
from icgrasp_ros.sim.objects import GraspObject, load_object, resolve_objects
from icgrasp_ros.sim.regions import grasp_hits, named_region_mask, task_region_mask

__all__ = [
    "DepthCamera",
    "GraspExecutor",
    "GraspObject",
    "GraspResult",
    "Protocol",
    "capture_cloud",
    "grasp_hits",
    "load_object",
    "named_region_mask",
    "resolve_objects",
    "task_region_mask",
]
