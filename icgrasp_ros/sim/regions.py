"""Target regions on an object's surface and the one definition of a "hit".

A grasp *hits* a target region when the object points enclosed between its two fingers at
the grasp pose lie in majority inside the region. Training labels, evaluation and the demo
all call ``grasp_hits``; nothing else decides it.
"""

from __future__ import annotations

import numpy as np

from icgrasp_ros.geometry import gripper

HIT_MAJORITY = 0.5  # fraction of enclosed points that must be in the region
REGION_FRACTION = (0.15, 0.5)  # fraction of the surface a random target region covers


def enclosed_points(points: np.ndarray, pose: np.ndarray, width: float) -> np.ndarray:
    """Mask of ``points`` (N, 3, same frame as ``pose``) inside the closing volume of the
    gripper at ``pose`` (4x4) opened to ``width``."""
    local = (points - pose[:3, 3]) @ pose[:3, :3]
    return gripper.points_between_fingers(local, width)


def grasp_hits(
    points: np.ndarray, in_region: np.ndarray, poses: np.ndarray, widths: np.ndarray
) -> np.ndarray:
    """Per grasp, whether its enclosed points lie in majority inside the region.

    A grasp that encloses no point hits nothing."""
    hits = np.zeros(len(poses), dtype=bool)
    for i, (T, w) in enumerate(zip(poses, widths)):
        inside = enclosed_points(points, T, float(w))
        hits[i] = inside.any() and in_region[inside].mean() > HIT_MAJORITY
    return hits


def named_region_mask(obj, points: np.ndarray, name: str, tol: float = 1e-3) -> np.ndarray:
    """Mask of surface ``points`` (object frame) on the parts of ``obj``'s named region (e.g. a
    mug's ``handle``): within ``tol`` m of, or inside, one of those convex parts."""
    if name not in obj.regions:
        have = ", ".join(sorted(obj.regions)) or "none"
        raise ValueError(f"{obj.name} has no region '{name}' (named regions: {have})")
    mask = np.zeros(len(points), dtype=bool)
    for i in obj.regions[name]:
        eq = obj.planes[i]
        mask |= np.max(points @ eq[:, :3].T + eq[:, 3], axis=1) < tol
    return mask


def task_region_mask(obj, points: np.ndarray, spec: str) -> np.ndarray:
    """Mask of object-frame ``points`` in a task region given as text: a named region of the
    object (``handle``), ``sphere:x,y,z,r`` or ``halfspace:nx,ny,nz,d`` (the side n·x ≥ d), all
    in the object frame in metres. ValueError, with the reason, for anything else."""
    kind, _, args = spec.partition(":")
    if not args:
        return named_region_mask(obj, points, spec)
    try:
        values = np.array([float(v) for v in args.split(",")])
    except ValueError:
        raise ValueError(f"task region '{spec}': numbers expected after '{kind}:'") from None
    if kind == "sphere" and len(values) == 4 and values[3] > 0:
        return np.linalg.norm(points - values[:3], axis=1) <= values[3]
    if kind == "halfspace" and len(values) == 4 and np.linalg.norm(values[:3]) > 0:
        n = values[:3] / np.linalg.norm(values[:3])
        return points @ n >= values[3]
    raise ValueError(
        f"task region '{spec}': use a region name, sphere:x,y,z,r (r > 0) or halfspace:nx,ny,nz,d"
    )


def sample_region(
    points: np.ndarray, rng: np.random.Generator, fraction: tuple[float, float] = REGION_FRACTION
) -> np.ndarray:
    """A random target region: the points nearest a random surface point, covering a
    uniformly drawn fraction of the surface samples (a compact patch, as in paper §III-B).
    Returns the boolean mask; its complement is the non-target region."""
    center = points[rng.integers(len(points))]
    k = max(1, int(round(rng.uniform(*fraction) * len(points))))
    order = np.argsort(np.linalg.norm(points - center, axis=1))
    mask = np.zeros(len(points), dtype=bool)
    mask[order[:k]] = True
    return mask
