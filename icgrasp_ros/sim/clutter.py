"""Cluttered tables: a target object with neighbours standing around it at chosen gaps.

Each neighbour is settled on the table on its own (``executor.settle_on_table``) and then slid
towards the target, along its own direction, until the smallest distance between the two
objects' surfaces is the drawn gap (bisection on the offset). A neighbour that would come
closer than the smallest gap to one placed before it is tried along another direction. The
result is an ``executor.Scene`` whose ``neighbours`` the executor and the camera both see.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from icgrasp_ros.geometry import random_rotations
from icgrasp_ros.sim.executor import Scene, settle_on_table
from icgrasp_ros.sim.objects import GraspObject

SURFACE_SAMPLES = 3000  # points per object the gaps are measured on (a few mm apart)
BISECTIONS = 20  # halvings of the offset interval: well under a millimetre
DIRECTION_TRIES = 8  # directions tried per neighbour before it is left out


@dataclass(frozen=True)
class ClutterSettings:
    """How many neighbours a scene has and how far apart (m) they stand from the target."""

    neighbours: tuple[int, int] = (2, 4)  # inclusive
    gap: tuple[float, float] = (0.01, 0.05)

    def __post_init__(self) -> None:
        """Raises ValueError for a negative count, an empty range or a gap not above 0."""
        lo, hi = self.neighbours
        if lo < 0 or hi < lo or self.gap[0] <= 0 or self.gap[1] < self.gap[0]:
            raise ValueError(
                f"clutter needs 0 <= neighbours lo <= hi and 0 < gap lo <= hi: {self}"
            )


@dataclass(frozen=True)
class Placed:
    """A neighbour as placed: the object, its 4x4 pose in the world, the gap to the target."""

    obj: GraspObject
    pose: np.ndarray
    gap: float


def _surface(obj: GraspObject, pose: np.ndarray, seed: int) -> np.ndarray:
    pts, _ = obj.sample_surface(SURFACE_SAMPLES, np.random.default_rng(seed))
    return pts @ pose[:3, :3].T + pose[:3, 3]


def _gap(a: cKDTree, b: np.ndarray) -> float:
    return float(a.query(b, k=1)[0].min())


def _slide(target: cKDTree, surface: np.ndarray, direction: np.ndarray, gap: float) -> float:
    """The offset along ``direction`` (unit, horizontal) at which ``surface`` (centred on the
    target's position) is ``gap`` from the target: bisection between touching and far."""
    near, far = 0.0, 1.0
    for _ in range(BISECTIONS):
        mid = 0.5 * (near + far)
        if _gap(target, surface + mid * direction) < gap:
            near = mid
        else:
            far = mid
    return far


def place_neighbours(
    target: GraspObject,
    target_pose: np.ndarray,
    candidates: list[GraspObject],
    settings: ClutterSettings,
    rng: np.random.Generator,
) -> list[Placed]:
    """Neighbours drawn from ``candidates`` around ``target`` (at ``target_pose`` on the table),
    each at a gap drawn from ``settings.gap`` to the target and no closer than the smallest gap
    to another neighbour; fewer than drawn where no direction leaves room."""
    count = int(rng.integers(settings.neighbours[0], settings.neighbours[1] + 1))
    tree = cKDTree(_surface(target, target_pose, 0))
    placed: list[Placed] = []
    placed_surfaces: list[cKDTree] = []
    start = rng.uniform(0, 2 * np.pi)
    for k in range(count):
        obj = candidates[int(rng.integers(len(candidates)))]
        pose = settle_on_table(obj, random_rotations(1, rng)[0])
        pose[:2, 3] = target_pose[:2, 3]
        surface = _surface(obj, pose, k + 1)
        gap = float(rng.uniform(*settings.gap))
        for attempt in range(DIRECTION_TRIES):
            angle = start + 2 * np.pi * (k + attempt / DIRECTION_TRIES) / max(count, 1)
            direction = np.array([np.cos(angle), np.sin(angle), 0.0])
            offset = _slide(tree, surface, direction, gap)
            moved = surface + offset * direction
            if all(_gap(other, moved) >= settings.gap[0] for other in placed_surfaces):
                pose[:3, 3] += offset * direction
                placed.append(Placed(obj, pose, gap))
                placed_surfaces.append(cKDTree(moved))
                break
    return placed


def cluttered(scene: Scene, placed: list[Placed]) -> Scene:
    """``scene`` with ``placed`` standing around its object."""
    return Scene(scene.obj, scene.pose, scene.table, tuple((p.obj, p.pose) for p in placed))
