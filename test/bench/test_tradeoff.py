"""The quality/speed trade-off bench: one row per checkpoint, points, sampler and steps."""

import numpy as np
import torch
from tiny_policy import tiny_config

from icgrasp_ros.bench.sampler import Setting, bench_sampler, evaluations, markdown, with_points
from icgrasp_ros.model.policy import GraspPolicy


def _policy(**changes) -> GraspPolicy:
    torch.manual_seed(0)
    return GraspPolicy(tiny_config(flow_steps=2, **changes)).eval()


def test_with_points_changes_the_encoder_subset_and_shares_the_weights():
    policy = _policy()
    other = with_points(policy, 64)
    assert other.config.num_points == 64 and policy.config.num_points == 128
    assert other.flow_head is policy.flow_head and with_points(policy, 0) is policy
    cloud = np.random.default_rng(0).normal(scale=0.05, size=(400, 3))
    poses_a, _ = policy.plan(cloud, 4, seed=1)
    poses_b, _ = other.plan(cloud, 4, seed=1)
    assert not np.allclose(poses_a, poses_b)  # fewer points, another encoding


def test_rows_follow_the_settings_and_the_first_is_the_reference():
    policies = {"a": _policy(), "b": _policy(channels=4)}
    settings = (Setting("a", "euler", 2), Setting("b", "heun", 2, points=64, sample_factor=2))
    out = bench_sampler(policies, ["proc/box_005"], 1, 4, 0, settings, progress=False)
    first, second = out["rows"]
    assert (first["checkpoint"], first["channels"], first["points"]) == ("a", 8, 128)
    assert (second["checkpoint"], second["channels"], second["points"]) == ("b", 4, 64)
    assert second["evaluations"] == evaluations(2, "heun") == 3 and first["evaluations"] == 2
    assert (first["sample_factor"], second["sample_factor"]) == (1, 2)
    assert first["speedup"] == 1.0 and second["p50_ms"] > 0
    for key in ("raw_success", "raw_table", "first_success", "published_success"):
        assert 0.0 <= first[key] <= 1.0 and 0.0 <= second[key] <= 1.0
    assert markdown(out).count("\n") == 3
