"""Training views of an object resting on a table, as a robot's camera sees it.

Each view settles the object in a random stable pose on the sim's table, looks at it with the
depth camera from where a robot's camera would be (``sim.camera.RobotView``: 0.4–0.9 m away, any
azimuth, 20–75° elevation, depth noise, a share of missing returns), and keeps the object's
points: the table is cropped, the convention the planner follows after ``segmentation: plane``;
a policy trained with ``support_margin`` sees the table again as the patch ``geometry.support``
draws from the view's ``plane``. A grasp through the table in that pose is no target there
(``allowed``), nor one that comes closer to it than ``clearance`` (so that the flow's
error of a few millimetres does not put the fingers into it). Clouds and planes are in the
object frame, like the dataset's grasps.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from icgrasp_ros.geometry import pose_inverse, random_rotations, transform_points
from icgrasp_ros.planning.refinement import above_plane
from icgrasp_ros.sim.camera import RobotView
from icgrasp_ros.sim.executor import TABLE_PLANE, GraspExecutor, Scene, settle_on_table
from icgrasp_ros.sim.objects import GraspObject

MIN_POINTS = 64


@dataclass(frozen=True)
class TableView:
    cloud: np.ndarray  # (N, 3) the object's points this view saw, object frame
    allowed: np.ndarray  # (G,) the object's grasps that stay above the table in this pose
    pose: np.ndarray  # (4, 4) object-to-world pose on the table (table top z = 0)

    @property
    def plane(self) -> np.ndarray:
        """The table's top (a, b, c, d; a·x + b·y + c·z + d ≥ 0 above it) in the object frame."""
        normal = np.asarray(TABLE_PLANE[:3])
        return np.append(self.pose[:3, :3].T @ normal, normal @ self.pose[:3, 3] + TABLE_PLANE[3])


def table_views(
    obj: GraspObject,
    grasps: np.ndarray,
    widths: np.ndarray,
    count: int,
    rng: np.random.Generator,
    camera: RobotView = RobotView(),
    clearance: float = 0.0,
) -> list[TableView]:
    """Up to ``count`` views of ``obj`` at rest on the table through ``camera``; ``grasps``
    (G, 4, 4) and ``widths`` (G,) in the object frame; a grasp is allowed where its palm and
    fingers stay ``clearance`` (m) above the table. Views with fewer than MIN_POINTS points are
    left out."""
    views = []
    for _ in range(count):
        pose = settle_on_table(obj, random_rotations(1, rng)[0])
        seen = camera.capture(GraspExecutor(Scene(obj, pose, table=True)), rng)
        if len(seen) < MIN_POINTS:
            continue
        allowed = above_plane(pose @ grasps, widths, np.asarray(TABLE_PLANE), clearance)
        views.append(TableView(transform_points(pose_inverse(pose), seen), allowed, pose))
    return views
