"""Which object of a scene is the target: nearest a point, by label, in a box, or every one."""

import numpy as np
import pytest
from scenes import _box_surface

from icgrasp_ros.geometry.segmentation import remove_support
from icgrasp_ros.geometry.targets import TargetSettings, choose_targets

SIDE = 0.06


def table_with_boxes(centres_x, seed=0) -> tuple[np.ndarray, np.ndarray]:
    """A flat table (z = 0, 2 mm noise) with 6 cm boxes centred at ``centres_x`` on the x axis;
    and per point its box (0, 1, ...) or -1 for the table."""
    rng = np.random.default_rng(seed)
    table = np.column_stack([rng.uniform(-0.4, 0.4, (6000, 2)), rng.normal(0, 0.002, 6000)])
    parts, labels = [table], [np.full(len(table), -1)]
    for k, x in enumerate(centres_x):
        parts.append(_box_surface(1500, SIDE, rng) + [x, 0.0, 0.0])
        labels.append(np.full(1500, k))
    return np.concatenate(parts), np.concatenate(labels)


def targets(points, clustered=True, labels=None, **settings):
    support = remove_support(points, "plane", seed=0)
    return support, choose_targets(support, clustered, TargetSettings(**settings), labels=labels)


def test_two_boxes_two_centimetres_apart_are_two_clusters():
    points, labels = table_with_boxes([-0.04, 0.04])  # faces 2 cm apart
    support, found = targets(points, target="any")
    assert len(found.members) == 2 and not found.warning
    for k in range(2):
        owners = labels[support.index[found.members[k]]]
        assert len(np.unique(owners)) == 1  # each cluster is one box


def test_the_target_point_picks_its_box_and_the_other_is_an_obstacle():
    points, _ = table_with_boxes([-0.04, 0.04])
    _, found = targets(points, target_point=(0.04, 0.0, 0.03))
    assert len(found.members) == 1
    assert found.points(0)[:, 0].min() > 0.0 and found.obstacles(0)[:, 0].max() < 0.0


def test_a_labelled_cloud_plans_on_the_labelled_points_only():
    points, labels = table_with_boxes([-0.04, 0.04])
    support, found = targets(points, target="label", target_label=1, labels=labels)
    assert np.all(labels[support.index[found.members[0]]] == 1)
    assert np.count_nonzero(labels[support.index] == 1) == len(found.members[0])
    assert len(found.obstacles(0)) and found.obstacles(0)[:, 0].max() < 0.0


def test_a_label_that_names_no_point_is_no_target_with_the_reason():
    points, labels = table_with_boxes([-0.04, 0.04])
    _, found = targets(points, target="label", target_label=7, labels=labels)
    assert not found.members and "target_label 7" in found.reason
    with pytest.raises(ValueError, match="label"):
        targets(points, target="label", target_label=1)


def test_a_target_box_keeps_the_points_inside_it():
    points, _ = table_with_boxes([-0.04, 0.04])
    _, found = targets(points, target="box", target_box=(0.0, 0.2, -0.1, 0.1, 0.0, 0.2))
    assert found.points(0)[:, 0].min() >= 0.0 and len(found.obstacles(0))


def test_touching_boxes_wider_than_one_object_are_reported_merged():
    # four boxes in a row with no gap: 24 cm long, one cluster at any link distance
    points, _ = table_with_boxes([-0.09, -0.03, 0.03, 0.09])
    _, found = targets(points, max_object_size=0.2)
    assert len(found.members) == 1 and "max_object_size" in found.warning
    _, apart = targets(table_with_boxes([-0.04, 0.04])[0], max_object_size=0.2)
    assert not apart.warning


def any_targets(points, **settings):
    support = remove_support(points, "plane", seed=0)
    return choose_targets(support, True, TargetSettings(target="any", **settings))


def test_two_boxes_closer_than_the_link_distance_come_apart_as_large_pieces():
    # faces 1.5 cm apart: one cluster at 2 cm links, two large pieces at 1 cm
    points, _ = table_with_boxes([-0.0375, 0.0375])
    assert len(any_targets(points, max_object_size=1.0).members) == 2


def test_a_small_piece_that_comes_apart_stays_with_its_object():
    points, labels = table_with_boxes([0.0])
    rng = np.random.default_rng(3)
    # a sparse knob 1.5 cm off the box's side: its own piece at 1 cm links, but a small one
    knob = rng.normal(0, 0.003, (80, 3)) + [SIDE / 2 + 0.015, 0.0, 0.04]
    found = any_targets(np.concatenate([points, knob]))
    assert len(found.members) == 1 and len(found.members[0]) == len(found.rest)


def test_an_oversized_cluster_is_split_at_a_finer_link_distance():
    # three boxes 1.5 cm apart: no piece holds 35 % of the cluster, so only its size splits it
    points, _ = table_with_boxes([-0.075, 0.0, 0.075])
    assert len(any_targets(points, max_object_size=1.0).members) == 1
    assert len(any_targets(points, max_object_size=0.1).members) == 3


def test_without_clustering_everything_left_is_the_target():
    points, _ = table_with_boxes([-0.04, 0.04])
    support, found = targets(points, clustered=False)
    assert len(found.members[0]) == len(support.rest) and len(found.obstacles(0)) == 0


def test_settings_are_checked():
    with pytest.raises(ValueError, match="target"):
        TargetSettings(target="nearest")
    with pytest.raises(ValueError):
        TargetSettings(target_box=(1.0, 0.0, 0.0, 1.0, 0.0, 1.0))
