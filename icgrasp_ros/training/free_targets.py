"""Target grasps that tolerate the flow's error: the dataset's verified grasps opened wider and
backed off along their approach, as far as they hold the same.

The flow's samples land millimetres to a centimetre from the grasps it learned from, and a
sample that lands too close across the jaws or too deep along the approach puts a finger or the
palm into the object (or, on a table, into the table). Two properties of each verified grasp give
that error room without changing what the grasp holds:

- its *free width* (``free_widths``): the widest opening, up to the gripper's less the
  executor's open margin, that the fingers sweep without collision on their way to the
  contacts, so the grasp closes as before;
- its *free depth* (``free_depths``): the largest retreat along its approach, in steps of
  DEPTH_STEP up to MAX_RETREAT, at which the grasp, and every shallower retreat on the way,
  still holds when executed (lift and shake), so the grasp it teaches sits that far out of the
  object.

Both cost seconds per object, so they are computed once per dataset file and cached
(``cached_free_widths``, ``cached_free_depths``) in FREE_CACHE or beside the file (FREE_FOLDER),
keyed by the file's content, the executor's world (object mesh, gripper, table; its MJCF) and
pose, the settings and the executor's protocol; the repository carries them for its own dataset.
"""

from __future__ import annotations

import hashlib
import os
import warnings
from collections.abc import Callable
from pathlib import Path

import numpy as np

from icgrasp_ros.geometry import gripper
from icgrasp_ros.sim.executor import GraspExecutor, scene_mjcf

FREE_STEP = 0.01  # m between the openings ``free_widths`` checks
DEPTH_STEP = 0.01  # m between the retreats ``free_depths`` executes
MAX_RETREAT = 0.02  # m: the flow's samples that go too deep mostly do so by less
_FREE_CACHE_ENV = os.environ.get("ICGRASP_FREE_TARGET_CACHE", "")
FREE_CACHE = Path(_FREE_CACHE_ENV) if _FREE_CACHE_ENV else None
FREE_FOLDER = "free_targets"


def free_widths(
    ex: GraspExecutor, poses: np.ndarray, widths: np.ndarray, step: float = FREE_STEP
) -> np.ndarray:
    """Per grasp (poses (G, 4, 4) in ``ex``'s world, widths (G,) m), the widest width up to
    ``MAX_WIDTH - open_margin`` such that every opening from the grasp's own width to it, in
    steps of ``step``, is free of collision (``GraspExecutor.collides``): the fingers sweep
    them all while closing, so the grasp holds as before and tolerates more error across the
    jaws. A grasp already in collision keeps its width."""
    top = gripper.MAX_WIDTH - ex.protocol.open_margin
    out = np.asarray(widths, dtype=float).copy()
    for k, T in enumerate(poses):
        if ex.collides(T, out[k]):
            continue
        w = out[k] + step
        while w <= top + 1e-9 and not ex.collides(T, w):
            out[k] = w
            w += step
    return out


def free_depths(
    ex: GraspExecutor,
    poses: np.ndarray,
    widths: np.ndarray,
    step: float = DEPTH_STEP,
    top: float = MAX_RETREAT,
) -> np.ndarray:
    """Per verified grasp (poses (G, 4, 4) in ``ex``'s world, widths (G,) m), the largest
    retreat d (m), a multiple of ``step`` up to ``top``, such that the grasp retreated by every
    multiple of ``step`` up to d holds when executed (``GraspExecutor.execute``); 0 where the
    first retreat fails."""
    out = np.zeros(len(poses))
    alive = np.arange(len(poses))
    depth = step
    while depth <= top + 1e-9 and len(alive):
        moved = gripper.retreated(poses[alive], depth)
        held = np.array([r.success for r in ex.execute_many(moved, widths[alive])], dtype=bool)
        alive = alive[held]
        out[alive] = depth
        depth += step
    return out


def cached_free_widths(
    path: Path, ex: GraspExecutor, poses: np.ndarray, widths: np.ndarray, moved: bytes = b""
) -> np.ndarray:
    """``free_widths`` of the grasps of dataset file ``path`` (cached, module docstring);
    ``moved``: how ``poses`` differ from the file's (e.g. their free depths), for the key."""
    settings = repr((FREE_STEP, ex.protocol, gripper.MAX_WIDTH)).encode() + moved
    return _cached(path, ex, "width", settings, lambda: free_widths(ex, poses, widths))


def cached_free_depths(
    path: Path, ex: GraspExecutor, poses: np.ndarray, widths: np.ndarray
) -> np.ndarray:
    """``free_depths`` of the grasps of dataset file ``path`` (cached, module docstring)."""
    settings = repr((DEPTH_STEP, MAX_RETREAT, ex.protocol)).encode()
    return _cached(path, ex, "depth", settings, lambda: free_depths(ex, poses, widths))


def _cached(
    path: Path, ex: GraspExecutor, kind: str, settings: bytes, compute: Callable[[], np.ndarray]
) -> np.ndarray:
    scene = ex.scene
    world = scene_mjcf(scene.obj, scene.table, ex.protocol).encode() + scene.pose.tobytes()
    key = hashlib.sha1(path.read_bytes() + world + settings).hexdigest()
    cache = (FREE_CACHE or path.parent / FREE_FOLDER) / f"{path.stem}_{kind}_{key[:16]}.npy"
    if cache.exists():
        return np.load(cache)
    out = compute()
    tmp = cache.with_suffix(f".{os.getpid()}.tmp.npy")
    try:
        cache.parent.mkdir(parents=True, exist_ok=True)
        np.save(tmp, out)
        tmp.replace(cache)  # atomic: parallel runs may fill the same cache
    except OSError as err:
        tmp.unlink(missing_ok=True)
        warnings.warn(f"free {kind}s of {path.name} not cached ({err}): computed again next time")
    return out
