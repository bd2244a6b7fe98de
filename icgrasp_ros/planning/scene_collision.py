"""Grasps against the whole scene: every point that is not the target's, and the support plane.

The ``clear`` stage fits each grasp to the target's own cloud; what stands around the target
(the neighbours of a cluttered table, the parts of the scene segmentation left out) is checked
here, once the opening is final. Four volumes of the hand are tested, each grown by a clearance:

- ``palm``: the palm box;
- ``fingers``: both finger boxes at the opening the executor uses (width + ``OPEN_MARGIN``);
- ``closing``: the volume between the pads that closing sweeps (a neighbour there is grasped);
- ``corridor``: the palm's cross-section swept back along the approach axis by ``corridor``
  metres, where the hand comes from (also tested against the support plane).

The scene is voxelised first: its points collapse to the centre of each occupied voxel of edge
``VOXEL``, and the clearance is widened by the farthest a point can lie from its voxel's centre
(half the voxel's diagonal), so no point the boxes hold is missed. All grasps are tested at once
against all voxel centres (one matrix product, then box tests). The corridor's far end is also
tested against the support plane, as it is (not grown): the ``clear`` stage already keeps the
palm and fingers above it.
"""

from __future__ import annotations

import numpy as np

from icgrasp_ros.geometry import gripper
from icgrasp_ros.geometry.segmentation import voxel_index
from icgrasp_ros.planning.refinement import OPEN_MARGIN, corners_above_plane

VOXEL = 0.003  # m, edge of the voxels the scene collapses to
REASONS = ("palm", "fingers", "closing", "corridor")
DROPPED = {
    "palm": "palm strikes the scene",
    "fingers": "a finger strikes the scene",
    "closing": "closes on another object",
    "corridor": "approach corridor blocked",
}
CLEAR = -1  # the reason index of a grasp that clears the scene
_CHUNK = 1 << 20  # grasp x voxel pairs tested at once: bounds the temporaries to ~100 MB


def voxel_centres(points: np.ndarray, voxel: float = VOXEL) -> np.ndarray:
    """The centre (M, 3) of every voxel of edge ``voxel`` (m) that holds one of ``points``
    (N, 3); every point lies within half a voxel diagonal of its voxel's centre."""
    if len(points) == 0:
        return np.zeros((0, 3))
    index, m = voxel_index(points, voxel)
    one = np.empty(m, dtype=np.int64)
    one[index] = np.arange(len(points))  # a point of each voxel
    origin = points.min(axis=0)
    return origin + (np.floor((points[one] - origin) / voxel) + 0.5) * voxel


def _boxes(local: np.ndarray, opening: np.ndarray, corridor: float, m: float) -> np.ndarray:
    """Per grasp and point (G, M), the first of REASONS whose volume holds the point (grown by
    ``m``), or CLEAR; ``local`` (G, M, 3) points in the gripper frames, ``opening`` (G,)."""
    # the palm and finger boxes of gripper.points_in_gripper, written out so that the four
    # volumes share |x| and |y| (calling it here makes the stage three times slower)
    x, y, z = np.abs(local[..., 0]), np.abs(local[..., 1]), local[..., 2]
    ph, pc = gripper.PALM_HALF, gripper.PALM_CENTER
    in_palm_xy = (x <= ph[0] + m) & (y <= ph[1] + m)
    palm = in_palm_xy & (np.abs(z - pc[2]) <= ph[2] + m)
    back = pc[2] - ph[2]
    behind = in_palm_xy & (z < back) & (z >= back - corridor - m)
    half = opening[:, None] / 2
    along = np.abs(z - gripper.FINGER_CENTER_Z) <= gripper.FINGER_HALF[2] + m
    finger_y = y <= gripper.FINGER_HALF[1] + m
    fingers = (np.abs(x - half - gripper.FINGER_THICK / 2) <= gripper.FINGER_HALF[0] + m) & along
    fingers &= finger_y
    between = (x < half) & finger_y & along
    out = np.full(x.shape, CLEAR, dtype=np.int8)
    for k, hit in reversed(list(enumerate((palm, fingers, between, behind)))):
        out[hit] = k
    return out


def _first_reason(codes: np.ndarray) -> np.ndarray:
    """Per grasp (G,), the smallest reason index over its points (G, M), or CLEAR."""
    hit = codes >= 0
    first = np.where(hit, codes, len(REASONS)).min(axis=1, initial=len(REASONS))
    return np.where(first == len(REASONS), CLEAR, first)


def _corridor_below_plane(
    poses: np.ndarray, corridor: float, plane: np.ndarray | None
) -> np.ndarray:
    """(G,) whether the far end of the approach corridor (the palm's back face moved back by
    ``corridor``, its four corners) lies below ``plane`` (a, b, c, d; a zero normal is no
    plane)."""
    if plane is None or corridor <= 0:
        return np.zeros(len(poses), dtype=bool)
    ph, pc = gripper.PALM_HALF, gripper.PALM_CENTER
    z = pc[2] - ph[2] - corridor
    corners = np.array([[sx * ph[0], sy * ph[1], z] for sx in (-1, 1) for sy in (-1, 1)])
    return ~corners_above_plane(poses, corners, plane)


def scene_collisions(
    centres: np.ndarray,
    poses: np.ndarray,
    widths: np.ndarray,
    corridor: float,
    clearance: float,
    plane: np.ndarray | None = None,
) -> np.ndarray:
    """Per grasp (G,), the index in REASONS of the first hand volume (module docstring) that
    holds a scene point, or CLEAR.

    ``centres`` (M, 3): the scene minus the target, voxelised (``voxel_centres``), in the
    poses' frame; ``poses`` (G, 4, 4) gripper-base poses; ``widths`` (G,) published openings
    (m); ``corridor`` (m) how far back the approach is kept free; ``clearance`` (m) the margin
    every box is grown by (plus the voxel's half diagonal); ``plane`` (4,) the support plane
    the corridor must stay above, or None."""
    g = len(poses)
    out = np.full(g, CLEAR, dtype=np.int64)
    if g == 0:
        return out
    opening = np.minimum(np.asarray(widths, float) + OPEN_MARGIN, gripper.MAX_WIDTH)
    margin = clearance + VOXEL * np.sqrt(3) / 2
    per_chunk = max(1, _CHUNK // max(len(centres), 1))
    for start in range(0, g if len(centres) else 0, per_chunk):
        part = slice(start, start + per_chunk)
        local = gripper.in_gripper_frames(centres, poses[part])
        out[part] = _first_reason(_boxes(local, opening[part], corridor, margin))
    blocked = (out == CLEAR) & _corridor_below_plane(poses, corridor, plane)
    out[blocked] = REASONS.index("corridor")
    return out
