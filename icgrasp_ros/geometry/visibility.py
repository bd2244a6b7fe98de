"""Visibility of a single-view cloud: where its camera looked from, and what it could not see.

A depth camera sees one surface along each ray, so a single view is a height field along its
viewing direction, and a point that lies behind that surface was hidden from it. Registration
uses this (``context_transfer._decide``): two partial views of a near-symmetric body (a mug
seen from opposite sides) share little surface when correctly aligned, and a plain two-way
distance prefers the motion that lays one shell onto the other, which carries the grasp to
the wrong side. A point hidden behind the other view's surface is not evidence against a
motion; a point where that view saw free space is.

The direction is estimated from the cloud alone (no camera pose is needed): of DIRECTIONS
spread over a hemisphere, the one along which the fewest points of a pinhole image lie over
one another (``view_direction``), on the side of the support's normal (a camera looks down on
a table). A cloud fused from several views is no height field along any direction; it gets no
direction (None) and is scored without this test. The test uses SAMPLE points in CELL-wide
cells, so a fused cloud of an object much larger than the sim's (tens of cm) may pass for one
view.
"""

from __future__ import annotations

import hashlib
from collections import OrderedDict

import numpy as np
from scipy.ndimage import grey_dilation

DIRECTIONS = 150  # candidate view directions over a hemisphere (the sign is decided apart)
SAMPLE = 768  # points the direction is searched with
CHUNK = 30  # directions imaged at once
CELL = 0.003  # m, image cell (at CAMERA_DISTANCE) of the search and of the depth map
# m from the cloud's centroid the camera is assumed at (a tabletop camera)
CAMERA_DISTANCE = 0.5
# m: a cell whose points spread more than this along a direction holds two layers
LAYER_GAP = 0.006
SINGLE_VIEW = 0.06  # at most this share of points in two-layer cells: a single view
BEHIND = 0.005  # m behind the seen surface a point must lie to count as hidden
# a direction closer to the support's plane has no trusted side
MIN_ELEVATION = np.sin(np.radians(15.0))
CACHED = 64  # directions remembered (``view_direction``)

_directions: OrderedDict[bytes, np.ndarray | None] = OrderedDict()


def _hemisphere(n: int) -> np.ndarray:
    """``n`` near-uniform unit vectors with z > 0 (a Fibonacci spiral)."""
    i = np.arange(n) + 0.5
    z = i / n
    r = np.sqrt(1.0 - z * z)
    a = np.pi * (1.0 + 5**0.5) * i
    return np.stack([r * np.cos(a), r * np.sin(a), z], axis=1)


def _image_axes(d: np.ndarray) -> np.ndarray:
    """(..., 2, 3): two unit axes orthogonal to each direction d (..., 3) and to each other."""
    helper = np.where(np.abs(d[..., :1]) < 0.9, [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    u = np.cross(d, helper)
    u /= np.linalg.norm(u, axis=-1, keepdims=True)
    return np.stack([u, np.cross(d, u)], axis=-2)


CANDIDATES = _hemisphere(DIRECTIONS)


def _image(
    points: np.ndarray, eye: np.ndarray, direction: np.ndarray, axes: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Pinhole image of points (N, 3) from each ``eye`` (D, 3) looking along -``direction``
    (D, 3) with image ``axes`` (D, 2, 3): cells (D, N, 2) of CELL at CAMERA_DISTANCE and depths
    (D, N), with matmuls for all cameras at once (cheaper than an einsum)."""
    depth = (eye * direction).sum(1)[:, None] - direction @ points.T
    plane = (axes.reshape(-1, 3) @ points.T).reshape(len(eye), 2, -1) - (axes @ eye[:, :, None])
    return np.floor(
        plane.transpose(0, 2, 1) / np.maximum(depth, 1e-6)[..., None] * (CAMERA_DISTANCE / CELL)
    ).astype(np.int64), depth


def _layered_share(points: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """(D,): per direction (D, 3), with the camera CAMERA_DISTANCE from the centroid along it,
    the share of ``points`` in image cells whose depths spread more than LAYER_GAP; CHUNK
    directions at a time in one dense grid of cells (bounded memory for a wide cloud)."""
    return np.concatenate(
        [
            _layered_chunk(points, directions[i : i + CHUNK])
            for i in range(0, len(directions), CHUNK)
        ]
    )


def _layered_chunk(points: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """``_layered_share`` for a few directions at once."""
    cells, depth = _image(
        points, points.mean(0) + CAMERA_DISTANCE * directions, directions, _image_axes(directions)
    )
    cells -= cells.min(axis=1, keepdims=True)
    shape = cells.max(axis=(0, 1)) + 1
    flat = (np.arange(len(directions))[:, None] * shape[0] + cells[..., 0]) * shape[1] + cells[
        ..., 1
    ]
    lo = np.full(len(directions) * shape[0] * shape[1], np.inf)
    hi = np.full_like(lo, -np.inf)
    np.minimum.at(lo, flat.ravel(), depth.ravel())
    np.maximum.at(hi, flat.ravel(), depth.ravel())
    return ((hi - lo)[flat] > LAYER_GAP).mean(1)


def view_direction(points: np.ndarray, up: np.ndarray) -> np.ndarray | None:
    """Unit direction (3,) from the cloud towards the camera that took it, in the cloud's own
    frame, on the side of ``up`` (the support's normal: the camera looks down on it; the cloud
    alone cannot tell the front of a surface from its back); None if the cloud is not one view
    (no direction makes it a height field), the camera would lie within MIN_ELEVATION of the
    support's plane (its side is not to be trusted), or a point of the cloud lies farther than
    half the camera's distance from its centroid (no tabletop object). The CACHED most recently
    used are remembered by the clouds' bytes: a context entry's cloud is registered again at
    every plan."""
    key = _key(points, up)
    if key in _directions:
        _directions.move_to_end(key)
    else:
        _directions[key] = _search(points, np.asarray(up, float))
        while len(_directions) > CACHED:
            _directions.popitem(last=False)
    d = _directions[key]
    return None if d is None else d.copy()


def _key(points: np.ndarray, up: np.ndarray) -> bytes:
    """A cloud's and a normal's digest, by their bytes."""
    return hashlib.blake2b(
        np.ascontiguousarray(points, float).tobytes() + np.asarray(up, float).tobytes()
    ).digest()


def _search(points: np.ndarray, up: np.ndarray) -> np.ndarray | None:
    """``view_direction``, searched (on SAMPLE points of a seeded draw)."""
    if np.linalg.norm(points - points.mean(0), axis=1).max() > CAMERA_DISTANCE / 2:
        return None
    rng = np.random.default_rng(0)
    sample = (
        points[rng.choice(len(points), SAMPLE, replace=False)] if len(points) > SAMPLE else points
    )
    toward = up / max(np.linalg.norm(up), 1e-12)
    # the cameras on the support's side
    above = CANDIDATES * np.where(CANDIDATES @ toward < 0, -1.0, 1.0)[:, None]
    share = _layered_share(sample, above)
    best = int(share.argmin())
    if share[best] > SINGLE_VIEW or above[best] @ toward < MIN_ELEVATION:
        return None
    return above[best]


class DepthMap:
    """The surface a single view saw, as its depth image: per CELL, the depth of the point
    nearest the camera (placed CAMERA_DISTANCE from the cloud's centroid along its direction);
    an empty cell next to seen ones takes their nearest depth, so the test forgives a camera
    elsewhere on that line and sparse pixels, and a seen cell keeps its own."""

    def __init__(self, points: np.ndarray, direction: np.ndarray):
        self.direction = direction
        self.eye = points.mean(0) + CAMERA_DISTANCE * direction
        self.axes = _image_axes(direction)
        cells, depth = self._image(points)
        self.lo = cells.min(0) - 1
        front = np.full(cells.max(0) - self.lo + 2, np.inf)
        np.minimum.at(front, tuple((cells - self.lo).T), depth)
        self.front = np.where(np.isinf(front), -grey_dilation(-front, size=(3, 3)), front)

    def _image(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Cells (N, 2) and depths (N,) of points (N, 3) in this view's image."""
        cells, depth = _image(points, self.eye[None], self.direction[None], self.axes[None])
        return cells[0], depth[0]

    def hidden(self, points: np.ndarray) -> np.ndarray:
        """Mask (...,) of points (..., 3) that lie more than BEHIND behind the seen surface,
        within its outline: the view could not have seen them."""
        cells, depth = self._image(points.reshape(-1, 3))
        cells -= self.lo
        inside = np.all((cells >= 0) & (cells < self.front.shape), axis=1)
        cells = np.clip(cells, 0, np.array(self.front.shape) - 1)
        behind = depth > self.front[cells[:, 0], cells[:, 1]] + BEHIND
        return (inside & behind).reshape(points.shape[:-1])
