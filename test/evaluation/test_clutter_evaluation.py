"""The clutter evaluation: a target among neighbours, the whole scene through the planner."""

import numpy as np
import torch
from tiny_policy import tiny_config

from icgrasp_ros.evaluation.clutter import (
    evaluate_clutter,
    make_clutter_scenes,
    segmentation_iou,
)
from icgrasp_ros.model.policy import GraspPolicy
from icgrasp_ros.planning.config import DEFAULTS
from icgrasp_ros.sim.camera import OBJECT, TABLE

OBJECTS = ["proc/box_000", "proc/mug_000", "proc/bottle_000", "proc/can_000"]


def test_scenes_are_seeded_and_their_neighbours_are_other_objects():
    scenes = make_clutter_scenes(OBJECTS, 3, seed=0)
    again = make_clutter_scenes(OBJECTS, 3, seed=0)
    for (target, placed), (_, placed_again) in zip(scenes, again):
        assert 2 <= len(placed) <= 4
        assert all(p.obj.name != target.obj.name for p in placed)
        assert all(np.array_equal(p.pose, q.pose) for p, q in zip(placed, placed_again))


def test_segmentation_iou_counts_the_target_points_the_planner_kept():
    cloud = np.random.default_rng(0).normal(size=(100, 3))
    labels = np.where(np.arange(100) < 40, OBJECT, TABLE)
    assert segmentation_iou(cloud, labels, cloud[:40]) == 1.0
    assert segmentation_iou(cloud, labels, cloud[:20]) == 0.5
    assert segmentation_iou(cloud, labels, cloud[:80]) == 0.5
    assert segmentation_iou(cloud, labels, cloud[:0]) == 0.0


def test_the_evaluation_reports_its_figures_on_a_few_scenes():
    torch.manual_seed(0)
    policy = GraspPolicy(tiny_config(flow_steps=2)).eval()
    config = DEFAULTS.replace(segmentation="plane_cluster", scene_collision=True, num_grasps=8)
    r = evaluate_clutter(policy, OBJECTS, 2, config, seed=0, progress=False)
    assert r["scenes"] == 2
    for key in ("first_success", "first_success_alone", "top4_neighbour_strikes"):
        assert 0.0 <= r[key] <= 1.0
    # the segmentation does not depend on the policy: each target is found whole
    assert r["segmentation_iou"] > 0.6
    assert sum(b["scenes"] for b in r["by_smallest_gap"].values()) == 2
