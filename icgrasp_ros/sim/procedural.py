"""Seeded procedural objects for a parallel-jaw gripper with an 8 cm maximum opening.

Every object is a list of convex, watertight ``trimesh.Trimesh`` parts in metres,
expressed in an object frame centred on the bounding box of all parts. MuJoCo
collides against the convex hull of each geom, so concave shapes (mug, torus,
L-shape, ...) are unions of convex pieces. Dimensions are drawn so that the
object spans roughly 4-20 cm and at least one part is thinner than ~6.5 cm
along some axis, i.e. fits between the open jaws.
"""

from __future__ import annotations

import re
import zlib
from typing import Callable

import numpy as np
import trimesh

from icgrasp_ros.sim import household
from icgrasp_ros.sim.shapes import SECTIONS, Parts, box_at, cover, frustum, ring, rod, x_rod, z_rod

Builder = Callable[[np.random.Generator], Parts]
_NAME_RE = re.compile(r"^proc/([a-z_]+)_(\d+)$")

# Fixed part counts keep part indices (and so named regions) stable within a family.
_TORUS_SEGMENTS = 16
_MUG_WALL_SEGMENTS = 20
_MUG_HANDLE_SEGMENTS = 7
_BOWL_WALL_SEGMENTS = 20


Layout = Callable[[float, float, float], tuple[tuple[float, float], tuple[float, float]]]


def _bars(rng: np.random.Generator, layout: Layout) -> Parts:
    """Two crossing bars (one along x, one along y) of common width and depth.

    ``layout(x_length, y_length, width)`` gives the xy centres of the x bar and the y bar.
    """
    width, depth = rng.uniform(0.025, 0.045), rng.uniform(0.03, 0.05)
    x_length, y_length = rng.uniform(0.07, 0.16, size=2)
    x_center, y_center = layout(x_length, y_length, width)
    return [
        box_at(np.array([x_length, width, depth]), np.array([*x_center, 0.0])),
        box_at(np.array([width, y_length, depth]), np.array([*y_center, 0.0])),
    ]


# --------------------------------------------------------------------------- families


def _box(rng: np.random.Generator) -> Parts:
    extents = rng.permutation([rng.uniform(0.03, 0.06), *rng.uniform(0.04, 0.15, size=2)])
    return [trimesh.creation.box(extents=extents)]


def _cylinder(rng: np.random.Generator) -> Parts:
    height = rng.uniform(0.04, 0.18)
    return [z_rod(rng.uniform(0.015, 0.032), -height / 2, height / 2)]


def _capsule(rng: np.random.Generator) -> Parts:
    # ``height`` is the distance between the two hemisphere centres.
    height, radius = rng.uniform(0.03, 0.14), rng.uniform(0.015, 0.03)
    return [trimesh.creation.capsule(height=height, radius=radius, count=[16, 8])]


def _cone(rng: np.random.Generator) -> Parts:
    radius, height = rng.uniform(0.02, 0.032), rng.uniform(0.05, 0.14)
    return [trimesh.creation.cone(radius=radius, height=height, sections=SECTIONS)]


def _ellipsoid(rng: np.random.Generator) -> Parts:
    radii = rng.permutation([rng.uniform(0.015, 0.03), *rng.uniform(0.02, 0.07, size=2)])
    return [trimesh.creation.icosphere(subdivisions=2).apply_transform(np.diag([*radii, 1.0]))]


def _prism(rng: np.random.Generator) -> Parts:
    base, height = rng.uniform(0.035, 0.065), rng.uniform(0.03, 0.06)
    length = rng.uniform(0.05, 0.18)
    triangle = np.array([[0.0, 0.0], [base, 0.0], [rng.uniform(0.0, base), height]])
    points = np.vstack([np.column_stack([triangle, np.full(3, z)]) for z in (0.0, length)])
    return [trimesh.Trimesh(vertices=points).convex_hull]


def _torus(rng: np.random.Generator) -> Parts:
    major, tube = rng.uniform(0.035, 0.07), rng.uniform(0.015, 0.022)
    return ring(major, _TORUS_SEGMENTS, lambda half: x_rod(tube, cover(major + tube, half)))


def _mug(rng: np.random.Generator) -> Parts:
    """Wall (ring of thin boxes), bottom disc, then a half-ring handle on +x."""
    outer, height = rng.uniform(0.03, 0.045), rng.uniform(0.07, 0.12)
    wall = rng.uniform(0.004, 0.007)
    arc, tube = rng.uniform(0.02, min(0.032, height / 2 - 0.008)), rng.uniform(0.004, 0.007)
    body = ring(
        outer - wall / 2,
        _MUG_WALL_SEGMENTS,
        lambda half: trimesh.creation.box(extents=(cover(outer, half), wall, height)),
        center=np.array([0.0, 0.0, height / 2]),
    )
    bottom = z_rod(outer - wall / 2, 0.0, wall)
    # Handle in the xz plane, from the bottom attachment around +x to the top one,
    # centred in the wall so its end pieces sink into it.
    xz_plane = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
    handle = ring(
        arc,
        _MUG_HANDLE_SEGMENTS,
        lambda half: x_rod(tube, cover(arc + tube, half)),
        start=-np.pi / 2,
        stop=np.pi / 2,
        frame=xz_plane,
        center=np.array([outer - wall / 2, 0.0, height / 2]),
    )
    return [*body, bottom, *handle]


def _bowl(rng: np.random.Generator) -> Parts:
    """Flared wall (ring of tilted thin boxes) on a bottom disc."""
    top, height = rng.uniform(0.05, 0.08), rng.uniform(0.035, 0.07)
    wall = rng.uniform(0.004, 0.007)
    bottom = top * rng.uniform(0.45, 0.7)
    flare = np.arctan2(top - bottom, height)
    # Tilting about the tangent (x) by -flare leans the piece's top outward (+y).
    tilt = trimesh.transformations.rotation_matrix(-flare, [1.0, 0.0, 0.0])
    slant = np.hypot(top - bottom, height)

    def piece(half: float) -> trimesh.Trimesh:
        extents = (cover(top + wall, half), wall, slant)
        return trimesh.creation.box(extents=extents, transform=tilt)

    wall_parts = ring(
        (top + bottom) / 2, _BOWL_WALL_SEGMENTS, piece, center=np.array([0.0, 0.0, height / 2])
    )
    return [*wall_parts, z_rod(bottom, 0.0, wall)]


def _bottle(rng: np.random.Generator) -> Parts:
    """Body cylinder, shoulder frustum and neck cylinder, stacked along z."""
    body_r, body_h = rng.uniform(0.022, 0.04), rng.uniform(0.07, 0.12)
    neck_r, neck_h = rng.uniform(0.01, 0.018), rng.uniform(0.025, 0.045)
    shoulder_h = rng.uniform(0.015, 0.03)
    neck_z = body_h + shoulder_h
    return [
        z_rod(body_r, 0.0, body_h),
        frustum(body_r, neck_r, body_h, neck_z),
        z_rod(neck_r, neck_z - 0.002, neck_z + neck_h),
    ]


def _l_shape(rng: np.random.Generator) -> Parts:
    return _bars(rng, lambda a, b, w: ((a / 2, w / 2), (w / 2, b / 2)))


def _t_shape(rng: np.random.Generator) -> Parts:
    return _bars(rng, lambda a, b, w: ((0.0, b - w / 2), (0.0, b / 2)))


def _cross(rng: np.random.Generator) -> Parts:
    return _bars(rng, lambda a, b, w: ((0.0, 0.0), (0.0, 0.0)))


def _hammer(rng: np.random.Generator) -> Parts:
    """Handle cylinder along x, then a head box across its +x end (along y)."""
    handle_r, handle_l = rng.uniform(0.01, 0.018), rng.uniform(0.12, 0.18)
    head = np.array([rng.uniform(0.025, 0.04), rng.uniform(0.07, 0.12), rng.uniform(0.03, 0.045)])
    handle = rod(handle_r, np.zeros(3), np.array([handle_l, 0.0, 0.0]))
    return [handle, box_at(head, np.array([handle_l - head[0] / 2, 0.0, 0.0]))]


def _dumbbell(rng: np.random.Generator) -> Parts:
    """Bar cylinder along x with a sphere at each end."""
    bar_r, bar_l = rng.uniform(0.01, 0.017), rng.uniform(0.08, 0.14)
    end_r = rng.uniform(0.02, 0.032)
    ends = [
        trimesh.creation.icosphere(subdivisions=2, radius=end_r).apply_translation([x, 0, 0])
        for x in (-bar_l / 2, bar_l / 2)
    ]
    return [x_rod(bar_r, bar_l), *ends]


_TRAINING_BUILDERS: dict[str, Builder] = {
    "box": _box,
    "cylinder": _cylinder,
    "capsule": _capsule,
    "cone": _cone,
    "ellipsoid": _ellipsoid,
    "prism": _prism,
    "torus": _torus,
    "mug": _mug,
    "bowl": _bowl,
    "bottle": _bottle,
    "l_shape": _l_shape,
    "t_shape": _t_shape,
    "cross": _cross,
    "hammer": _hammer,
    "dumbbell": _dumbbell,
}

# the training families; the household ones (sim.household) are built alike, kept apart
FAMILIES: tuple[str, ...] = tuple(_TRAINING_BUILDERS)
HOUSEHOLD_FAMILIES: tuple[str, ...] = tuple(household.BUILDERS)
ALL_FAMILIES: tuple[str, ...] = FAMILIES + HOUSEHOLD_FAMILIES
_BUILDERS: dict[str, Builder] = _TRAINING_BUILDERS | household.BUILDERS

_MUG_BODY_PARTS = _MUG_WALL_SEGMENTS + 1  # wall pieces and bottom disc
_REGIONS: dict[str, dict[str, list[int]]] = {
    "mug": {
        "body": list(range(_MUG_BODY_PARTS)),
        "handle": list(range(_MUG_BODY_PARTS, _MUG_BODY_PARTS + _MUG_HANDLE_SEGMENTS)),
    },
    "hammer": {"handle": [0], "head": [1]},
    "bottle": {"body": [0], "shoulder": [1], "neck": [2]},
    "dumbbell": {"handle": [0], "ends": [1, 2]},
} | household.REGIONS


# --------------------------------------------------------------------------- public API


def _check_family(family: str) -> None:
    if family not in _BUILDERS:
        raise ValueError(f"unknown procedural family {family!r}; expected one of {ALL_FAMILIES}")


def _check_key(family: str, index: int) -> None:
    _check_family(family)
    if index < 0:
        raise ValueError(f"procedural index must be >= 0, got {index} for family {family!r}")


def make_procedural(family: str, index: int) -> Parts:
    """Build object ``index`` of ``family`` as convex parts, centred on their joint bounding box.

    The result depends only on ``(family, index)``.
    """
    _check_key(family, index)
    rng = np.random.default_rng([zlib.crc32(family.encode()), index])
    parts = _BUILDERS[family](rng)
    bounds = np.array([part.bounds for part in parts])
    center = (bounds[:, 0].min(axis=0) + bounds[:, 1].max(axis=0)) / 2
    return [part.apply_translation(-center) for part in parts]


def procedural_name(family: str, index: int) -> str:
    """Stable object name, e.g. ``proc/mug_017``."""
    _check_key(family, index)
    return f"proc/{family}_{index:03d}"


def parse_procedural_name(name: str) -> tuple[str, int]:
    """Inverse of :func:`procedural_name`; ValueError for malformed or non-canonical names."""
    match = _NAME_RE.match(name)
    if (
        match is None
        or match.group(1) not in _BUILDERS
        or procedural_name(match.group(1), int(match.group(2))) != name
    ):
        raise ValueError(f"not a procedural object name: {name!r}")
    return match.group(1), int(match.group(2))


def named_region_parts(family: str) -> dict[str, list[int]]:
    """Named regions (e.g. mug ``handle``/``body``) mapped to part indices.

    Empty for families without meaningful regions.
    """
    _check_family(family)
    return {region: list(indices) for region, indices in _REGIONS.get(family, {}).items()}
