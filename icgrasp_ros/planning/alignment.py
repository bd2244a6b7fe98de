"""Rigid alignment of point clouds: candidate scoring on a distance field, trimmed ICP.

The building blocks of ``registration``: the 24 proper signed axis permutations, principal
frames, batched Kabsch, a voxel distance field of the target and exact nearest-neighbour pairs.
Shapes: clouds (N, 3) in metres, candidate motions batched as R (E, K, 3, 3), t (E, K, 3).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import Callable

import numpy as np
import torch
from scipy.ndimage import distance_transform_edt
from scipy.spatial import cKDTree

from icgrasp_ros.geometry.point_cloud import downsample


@dataclass(frozen=True)
class RegistrationSettings:
    """Tuning of ``register`` (lengths in metres, angles in radians but ``symmetry_turn``, in
    degrees)."""

    voxel: float = 0.004  # m, the target's distance field
    margin: float = 0.03  # m of field around the target's bounding box
    # seeded random rotations (principal frames) besides the 24 axis matches
    random_candidates: int = 3000
    coarse_points: int = 16  # source points of the first, cheap score
    coarse_focus_points: int = 8  # focus points of the first score
    coarse_keep: int = 256  # candidates the first score keeps
    # source points the kept candidates are scored with (plus the focus points)
    score_points: int = 64
    focus_points: int = 32  # source points nearest the focus, never trimmed, scored on top
    refine_keep: int = 12  # best candidates refined by ICP
    decide_candidates: int = 4  # distinct refined candidates decided between
    decide_points: int = 256  # points per direction they are scored with
    distinct_angle: float = float(np.radians(3.0))  # rad: refined candidates closer than this
    distinct_shift: float = 0.003  # m: and this are one
    icp_points: int = 128  # source points paired by ICP
    icp_field_iterations: int = 4  # ICP iterations with pairs from the distance field
    icp_exact_iterations: int = 4  # then with exact pairs
    # target points the exact pairs are searched among (a seeded subset)
    exact_points: int = 2048
    # share of nearest-neighbour pairs kept per ICP step (partial overlap)
    trim: float = 0.9
    cap: float = 0.02  # m, the most one source point adds to a candidate's score
    symmetry_turn: int = 30  # degrees between the turns about each principal axis
    # alternatives whose focus fit is within this factor of the best's qualify
    symmetry_slack: float = 1.5
    focus_tolerance: float = 0.001  # m added to that bound (sensor noise)
    # m: the most a point the other view could not have seen adds to a score
    hidden_cap: float = 0.002

    @property
    def symmetry_turns(self) -> np.ndarray:
        """(n,) rad: the turns about each principal axis that ``registration._twins`` tries."""
        return np.radians(np.arange(self.symmetry_turn, 360, self.symmetry_turn))


SETTINGS = RegistrationSettings()
S = SETTINGS  # short name inside the registration modules


def _proper_signed_permutations() -> torch.Tensor:
    mats = []
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1.0, -1.0), repeat=3):
            P = np.zeros((3, 3))
            P[range(3), perm] = signs
            if np.linalg.det(P) > 0:
                mats.append(P)
    return torch.tensor(np.stack(mats), dtype=torch.float32)  # (24, 3, 3)


CANDIDATES = _proper_signed_permutations()


def principal_axes(x: torch.Tensor) -> torch.Tensor:
    """Principal axes of centred points as a rotation's columns (largest spread first), each
    signed toward the points' skew, the last one fixing the handedness: a frame that moves
    with the points, so candidates expressed in it (and the registration) are equivariant."""
    _, vecs = torch.linalg.eigh(x.T @ x)
    vecs = vecs.flip(-1)
    skew = ((x @ vecs) ** 3).sum(0)
    vecs = vecs * torch.where(skew < 0, -1.0, 1.0)
    vecs[:, 2] = torch.linalg.cross(vecs[:, 0], vecs[:, 1])
    return vecs


def kabsch(
    src: torch.Tensor, dst: torch.Tensor, keep: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Batched least-squares rotation and shift with R src + t ≈ dst over the kept pairs
    (src, dst (..., N, 3), keep (..., N))."""
    w = keep.to(src.dtype)[..., None]
    n = w.sum(-2, keepdim=True)
    cs, cd = (src * w).sum(-2, keepdim=True) / n, (dst * w).sum(-2, keepdim=True) / n
    H = ((src - cs) * w).transpose(-1, -2) @ (dst - cd)
    U, _, Vt = torch.linalg.svd(H)
    d = torch.sign(torch.linalg.det(Vt.transpose(-1, -2) @ U.transpose(-1, -2)))
    D = torch.diag_embed(torch.stack([torch.ones_like(d), torch.ones_like(d), d], -1))
    R = Vt.transpose(-1, -2) @ D @ U.transpose(-1, -2)
    return R, cd.squeeze(-2) - (R @ cs.transpose(-1, -2)).squeeze(-1)


def seeded_subset(points: np.ndarray, size: int, rng: np.random.Generator) -> torch.Tensor:
    """A seeded random subset of at most ``size`` points (by index: rigid motions commute with
    it)."""
    return torch.as_tensor(downsample(points, size, rng), dtype=torch.float32)


class DistanceField:
    """Distance (m) from any point to the nearest target point, and that point, on a voxel grid
    around the target (its margin bounds what a point outside can score): thousands of
    candidate motions are scored, and ICP finds its pairs, with one lookup per point."""

    def __init__(self, points: np.ndarray):
        self.lo = torch.as_tensor(points.min(0) - S.margin, dtype=torch.float32)
        shape = np.ceil((points.max(0) + S.margin - self.lo.numpy()) / S.voxel).astype(int) + 1
        voxels = np.ravel_multi_index(
            tuple(np.round((points - self.lo.numpy()) / S.voxel).astype(int).T), shape
        )
        occupied = np.zeros(shape, dtype=bool)
        occupied.flat[voxels] = True
        dist, nearest = distance_transform_edt(~occupied, return_indices=True)
        owner = np.zeros(occupied.size, dtype=np.int64)
        owner[voxels] = np.arange(len(points))  # one target point per occupied voxel
        # voxel indices in floats (exact below 2**24 in float32), one matmul to the flat index:
        # much cheaper than integer clamps and sums over every candidate's points
        index_type = torch.float32 if occupied.size < 2**24 else torch.float64
        self.top = torch.as_tensor(shape - 1, dtype=index_type)
        self.strides = torch.as_tensor([shape[1] * shape[2], shape[2], 1], dtype=index_type)
        self.field = torch.as_tensor(dist * S.voxel, dtype=torch.float32).reshape(-1)
        self.nearest = torch.as_tensor(
            owner[np.ravel_multi_index(tuple(nearest.reshape(3, -1)), shape)]
        )
        self.points = torch.as_tensor(points, dtype=torch.float32)

    def _voxel(self, pts: torch.Tensor) -> torch.Tensor:
        """Flat index of the voxel nearest each point (..., 3), clamped to the grid."""
        i = (
            ((pts - self.lo) / S.voxel)
            .round_()
            .to(self.top.dtype)
            .clamp_(min=torch.zeros_like(self.top), max=self.top)
        )
        return (i @ self.strides).long()

    def __call__(self, pts: torch.Tensor) -> torch.Tensor:
        """(..., 3) -> (...), at the nearest voxel."""
        return self.field[self._voxel(pts)]

    def pairs(self, pts: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Distance (...) and the nearest target point (..., 3) of each point (K, N, 3), to the
        voxel (a point outside the grid gets its border voxel's: at least S.margin, so trimmed
        first)."""
        v = self._voxel(pts)
        return self.field[v], self.points[self.nearest[v]]


def move_points(pts: torch.Tensor, R: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    """Points (..., N, 3) moved by each motion (R (..., 3, 3), t (..., 3)), broadcast."""
    return pts @ R.transpose(-1, -2) + t[..., None, :]


def field_score(
    field: DistanceField, src: torch.Tensor, local: torch.Tensor, R: torch.Tensor, t: torch.Tensor
) -> torch.Tensor:
    """Mean distance of the moved source (E, N, 3) to the target, each capped (parts one view
    shows and the other does not), plus the uncapped mean of the focus points (E, L, 3), for
    every entry's candidates (R (E, K, 3, 3), t (E, K, 3)): (E, K)."""
    d = field(move_points(src[:, None], R, t)).clamp(max=S.cap).mean(-1)
    return d + (field(move_points(local[:, None], R, t)).mean(-1) if local.shape[1] else 0.0)


Pairs = Callable[[torch.Tensor], tuple[torch.Tensor, torch.Tensor]]


def exact_pairs(target: torch.Tensor) -> Pairs:
    """As ``DistanceField.pairs``, exact: a k-d tree over ``target`` (M, 3), built once per
    target (brute force over all pairs would dominate a registration). One thread: scipy's
    ``workers`` start their threads per query, which costs more than it saves here."""
    tree = cKDTree(target.numpy())

    def pairs(pts: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        d, i = tree.query(pts.reshape(-1, 3).numpy())
        i = torch.as_tensor(i).reshape(pts.shape[:-1])
        return torch.as_tensor(d, dtype=torch.float32).reshape(pts.shape[:-1]), target[i]

    return pairs


def take_candidates(
    R: torch.Tensor, t: torch.Tensor, index: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Each entry's candidates (R (E, K, 3, 3), t (E, K, 3)) at ``index`` (E, J)."""
    return (
        torch.take_along_dim(R, index[..., None, None], dim=1),
        torch.take_along_dim(t, index[..., None], dim=1),
    )


def icp(
    pairs: Pairs,
    src: torch.Tensor,
    R: torch.Tensor,
    t: torch.Tensor,
    iterations: int,
    local: torch.Tensor,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Trimmed point-to-point ICP of every entry's candidates (R (E, K, 3, 3), t (E, K, 3)) at
    once, each entry's ``src`` (E, N, 3) paired with the nearest target points from ``pairs``,
    its ``local`` points (E, L, 3) always kept (trimming would drop exactly a misplaced handle)."""
    pts = torch.cat([src, local], 1)[:, None].expand(-1, R.shape[1], -1, -1)  # (E, K, N + L, 3)
    n, kept = src.shape[1], int(S.trim * src.shape[1])
    for _ in range(iterations):
        d, nearest = pairs(move_points(pts, R, t))
        keep = d <= d[..., :n].kthvalue(kept, dim=-1, keepdim=True).values
        keep[..., n:] = True
        R, t = kabsch(pts, nearest, keep)
    return R, t


def distinct_candidates(
    R: torch.Tensor, t: torch.Tensor, order: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """The first S.decide_candidates candidates in ``order`` that differ from every earlier kept
    one by more than S.distinct_angle / S.distinct_shift in rotation or shift (ICP brings many
    candidates to the same motion)."""
    R, t = R[order], t[order]
    cos = (((R[:, None] * R[None]).sum((-1, -2)) - 1) / 2).clamp(-1, 1)
    same = (
        (torch.arccos(cos) < S.distinct_angle) & (torch.cdist(t, t) < S.distinct_shift)
    ).numpy()
    keep: list[int] = []
    for i in range(len(R)):
        if not same[i, keep].any():
            keep.append(i)
        if len(keep) == S.decide_candidates:
            break
    return R[keep], t[keep]
