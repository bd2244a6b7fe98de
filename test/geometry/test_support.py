"""The table patch under an object: on the plane, near the footprint, moving with the scene."""

import numpy as np

from icgrasp_ros.geometry import make_pose, random_rotations, transform_points
from icgrasp_ros.geometry.support import PATCH_SHARE, support_patch, with_support

PLANE = np.array([0.0, 0.0, 1.0, 0.0])


def _object(rng: np.random.Generator) -> np.ndarray:
    return rng.uniform([-0.03, -0.02, 0.0], [0.03, 0.02, 0.05], (200, 3))


def test_patch_lies_on_the_plane_within_the_margin_of_the_footprint():
    rng = np.random.default_rng(0)
    points = _object(rng)
    patch = support_patch(points, 2.0 * PLANE, 0.02, rng)  # any normal length
    assert len(patch) == int(PATCH_SHARE * len(points))
    np.testing.assert_allclose(patch[:, 2], 0.0, atol=1e-12)
    gap = np.linalg.norm(patch[:, None, :2] - points[None, :, :2], axis=-1).min(1)
    assert gap.max() <= 0.02 + 1e-9 and gap.max() > 0.01  # it reaches out around the object
    assert np.abs(patch[:, 0]).max() > 0.035  # beyond the object's own extent


def test_patch_moves_with_the_object_and_its_plane():
    rng = np.random.default_rng(1)
    points = _object(rng)
    T = make_pose(random_rotations(1, rng)[0], rng.normal(size=3))
    normal = T[:3, :3] @ PLANE[:3]
    plane = np.append(normal, -normal @ T[:3, 3])
    moved = with_support(transform_points(T, points), plane, 0.03, seed=4)
    here = with_support(points, PLANE, 0.03, seed=4)
    np.testing.assert_allclose(moved, transform_points(T, here), atol=1e-9)


def test_without_a_plane_or_margin_the_points_are_unchanged():
    points = _object(np.random.default_rng(2))
    assert with_support(points, None, 0.03, 0) is points
    assert with_support(points, PLANE, 0.0, 0) is points
    assert len(with_support(points, PLANE, 0.03, 0)) == len(points) * (1 + PATCH_SHARE)
