"""Fixtures of the ROS tests in this folder: planner nodes in a robot cell (``cell_rig``)."""

import pytest
from cell_rig import Cell

from icgrasp_ros.ros import frames


@pytest.fixture
def cell(context, monkeypatch):
    # camera_pose, not /tf, places the camera here, also where tf2 imports
    monkeypatch.setattr(frames, "tf2_ros", None)
    made = []

    def make(**params) -> Cell:
        made.append(Cell(context, **params))
        return made[-1]

    yield make
    for c in made:
        c.close()
