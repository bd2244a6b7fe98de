"""Registration: the rigid motion that lands a context entry's cloud on the current cloud.

``register``: both clouds in their principal frames (which move with the clouds, so the
result is equivariant), the 24 proper signed axis matches and ``random_candidates`` seeded
rotations scored at once on a distance field of the target (first with a few points, then the
best ``coarse_keep`` with more), the best ``refine_keep`` refined by trimmed point-to-point ICP
(its first pairs looked up in the same field, the last ones exact); of those, the best
``decide_candidates`` distinct ones are decided between by an exact two-way distance
(``_decide``). On a support, with its normal given, a point that the other cloud's single view
could not have seen (behind what it saw, ``geometry.visibility``) counts as matched, since two
views from opposite sides share little surface. Points near a focus (the grasp's fingertip
centre) are never trimmed and count on top, so the part the grasp held must land on the same
shape. A plan's entries go through every stage together (``register_entries``); each draws its
own seeded subsets (``Source``), so it lands as it would registered alone. Settings:
``alignment.RegistrationSettings``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial
from typing import Callable

import numpy as np
import torch
from scipy.spatial import cKDTree

from icgrasp_ros.geometry import gripper
from icgrasp_ros.planning.alignment import (
    S,
    distinct_candidates,
    field_score,
    icp,
    move_points,
    take_candidates,
)
from icgrasp_ros.planning.prepared import (
    Source,
    Target,
    prepare_source,
    prepare_target,
    unseen_capped,
)

# (poses (N, 4, 4), widths (N,)) -> (N,) mask
Feasible = Callable[[np.ndarray, np.ndarray], np.ndarray]

# a motion (4, 4) -> whether it keeps an entry's grasp feasible
Keeps = Callable[[np.ndarray], bool]


@dataclass
class Registration:
    T: np.ndarray  # (4, 4): T applied to the source cloud lands it on the target
    residual: float  # the alignment's two-way score (m, ``_decide``)
    # mean distance (m) of the points about the grasp to the target (``_decide``)
    focus: float = 0.0
    # the other candidates decided between (on a support also the
    # unmoved motion, as it is and refined, and where needed the
    # twins), by residual
    alternatives: tuple["Registration", ...] = ()


def _decide(
    target: Target, sources: list[Source], R: list[torch.Tensor], t: list[torch.Tensor]
) -> tuple[list[torch.Tensor], list[torch.Tensor]]:
    """Exact two-way score of each source's candidates (R[e] (K_e, 3, 3), t[e] (K_e, 3)): the
    capped mean distance of the moved source points to the target and of the target's points to
    the source, plus the focus points' mean. The voxel score is a few tenths of a millimetre apart
    between a near-symmetric shape's sides and quantised at 4 mm, and a side that covers the
    target one way can leave part of it bare the other way (on 80 + 80 seed-0 entries,
    registrations > 1 cm off: 0.26 -> 0.23 ID, 0.20 -> 0.10 OOD). Where a cloud's ``view`` is
    known, every distance of a point that view could not have seen, the focus points' too, is
    capped at S.hidden_cap (``unseen_capped``): a handle hidden behind the body is no evidence
    against the motion that puts it there. Returns the scores and, apart, the focus points'
    mean distance (zeros without a focus)."""
    owner = torch.cat([torch.full((len(r),), e) for e, r in enumerate(R)])
    Rs, ts = torch.cat(R), torch.cat(t)
    n = sources[0].decide.shape[0]
    # (M, n + L, 3)
    pts = torch.stack([torch.cat([s.decide, s.local]) for s in sources])[owner]
    moved = move_points(pts, Rs, ts)
    d_all = unseen_capped(target.view, moved, target.exact(moved)[0])
    focus = d_all[:, n:].mean(1) if d_all.shape[1] > n else torch.zeros(len(d_all))
    d = d_all[:, :n].clamp(max=S.cap).mean(1) + focus
    # target points in each source's frame
    back = (target.back[None] - ts[:, None]) @ Rs
    scores = []
    for e, s in enumerate(sources):
        d_back, _ = cKDTree(s.points).query(back[owner == e].reshape(-1, 3).numpy())
        d_back = torch.as_tensor(d_back, dtype=torch.float32).reshape(len(R[e]), -1)
        d_back = unseen_capped(s.view, back[owner == e], d_back)
        scores.append(d[owner == e] + d_back.clamp(max=S.cap).mean(1))
    return scores, [focus[owner == e] for e in range(len(sources))]


def register(
    source: np.ndarray, target: np.ndarray, seed: int = 0, focus: np.ndarray | None = None
) -> Registration:
    """Rigid motion taking ``source`` (N, 3) onto ``target`` (M, 3), same object in two poses.
    Both clouds are put in their principal frames (which move with them, so the result is
    equivariant), every candidate rotation is scored on the target's distance field, the best
    few are refined by ICP. With a ``focus`` point (source frame, e.g. a grasp's fingertip
    centre) the points around it are never trimmed and their fit counts on top: the part a grasp
    held must land on the same shape (a mug's handle, not its body)."""
    rng = np.random.default_rng(seed)
    target_ = prepare_target(target, rng)
    return _register(target_, [prepare_source(source, rng, focus)])[0]


def _register(
    target: Target, sources: list[Source], keeps: list[Keeps] | None = None
) -> list[Registration]:
    """Every source registered onto ``target``, those with the same subset sizes in one batch
    (one pass of each stage for all of them; with the float voxel index, 0.67-0.72x the time of
    registering 8 entries one by one); ``keeps`` as for ``_register_batch``."""
    regs: list[Registration | None] = [None] * len(sources)
    for shapes in dict.fromkeys(s.shapes() for s in sources):
        group = [i for i, s in enumerate(sources) if s.shapes() == shapes]
        batch = _register_batch(
            target,
            [sources[i] for i in group],
            None if keeps is None else [keeps[i] for i in group],
        )
        for i, reg in zip(group, batch):
            regs[i] = reg
    return regs


def _register_batch(
    target: Target, sources: list[Source], keeps: list[Keeps] | None = None
) -> list[Registration]:
    """``_register`` for sources of equal subset sizes. With ``keeps`` (per source: whether a
    motion keeps its grasp where it can be executed, e.g. off the table) the object rests on a
    support, so it may have stayed where it was (the motion that leaves it there is decided on
    with the others, as it is and refined by ICP: between two partial views ICP slides it
    towards more overlap, 1-3 cm off) and a grasp that held came from free space: where the best
    motion does not keep the grasp, its ``_twins`` join its alternatives for
    ``feasible_choice``."""
    src, local, R = (
        torch.stack([getattr(s, k) for s in sources]) for k in ("score", "local", "rotations")
    )
    t = torch.zeros(*R.shape[:2], 3)
    R, t = take_candidates(
        R,
        t,
        field_score(
            target.field, src[:, : S.coarse_points], local[:, : S.coarse_focus_points], R, t
        ).argsort(-1)[:, : S.coarse_keep],
    )
    R, t = take_candidates(
        R, t, field_score(target.field, src, local, R, t).argsort(-1)[:, : S.refine_keep]
    )
    icp_src = torch.stack([s.icp for s in sources])
    R, t = _refine(target, icp_src, R, t, local)
    order = field_score(target.field, src, local, R, t).argsort(-1)
    kept = [distinct_candidates(R[e], t[e], order[e]) for e in range(len(sources))]
    if keeps is not None:
        R0, t0 = _stay(target, sources)
        R1, t1 = _refine(target, icp_src, R0, t0, local)
        kept = [
            (torch.cat([Re, R0[e], R1[e]]), torch.cat([te, t0[e], t1[e]]))
            for e, (Re, te) in enumerate(kept)
        ]
    scores, focus = _decide(target, sources, [k[0] for k in kept], [k[1] for k in kept])
    regs = [
        _registration(target, s, Re, te, score, f)
        for s, (Re, te), score, f in zip(sources, kept, scores, focus)
    ]
    todo = [] if keeps is None else [e for e, reg in enumerate(regs) if not keeps[e](reg.T)]
    if todo:
        twin = [
            _twins(
                kept[e][0][scores[e].argmin()], kept[e][1][scores[e].argmin()], sources[e].focus
            )
            for e in todo
        ]
        twin_scores, twin_focus = _decide(
            target, [sources[e] for e in todo], [k[0] for k in twin], [k[1] for k in twin]
        )
        for e, (Rw, tw), b, f in zip(todo, twin, twin_scores, twin_focus):
            # a twin never wins the registration (it is an alternative only): one that fits
            # better than the best gets the best's residual, so such twins follow it in the
            # order they are made (axis, then angle)
            regs[e] = _registration(
                target,
                sources[e],
                torch.cat([kept[e][0], Rw]),
                torch.cat([kept[e][1], tw]),
                torch.cat([scores[e], torch.maximum(b, scores[e].min())]),
                torch.cat([focus[e], f]),
            )
    return regs


def _refine(
    target: Target, src: torch.Tensor, R: torch.Tensor, t: torch.Tensor, local: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """``icp`` of the candidates: S.icp_field_iterations iterations with pairs from the
    target's distance field,
    then S.icp_exact_iterations with exact pairs."""
    R, t = icp(target.field.pairs, src, R, t, S.icp_field_iterations, local)
    return icp(target.exact, src, R, t, S.icp_exact_iterations, local)


def _stay(target: Target, sources: list[Source]) -> tuple[torch.Tensor, torch.Tensor]:
    """(B, 1, 3, 3), (B, 1, 3): the motion that leaves each source where it is, in the
    principal frames."""
    R = np.stack([target.axes.T @ s.axes for s in sources])
    t = np.stack([target.axes.T @ (s.centroid - target.centroid) for s in sources])
    return torch.as_tensor(R, dtype=torch.float32)[:, None], torch.as_tensor(
        t, dtype=torch.float32
    )[:, None]


def _twins(
    R: torch.Tensor, t: torch.Tensor, focus: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """A motion (principal frames) turned by each of S.symmetry_turns about each of the target's
    principal axes through where it puts the ``focus`` (the grasp's fingertip centre): where the
    shape about the grasp is symmetric about such an axis (a bar), these fit it as well as the
    motion itself, so the registration cannot choose between them; ``feasible_choice`` can."""
    Q = torch.as_tensor(np.concatenate([_axis_turns(axis) for axis in range(3)]), dtype=R.dtype)
    p = R @ focus + t
    return Q @ R, (Q @ (t - p)[:, None])[..., 0] + p


def _axis_turns(axis: int) -> np.ndarray:
    c, s = np.cos(S.symmetry_turns), np.sin(S.symmetry_turns)
    i, j = [k for k in range(3) if k != axis]
    Q = np.tile(np.eye(3), (len(S.symmetry_turns), 1, 1))
    Q[:, i, i], Q[:, i, j], Q[:, j, i], Q[:, j, j] = c, -s, s, c
    return Q


def _registration(
    target: Target,
    source: Source,
    R: torch.Tensor,
    t: torch.Tensor,
    score: torch.Tensor,
    focus: torch.Tensor,
) -> Registration:
    """The best-scored candidate (principal frames) as a motion of the clouds themselves, the
    others as its alternatives, best first."""
    motions = []
    for i in score.argsort(stable=True).tolist():
        T = np.eye(4)
        T[:3, :3] = target.axes @ R[i].double().numpy() @ source.axes.T
        T[:3, 3] = (
            target.axes @ t[i].double().numpy() + target.centroid - T[:3, :3] @ source.centroid
        )
        motions.append(Registration(T, float(score[i]), float(focus[i])))
    return Registration(motions[0].T, motions[0].residual, motions[0].focus, tuple(motions[1:]))


def feasible_choice(
    reg: Registration, pose: np.ndarray, width: float, feasible: Feasible
) -> Registration:
    """Of a registration and its alternatives whose points about the grasp fit within
    S.symmetry_slack of its own (plus S.focus_tolerance), the first one (by residual) that
    carries the entry's grasp
    (``pose``, ``width``) to where ``feasible`` allows it (e.g. off the table); ``reg`` if none
    does. Where the shape about the grasp is symmetric (a bar), two views of it fit as well
    turned about its axis (``_twins``), and a grasp that held came from free space: the turn
    that sends it through the table is the wrong one."""
    near = [reg] + [
        a for a in reg.alternatives if a.focus <= S.symmetry_slack * reg.focus + S.focus_tolerance
    ]
    for r in near:
        if _keeps_grasp(feasible, pose, width, r.T):
            return Registration(r.T, r.residual, r.focus)
    return reg


def _keeps_grasp(feasible: Feasible, pose: np.ndarray, width: float, T: np.ndarray) -> bool:
    """Whether the motion ``T`` carries the grasp (``pose``, ``width``) to where ``feasible``
    allows it."""
    return bool(feasible((T @ pose)[None], np.array([width]))[0])


def register_entries(
    cloud: np.ndarray,
    entry_clouds: list[np.ndarray],
    poses: np.ndarray,
    seed: int = 0,
    index: list[int] | None = None,
    widths: np.ndarray | None = None,
    feasible: Feasible | None = None,
    up: np.ndarray | None = None,
    checked: bool = False,
) -> list[Registration]:
    """Each entry's cloud registered onto ``cloud`` (prepared once; validated unless ``checked``)
    with its grasp's fingertip
    centre as the focus; entry i draws its subsets from seed (seed, ``index[i]``). With
    ``feasible`` (and the grasps' ``widths``) the object rests on a support (``_register_batch``);
    with the support's normal ``up`` (all clouds in one frame, the camera above the support),
    a point one view could not have seen is no evidence against a motion (``unseen_capped``)."""
    target = prepare_target(cloud, np.random.default_rng(seed), up, checked)
    index = list(range(len(entry_clouds))) if index is None else index
    keeps = (
        None
        if feasible is None
        else [partial(_keeps_grasp, feasible, P, float(w)) for P, w in zip(poses, widths)]
    )
    return _register(
        target,
        [
            prepare_source(
                c, np.random.default_rng([seed, i]), gripper.tcp_positions(P[None])[0], up
            )
            for c, P, i in zip(entry_clouds, poses, index)
        ],
        keeps,
    )
