"""Context transfer: a context grasp carried into the current scene by registering its cloud.

Our addition to the paper (README, "How it works", context transfer). A context entry is a
grasp that held on the same object seen in another pose, so the rigid motion that maps the
entry's cloud onto the current cloud maps its grasp onto the current object, at the same place.
The planner starts the flow late on the paths to those transferred grasps
(``GraspPolicy.plan(start=...)``): the learned flow (with the context encoder) finishes them on
the current cloud, so they stay in the region the context implies and fit what is seen now.

Registration (``register``): both clouds in their principal frames (which move with the
clouds, so the result is equivariant), the 24 proper signed axis matches and RANDOM_CANDIDATES
seeded rotations scored at once on a distance field of the target (first with a few points,
then the best COARSE[2] with more), the best REFINE_KEEP refined by trimmed point-to-point ICP
(its first pairs looked up in the same field, the last ones exact); of those, the best DECIDE[0]
distinct ones are decided between by an exact two-way distance (``_decide``); on a support,
with its normal given, a point that the other cloud's single view could not have seen (behind
what it saw, ``visibility``) counts as matched: two views of a mug from opposite sides share
little surface, and without this the fit laid one side on the other.
Points near a focus (the grasp's fingertip centre) are never trimmed and count on top, so the
part the grasp held must land on the same shape. Symmetric objects stay ambiguous, as for any
shape matching; with several entries, the transferred grasps vote (``transfer_grasps``).
A plan's entries go through every stage together (``register_entries``, ``_register_batch``);
each draws its own seeded subsets (``_Source``), so it lands as it would registered alone.
"""

from __future__ import annotations

import itertools
from functools import partial
from dataclasses import dataclass
from typing import Callable

import numpy as np
import torch
from scipy.ndimage import distance_transform_edt
from scipy.spatial import cKDTree

from icgrasp_ros import gripper
from icgrasp_ros.geometry import random_rotations
from icgrasp_ros.point_cloud import downsample, validate_cloud
from icgrasp_ros.visibility import DepthMap, view_direction

VOXEL = 0.004           # m, the target's distance field
MARGIN = 0.03           # m of field around the target's bounding box
RANDOM_CANDIDATES = 3000  # seeded random rotations (in the principal frames) besides the 24 axis matches
COARSE = (16, 8, 256)   # source points, focus points and candidates kept by the first, cheap score
SCORE_POINTS = 64       # source points the kept candidates are scored with (plus the focus points)
FOCUS_POINTS = 32       # source points nearest the focus, never trimmed, scored on top
REFINE_KEEP = 12        # best candidates refined by ICP
DECIDE = (4, 256)       # distinct refined candidates decided between, and points per direction they are scored with
DISTINCT = (np.radians(3.0), 0.003)  # rad, m: refined candidates closer than both are one
ICP = (128, 4, 4)       # source points, iterations with pairs from the distance field, then with exact pairs
EXACT_POINTS = 2048     # target points the exact pairs are searched among (a seeded subset of larger clouds)
TRIM = 0.9              # share of nearest-neighbour pairs kept per ICP step (partial overlap)
CAP = 0.02              # m, the most one source point adds to a candidate's score
TRANSFER_T = 0.99     # flow time the transferred grasps start at (README: 0.5-1.0 measured; 0.99 chosen on the seed-1 tasks)
MAX_ENTRIES = 8       # entries transferred per plan (the newest; each costs one registration)
RESIDUAL_SLACK = 2.0  # entries whose residual is within this factor of the best one are kept
SYMMETRY_TURNS = np.radians(np.arange(30, 360, 30))   # about each principal axis (``_twins``)
SYMMETRY_SLACK = 1.5  # alternatives whose focus fit is within this factor of the best's may replace it (feasible_choice)
FOCUS_TOLERANCE = 0.001  # m added to that bound (sensor noise)
HIDDEN = 0.002        # m: the most a point its other view could not have seen adds to a score (``_unseen_capped``)
VOTE_RADIUS = 0.04    # m: of 3+ transferred grasps, those with the most others this close are kept


Feasible = Callable[[np.ndarray, np.ndarray], np.ndarray]   # (poses (N, 4, 4), widths (N,)) -> (N,) mask
Keeps = Callable[[np.ndarray], bool]                        # a motion (4, 4) -> whether it keeps an entry's grasp feasible


def _proper_signed_permutations() -> torch.Tensor:
    mats = []
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1.0, -1.0), repeat=3):
            P = np.zeros((3, 3))
            P[range(3), perm] = signs
            if np.linalg.det(P) > 0:
                mats.append(P)
    return torch.tensor(np.stack(mats), dtype=torch.float32)    # (24, 3, 3)


CANDIDATES = _proper_signed_permutations()


@dataclass
class Registration:
    T: np.ndarray       # (4, 4): T applied to the source cloud lands it on the target
    residual: float     # the alignment's two-way score (m, ``_decide``)
    focus: float = 0.0  # mean distance (m) of the points about the grasp to the target (``_decide``)
    alternatives: tuple["Registration", ...] = ()   # the other candidates decided between (on a support also the
                                                    # unmoved motion, as it is and refined, and where needed the
                                                    # twins), by residual


def _principal_axes(x: torch.Tensor) -> torch.Tensor:
    """Principal axes of centred points as a rotation's columns (largest spread first), each
    signed toward the points' skew, the last one fixing the handedness: a frame that moves
    with the points, so candidates expressed in it (and the registration) are equivariant."""
    _, vecs = torch.linalg.eigh(x.T @ x)
    vecs = vecs.flip(-1)
    skew = ((x @ vecs) ** 3).sum(0)
    vecs = vecs * torch.where(skew < 0, -1.0, 1.0)
    vecs[:, 2] = torch.linalg.cross(vecs[:, 0], vecs[:, 1])
    return vecs


def _kabsch(src: torch.Tensor, dst: torch.Tensor, keep: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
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


def _subset(points: np.ndarray, size: int, rng: np.random.Generator) -> torch.Tensor:
    """A seeded random subset of at most ``size`` points (by index: rigid motions commute with it)."""
    return torch.as_tensor(downsample(points, size, rng), dtype=torch.float32)


class DistanceField:
    """Distance (m) from any point to the nearest target point, and that point, on a voxel grid
    around the target (its margin bounds what a point outside can score): thousands of
    candidate motions are scored, and ICP finds its pairs, with one lookup per point."""

    def __init__(self, points: np.ndarray):
        self.lo = torch.as_tensor(points.min(0) - MARGIN, dtype=torch.float32)
        shape = np.ceil((points.max(0) + MARGIN - self.lo.numpy()) / VOXEL).astype(int) + 1
        voxels = np.ravel_multi_index(tuple(np.round((points - self.lo.numpy()) / VOXEL).astype(int).T), shape)
        occupied = np.zeros(shape, dtype=bool)
        occupied.flat[voxels] = True
        dist, nearest = distance_transform_edt(~occupied, return_indices=True)
        owner = np.zeros(occupied.size, dtype=np.int64)
        owner[voxels] = np.arange(len(points))          # one target point per occupied voxel
        # voxel indices in floats (exact below 2**24 in float32), one matmul to the flat index:
        # five times faster than integer clamps and sums on the first score's 24 points x 3024 candidates
        index_type = torch.float32 if occupied.size < 2 ** 24 else torch.float64
        self.top = torch.as_tensor(shape - 1, dtype=index_type)
        self.strides = torch.as_tensor([shape[1] * shape[2], shape[2], 1], dtype=index_type)
        self.field = torch.as_tensor(dist * VOXEL, dtype=torch.float32).reshape(-1)
        self.nearest = torch.as_tensor(owner[np.ravel_multi_index(tuple(nearest.reshape(3, -1)), shape)])
        self.points = torch.as_tensor(points, dtype=torch.float32)

    def _voxel(self, pts: torch.Tensor) -> torch.Tensor:
        """Flat index of the voxel nearest each point (..., 3), clamped to the grid."""
        i = ((pts - self.lo) / VOXEL).round_().to(self.top.dtype).clamp_(min=torch.zeros_like(self.top), max=self.top)
        return (i @ self.strides).long()

    def __call__(self, pts: torch.Tensor) -> torch.Tensor:
        """(..., 3) -> (...), at the nearest voxel."""
        return self.field[self._voxel(pts)]

    def pairs(self, pts: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Distance (...) and the nearest target point (..., 3) of each point (K, N, 3), to the voxel
        (a point outside the grid gets its border voxel's: at least MARGIN, so trimmed first)."""
        v = self._voxel(pts)
        return self.field[v], self.points[self.nearest[v]]


def _moved(pts: torch.Tensor, R: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    """Points (..., N, 3) moved by each motion (R (..., 3, 3), t (..., 3)), broadcast."""
    return pts @ R.transpose(-1, -2) + t[..., None, :]


def _score(field: DistanceField, src: torch.Tensor, local: torch.Tensor, R: torch.Tensor, t: torch.Tensor
           ) -> torch.Tensor:
    """Mean distance of the moved source (E, N, 3) to the target, each capped (parts one view
    shows and the other does not), plus the uncapped mean of the focus points (E, L, 3), for
    every entry's candidates (R (E, K, 3, 3), t (E, K, 3)): (E, K)."""
    d = field(_moved(src[:, None], R, t)).clamp(max=CAP).mean(-1)
    return d + (field(_moved(local[:, None], R, t)).mean(-1) if local.shape[1] else 0.0)


Pairs = Callable[[torch.Tensor], tuple[torch.Tensor, torch.Tensor]]


def _exact_pairs(target: torch.Tensor) -> Pairs:
    """As ``DistanceField.pairs``, exact: a k-d tree over ``target`` (M, 3), built once per
    target (brute force over all pairs took most of a registration). One thread: scipy's
    ``workers=2`` made the batched transfer 1.4x slower here (threads started per query)."""
    tree = cKDTree(target.numpy())

    def pairs(pts: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        d, i = tree.query(pts.reshape(-1, 3).numpy())
        i = torch.as_tensor(i).reshape(pts.shape[:-1])
        return torch.as_tensor(d, dtype=torch.float32).reshape(pts.shape[:-1]), target[i]
    return pairs


def _take(R: torch.Tensor, t: torch.Tensor, index: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Each entry's candidates (R (E, K, 3, 3), t (E, K, 3)) at ``index`` (E, J)."""
    return (torch.take_along_dim(R, index[..., None, None], dim=1),
            torch.take_along_dim(t, index[..., None], dim=1))


def _icp(pairs: Pairs, src: torch.Tensor, R: torch.Tensor, t: torch.Tensor, iterations: int,
         local: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Trimmed point-to-point ICP of every entry's candidates (R (E, K, 3, 3), t (E, K, 3)) at
    once, each entry's ``src`` (E, N, 3) paired with the nearest target points from ``pairs``,
    its ``local`` points (E, L, 3) always kept (trimming would drop exactly a misplaced handle)."""
    pts = torch.cat([src, local], 1)[:, None].expand(-1, R.shape[1], -1, -1)   # (E, K, N + L, 3)
    n, kept = src.shape[1], int(TRIM * src.shape[1])
    for _ in range(iterations):
        d, nearest = pairs(_moved(pts, R, t))
        keep = d <= d[..., :n].kthvalue(kept, dim=-1, keepdim=True).values
        keep[..., n:] = True
        R, t = _kabsch(pts, nearest, keep)
    return R, t


def _distinct(R: torch.Tensor, t: torch.Tensor, order: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The first DECIDE[0] candidates in ``order`` that differ from every earlier kept one by
    more than DISTINCT in rotation or shift (ICP brings many candidates to the same motion)."""
    R, t = R[order], t[order]
    cos = (((R[:, None] * R[None]).sum((-1, -2)) - 1) / 2).clamp(-1, 1)
    same = ((torch.arccos(cos) < DISTINCT[0]) & (torch.cdist(t, t) < DISTINCT[1])).numpy()
    keep: list[int] = []
    for i in range(len(R)):
        if not same[i, keep].any():
            keep.append(i)
        if len(keep) == DECIDE[0]:
            break
    return R[keep], t[keep]


@dataclass
class _Source:
    """A cloud prepared to be registered: its principal frame and seeded subsets, all drawn here
    in one order, so a source registers the same alone or batched with others."""

    centroid: np.ndarray
    axes: np.ndarray            # principal axes as columns
    points: np.ndarray          # the cloud in its principal frame
    score: torch.Tensor         # SCORE_POINTS of them, the candidates are scored with
    local: torch.Tensor         # FOCUS_POINTS nearest the focus (none without a focus)
    rotations: torch.Tensor     # the candidate rotations (principal frames)
    icp: torch.Tensor           # ICP[0] points paired by ICP
    decide: torch.Tensor        # DECIDE[1] points the distinct candidates are decided with
    focus: torch.Tensor         # (3,) the focus in the principal frame (the centroid without one)
    view: DepthMap | None       # what its camera saw (principal frame); None unless on a support and one view

    def shapes(self) -> tuple[int, ...]:
        return len(self.score), len(self.local), len(self.icp), len(self.decide)


def _decide(target: _Target, sources: list[_Source], R: list[torch.Tensor], t: list[torch.Tensor]
            ) -> tuple[list[torch.Tensor], list[torch.Tensor]]:
    """Exact two-way score of each source's candidates (R[e] (K_e, 3, 3), t[e] (K_e, 3)): the
    capped mean distance of the moved source points to the target and of the target's points to
    the source, plus the focus points' mean. The voxel score is a few tenths of a millimetre apart
    between a near-symmetric shape's sides and quantised at 4 mm, and a side that covers the
    target one way can leave part of it bare the other way (on 80 + 80 seed-0 entries,
    registrations > 1 cm off: 0.26 -> 0.23 ID, 0.20 -> 0.10 OOD). Where a cloud's ``view`` is
    known, every distance of a point that view could not have seen, the focus points' too, is
    capped at HIDDEN (``_unseen_capped``): a handle hidden behind the body is no evidence
    against the motion that puts it there. Returns the scores and, apart, the focus points'
    mean distance (zeros without a focus)."""
    owner = torch.cat([torch.full((len(r),), e) for e, r in enumerate(R)])
    Rs, ts = torch.cat(R), torch.cat(t)
    n = sources[0].decide.shape[0]
    pts = torch.stack([torch.cat([s.decide, s.local]) for s in sources])[owner]       # (M, n + L, 3)
    moved = _moved(pts, Rs, ts)
    d_all = _unseen_capped(target.view, moved, target.exact(moved)[0])
    focus = d_all[:, n:].mean(1) if d_all.shape[1] > n else torch.zeros(len(d_all))
    d = d_all[:, :n].clamp(max=CAP).mean(1) + focus
    back = (target.back[None] - ts[:, None]) @ Rs              # target points in each source's frame
    scores = []
    for e, s in enumerate(sources):
        d_back, _ = cKDTree(s.points).query(back[owner == e].reshape(-1, 3).numpy())
        d_back = torch.as_tensor(d_back, dtype=torch.float32).reshape(len(R[e]), -1)
        d_back = _unseen_capped(s.view, back[owner == e], d_back)
        scores.append(d[owner == e] + d_back.clamp(max=CAP).mean(1))
    return scores, [focus[owner == e] for e in range(len(sources))]


def _unseen_capped(view: DepthMap | None, pts: torch.Tensor, dist: torch.Tensor) -> torch.Tensor:
    """``dist`` (...) of points ``pts`` (..., 3) to a cloud, capped at HIDDEN where the cloud's
    view could not have seen them (``visibility``): no evidence against the motion."""
    if view is None:
        return dist
    return torch.where(torch.as_tensor(view.hidden(pts.numpy())), dist.clamp(max=HIDDEN), dist)


def _near(points: np.ndarray, focus: np.ndarray | None, k: int) -> torch.Tensor:
    """The k points nearest ``focus`` (none without a focus)."""
    if focus is None:
        return torch.zeros(0, 3)
    order = np.argsort(np.linalg.norm(points - focus, axis=1))[:k]
    return torch.as_tensor(points[order], dtype=torch.float32)


@dataclass
class _Target:
    """A cloud prepared once to register any number of sources onto it."""

    centroid: np.ndarray
    axes: np.ndarray        # principal axes as columns
    field: DistanceField    # of the cloud in its principal frame
    exact: Pairs            # nearest of EXACT_POINTS of the cloud (principal frame), for the last ICP pairs
    back: torch.Tensor      # DECIDE[1] of the cloud's points (principal frame), scored against each source
    view: DepthMap | None   # what its camera saw (principal frame); None unless on a support and one view


def _principal_frame(points: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Centroid and principal axes (``_principal_axes``) of a cloud."""
    c = points.mean(0)
    return c, _principal_axes(_subset(points, 1024, rng) - torch.as_tensor(c, dtype=torch.float32)).double().numpy()


def _prepare_target(target: np.ndarray, rng: np.random.Generator, up: np.ndarray | None = None) -> _Target:
    target = validate_cloud(target)
    c, axes = _principal_frame(target, rng)
    local = (target - c) @ axes
    return _Target(c, axes, DistanceField(local), _exact_pairs(_subset(local, EXACT_POINTS, rng)),
                   _subset(local, DECIDE[1], rng), _view(target, local, axes, up))


def _prepare_source(source: np.ndarray, rng: np.random.Generator, focus: np.ndarray | None,
                    up: np.ndarray | None = None) -> _Source:
    source = validate_cloud(source)
    c, axes = _principal_frame(source, rng)
    local = (source - c) @ axes
    score = _subset(local, SCORE_POINTS, rng)
    near = _near(local, None if focus is None else (focus - c) @ axes, FOCUS_POINTS)
    R = torch.cat([CANDIDATES, torch.as_tensor(random_rotations(RANDOM_CANDIDATES, rng), dtype=torch.float32)])
    centre = torch.zeros(3) if focus is None else torch.as_tensor((focus - c) @ axes, dtype=torch.float32)
    return _Source(c, axes, local, score, near, R, _subset(local, ICP[0], rng), _subset(local, DECIDE[1], rng), centre,
                   _view(source, local, axes, up))


def _view(cloud: np.ndarray, local: np.ndarray, axes: np.ndarray, up: np.ndarray | None) -> DepthMap | None:
    """What the camera of a cloud saw, in its principal frame (``local`` = the cloud there, its
    ``axes``), with the support's normal ``up`` (the cloud's frame): the direction is found on
    the cloud as given (the same bytes at every plan, so it is remembered) and turned into the
    principal frame. None without a support or where ``view_direction`` finds none."""
    d = None if up is None else view_direction(cloud, up)
    return None if d is None else DepthMap(local, axes.T @ d)


def register(source: np.ndarray, target: np.ndarray, seed: int = 0, focus: np.ndarray | None = None
             ) -> Registration:
    """Rigid motion taking ``source`` (N, 3) onto ``target`` (M, 3), same object in two poses.
    Both clouds are put in their principal frames (which move with them, so the result is
    equivariant), every candidate rotation is scored on the target's distance field, the best
    few are refined by ICP. With a ``focus`` point (source frame, e.g. a grasp's fingertip
    centre) the points around it are never trimmed and their fit counts on top: the part a grasp
    held must land on the same shape (a mug's handle, not its body)."""
    rng = np.random.default_rng(seed)
    target_ = _prepare_target(target, rng)
    return _register(target_, [_prepare_source(source, rng, focus)])[0]


def _register(target: _Target, sources: list[_Source], keeps: list[Keeps] | None = None) -> list[Registration]:
    """Every source registered onto ``target``, those with the same subset sizes in one batch
    (one pass of each stage for all of them; with the float voxel index, 0.67-0.72x the time of
    registering 8 entries one by one); ``keeps`` as for ``_register_batch``."""
    regs: list[Registration | None] = [None] * len(sources)
    for shapes in dict.fromkeys(s.shapes() for s in sources):
        group = [i for i, s in enumerate(sources) if s.shapes() == shapes]
        batch = _register_batch(target, [sources[i] for i in group], None if keeps is None else [keeps[i] for i in group])
        for i, reg in zip(group, batch):
            regs[i] = reg
    return regs


def _register_batch(target: _Target, sources: list[_Source], keeps: list[Keeps] | None = None) -> list[Registration]:
    """``_register`` for sources of equal subset sizes. With ``keeps`` (per source: whether a
    motion keeps its grasp where it can be executed, e.g. off the table) the object rests on a
    support, so it may have stayed where it was (the motion that leaves it there is decided on
    with the others, as it is and refined by ICP: between two partial views ICP slides it
    towards more overlap, 1-3 cm off) and a grasp that held came from free space: where the best
    motion does not keep the grasp, its ``_twins`` join its alternatives for ``feasible_choice``."""
    src, local, R = (torch.stack([getattr(s, k) for s in sources]) for k in ("score", "local", "rotations"))
    t = torch.zeros(*R.shape[:2], 3)
    R, t = _take(R, t, _score(target.field, src[:, :COARSE[0]], local[:, :COARSE[1]], R, t).argsort(-1)[:, :COARSE[2]])
    R, t = _take(R, t, _score(target.field, src, local, R, t).argsort(-1)[:, :REFINE_KEEP])
    icp_src = torch.stack([s.icp for s in sources])
    R, t = _refine(target, icp_src, R, t, local)
    order = _score(target.field, src, local, R, t).argsort(-1)
    kept = [_distinct(R[e], t[e], order[e]) for e in range(len(sources))]
    if keeps is not None:
        R0, t0 = _stay(target, sources)
        R1, t1 = _refine(target, icp_src, R0, t0, local)
        kept = [(torch.cat([Re, R0[e], R1[e]]), torch.cat([te, t0[e], t1[e]])) for e, (Re, te) in enumerate(kept)]
    scores, focus = _decide(target, sources, [k[0] for k in kept], [k[1] for k in kept])
    regs = [_registration(target, s, Re, te, score, f) for s, (Re, te), score, f in zip(sources, kept, scores, focus)]
    todo = [] if keeps is None else [e for e, reg in enumerate(regs) if not keeps[e](reg.T)]
    if todo:
        twin = [_twins(kept[e][0][scores[e].argmin()], kept[e][1][scores[e].argmin()], sources[e].focus) for e in todo]
        twin_scores, twin_focus = _decide(target, [sources[e] for e in todo], [k[0] for k in twin], [k[1] for k in twin])
        for e, (Rw, tw), b, f in zip(todo, twin, twin_scores, twin_focus):
            # a twin never wins the registration (it is an alternative only): one that fits better than the best
            # gets the best's residual, so such twins follow it in the order they are made (axis, then angle)
            regs[e] = _registration(target, sources[e], torch.cat([kept[e][0], Rw]), torch.cat([kept[e][1], tw]),
                                    torch.cat([scores[e], torch.maximum(b, scores[e].min())]), torch.cat([focus[e], f]))
    return regs


def _refine(target: _Target, src: torch.Tensor, R: torch.Tensor, t: torch.Tensor, local: torch.Tensor
            ) -> tuple[torch.Tensor, torch.Tensor]:
    """``_icp`` of the candidates: ICP[1] iterations with pairs from the target's distance field,
    then ICP[2] with exact pairs."""
    R, t = _icp(target.field.pairs, src, R, t, ICP[1], local)
    return _icp(target.exact, src, R, t, ICP[2], local)


def _stay(target: _Target, sources: list[_Source]) -> tuple[torch.Tensor, torch.Tensor]:
    """(B, 1, 3, 3), (B, 1, 3): the motion that leaves each source where it is, in the principal frames."""
    R = np.stack([target.axes.T @ s.axes for s in sources])
    t = np.stack([target.axes.T @ (s.centroid - target.centroid) for s in sources])
    return torch.as_tensor(R, dtype=torch.float32)[:, None], torch.as_tensor(t, dtype=torch.float32)[:, None]


def _twins(R: torch.Tensor, t: torch.Tensor, focus: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """A motion (principal frames) turned by each of SYMMETRY_TURNS about each of the target's
    principal axes through where it puts the ``focus`` (the grasp's fingertip centre): where the
    shape about the grasp is symmetric about such an axis (a bar), these fit it as well as the
    motion itself, so the registration cannot choose between them; ``feasible_choice`` can."""
    Q = torch.as_tensor(np.concatenate([_axis_turns(axis) for axis in range(3)]), dtype=R.dtype)
    p = R @ focus + t
    return Q @ R, (Q @ (t - p)[:, None])[..., 0] + p


def _axis_turns(axis: int) -> np.ndarray:
    c, s = np.cos(SYMMETRY_TURNS), np.sin(SYMMETRY_TURNS)
    i, j = [k for k in range(3) if k != axis]
    Q = np.tile(np.eye(3), (len(SYMMETRY_TURNS), 1, 1))
    Q[:, i, i], Q[:, i, j], Q[:, j, i], Q[:, j, j] = c, -s, s, c
    return Q


def _registration(target: _Target, source: _Source, R: torch.Tensor, t: torch.Tensor, score: torch.Tensor,
                  focus: torch.Tensor) -> Registration:
    """The best-scored candidate (principal frames) as a motion of the clouds themselves, the
    others as its alternatives, best first."""
    motions = []
    for i in score.argsort(stable=True).tolist():
        T = np.eye(4)
        T[:3, :3] = target.axes @ R[i].double().numpy() @ source.axes.T
        T[:3, 3] = target.axes @ t[i].double().numpy() + target.centroid - T[:3, :3] @ source.centroid
        motions.append(Registration(T, float(score[i]), float(focus[i])))
    return Registration(motions[0].T, motions[0].residual, motions[0].focus, tuple(motions[1:]))


def feasible_choice(reg: Registration, pose: np.ndarray, width: float, feasible: Feasible) -> Registration:
    """Of a registration and its alternatives whose points about the grasp fit within
    SYMMETRY_SLACK of its own (plus FOCUS_TOLERANCE), the first one (by residual) that carries the entry's grasp
    (``pose``, ``width``) to where ``feasible`` allows it (e.g. off the table); ``reg`` if none
    does. Where the shape about the grasp is symmetric (a bar), two views of it fit as well
    turned about its axis (``_twins``), and a grasp that held came from free space: the turn
    that sends it through the table is the wrong one."""
    near = [reg] + [a for a in reg.alternatives if a.focus <= SYMMETRY_SLACK * reg.focus + FOCUS_TOLERANCE]
    for r in near:
        if _keeps_grasp(feasible, pose, width, r.T):
            return Registration(r.T, r.residual, r.focus)
    return reg


def _keeps_grasp(feasible: Feasible, pose: np.ndarray, width: float, T: np.ndarray) -> bool:
    """Whether the motion ``T`` carries the grasp (``pose``, ``width``) to where ``feasible`` allows it."""
    return bool(feasible((T @ pose)[None], np.array([width]))[0])


def register_entries(cloud: np.ndarray, entry_clouds: list[np.ndarray], poses: np.ndarray, seed: int = 0,
                     index: list[int] | None = None, widths: np.ndarray | None = None,
                     feasible: Feasible | None = None, up: np.ndarray | None = None) -> list[Registration]:
    """Each entry's cloud registered onto ``cloud`` (prepared once) with its grasp's fingertip
    centre as the focus; entry i draws its subsets from seed (seed, ``index[i]``). With
    ``feasible`` (and the grasps' ``widths``) the object rests on a support (``_register_batch``);
    with the support's normal ``up`` (all clouds in one frame, the camera above the support),
    a point one view could not have seen is no evidence against a motion (``_unseen_capped``)."""
    target = _prepare_target(cloud, np.random.default_rng(seed), up)
    index = list(range(len(entry_clouds))) if index is None else index
    keeps = None if feasible is None else [partial(_keeps_grasp, feasible, P, float(w)) for P, w in zip(poses, widths)]
    return _register(target, [_prepare_source(c, np.random.default_rng([seed, i]), gripper.tcp_positions(P[None])[0],
                                              up) for c, P, i in zip(entry_clouds, poses, index)], keeps)


def transferred_entries(count: int) -> range:
    """Indices of the entries a transfer registers, of ``count``: the newest MAX_ENTRIES."""
    return range(max(0, count - MAX_ENTRIES), count)


def carry_grasps(regs: list[Registration], poses: np.ndarray, widths: np.ndarray, feasible: Feasible | None = None
                 ) -> tuple[np.ndarray, np.ndarray]:
    """The grasps (B, 4, 4) and widths (B,) of registered entries carried by their motions
    (``regs``, one each; with ``feasible``, each its ``feasible_choice``): those that fit about
    as well as the best one kept; of three or more, only those with the most others within
    VOTE_RADIUS (fingertip centres), since a registration that mistook a symmetric object's side
    lands alone."""
    if feasible is not None:
        regs = [feasible_choice(r, P, float(w), feasible) for r, P, w in zip(regs, poses, widths)]
    best = min(r.residual for r in regs)
    keep = [i for i, r in enumerate(regs) if r.residual <= RESIDUAL_SLACK * best + 1e-6]
    P, W = np.stack([regs[i].T @ poses[i] for i in keep]), widths[keep]
    if len(P) > 2:
        tcp = gripper.tcp_positions(P)
        support = (np.linalg.norm(tcp[:, None] - tcp[None], axis=-1) < VOTE_RADIUS).sum(1)
        agree = support >= support.max()
        P, W = P[agree], W[agree]
    return P, W


def transfer_grasps(cloud: np.ndarray, entry_clouds: list[np.ndarray], poses: np.ndarray, widths: np.ndarray,
                    seed: int = 0, feasible: Feasible | None = None, up: np.ndarray | None = None
                    ) -> tuple[np.ndarray, np.ndarray]:
    """The context grasps (poses (B, 4, 4) in their clouds' frames, widths (B,)) carried onto
    ``cloud``: the ``transferred_entries`` registered (``register_entries``; with ``feasible``
    and ``up``, as on a support) and carried (``carry_grasps``, with ``feasible`` if given).
    Returns poses (K, 4, 4) in ``cloud``'s frame and widths (K,), K ≥ 1 if B ≥ 1."""
    chosen = list(transferred_entries(len(entry_clouds)))
    if not chosen:
        return np.zeros((0, 4, 4)), np.zeros(0)
    regs = register_entries(cloud, [entry_clouds[i] for i in chosen], poses[chosen], seed, chosen,
                            np.asarray(widths)[chosen], feasible, up)
    return carry_grasps(regs, poses[chosen], np.asarray(widths)[chosen], feasible)
