"""Which object of a segmented scene to plan on, and what else is there to avoid.

After the support plane is removed (``segmentation.remove_support``) the rest of the scene is
split into targets, each with the scene points that are not its own (its obstacles):

- ``point``: the Euclidean cluster nearest ``target_point`` (the largest when it is all NaN);
  with segmentation "plane" or "none", everything left is the one target;
- ``label``: the points whose label (a per-point integer of the input cloud) is
  ``target_label``, as a segmentation node would mark them;
- ``box``: the points inside ``target_box``;
- ``any``: every cluster, each a target of its own (bin picking).

Clusters link points within ``cluster_radius`` (2 cm), at which objects a centimetre or two
apart merge. A cluster that comes apart at half the link distance into two large pieces is
taken as two objects; one wider than ``max_object_size`` is split at half the link distance;
each part is split again the same way, at most ``SPLITS`` levels deep; and one still too wide is
reported (``Targets.warning``): objects may have merged into it.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from scipy.spatial import cKDTree

from icgrasp_ros.geometry.segmentation import (
    SegmentationSettings,
    Support,
    box_mask,
    check_target_point,
    clusters,
)

__all__ = ["TARGETS", "MAX_OBJECT_SIZE", "TargetSettings", "Targets", "choose_targets"]

TARGETS = ("point", "label", "box", "any")
# m, x-y diagonal: wider than every catalogue object but one in fifty of the household ones
MAX_OBJECT_SIZE = 0.22
SPLITS = 2  # times a cluster is split again (``_split``)
# a piece of a cluster split at half the link distance with at least this share of its points
# counts as an object of its own (measured on cluttered tables: 0.15 and 0.25 split single
# objects too, 0.35 does not)
LARGE_PIECE = 0.35


@dataclass(frozen=True)
class TargetSettings:
    """How the target is chosen (module docstring); lengths in metres."""

    target: str = "point"
    target_point: tuple[float, ...] = (np.nan, np.nan, np.nan)
    target_label: int = -1
    target_box: tuple[float, ...] = (0.0,) * 6
    max_object_size: float = MAX_OBJECT_SIZE  # widest horizontal extent of one object
    max_targets: int = 8  # ``any``: the largest clusters planned on

    def __post_init__(self) -> None:
        """Raises ValueError for an unknown ``target`` or a bad point or box."""
        if self.target not in TARGETS:
            raise ValueError(f"unknown target {self.target!r}, expected one of {TARGETS}")
        check_target_point(self.target_point)
        box_mask(np.zeros((0, 3)), self.target_box)


@dataclass(frozen=True)
class Targets:
    """The targets of one scene: ``rest`` (M, 3) what is above the plane, ``members`` one index
    array into ``rest`` per target (best first: nearest the point, or largest), ``reason`` ''
    when there is a target, and ``warning`` '' unless a cluster looks like several objects."""

    rest: np.ndarray
    members: list[np.ndarray] = field(default_factory=list)
    reason: str = ""
    warning: str = ""

    def points(self, k: int = 0) -> np.ndarray:
        """Target ``k``'s points (P, 3)."""
        return self.rest[self.members[k]]

    def obstacles(self, k: int = 0) -> np.ndarray:
        """The points of ``rest`` that are not target ``k``'s (Q, 3)."""
        mask = np.ones(len(self.rest), dtype=bool)
        mask[self.members[k]] = False
        return self.rest[mask]


def _extent(points: np.ndarray) -> float:
    """The widest horizontal span of ``points`` (m): the diagonal of their x-y bounding box."""
    span = points[:, :2].max(axis=0) - points[:, :2].min(axis=0)
    return float(np.hypot(*span))


def _with_nearest(points: np.ndarray, labels: np.ndarray, kept: np.ndarray) -> list[np.ndarray]:
    """One index array per label in ``kept``: its points, and every point of another label
    (a piece too small to be an object, or noise) with the kept piece nearest it, so a split
    loses no point of the cluster to the obstacles."""
    gaps = np.stack([cKDTree(points[labels == k]).query(points)[0] for k in kept], axis=1)
    owner = kept[np.argmin(gaps, axis=1)]
    own = np.isin(labels, kept)
    owner[own] = labels[own]
    return [np.flatnonzero(owner == k) for k in kept]


def split_clusters(
    points: np.ndarray, settings: SegmentationSettings, max_size: float, splits: int = SPLITS
) -> list[tuple[np.ndarray, float]]:
    """``points``' clusters as (index array, extent in m), largest first, each split further
    where it looks like several objects (``_split``); points of no cluster (noise) are in
    none."""
    labels = clusters(points, settings)
    out = []
    for k in range(labels.max(initial=-1) + 1):
        group = np.flatnonzero(labels == k)
        out += [(group[p], size) for p, size in _split(points[group], settings, max_size, splits)]
    out.sort(key=lambda gs: len(gs[0]), reverse=True)
    return out


def _split(
    points: np.ndarray, settings: SegmentationSettings, max_size: float, splits: int
) -> list[tuple[np.ndarray, float]]:
    """One cluster as (index array, extent) parts that hold all its points, from its pieces at
    half the link distance: two pieces of at least LARGE_PIECE of its points each are two
    objects a centimetre or two apart, each split again; else, if it is wider than
    ``max_size``, its pieces of at least ``min_cluster_points`` are, each split again at that
    distance; the other pieces go with the part nearest them (``_with_nearest``). Else whole:
    one object whose sparse parts come apart (a handle, an edge seen edge-on), and whole, too,
    once ``splits`` are used up."""
    whole = [(np.arange(len(points)), _extent(points))]
    if splits == 0:
        return whole
    finer = replace(settings, cluster_radius=settings.cluster_radius / 2)
    labels = clusters(points, replace(finer, min_cluster_points=1))
    sizes = np.bincount(labels)
    large = np.flatnonzero(sizes >= LARGE_PIECE * len(points))
    if len(large) > 1:
        kept, within = large, settings
    elif whole[0][1] > max_size:
        kept, within = np.flatnonzero(sizes >= settings.min_cluster_points), finer
    else:
        return whole
    if len(kept) < 2:
        return whole
    return [
        (part[p], size)
        for part in _with_nearest(points, labels, kept)
        for p, size in _split(points[part], within, max_size, splits - 1)
    ]


def _nearest(points: np.ndarray, groups: list, target: np.ndarray) -> list:
    """``groups`` (index array, extent) with the one whose centroid is nearest ``target`` first
    (all NaN: as they are)."""
    if np.all(np.isnan(target)):
        return groups
    gaps = [np.linalg.norm(points[g].mean(axis=0) - target) for g, _ in groups]
    first = int(np.argmin(gaps))
    return [groups[first]] + groups[:first] + groups[first + 1 :]


def choose_targets(
    support: Support,
    clustered: bool,
    settings: TargetSettings,
    segmentation: SegmentationSettings = SegmentationSettings(),
    labels: np.ndarray | None = None,
) -> Targets:
    """The targets of a scene's ``support`` (``segmentation.remove_support``) by
    ``settings.target`` (module docstring); ``clustered``: whether ``point`` picks a cluster
    (segmentation "plane_cluster"); ``labels`` (N,): the input cloud's per-point labels, which
    ``support.index`` indexes (``label`` needs them; ValueError without).

    A label, box or cluster that holds no point gives no target, with the reason."""
    rest = support.rest
    if support.reason:
        return Targets(rest, reason=support.reason)
    if settings.target == "label":
        if labels is None:
            raise ValueError("target label needs a cloud with a 'label' field")
        return _one(rest, labels[support.index] == settings.target_label, "label", settings)
    if settings.target == "box":
        return _one(rest, box_mask(rest, settings.target_box), "box", settings)
    if settings.target == "point" and not clustered:
        return Targets(rest, [np.arange(len(rest))])
    groups = split_clusters(rest, segmentation, settings.max_object_size)
    if not groups:
        reason = f"no cluster of at least {segmentation.min_cluster_points} points"
        return Targets(rest, reason=reason)
    groups = _nearest(rest, groups, check_target_point(settings.target_point))
    groups = groups[: 1 if settings.target == "point" else settings.max_targets]
    widest = max(size for _, size in groups)
    warning = ""
    if widest > settings.max_object_size:
        warning = (
            f"a cluster {widest:.2f} m wide is more than max_object_size "
            f"{settings.max_object_size:.2f} m: objects closer than the link distance may have "
            "merged into one (set target_point, a target_box or a label to separate them)"
        )
    return Targets(rest, [g for g, _ in groups], warning=warning)


def _one(rest: np.ndarray, mask: np.ndarray, what: str, settings: TargetSettings) -> Targets:
    if not mask.any():
        value = settings.target_label if what == "label" else list(settings.target_box)
        return Targets(rest, reason=f"target_{what} {value} names no point of the scene")
    return Targets(rest, [np.flatnonzero(mask)])
