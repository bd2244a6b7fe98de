"""The base evaluation: the ranking figures (oracle, score AUROC) beside the success rates."""

import numpy as np
import torch
from tiny_policy import tiny_config

from icgrasp_ros.evaluation.base import encode_or_skip, evaluate_base, make_scenes, score_auroc
from icgrasp_ros.model.policy import GraspPolicy

TINY = tiny_config(flow_steps=4)


def test_score_auroc_counts_pairs_within_each_plan_only():
    good = (np.array([0.9, 0.8, 0.1]), np.array([True, True, False]))
    bad = (np.array([0.2, 0.7]), np.array([True, False]))
    assert score_auroc([good]) == 1.0
    assert score_auroc([bad]) == 0.0
    assert score_auroc([good, bad]) == 2 / 3  # 2 right pairs of 3; none across plans
    assert score_auroc([(np.array([0.5, 0.5]), np.array([True, False]))]) == 0.5
    assert score_auroc([(np.array([0.5]), np.array([True]))]) is None


def test_evaluate_base_reports_the_ranking_beside_the_success():
    torch.manual_seed(0)
    policy = GraspPolicy(TINY).eval()
    out = evaluate_base(
        policy,
        ["proc/box_000"],
        2,
        8,
        seed=0,
        cloud_kinds=("full",),
        dataset_dir=None,
        progress=False,
    )
    r = out["clouds"]["full"]
    assert out["scenes"] == 2 and out["grasps_per_scene"] == 8
    assert 0.0 <= r["top4_success"] <= r["top4_oracle"] <= 1.0
    assert r["score_auroc"] is None or 0.0 <= r["score_auroc"] <= 1.0
    reasons = r["raw_reasons"]
    assert abs(sum(reasons.values()) - 1) < 1e-9 and reasons["ok"] == r["raw_success"]


def test_a_cloud_the_policy_cannot_use_is_skipped_with_a_warning():
    policy = GraspPolicy(TINY).eval()
    scene = make_scenes(["proc/box_000"], 1, seed=0)[0]
    warnings = []
    assert encode_or_skip(policy, np.zeros((10, 3)), scene, "partial", warnings.append) is None
    assert len(warnings) == 1 and "proc/box_000 (partial) skipped" in warnings[0]
    cloud = scene.cloud("full", scene.executor())
    assert (
        encode_or_skip(policy, cloud, scene, "full", warnings.append) is not None
        and len(warnings) == 1
    )


def test_scenes_execute_with_the_protocol_they_are_given():
    from icgrasp_ros.sim.executor import Protocol

    strict = Protocol(hold_time=0.5)
    assert (
        make_scenes(["proc/box_000"], 1, seed=0, protocol=strict)[0].executor().protocol == strict
    )
    assert make_scenes(["proc/box_000"], 1, seed=0)[0].executor().protocol == Protocol()
