"""Convex, watertight building blocks of the procedural objects (``trimesh.Trimesh``, metres).

MuJoCo collides against the convex hull of each geom, so every object is a list of these parts;
concave shapes (rings, handles) are unions of them placed with ``ring``.
"""

from __future__ import annotations

from typing import Callable

import numpy as np
import trimesh

Parts = list[trimesh.Trimesh]
SECTIONS = 24  # circle resolution of cylinders, cones and frusta
# Builds one ring piece, given the half angle of the arc it covers.
Segment = Callable[[float], trimesh.Trimesh]


def transformed(
    mesh: trimesh.Trimesh, rotation: np.ndarray, translation: np.ndarray
) -> trimesh.Trimesh:
    """Apply a rigid transform to ``mesh`` in place and return it."""
    matrix = np.eye(4)
    matrix[:3, :3] = rotation
    matrix[:3, 3] = translation
    return mesh.apply_transform(matrix)


def rod(radius: float, start: np.ndarray, end: np.ndarray) -> trimesh.Trimesh:
    """Cylinder of ``radius`` whose axis runs from ``start`` to ``end``."""
    segment = np.array([start, end], dtype=float)
    return trimesh.creation.cylinder(radius=radius, segment=segment, sections=SECTIONS)


def box_at(extents: np.ndarray, center: np.ndarray) -> trimesh.Trimesh:
    """Axis-aligned box of ``extents`` centred at ``center``."""
    translation = trimesh.transformations.translation_matrix(center)
    return trimesh.creation.box(extents=extents, transform=translation)


def x_rod(radius: float, length: float) -> trimesh.Trimesh:
    """Cylinder centred at the origin along x."""
    return rod(radius, np.array([-length / 2, 0.0, 0.0]), np.array([length / 2, 0.0, 0.0]))


def z_rod(radius: float, z0: float, z1: float) -> trimesh.Trimesh:
    """Cylinder along z between heights ``z0`` and ``z1``."""
    return rod(radius, np.array([0.0, 0.0, z0]), np.array([0.0, 0.0, z1]))


def frustum(r0: float, r1: float, z0: float, z1: float) -> trimesh.Trimesh:
    """Truncated cone along z: radius ``r0`` at ``z0``, ``r1`` at ``z1``."""
    angles = np.linspace(0.0, 2 * np.pi, SECTIONS, endpoint=False)
    circle = np.column_stack([np.cos(angles), np.sin(angles)])
    points = np.vstack(
        [
            np.column_stack([r0 * circle, np.full(SECTIONS, z0)]),
            np.column_stack([r1 * circle, np.full(SECTIONS, z1)]),
        ]
    )
    return trimesh.Trimesh(vertices=points).convex_hull


def cover(outer_radius: float, half_angle: float) -> float:
    """Tangential length that closes the gaps of a ring piece out to ``outer_radius``."""
    return 2.0 * outer_radius * np.tan(half_angle)


def ring(
    radius: float,
    count: int,
    segment: Segment,
    *,
    start: float = 0.0,
    stop: float = 2 * np.pi,
    frame: np.ndarray = np.eye(3),
    center: np.ndarray = np.zeros(3),
) -> Parts:
    """Place ``count`` pieces evenly along a circular arc of ``radius``.

    ``segment(half_angle)`` builds one piece in a local frame whose x axis is the
    arc tangent, y the outward radial direction and z the ring normal. The columns
    of ``frame`` are the two in-plane axes and the normal of the ring plane.
    """
    step = (stop - start) / count
    parts = []
    for k in range(count):
        theta = start + (k + 0.5) * step
        radial = np.array([np.cos(theta), np.sin(theta), 0.0])
        tangent = np.array([-np.sin(theta), np.cos(theta), 0.0])
        local = np.column_stack([tangent, radial, [0.0, 0.0, 1.0]])
        position = center + frame @ (radius * radial)
        parts.append(transformed(segment(step / 2), frame @ local, position))
    return parts
