"""Random rigid motions for the registration, context-transfer and steering tests, and a policy
whose flow noise turns with the cloud (the equivariance tests' device)."""

import numpy as np
import torch

from icgrasp_ros.geometry import make_pose, random_rotations
from icgrasp_ros.model.flow_matching import FlowState, sample_prior


def random_motion(seed):
    rng = np.random.default_rng(seed)
    return make_pose(random_rotations(1, rng)[0], rng.uniform(-0.3, 0.3, 3))


def moved_points(points, T):
    return points @ T[:3, :3].T + T[:3, 3]


class MovedNoise:
    """A policy whose flow starts from its seeded prior (``noise_std``) rotated by R: the plan
    on a moved cloud then is the moved plan."""

    def __init__(self, policy, R, noise_std):
        self._policy, self._R = policy, torch.tensor(R, dtype=torch.float32)
        self._std = noise_std

    def __getattr__(self, name):
        return getattr(self._policy, name)

    def plan(self, points, num_grasps, seed=0, **kw):
        x0 = sample_prior(num_grasps, torch.Generator().manual_seed(seed), self._std)
        x0 = FlowState(self._R @ x0.R, x0.p @ self._R.T, x0.w)
        return self._policy.plan(points, num_grasps, seed=seed, noise=x0, **kw)
