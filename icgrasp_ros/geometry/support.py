"""The support surface under an object, as points the policy sees beside the object's own.

A cloud cropped to the object says nothing of where the table is, and an equivariant policy
cannot learn a fixed "down": the table has to be in its input. ``support_patch`` draws it from
the support plane alone (a, b, c, d with a·x + b·y + c·z + d ≥ 0 above it, frame of the
points): every object point projected onto the plane and moved within ``margin`` in the plane,
half as many patch points as object points. Built from the plane, not from the camera's table
returns, the patch is the same in training and deployment, whatever crops or segments the table.
"""

from __future__ import annotations

import numpy as np

PATCH_SHARE = 0.5  # patch points per object point


def support_patch(
    points: np.ndarray, plane: np.ndarray, margin: float, rng: np.random.Generator
) -> np.ndarray:
    """(M, 3) points on ``plane`` under and around ``points`` (N, 3), at most ``margin`` (m)
    in the plane from an object point's projection; M = PATCH_SHARE * N (rounded down)."""
    normal = np.asarray(plane[:3], float)
    scale = np.linalg.norm(normal)
    normal, offset = normal / scale, float(plane[3]) / scale
    count = int(PATCH_SHARE * len(points))
    base = points[rng.integers(len(points), size=count)]
    base = base - (base @ normal + offset)[:, None] * normal
    e1, e2 = _plane_axes(points, normal)
    radius = margin * np.sqrt(rng.random(count))  # uniform over the disc
    angle = rng.uniform(0.0, 2 * np.pi, count)
    return base + (radius * np.cos(angle))[:, None] * e1 + (radius * np.sin(angle))[:, None] * e2


def with_support(
    points: np.ndarray, plane: np.ndarray | None, margin: float, seed: int
) -> np.ndarray:
    """``points`` followed by their ``support_patch`` (seeded); unchanged without a plane or
    with ``margin`` 0 (a policy trained on object points only)."""
    if plane is None or margin <= 0 or not len(points):
        return points
    patch = support_patch(points, plane, margin, np.random.default_rng(seed))
    return np.concatenate([points, patch.astype(points.dtype)])


def _plane_axes(points: np.ndarray, normal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two in-plane unit axes taken from the points (towards the point farthest from their
    centroid), so that the patch moves with the scene exactly, not only in distribution; a
    fixed axis only where the points project onto one spot."""
    offsets = points - points.mean(0)
    offsets -= (offsets @ normal)[:, None] * normal
    far = offsets[np.argmax(np.linalg.norm(offsets, axis=1))]
    if np.linalg.norm(far) < 1e-9:
        far = np.cross(normal, [1.0, 0.0, 0.0] if abs(normal[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 = far / np.linalg.norm(far)
    return e1, np.cross(normal, e1)
