"""From a depth camera's whole scene to what stands on its support surface.

The scene cloud (table, clutter and objects; metres, in the planning frame) is cut to a crop box,
the dominant plane (the support surface) is found by RANSAC and removed together with everything
below it (``remove_support``), and what is left can be split into Euclidean clusters
(``clusters``); ``geometry.targets`` picks the object to plan on from them. Every step is seeded
and vectorised; nothing here raises for an empty or degenerate scene, which comes back empty
with the reason.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

__all__ = [
    "SEGMENTATIONS",
    "SegmentationSettings",
    "Support",
    "voxel_index",
    "box_mask",
    "crop",
    "fit_plane",
    "orient_plane",
    "clusters",
    "remove_support",
    "check_target_point",
]

SEGMENTATIONS = ("none", "plane", "plane_cluster")

# RANSAC hypotheses are scored in chunks of this many, bounding the (subset x chunk) distance
# matrix to a few MB while keeping the number of numpy calls small.
_HYPOTHESES_PER_CHUNK = 64
# Least-squares refits on the subset's inliers: the first frees the plane from its three sample
# points, the second refits on the inlier set that the first one moved.
_REFITS = 2
# Clustering links voxel centroids rather than points; the voxel edge is this fraction of the
# link distance: small enough that a centroid stays near each of its voxel's points, large
# enough that a dense surface collapses to few graph nodes.
_VOXEL_PER_RADIUS = 0.5


@dataclass(frozen=True)
class SegmentationSettings:
    """Tuning of :func:`remove_support` and :func:`clusters`; lengths in metres.

    Raises ValueError for a non-positive distance (``above_plane`` may be 0), no RANSAC
    iteration, or a RANSAC subset of fewer than 3 points."""

    plane_threshold: float = 0.01  # RANSAC inlier distance
    plane_iterations: int = 200  # RANSAC hypotheses
    min_plane_points: int = 200  # fewer inliers than this: no plane found
    cluster_radius: float = 0.02  # Euclidean clustering link distance
    min_cluster_points: int = 50  # smaller clusters are noise (label -1)
    above_plane: float = 0.005  # points closer than this above the plane go with it
    max_points_for_ransac: int = 20000  # the plane is fitted on a seeded subset this large

    def __post_init__(self) -> None:
        """Raises ValueError for settings no scene could use (zero distances or samples)."""
        if self.plane_threshold <= 0 or self.cluster_radius <= 0 or self.above_plane < 0:
            raise ValueError(f"segmentation distances must be positive (above_plane >= 0): {self}")
        if self.plane_iterations < 1 or self.max_points_for_ransac < 3:
            raise ValueError(f"RANSAC needs an iteration and 3 points to fit on: {self}")


def box_mask(points: np.ndarray, box: Sequence[float]) -> np.ndarray:
    """Mask (N,) of the rows of ``points`` (N, 3) inside ``box`` = [xmin, xmax, ymin, ymax, zmin,
    zmax], bounds included; a box of all zeros is "off" and keeps every row.

    Raises ValueError for a box of other than six numbers, with a NaN, or with a min above its
    max."""
    b = np.asarray(box, dtype=np.float64).reshape(-1)
    if b.shape != (6,):
        raise ValueError(f"crop box must be [xmin, xmax, ymin, ymax, zmin, zmax], got {box!r}")
    if not np.any(b):
        return np.ones(len(points), dtype=bool)
    if np.any(np.isnan(b)):
        raise ValueError(f"crop box has NaN bounds: {box!r}")
    lo, hi = b[0::2], b[1::2]
    if np.any(lo > hi):
        raise ValueError(f"crop box has a min above its max: {box!r}")
    return np.all((points >= lo) & (points <= hi), axis=1)


def crop(points: np.ndarray, box: Sequence[float]) -> np.ndarray:
    """The rows of ``points`` (N, 3) inside ``box`` (:func:`box_mask`); a box of all zeros
    returns ``points`` unchanged."""
    mask = box_mask(points, box)
    return points if mask.all() else points[mask]


def _plane_distance(points: np.ndarray, plane: np.ndarray) -> np.ndarray:
    """Signed distances (N,) of ``points`` (N, 3) from ``plane`` (4,) with a unit normal."""
    return points @ plane[:3] + plane[3]


def _least_squares_plane(points: np.ndarray) -> np.ndarray:
    """The plane (4,) through ``points`` (K >= 3, 3) minimising the squared orthogonal
    distances: through the centroid, normal along the scatter's least eigenvector."""
    centroid = points.mean(axis=0)
    centred = points - centroid
    _, vectors = np.linalg.eigh(centred.T @ centred)
    normal = vectors[:, 0]
    return np.append(normal, -normal @ centroid)


def _ransac_hypothesis(
    sample: np.ndarray, settings: SegmentationSettings, rng: np.random.Generator
) -> np.ndarray | None:
    """The plane (4,) through three points of ``sample`` with the most inliers in ``sample``,
    or None when every drawn triple is collinear."""
    triples = sample[rng.integers(0, len(sample), size=(settings.plane_iterations, 3))]
    normals = np.cross(triples[:, 1] - triples[:, 0], triples[:, 2] - triples[:, 0])
    norms = np.linalg.norm(normals, axis=1)
    valid = norms > 1e-12  # collinear or repeated points span no plane
    if not np.any(valid):
        return None
    normals = normals[valid] / norms[valid, None]
    offsets = -np.einsum("ij,ij->i", normals, triples[valid, 0])
    scores = np.empty(len(normals), dtype=np.int64)
    for start in range(0, len(normals), _HYPOTHESES_PER_CHUNK):
        part = slice(start, start + _HYPOTHESES_PER_CHUNK)
        # (hypotheses, points) so each count runs along contiguous memory; in place to spare
        # the allocations of a (subset x chunk) temporary per step
        dist = normals[part] @ sample.T
        dist += offsets[part, None]
        np.abs(dist, out=dist)
        scores[part] = (dist <= settings.plane_threshold).sum(axis=1)
    best = int(np.argmax(scores))  # first of equals: deterministic
    return np.append(normals[best], offsets[best])


def fit_plane(
    points: np.ndarray, settings: SegmentationSettings, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray] | None:
    """The dominant plane of ``points`` (N, 3) by RANSAC over 3-point samples, refitted by
    least squares on its inliers.

    The plane is fitted on a subset of at most ``settings.max_points_for_ransac`` points drawn
    from ``rng``; the inliers returned (within ``settings.plane_threshold``) are those of all
    points. Returns (plane (4,) as a, b, c, d with unit normal (a, b, c) and arbitrary sign,
    inlier mask (N,) bool), or None when fewer than ``settings.min_plane_points`` (or 3) points
    are inliers."""
    n = len(points)
    if n < max(3, settings.min_plane_points):
        return None
    sample = points
    if n > settings.max_points_for_ransac:
        sample = points[rng.choice(n, settings.max_points_for_ransac, replace=False)]
    plane = _ransac_hypothesis(sample, settings, rng)
    if plane is None:
        return None
    for _ in range(_REFITS):
        near = np.abs(_plane_distance(sample, plane)) <= settings.plane_threshold
        if np.count_nonzero(near) < 3:
            break
        plane = _least_squares_plane(sample[near])
    inliers = np.abs(_plane_distance(points, plane)) <= settings.plane_threshold
    if np.count_nonzero(inliers) < max(3, settings.min_plane_points):
        return None
    return plane, inliers


def orient_plane(plane: np.ndarray, points: np.ndarray, tolerance: float = 0.01) -> np.ndarray:
    """``plane`` (4,) with its sign chosen so that most of ``points`` (N, 3) farther than
    ``tolerance`` (m) from it lie on its positive side (a x + b y + c z + d > 0: above the
    table, where the objects are). Ties, and no such points, keep the given sign."""
    dist = _plane_distance(points, plane)
    above = np.count_nonzero(dist > tolerance)
    below = np.count_nonzero(dist < -tolerance)
    return -plane if below > above else plane.copy()


def voxel_index(points: np.ndarray, size: float) -> tuple[np.ndarray, int]:
    """The voxel (of edge ``size``) of each of ``points`` (N, 3) as (N,) indices into the
    occupied voxels, in a fixed order (sorted by voxel key), and the number occupied."""
    cells = np.floor((points - points.min(axis=0)) / size).astype(np.int64)
    dims = cells.max(axis=0) + 1
    if int(dims[0]) * int(dims[1]) * int(dims[2]) < 2**62:
        keys = np.ravel_multi_index(tuple(cells.T), tuple(int(d) for d in dims))
        occupied, index = np.unique(keys, return_inverse=True)
    else:  # a huge, sparse extent whose flat key would overflow int64
        occupied, index = np.unique(cells, axis=0, return_inverse=True)
    return index.reshape(-1), len(occupied)


def clusters(points: np.ndarray, settings: SegmentationSettings) -> np.ndarray:
    """Euclidean cluster labels (N,) int of finite ``points`` (N, 3): connected components of
    the graph linking points within ``settings.cluster_radius`` (m).

    The graph is built on voxel centroids (edge half the radius) and every point takes its
    voxel's label, so clusters are exact up to that voxel size. Labels count up from 0 by
    decreasing cluster size (0 is the largest; equal sizes in voxel order); points of clusters
    smaller than ``settings.min_cluster_points`` get -1."""
    n = len(points)
    labels = np.full(n, -1, dtype=np.int64)
    if n == 0:
        return labels
    voxel, m = voxel_index(points, _VOXEL_PER_RADIUS * settings.cluster_radius)
    counts = np.bincount(voxel, minlength=m)
    centroids = np.stack([np.bincount(voxel, points[:, k], m) for k in range(3)], axis=1)
    centroids /= counts[:, None]
    pairs = cKDTree(centroids).query_pairs(settings.cluster_radius, output_type="ndarray")
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(m, m))
    _, component = connected_components(graph, directed=False)
    sizes = np.bincount(component, weights=counts).astype(np.int64)
    order = np.argsort(-sizes, kind="stable")
    kept = order[sizes[order] >= settings.min_cluster_points]
    relabel = np.full(len(sizes), -1, dtype=np.int64)
    relabel[kept] = np.arange(len(kept))
    labels[:] = relabel[component[voxel]]
    return labels


@dataclass(frozen=True)
class Support:
    """What :func:`remove_support` leaves: ``rest`` (M, 3) the scene's points above the support
    plane (or all of them in the box, for mode "none"), ``index`` (M,) their rows in the input
    (flattened), the oriented ``plane`` or None, and ``reason`` ('' while points are left)."""

    rest: np.ndarray
    index: np.ndarray
    plane: np.ndarray | None
    reason: str


def _no_support(plane: np.ndarray | None, reason: str) -> Support:
    return Support(np.empty((0, 3)), np.zeros(0, dtype=np.int64), plane, reason)


def remove_support(
    points: np.ndarray,
    mode: str = "none",
    box: Sequence[float] = (0.0,) * 6,
    settings: SegmentationSettings = SegmentationSettings(),
    seed: int = 0,
) -> Support:
    """The points of a scene ``points`` (..., 3) (metres, planning frame; an organised (H, W, 3)
    cloud is flattened, its NaN/inf points dropped) inside ``box`` (see :func:`crop`) and, for
    ``mode`` "plane" or "plane_cluster", above the dominant plane: its inliers and every point
    below it or within ``settings.above_plane`` above it are removed (the plane is oriented
    towards the rest). Deterministic for a given ``seed``; an empty or degenerate scene comes
    back empty with the reason.

    Raises ValueError for a ``mode`` not in SEGMENTATIONS, a bad box or ``points`` whose last
    axis is not 3."""
    if mode not in SEGMENTATIONS:
        raise ValueError(f"unknown segmentation {mode!r}, expected one of {SEGMENTATIONS}")
    pts = np.asarray(points, dtype=np.float64)
    if pts.size == 0:
        pts = pts.reshape(0, 3)
    if pts.shape[-1] != 3:
        raise ValueError(f"points must have shape (..., 3), got {pts.shape}")
    pts = pts.reshape(-1, 3)
    index = np.flatnonzero(np.all(np.isfinite(pts), axis=1))
    if len(index) == 0:
        crop(pts[:0], box)  # a bad box is still a caller's error
        return _no_support(None, "no finite points in the scene")
    index = index[box_mask(pts[index], box)]
    if len(index) == 0:
        return _no_support(None, "no points left after the crop box")
    if mode == "none":
        return Support(pts[index], index, None, "")
    cropped = pts[index]
    fit = fit_plane(cropped, settings, np.random.default_rng(seed))
    if fit is None:
        return _no_support(
            None, f"no support plane of at least {settings.min_plane_points} points"
        )
    plane, inliers = fit
    plane = orient_plane(plane, cropped, settings.plane_threshold)
    above = ~inliers & (_plane_distance(cropped, plane) > settings.above_plane)
    if not np.any(above):
        return _no_support(plane, "nothing above the support plane")
    return Support(cropped[above], index[above], plane, "")


def check_target_point(target_point: Sequence[float]) -> np.ndarray:
    """``target_point`` as (3,) floats; ValueError unless three numbers, all finite or all NaN."""
    target = np.asarray(target_point, dtype=np.float64).reshape(-1)
    if target.shape != (3,) or not (np.all(np.isfinite(target)) or np.all(np.isnan(target))):
        raise ValueError(f"target_point must be 3 finite numbers or 3 NaN, got {target_point!r}")
    return target
