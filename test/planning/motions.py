"""Random rigid motions for the registration and context-transfer tests."""

import numpy as np

from icgrasp_ros.geometry import make_pose, random_rotations


def random_motion(seed):
    rng = np.random.default_rng(seed)
    return make_pose(random_rotations(1, rng)[0], rng.uniform(-0.3, 0.3, 3))


def moved_points(points, T):
    return points @ T[:3, :3].T + T[:3, 3]
