"""A plan in the browser (viser, the ``view`` extra): the cloud as points, each grasp as the
line segments of a parallel-jaw gripper, one scene node per grasp named by its id."""

from __future__ import annotations

import numpy as np

from icgrasp_ros.geometry import gripper
from icgrasp_ros.planning.cell import CellPlan
from icgrasp_ros.visual import colours

POINT_SIZE = 0.002  # m
LINE_THICKNESS = 2.0  # screen pixels: as legible near and far


def serve(plan: CellPlan, port: int = 8080, host: str = "127.0.0.1"):
    """A running ``viser.ViserServer`` on ``host:port`` showing the cloud ``plan`` was planned on
    (N, 3) and every grasp of it, both in the planning frame (metres), the best in
    ``colours.BEST``. It serves from its own threads until ``server.stop()``.
    ModuleNotFoundError without viser."""
    points = plan.cloud.points
    import viser

    server = viser.ViserServer(host=host, port=port, verbose=False)
    server.scene.add_point_cloud(
        "/cloud", points.astype(np.float32), colours.CLOUD, point_size=POINT_SIZE
    )
    segments = gripper.posed_segments(plan.poses, plan.widths)
    for rank, grasp_id in enumerate(plan.ids):
        server.scene.add_line_segments(
            f"/grasps/{grasp_id:03d}",
            segments[rank],
            colours.grasp_colour(rank),
            thickness=LINE_THICKNESS,
            thickness_units="screen",
        )
    return server
