"""Scene segmentation: a tilted table with two objects on it, cut down to the object to grasp."""

from typing import NamedTuple

import numpy as np
import pytest
from scenes import BAND, NORMAL, OFFSET, Scene, T, make_scene, to_planning, to_table
from scipy.spatial import cKDTree

from icgrasp_ros.geometry.segmentation import (
    SEGMENTATIONS,
    SegmentationSettings,
    clusters,
    crop,
    fit_plane,
    orient_plane,
    remove_support,
)
from icgrasp_ros.geometry.targets import TargetSettings, choose_targets


class Segmented(NamedTuple):
    points: np.ndarray
    plane: np.ndarray | None
    reason: str


def segment(
    points,
    mode="none",
    box=(0.0,) * 6,
    target_point=(np.nan,) * 3,
    settings=SegmentationSettings(),
    seed=0,
) -> Segmented:
    """The object cloud as the planner cuts it out of a scene: the support removed, then for
    ``plane_cluster`` the cluster nearest ``target_point`` (or the largest)."""
    target = TargetSettings(target_point=tuple(np.asarray(target_point, float).reshape(-1)))
    support = remove_support(points, mode, box, settings, seed)
    found = choose_targets(support, mode == "plane_cluster", target, settings)
    kept = found.points(0) if found.members else np.zeros((0, 3))
    return Segmented(kept, support.plane, found.reason)


@pytest.fixture(scope="module")
def scene() -> Scene:
    return make_scene()


def _rows_of(found: np.ndarray, cloud: np.ndarray) -> np.ndarray:
    """Which rows of ``found`` are (bit for bit) rows of ``cloud``."""
    if len(found) == 0:
        return np.zeros(0, dtype=bool)
    return cKDTree(cloud).query(found)[0] == 0.0


def _high(points: np.ndarray) -> np.ndarray:
    """The rows of ``points`` clear of the table's band."""
    return points[to_table(points)[:, 2] > BAND]


# --- plane --------------------------------------------------------------------------------------


@pytest.mark.parametrize("mirror", [1.0, -1.0], ids=["scene", "mirrored"])
def test_plane_removes_the_table_and_returns_it_oriented_towards_the_objects(scene, mirror):
    # negating every point keeps the cloud's scatter but turns up into down, so a plane whose
    # sign is left to the fit points away from the objects in one of the two scenes
    normal, origin = mirror * NORMAL, mirror * T
    out = segment(mirror * scene.points, "plane")
    assert out.reason == ""
    assert np.all(out.points @ normal + OFFSET > 0.005)  # no table point, nothing below it
    angle = np.degrees(np.arccos(np.clip(out.plane[:3] @ normal, -1.0, 1.0)))
    assert angle < 2.0
    assert abs(np.linalg.norm(out.plane[:3]) - 1.0) < 1e-9
    assert abs(out.plane[:3] @ origin + out.plane[3]) < 0.002  # the table's origin is on it
    objects = np.concatenate([scene.a, scene.b])
    assert _rows_of(out.points, mirror * objects).all()
    assert len(out.points) >= 0.9 * len(_high(objects))


def test_fit_plane_finds_the_table_and_its_inliers(scene):
    pts = scene.points[np.all(np.isfinite(scene.points), axis=1)]
    plane, inliers = fit_plane(pts, SegmentationSettings(), np.random.default_rng(0))
    assert inliers.shape == (len(pts),) and inliers.dtype == bool
    assert abs(abs(plane[:3] @ NORMAL) - 1.0) < 1e-3
    height = pts @ NORMAL + OFFSET
    assert np.all(np.abs(height[inliers]) <= 0.0105)
    assert np.count_nonzero(inliers) >= 20000 * 0.99  # the table, whatever the objects add


def test_fit_plane_gives_none_for_too_few_or_collinear_points():
    rng = np.random.default_rng(0)
    settings = SegmentationSettings()
    flat = np.column_stack([rng.random((150, 2)), np.zeros(150)])
    assert fit_plane(flat, settings, rng) is None  # fewer than min_plane_points
    line = np.outer(np.linspace(0, 1, 500), [1.0, 2.0, 3.0])
    assert fit_plane(line, settings, rng) is None


def test_orient_plane_counts_only_points_off_the_plane():
    rng = np.random.default_rng(0)
    # many points just under the plane (within the tolerance), a few well above it
    on = np.column_stack([rng.random((1000, 2)), np.full(1000, -0.004)])
    above = np.column_stack([rng.random((20, 2)), np.full(20, 0.05)])
    pts = np.concatenate([on, above])
    up, down = np.array([0.0, 0.0, 1.0, 0.0]), np.array([0.0, 0.0, -1.0, 0.0])
    np.testing.assert_array_equal(orient_plane(down, pts), up)
    np.testing.assert_array_equal(orient_plane(up, pts), up)
    np.testing.assert_array_equal(orient_plane(up, -pts), down)


def test_plane_drops_what_is_below_it_or_just_above_it():
    rng = np.random.default_rng(0)
    grid = np.column_stack([rng.uniform(-0.5, 0.5, (5000, 2)), np.zeros(5000)])
    # heights off the table: under it, within above_plane over it, clear of it
    heights = np.repeat([-0.05, 0.003, 0.008], 100)
    off = np.column_stack([rng.uniform(-0.3, 0.3, (300, 2)), heights])
    settings = SegmentationSettings(plane_threshold=0.001)
    out = segment(to_planning(np.concatenate([grid, off])), "plane", settings=settings)
    np.testing.assert_allclose(to_table(out.points)[:, 2], 0.008, atol=1e-9)
    assert len(out.points) == 100


# --- plane_cluster ------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["a", "b"])
def test_plane_cluster_returns_the_object_nearest_the_target(scene, name):
    obj, other = (scene.a, scene.b) if name == "a" else (scene.b, scene.a)
    target = obj.mean(axis=0) + 0.02 * NORMAL
    out = segment(scene.points, "plane_cluster", target_point=target)
    assert out.reason == ""
    local, box = to_table(out.points), to_table(obj)
    assert np.all((local >= box.min(axis=0) - 1e-9) & (local <= box.max(axis=0) + 1e-9))
    assert _rows_of(out.points, obj).all() and not _rows_of(out.points, other).any()
    assert len(out.points) >= 0.9 * len(_high(obj))


def test_plane_cluster_without_a_target_returns_the_larger_object(scene):
    out = segment(scene.points, "plane_cluster")
    assert out.reason == "" and len(out.points) > 0
    assert _rows_of(out.points, scene.a).all()
    assert len(out.points) >= 0.9 * len(_high(scene.a))


def test_clusters_link_points_within_the_radius_and_drop_small_ones():
    settings = SegmentationSettings(cluster_radius=0.02, min_cluster_points=50)
    step = np.array([1.0, 0.0, 0.0])
    near = np.arange(80)[:, None] * 0.015 * step  # one chain, links of 1.5 cm
    far = np.arange(60)[:, None] * 0.025 * step + [0.0, 1.0, 0.0]  # singletons, 2.5 cm apart
    small = np.arange(60)[:, None] * 0.015 * step + [0.0, 2.0, 0.0]  # a chain of 60
    labels = clusters(np.concatenate([small, far, near]), settings)
    np.testing.assert_array_equal(labels[:60], 1)  # the second largest
    np.testing.assert_array_equal(labels[60:120], -1)
    np.testing.assert_array_equal(labels[120:], 0)
    assert clusters(np.empty((0, 3)), settings).shape == (0,)


# --- crop and degenerate scenes -----------------------------------------------------------------


def test_crop_keeps_exactly_the_points_inside_bounds_included():
    box = [-0.2, 0.3, -0.5, 0.1, 0.0, 0.4]
    pts = np.random.default_rng(0).uniform(-1, 1, (5000, 3))
    edge = np.array([[-0.2, 0.0, 0.2], [0.3, 0.1, 0.4], [0.3 + 1e-9, 0.0, 0.2]])
    pts = np.concatenate([pts, edge])
    inside = [
        box[0] <= x <= box[1] and box[2] <= y <= box[3] and box[4] <= z <= box[5]
        for x, y, z in pts
    ]
    kept = crop(pts, box)
    np.testing.assert_array_equal(kept, pts[inside])
    assert 0 < len(kept) < len(pts)
    assert crop(pts, [0.0] * 6) is pts


@pytest.mark.parametrize(
    "box", [[0.0] * 5, [0.1, -0.1, 0.0, 1.0, 0.0, 1.0], [0.0, 1.0, 0.0, 1.0, 0.5, 0.4]]
)
def test_crop_rejects_a_malformed_box(box):
    with pytest.raises(ValueError):
        crop(np.zeros((4, 3)), box)


def test_segment_none_returns_the_finite_points_in_the_box(scene):
    box = [0.4, 0.8, -0.4, 0.2, 0.1, 0.7]
    finite = scene.points[np.all(np.isfinite(scene.points), axis=1)]
    out = segment(scene.points, "none", box=box)
    np.testing.assert_array_equal(out.points, crop(finite, box))
    assert out.reason == "" and out.plane is None
    np.testing.assert_array_equal(segment(scene.points).points, finite)
    empty = segment(scene.points, "plane_cluster", box=[5.0, 6.0, 5.0, 6.0, 5.0, 6.0])
    assert len(empty.points) == 0 and empty.reason == "no points left after the crop box"


@pytest.mark.parametrize("mode", ["plane", "plane_cluster"])
def test_a_table_alone_gives_no_object_and_says_why(mode):
    out = segment(make_scene(objects=False).points, mode)
    assert out.points.shape == (0, 3)
    assert out.reason == "nothing above the support plane"
    assert out.plane is not None


@pytest.mark.parametrize(
    "points",
    [np.empty((0, 3)), np.full((10, 3), np.nan), np.random.default_rng(0).random((5, 3)), []],
    ids=["empty", "all-nan", "five-points", "empty-list"],
)
@pytest.mark.parametrize("mode", SEGMENTATIONS)
def test_degenerate_scenes_return_an_empty_cloud_with_a_reason(points, mode):
    out = segment(points, mode)
    if mode == "none" and len(points) == 5:
        assert len(out.points) == 5 and out.reason == ""
    else:
        assert out.points.shape == (0, 3) and out.reason


def test_small_clutter_alone_is_no_cluster(scene):
    table = make_scene(objects=False).points
    out = segment(np.concatenate([table, _high(scene.b)[:30]]), "plane_cluster")
    assert out.points.shape == (0, 3) and out.reason == "no cluster of at least 50 points"


def test_an_organised_cloud_is_flattened(scene):
    n = (len(scene.points) // 100) * 100
    organised = scene.points[:n].reshape(100, -1, 3)
    flat = segment(scene.points[:n], "plane_cluster")
    np.testing.assert_array_equal(segment(organised, "plane_cluster").points, flat.points)


def test_unknown_mode_and_bad_target_raise(scene):
    with pytest.raises(ValueError, match="unknown segmentation"):
        segment(scene.points, "planes")
    with pytest.raises(ValueError, match="target_point"):
        segment(scene.points, "plane_cluster", target_point=(0.0, np.nan, 0.0))


@pytest.mark.parametrize(
    "bad", [{"plane_threshold": 0.0}, {"cluster_radius": -0.01}, {"plane_iterations": 0}]
)
def test_unusable_settings_raise(bad):
    with pytest.raises(ValueError):
        SegmentationSettings(**bad)


def test_the_same_seed_gives_the_same_output(scene):
    first = segment(scene.points, "plane_cluster", seed=7)
    again = segment(scene.points.copy(), "plane_cluster", seed=7)
    assert len(first.points) > 0
    np.testing.assert_array_equal(first.points, again.points)
    np.testing.assert_array_equal(first.plane, again.plane)


def test_a_300k_point_scene_segments():
    big = make_scene(n_table=294000, seed=1)
    assert len(big.points) >= 300000
    out = segment(big.points, "plane_cluster")
    assert out.reason == "" and _rows_of(out.points, big.a).all()
