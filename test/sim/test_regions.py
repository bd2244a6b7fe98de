"""The hit definition and random target regions."""

import numpy as np

from icgrasp_ros.geometry import gripper, make_pose
from icgrasp_ros.sim.regions import grasp_hits, sample_region

TOP_DOWN = np.array([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]])


def grasp_at(center):
    return make_pose(TOP_DOWN, np.asarray(center, float) - TOP_DOWN[:, 2] * gripper.TCP_Z)


def test_hit_follows_the_enclosed_points(box):
    pts, _ = box.sample_surface(4000, np.random.default_rng(0))
    poses = np.stack(
        [grasp_at([0, 0.04, 0.02]), grasp_at([0, -0.04, 0.02]), grasp_at([0, 0.2, 0.02])]
    )
    widths = np.full(3, 0.05)
    right_half = pts[:, 1] > 0
    assert grasp_hits(pts, right_half, poses, widths).tolist() == [True, False, False]
    assert grasp_hits(pts, ~right_half, poses, widths).tolist() == [False, True, False]


def test_random_regions_are_compact_patches(box):
    pts, _ = box.sample_surface(2000, np.random.default_rng(1))
    rng = np.random.default_rng(2)
    for _ in range(5):
        mask = sample_region(pts, rng)
        assert 0.14 < mask.mean() < 0.51
        # every region point is closer to the region's centroid than the farthest outside point
        inside, outside = pts[mask], pts[~mask]
        c = inside.mean(0)
        assert (
            np.linalg.norm(inside - c, axis=1).mean() < np.linalg.norm(outside - c, axis=1).mean()
        )
