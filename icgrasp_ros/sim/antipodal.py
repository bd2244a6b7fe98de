"""Antipodal grasp candidates on a union of convex parts (the dataset's and baseline's sampler).

A surface point and its normal give the first contact; a ray into the object finds the
opposite contact where it leaves the union of parts; the pair must fit the opening and lie in
both friction cones. Approach directions are drawn around the grasp axis, with a depth offset
along the approach, and a cheap point-in-box test rejects candidates whose palm or fingers
would cut through the object before the executor decides.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from icgrasp_ros.geometry import gripper
from icgrasp_ros.sim.objects import GraspObject


@dataclass(frozen=True)
class AntipodalConfig:
    friction: float = 0.5  # friction coefficient of the cone test (below the sim's 1.0)
    axis_jitter_deg: float = 15.0  # the ray into the object deviates this much from -normal
    approaches_per_pair: int = 4  # approach directions drawn around each grasp axis
    depth_range: tuple[float, float] = (-0.005, 0.03)  # TCP offset past the contact midpoint (m)
    min_width: float = 0.003
    width_margin: float = 0.005  # contacts must be this much inside the maximum opening
    open_margin: float = 0.01  # must match the executor's pre-grasp opening margin
    filter_points: int = 1500  # surface points for the collision pre-filter


@dataclass
class Grasps:
    """Grasps in the object frame: 4x4 gripper-base poses, widths (m) and contact points."""

    poses: np.ndarray  # (N, 4, 4)
    widths: np.ndarray  # (N,)
    contacts: np.ndarray  # (N, 2, 3)

    def __len__(self) -> int:
        return len(self.widths)

    def subset(self, idx: np.ndarray) -> "Grasps":
        return Grasps(self.poses[idx], self.widths[idx], self.contacts[idx])


def _padded_planes(obj: GraspObject) -> np.ndarray:
    """All parts' half-spaces padded to one face count, (P, F, 4); padding is always satisfied."""
    f = max(len(p) for p in obj.planes)
    out = np.zeros((len(obj.planes), f, 4))
    out[:, :, 3] = -1.0
    for i, eq in enumerate(obj.planes):
        out[i, : len(eq)] = eq
    return out


def ray_exit(
    obj: GraspObject, origins: np.ndarray, dirs: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Distance along each ray (starting on or in the object) to where it leaves the union of
    parts, and the outward normal there. Intervals of overlapping parts are chained."""
    planes = _padded_planes(obj)  # (P, F, 4)
    n, d = planes[..., :3], planes[..., 3]
    denom = np.einsum("pfk,rk->rpf", n, dirs)  # (R, P, F)
    num = -(np.einsum("pfk,rk->rpf", n, origins) + d)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = num / denom
    t_enter = np.where(denom < 0, t, -np.inf).max(-1)
    exit_t = np.where(denom > 0, t, np.inf)
    t_exit = exit_t.min(-1)
    exit_face = exit_t.argmin(-1)
    # a ray parallel to a face and outside it misses that part entirely
    miss = np.any((np.abs(denom) < 1e-12) & (num < 0), axis=-1) | (t_enter > t_exit)
    t_enter, t_exit = np.where(miss, np.inf, t_enter), np.where(miss, -np.inf, t_exit)
    cur = np.zeros(len(dirs))
    part = np.full(len(dirs), -1)
    for _ in range(planes.shape[0]):
        reach = (t_enter <= cur[:, None] + 1e-6) & (t_exit > cur[:, None] + 1e-9)
        cand = np.where(reach, t_exit, -np.inf)
        best = cand.argmax(1)
        grow = cand[np.arange(len(cur)), best] > cur
        if not grow.any():
            break
        cur[grow] = cand[np.arange(len(cur)), best][grow]
        part[grow] = best[grow]
    rows = np.arange(len(dirs))
    normal = n[part, exit_face[rows, part]]
    normal[part < 0] = np.nan
    return np.where(part >= 0, cur, np.nan), normal


def _perpendicular_basis(axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    helper = np.where(np.abs(axis[:, :1]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]])
    u = np.cross(axis, helper)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    return u, np.cross(axis, u)


def _jitter(dirs: np.ndarray, max_deg: float, rng: np.random.Generator) -> np.ndarray:
    """Directions tilted by up to ``max_deg`` (uniform over the spherical cap)."""
    u, v = _perpendicular_basis(dirs)
    cos_t = rng.uniform(np.cos(np.radians(max_deg)), 1.0, len(dirs))
    sin_t = np.sqrt(1 - cos_t**2)
    phi = rng.uniform(0, 2 * np.pi, len(dirs))
    return cos_t[:, None] * dirs + sin_t[:, None] * (
        np.cos(phi)[:, None] * u + np.sin(phi)[:, None] * v
    )


def grasp_frames(
    c1: np.ndarray, c2: np.ndarray, angle: np.ndarray, depth: np.ndarray
) -> np.ndarray:
    """Gripper-base poses (N, 4, 4) closing along c1→c2 (x axis), approach (z) at ``angle``
    around that axis, TCP ``depth`` past the contact midpoint along the approach."""
    x = c2 - c1
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    u, v = _perpendicular_basis(x)
    z = np.cos(angle)[:, None] * u + np.sin(angle)[:, None] * v
    y = np.cross(z, x)
    T = np.tile(np.eye(4), (len(x), 1, 1))
    T[:, :3, 0], T[:, :3, 1], T[:, :3, 2] = x, y, z
    T[:, :3, 3] = 0.5 * (c1 + c2) + (depth - gripper.TCP_Z)[:, None] * z
    return T


def collision_free(
    obj_points: np.ndarray, poses: np.ndarray, widths: np.ndarray, open_margin: float
) -> np.ndarray:
    """Pre-filter: no object point inside the palm or the opened fingers (points in gripper
    frame)."""
    keep = np.ones(len(poses), dtype=bool)
    for i, (T, w) in enumerate(zip(poses, widths)):
        local = (obj_points - T[:3, 3]) @ T[:3, :3]
        keep[i] = not gripper.points_in_gripper(
            local, min(w + open_margin, gripper.MAX_WIDTH)
        ).any()
    return keep


def sample_antipodal(
    obj: GraspObject,
    num_pairs: int,
    rng: np.random.Generator,
    config: AntipodalConfig | None = None,
) -> Grasps:
    """Antipodal candidates in the object frame from ``num_pairs`` contact pairs, each with
    ``approaches_per_pair`` approach directions, after the collision pre-filter."""
    cfg = config or AntipodalConfig()
    p1, n1 = obj.sample_surface(num_pairs, rng)
    dirs = _jitter(-n1, cfg.axis_jitter_deg, rng)
    t, n2 = ray_exit(obj, p1, dirs)
    cos_cone = np.cos(np.arctan(cfg.friction))
    ok = (
        np.isfinite(t)
        & (t > cfg.min_width)
        & (t < gripper.MAX_WIDTH - cfg.width_margin)
        & (np.einsum("ij,ij->i", dirs, -n1) > cos_cone)
        & (np.einsum("ij,ij->i", dirs, np.nan_to_num(n2)) > cos_cone)
    )
    p1, dirs, t = p1[ok], dirs[ok], t[ok]
    p2 = p1 + t[:, None] * dirs
    k = cfg.approaches_per_pair
    c1, c2, widths = np.repeat(p1, k, 0), np.repeat(p2, k, 0), np.repeat(t, k)
    angle = rng.uniform(0, 2 * np.pi, len(widths))
    depth = rng.uniform(*cfg.depth_range, len(widths))
    poses = grasp_frames(c1, c2, angle, depth)
    surface, _ = obj.sample_surface(cfg.filter_points, rng)
    keep = collision_free(surface, poses, widths, cfg.open_margin)
    return Grasps(poses[keep], widths[keep], np.stack([c1, c2], axis=1)[keep])
