"""Context affinity: how much a grasp looks like stored grasps, in ϕ's invariant feature space.

A context entry's joint queries in its own grasp frame (``ContextQueries``) describe the
grasp–scene geometry wherever the scene was. A planned grasp is described the same way
(``GraspPolicy.grasp_queries``) under both jaw orientations, since the gripper is the same
after a half turn about its approach axis. A descriptor is the flattened features, taken
relative to a centre (the mean descriptor of the grasps planned so far: raw features share a
large common part, so raw cosines are all above 0.95; centred, grasps in one region of a mug
handle median 0.61 and across regions -0.05, measured with ``base``) and scaled to unit
length. The planner ranks its grasps by their affinity to the context (the best match among
the successes); the context selection uses it to find successes that sit among failures.
"""

from __future__ import annotations

import numpy as np

from icgrasp_ros.context_encoder import ContextQueries
from icgrasp_ros.geometry import make_pose

HALF_TURN = make_pose(np.diag([-1.0, -1.0, 1.0]), np.zeros(3))   # Rz(π): the jaw's symmetry


def raw_descriptors(q: ContextQueries) -> np.ndarray:
    """(B, D) flattened features of B encoded grasps."""
    return q.feat.reshape(len(q), -1).double().numpy()


def unit(raw: np.ndarray, centre: np.ndarray | None) -> np.ndarray:
    """Descriptors relative to ``centre`` (None: as they are), unit length along the last axis."""
    d = raw - centre if centre is not None else raw
    return d / np.maximum(np.linalg.norm(d, axis=-1, keepdims=True), 1e-12)


def planned_descriptors(policy, points: np.ndarray, poses: np.ndarray, widths: np.ndarray, seed: int) -> np.ndarray:
    """(2, N, D) raw descriptors of grasps planned on ``points``, as planned and half-turned."""
    both = np.concatenate([poses, poses @ HALF_TURN])
    d = raw_descriptors(policy.grasp_queries(points, both, np.concatenate([widths, widths]), seed))
    return d.reshape(2, len(poses), -1)


def affinity(planned: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """(N,) best cosine similarity of each planned grasp (2, N, D, unit) to the reference (M, D, unit)."""
    if not len(reference):
        return np.zeros(planned.shape[1])
    return (planned @ reference.T).max(axis=(0, 2))


class DescriptorCentre:
    """Running mean of the descriptors of planned grasps, per policy."""

    def __init__(self):
        self.policy, self.sum, self.count = None, None, 0

    def update(self, policy, raw: np.ndarray) -> None:
        if policy is not self.policy:
            self.policy, self.sum, self.count = policy, None, 0
        flat = raw.reshape(-1, raw.shape[-1])
        self.sum = flat.sum(0) if self.sum is None else self.sum + flat.sum(0)
        self.count += len(flat)

    def get(self, policy) -> np.ndarray | None:
        return self.sum / self.count if policy is self.policy and self.count else None
