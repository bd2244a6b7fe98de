"""A synthetic robot scene for the tests: a tilted table with two objects on it."""

from dataclasses import dataclass

import numpy as np

TILT = np.deg2rad(40.0)
# the table frame in the planning frame: tilted about x, lifted off the origin
C, S = np.cos(TILT), np.sin(TILT)
R = np.array([[1.0, 0.0, 0.0], [0.0, C, -S], [0.0, S, C]])
T = np.array([0.6, -0.1, 0.4])
NORMAL = R[:, 2]  # the table's true up, in the planning frame
OFFSET = -NORMAL @ T
# points within this of the table go with it (plane_threshold plus a margin for the noise)
BAND = 0.015


@dataclass
class Scene:
    points: np.ndarray  # the whole cloud, NaN/inf rows included, planning frame
    a: np.ndarray  # object A: a 4 cm-radius, 12 cm-tall cylinder (the larger), planning frame
    b: np.ndarray  # object B: a 6 cm box, planning frame


def to_planning(local: np.ndarray) -> np.ndarray:
    return local @ R.T + T


def to_table(points: np.ndarray) -> np.ndarray:
    return (points - T) @ R


def _box_surface(n: int, side: float, rng: np.random.Generator) -> np.ndarray:
    """Five faces (no bottom) of a cube of edge ``side`` standing on z = 0 about the origin."""
    h = side / 2
    face = rng.integers(0, 5, n)
    u, v = rng.uniform(-h, h, (2, n))
    pts = np.empty((n, 3))
    for f, (axis, sign) in enumerate([(0, -1), (0, 1), (1, -1), (1, 1), (2, 1)]):
        m = face == f
        others = [k for k in range(3) if k != axis]
        pts[m, axis] = sign * h
        pts[m, others[0]], pts[m, others[1]] = u[m], v[m]
    pts[:, 2] += h
    return pts


def _cylinder_surface(n: int, radius: float, height: float, rng: np.random.Generator):
    """Side and top of an upright cylinder standing on z = 0 about the origin, by area."""
    side = 2 * np.pi * radius * height
    top = rng.random(n) < np.pi * radius**2 / (side + np.pi * radius**2)
    phi = rng.uniform(0, 2 * np.pi, n)
    r = np.where(top, radius * np.sqrt(rng.random(n)), radius)
    z = np.where(top, height, rng.uniform(0, height, n))
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def make_scene(n_table: int = 20000, objects: bool = True, seed: int = 0) -> Scene:
    """A 1 m x 1 m table (2 mm noise) with a cylinder (A) and a box (B) 30 cm apart on it."""
    rng = np.random.default_rng(seed)
    table = np.column_stack([rng.uniform(-0.5, 0.5, (n_table, 2)), rng.normal(0, 0.002, n_table)])
    parts = [table]
    a = b = np.empty((0, 3))
    if objects:
        a = _cylinder_surface(4000, 0.04, 0.12, rng) + [0.15, 0.05, 0.0]
        b = _box_surface(2000, 0.06, rng) + [-0.15, 0.05, 0.0]
        a, b = (p + rng.normal(0, 0.001, p.shape) for p in (a, b))
        parts += [a, b]
    bad = np.full((300, 3), np.nan)
    bad[::3] = (0.6, np.inf, 0.4)  # rows with an infinity but no NaN
    pts = to_planning(np.concatenate(parts))
    pts = np.concatenate([pts, bad])[rng.permutation(len(pts) + len(bad))]
    return Scene(pts, to_planning(a), to_planning(b))
