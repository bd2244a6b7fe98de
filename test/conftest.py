"""Shared fixtures for the core tests (no ROS here)."""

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
