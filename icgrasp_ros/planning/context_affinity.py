"""Context affinity: how much a grasp looks like stored grasps, in ϕ's invariant feature space.

Two invariant descriptors of a grasp on its cloud, each compared by cosine similarity under
both jaw orientations (the gripper is the same after a half turn about its approach axis):
- ϕ's joint-query features in the grasp's own frame, as a context entry is encoded
  (``ContextQueries``; planned grasps through ``GraspPolicy.grasp_queries``), taken relative
  to a centre (the mean descriptor of the grasps planned so far: raw features share a large
  common part, so raw cosines are all near 1; centred, they tell a mug's handle grasps from its
  body grasps). They see the local geometry.
- a coarse histogram of the cloud in the grasp's frame (``shape_descriptors``): where the rest
  of the object lies as seen from the grasp, which ϕ's receptive field does not reach.
The affinity of a grasp to the context is the mean of the two best matches among the context
entries. Both descriptors are used by default: either one puts more of the top grasps in the
context's region than consensus alone (docs/how_it_works.md, section 7). The context
selection uses ϕ's descriptors to find successes that sit among failures.
"""

from __future__ import annotations

import numpy as np

from icgrasp_ros.geometry import make_pose
from icgrasp_ros.geometry.gripper import TCP_Z, in_gripper_frames
from icgrasp_ros.geometry.point_cloud import downsample
from icgrasp_ros.model.context_encoder import ContextQueries, raw_descriptors
from icgrasp_ros.model.policy import EncodedCloud

HALF_TURN = make_pose(np.diag([-1.0, -1.0, 1.0]), np.zeros(3))  # Rz(π): the jaw's symmetry
SHAPE_BINS = 6  # per axis of the shape histogram
SHAPE_HALF = 0.15  # m: the histogram spans ±SHAPE_HALF about the fingertip centre
SHAPE_POINTS = 1024  # cloud points the histogram is built from


def unit(raw: np.ndarray, centre: np.ndarray | None) -> np.ndarray:
    """Descriptors relative to ``centre`` (None: as they are), unit length along the last axis."""
    d = raw - centre if centre is not None else raw
    return d / np.maximum(np.linalg.norm(d, axis=-1, keepdims=True), 1e-12)


def planned_descriptors(
    policy, cloud: EncodedCloud, poses: np.ndarray, widths: np.ndarray
) -> np.ndarray:
    """(2, N, D) raw descriptors of grasps planned on an encoded cloud, as planned and
    half-turned."""
    both = np.concatenate([poses, poses @ HALF_TURN])
    d = raw_descriptors(policy.grasp_queries(cloud, both, np.concatenate([widths, widths])))
    return d.reshape(2, len(poses), -1)


def affinity(planned: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """(N,) best cosine similarity of each planned grasp (2, N, D, unit) to the reference
    (M, D, unit)."""
    if not len(reference):
        return np.zeros(planned.shape[1])
    return (planned @ reference.T).max(axis=(0, 2))


def entry_shapes(clouds: list[np.ndarray], poses: np.ndarray) -> np.ndarray:
    """(B, D) shape descriptors of B context entries (each grasp on its own cloud, as given)."""
    return (
        np.concatenate([shape_descriptors(c, T[None])[0] for c, T in zip(clouds, poses)])
        if len(poses)
        else np.zeros((0, SHAPE_BINS**3))
    )


def grasp_affinity(
    policy,
    points: np.ndarray,
    encoded: EncodedCloud,
    poses: np.ndarray,
    widths: np.ndarray,
    seed: int,
    context: ContextQueries,
    context_shapes: np.ndarray,
    centre: np.ndarray | None,
) -> tuple[np.ndarray, np.ndarray]:
    """(N,) affinity of grasps planned on ``points`` (``encoded`` by the policy) to the context
    (module docstring), and their raw ϕ descriptors (2, N, D) for the caller's centre;
    ``centre`` None centres on this plan."""
    raw = planned_descriptors(policy, encoded, poses, widths)
    c = centre if centre is not None else raw.reshape(-1, raw.shape[-1]).mean(0)
    phi = affinity(unit(raw, c), unit(raw_descriptors(context), c))
    return 0.5 * (phi + affinity(shape_descriptors(points, poses, seed), context_shapes)), raw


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


def shape_descriptors(cloud: np.ndarray, poses: np.ndarray, seed: int = 0) -> np.ndarray:
    """(2, N, D) unit-length histograms of the cloud in each grasp's frame about its fingertip
    centre, as given and half-turned: where the rest of the object lies as seen from the
    grasp, which ϕ's local features do not reach. Invariant to moving cloud and grasp together."""
    pts = downsample(cloud, SHAPE_POINTS, np.random.default_rng(seed))
    local = in_gripper_frames(pts, poses)
    local[..., 2] -= TCP_Z
    idx = np.clip(((local / SHAPE_HALF + 1) * SHAPE_BINS / 2).astype(int), -1, SHAPE_BINS)
    inside = np.all((idx >= 0) & (idx < SHAPE_BINS), axis=-1)
    hist = np.zeros((len(poses), SHAPE_BINS, SHAPE_BINS, SHAPE_BINS))
    g = np.repeat(np.arange(len(poses)), pts.shape[0]).reshape(len(poses), -1)
    np.add.at(hist, (g[inside], *idx[inside].T), 1.0)
    both = np.stack([hist, hist[:, ::-1, ::-1]]).reshape(2, len(poses), -1)
    return unit(np.sqrt(both), None)
