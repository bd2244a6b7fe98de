"""Clouds prepared for registration: principal frames, seeded subsets and what a view saw.

A source (an entry's cloud) and a target (the current cloud) are prepared once per plan; every
subset is drawn here in one fixed order from the caller's generator, so a source registers the
same alone or batched with others. Points (N, 3) in metres; the principal frame moves with the
cloud, which keeps the registration equivariant.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from icgrasp_ros.geometry import random_rotations
from icgrasp_ros.geometry.point_cloud import validate_cloud
from icgrasp_ros.geometry.visibility import DepthMap, view_direction
from icgrasp_ros.planning.alignment import (
    CANDIDATES,
    DistanceField,
    Pairs,
    S,
    exact_pairs,
    principal_axes,
    seeded_subset,
)


@dataclass
class Source:
    """A cloud prepared to be registered: its principal frame and seeded subsets, all drawn here
    in one order, so a source registers the same alone or batched with others."""

    centroid: np.ndarray
    axes: np.ndarray  # principal axes as columns
    points: np.ndarray  # the cloud in its principal frame
    score: torch.Tensor  # S.score_points of them, the candidates are scored with
    local: torch.Tensor  # S.focus_points nearest the focus (none without a focus)
    rotations: torch.Tensor  # the candidate rotations (principal frames)
    icp: torch.Tensor  # S.icp_points points paired by ICP
    decide: torch.Tensor  # S.decide_points points the distinct candidates are decided with
    focus: torch.Tensor  # (3,) the focus in the principal frame (the centroid without one)
    # what its camera saw (principal frame); None unless on a support and one view
    view: DepthMap | None

    def shapes(self) -> tuple[int, ...]:
        return len(self.score), len(self.local), len(self.icp), len(self.decide)


def unseen_capped(view: DepthMap | None, pts: torch.Tensor, dist: torch.Tensor) -> torch.Tensor:
    """``dist`` (...) of points ``pts`` (..., 3) to a cloud, capped at S.hidden_cap where the
    cloud's view could not have seen them (``visibility``): no evidence against the motion."""
    if view is None:
        return dist
    return torch.where(
        torch.as_tensor(view.hidden(pts.numpy())), dist.clamp(max=S.hidden_cap), dist
    )


def nearest_to(points: np.ndarray, focus: np.ndarray | None, k: int) -> torch.Tensor:
    """The k points nearest ``focus`` (none without a focus)."""
    if focus is None:
        return torch.zeros(0, 3)
    order = np.argsort(np.linalg.norm(points - focus, axis=1))[:k]
    return torch.as_tensor(points[order], dtype=torch.float32)


@dataclass
class Target:
    """A cloud prepared once to register any number of sources onto it."""

    centroid: np.ndarray
    axes: np.ndarray  # principal axes as columns
    field: DistanceField  # of the cloud in its principal frame
    # nearest of S.exact_points of the cloud (principal frame), for the last ICP pairs
    exact: Pairs
    # S.decide_points of the cloud's points (principal frame), scored against each source
    back: torch.Tensor
    # what its camera saw (principal frame); None unless on a support and one view
    view: DepthMap | None


def principal_frame(points: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Centroid and principal axes (``principal_axes``) of a cloud."""
    c = points.mean(0)
    return c, principal_axes(
        seeded_subset(points, 1024, rng) - torch.as_tensor(c, dtype=torch.float32)
    ).double().numpy()


def prepare_target(
    target: np.ndarray,
    rng: np.random.Generator,
    up: np.ndarray | None = None,
    checked: bool = False,
) -> Target:
    """The current cloud prepared once for any number of sources (validated unless
    ``checked``: ``validate_cloud`` already passed it)."""
    target = target if checked else validate_cloud(target)
    c, axes = principal_frame(target, rng)
    local = (target - c) @ axes
    return Target(
        c,
        axes,
        DistanceField(local),
        exact_pairs(seeded_subset(local, S.exact_points, rng)),
        seeded_subset(local, S.decide_points, rng),
        camera_view(target, local, axes, up),
    )


def prepare_source(
    source: np.ndarray,
    rng: np.random.Generator,
    focus: np.ndarray | None,
    up: np.ndarray | None = None,
) -> Source:
    source = validate_cloud(source)
    c, axes = principal_frame(source, rng)
    local = (source - c) @ axes
    score = seeded_subset(local, S.score_points, rng)
    near = nearest_to(local, None if focus is None else (focus - c) @ axes, S.focus_points)
    R = torch.cat(
        [
            CANDIDATES,
            torch.as_tensor(random_rotations(S.random_candidates, rng), dtype=torch.float32),
        ]
    )
    centre = (
        torch.zeros(3)
        if focus is None
        else torch.as_tensor((focus - c) @ axes, dtype=torch.float32)
    )
    return Source(
        c,
        axes,
        local,
        score,
        near,
        R,
        seeded_subset(local, S.icp_points, rng),
        seeded_subset(local, S.decide_points, rng),
        centre,
        camera_view(source, local, axes, up),
    )


def camera_view(
    cloud: np.ndarray, local: np.ndarray, axes: np.ndarray, up: np.ndarray | None
) -> DepthMap | None:
    """What the camera of a cloud saw, in its principal frame (``local`` = the cloud there, its
    ``axes``), with the support's normal ``up`` (the cloud's frame): the direction is found on
    the cloud as given (the same bytes at every plan, so it is remembered) and turned into the
    principal frame. None without a support or where ``view_direction`` finds none."""
    d = None if up is None else view_direction(cloud, up)
    return None if d is None else DepthMap(local, axes.T @ d)
