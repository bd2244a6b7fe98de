"""Training views of an object resting on a table, as a robot's camera sees it.

Each view settles the object in a random stable pose on the sim's table, looks at it with the
depth camera from above the table (0.4–0.9 m away, any azimuth, 20–75° elevation) with depth
noise and a share of missing returns, and keeps the object's points: the table is cropped, the
convention the planner follows after ``segmentation: plane``. A grasp through the table in that
pose is no target there (``allowed``). Clouds are in the object frame, like the dataset's grasps.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from icgrasp_ros.geometry import pose_inverse, random_rotations, transform_points
from icgrasp_ros.planning.refinement import above_plane
from icgrasp_ros.sim.camera import DepthCamera, viewpoints
from icgrasp_ros.sim.executor import TABLE_PLANE, GraspExecutor, Scene, settle_on_table
from icgrasp_ros.sim.objects import GraspObject

DISTANCE = (0.4, 0.9)  # m, camera to the object
MISSING = 0.05  # share of the returns a real depth camera drops
NOISE = 0.002  # m, depth noise along each ray
MIN_POINTS = 64


@dataclass(frozen=True)
class TableView:
    cloud: np.ndarray  # (N, 3) the object's points this view saw, object frame
    allowed: np.ndarray  # (G,) the object's grasps that stay above the table in this pose
    pose: np.ndarray  # (4, 4) object-to-world pose on the table (table top z = 0)


def table_views(
    obj: GraspObject, grasps: np.ndarray, widths: np.ndarray, count: int, rng: np.random.Generator
) -> list[TableView]:
    """Up to ``count`` views of ``obj`` at rest on the table; ``grasps`` (G, 4, 4) and
    ``widths`` (G,) in the object frame. Views with fewer than MIN_POINTS points are left out."""
    views = []
    cam = DepthCamera(noise_std=NOISE)
    for _ in range(count):
        pose = settle_on_table(obj, random_rotations(1, rng)[0])
        ex = GraspExecutor(Scene(obj, pose, table=True))
        eye = viewpoints(1, rng, pose[:3, 3], distance=rng.uniform(*DISTANCE))[0]
        seen = cam.capture(ex, eye, pose[:3, 3], rng)
        seen = seen[rng.random(len(seen)) >= MISSING]
        if len(seen) < MIN_POINTS:
            continue
        allowed = above_plane(pose @ grasps, widths, np.asarray(TABLE_PLANE))
        views.append(TableView(transform_points(pose_inverse(pose), seen), allowed, pose))
    return views
