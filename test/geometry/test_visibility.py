"""A single view: its direction estimated from the cloud, and the points it could not see."""

import numpy as np
import pytest

from icgrasp_ros.geometry import random_rotations
from icgrasp_ros.geometry.visibility import CAMERA_DISTANCE, DepthMap, view_direction


def sphere(n: int = 4000, radius: float = 0.04, seed: int = 0) -> np.ndarray:
    p = np.random.default_rng(seed).normal(size=(n, 3))
    return radius * p / np.linalg.norm(p, axis=1, keepdims=True)


def seen_from(direction: np.ndarray, radius: float = 0.04, pixels: int = 48) -> np.ndarray:
    """A depth camera's view of a sphere about the origin from CAMERA_DISTANCE along
    ``direction``: a grid of rays, each hitting the sphere's near side once."""
    eye = CAMERA_DISTANCE * direction
    u = np.cross(direction, [1.0, 0.0, 0.0] if abs(direction[0]) < 0.9 else [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    w = np.cross(direction, u)
    s = np.linspace(-1.2, 1.2, pixels) * radius / CAMERA_DISTANCE
    a, b = np.meshgrid(s, s)
    rays = -direction + a.reshape(-1, 1) * u + b.reshape(-1, 1) * w
    rays /= np.linalg.norm(rays, axis=1, keepdims=True)
    # |eye + t ray|^2 = radius^2, nearest root
    along = rays @ -eye
    disc = along**2 - (eye @ eye - radius**2)
    hit = disc > 0
    return eye + (along[hit] - np.sqrt(disc[hit]))[:, None] * rays[hit]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_view_direction_of_one_view_points_at_its_camera_on_the_side_of_up(seed):
    d = random_rotations(1, np.random.default_rng(seed))[0][:, 2]
    view = seen_from(d)
    up = d + 0.5 * np.cross(d, [1.0, 0.0, 0.0])  # any normal on the camera's side
    assert np.degrees(np.arccos(view_direction(view, up) @ d)) < 15
    # a camera under the table: searched there, on up's side
    below = view_direction(view, -up)
    assert below is None or below @ -up > 0


def test_a_fused_cloud_has_no_view_direction():
    assert view_direction(sphere(), np.array([0.0, 0.0, 1.0])) is None


def test_no_view_direction_from_the_side_of_the_support_or_for_a_room_sized_cloud():
    d = np.array([1.0, 0.0, 0.0])
    # camera level with the table
    assert view_direction(seen_from(d), np.array([0.0, 0.0, 1.0])) is None
    # wider than half the camera distance
    assert view_direction(10 * seen_from(d), d) is None


def test_points_behind_the_seen_surface_are_hidden_and_in_front_or_beside_it_are_not():
    d = np.array([0.0, 0.0, 1.0])
    view = seen_from(d)
    seen = DepthMap(view, view_direction(view, d))
    behind = np.array([[0.0, 0.0, 0.0], [0.01, 0.0, -0.035], [0.0, -0.02, -0.02]])
    in_front = np.array([[0.0, 0.0, 0.06], [0.02, 0.0, 0.05]])
    beside = np.array([[0.08, 0.0, -0.01], [0.0, -0.07, 0.0]])
    assert seen.hidden(behind).all()
    assert not seen.hidden(in_front).any()
    assert not seen.hidden(beside).any()
    # its own points are seen, but for a few on the steep rim (3 mm cells)
    assert seen.hidden(view).mean() < 0.05
    assert seen.hidden(np.stack([behind, behind])).shape == (2, 3)


def test_view_directions_are_remembered_and_the_least_recently_used_forgotten_first():
    from icgrasp_ros.geometry import visibility

    d = np.array([0.0, 0.0, 1.0])
    view = seen_from(d)
    shifted = [view + 0.001 * (k + 1) for k in range(visibility.CACHED)]
    first = view_direction(view, d)
    for cloud in shifted[:-1]:
        view_direction(cloud, d)
    # remembered by the cloud's bytes
    np.testing.assert_array_equal(view_direction(view.copy(), d), first)
    # one more than CACHED
    view_direction(shifted[-1], d)
    assert len(visibility._directions) == visibility.CACHED
    assert visibility._key(view, d) in visibility._directions  # used again: kept
    # least recently used: gone
    assert visibility._key(shifted[0], d) not in visibility._directions
    other = view_direction(seen_from(np.array([0.6, 0.0, 0.8])), d)
    assert other[0] > 0.4
