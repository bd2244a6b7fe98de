"""Point-cloud preparation for the policy: validation, farthest-point sampling, kNN graphs.

Everything here commutes with rigid motions of the cloud (FPS starts from the point nearest
the centroid and works on distances only), which the policy's equivariance relies on."""

from __future__ import annotations

import numpy as np
import torch

MIN_POINTS = 16


def validate_cloud(points: np.ndarray | torch.Tensor, min_points: int = MIN_POINTS) -> np.ndarray:
    """Finite (N, 3) float array with at least ``min_points`` points; NaN/inf rows are dropped.

    Raises ValueError with the reason for anything unusable (empty, all-NaN, wrong shape)."""
    pts = points.detach().cpu().numpy() if isinstance(points, torch.Tensor) else np.asarray(points)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"point cloud must have shape (N, 3), got {pts.shape}")
    if not np.issubdtype(pts.dtype, np.number):
        raise ValueError(f"point cloud must be numeric, got {pts.dtype}")
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    if len(pts) < min_points:
        raise ValueError(f"point cloud has {len(pts)} finite points, need at least {min_points}")
    return pts.astype(np.float64)


def farthest_point_sampling(points: np.ndarray, num: int) -> np.ndarray:
    """Indices (num,) of a farthest-point subset of ``points`` (N, 3); all points if N <= num.

    Starts at the point nearest the centroid so the subset is independent of point order
    up to ties, and of any rigid motion. numpy, because its per-call overhead is lower
    than torch's in this inherently sequential loop."""
    n = len(points)
    if n <= num:
        return np.arange(n)
    dist = np.full(n, np.inf)
    idx = np.empty(num, dtype=np.int64)
    cur = int(np.argmin(((points - points.mean(0)) ** 2).sum(1)))
    for k in range(num):
        idx[k] = cur
        np.minimum(dist, ((points - points[cur]) ** 2).sum(1), out=dist)
        cur = int(np.argmax(dist))
    return idx


def knn(query: torch.Tensor, ref: torch.Tensor, k: int) -> torch.Tensor:
    """Indices (..., Q, k) of the k nearest ``ref`` points (..., R, 3) for each query
    (..., Q, 3)."""
    d = torch.cdist(query, ref)
    return d.topk(min(k, ref.shape[-2]), dim=-1, largest=False).indices


def downsample(points: np.ndarray, max_points: int, rng: np.random.Generator) -> np.ndarray:
    """A random subset of at most ``max_points`` (cheap first cut for huge clouds before FPS)."""
    if len(points) <= max_points:
        return points
    return points[rng.choice(len(points), max_points, replace=False)]
