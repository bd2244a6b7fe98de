"""Shared fixtures: objects for the core tests, and for the ROS tests one rclpy context and one
tiny checkpoint per module (rclpy is imported only by the tests that use them)."""

import numpy as np
import pytest

from icgrasp_ros.sim.objects import GraspObject, load_object

BOX_SIZE = (0.05, 0.12, 0.08)


def box_object(size=BOX_SIZE, mass=0.2) -> GraspObject:
    hx, hy, hz = (s / 2 for s in size)
    corners = np.array(
        [[sx * hx, sy * hy, sz * hz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]
    )
    return GraspObject("test/box", [corners], mass)


@pytest.fixture
def box() -> GraspObject:
    return box_object()


@pytest.fixture(scope="module")
def views():
    """rand/0810 (no symmetry) sampled twice: the same object, two point samplings."""
    obj = load_object("rand/0810")
    rng = np.random.default_rng(0)
    return obj.sample_surface(2048, rng)[0], obj.sample_surface(2048, rng)[0]


@pytest.fixture(scope="module")
def context():
    """A fresh rclpy context on a random ROS_DOMAIN_ID for the module's nodes."""
    import rclpy
    from ros_helpers import init_context

    ctx = init_context()
    yield ctx
    rclpy.shutdown(context=ctx)


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    """The path of a saved tiny policy (``ros_helpers.TINY``)."""
    from ros_helpers import tiny_checkpoint

    return tiny_checkpoint(tmp_path_factory.mktemp("ckpt") / "tiny.pt")


@pytest.fixture
def cell(context, monkeypatch):
    """A maker of planner nodes in a robot cell (``ros/cell_rig.Cell``, for the tests in
    test/ros), each with the given parameters; closed after the test."""
    from cell_rig import Cell

    from icgrasp_ros.ros import frames

    # camera_pose, not /tf, places the camera here, also where tf2 imports
    monkeypatch.setattr(frames, "tf2_ros", None)
    made = []

    def make(**params):
        made.append(Cell(context, **params))
        return made[-1]

    yield make
    for c in made:
        c.close()
