"""The plan profile: stages from the plan's trace, the flow's evaluations and their parts."""

import numpy as np
import pytest
import torch
from tiny_policy import tiny_config

from icgrasp_ros.bench.profile import profile_plan, profile_table
from icgrasp_ros.model.policy import GraspPolicy
from icgrasp_ros.planning.context_store import ContextStore
from icgrasp_ros.planning.planner import GraspPlanner


@pytest.mark.parametrize(
    ("sampler", "steps", "evaluations"), [("euler", 3, 3), ("heun", 3, 5), ("euler", 0, 2)]
)
def test_the_profile_counts_the_flows_evaluations_and_leaves_the_policy_as_it_was(
    sampler, steps, evaluations
):
    """Steps 0 plan at the checkpoint's own count (the tiny policy's 2)."""
    torch.manual_seed(0)
    policy = GraspPolicy(tiny_config(flow_steps=2)).eval()
    planner = GraspPlanner(policy, ContextStore(None), sampler=sampler, learned_steering=False)
    cloud = np.random.default_rng(0).normal(scale=0.03, size=(300, 3))
    out = profile_plan(planner, cloud, num_grasps=4, steps=steps, repeats=2)
    assert out["evaluations_per_plan"] == evaluations
    assert list(out["stages"]) == planner.plan(cloud, 4, steps, 0).trace.names()
    assert 0 < out["stages"]["flow"]["share"] < 1 and out["plan_p50_ms"] > 0
    parts = out["evaluation_parts"]
    assert parts["gather from the scene"]["ms"] > 0 and parts["flow head"]["ms"] > 0
    assert sum(p["ms"] for p in parts.values()) == pytest.approx(out["evaluation_p50_ms"], 0.2)
    assert "displacement" not in vars(policy)  # the timing shim is gone
    assert not policy.flow_head._forward_hooks and not policy.gripper_encoder._forward_hooks
    table = profile_table(out)
    assert "| `flow` |" in table and "| gather from the scene |" in table


def test_the_scene_obstacles_are_the_clutter_around_the_profiled_object():
    from icgrasp_ros.bench.plan import profile_cloud, scene_obstacles

    obstacles = scene_obstacles(6000)
    mug = profile_cloud(2048)
    # the table is segmented away and the mug's own points are not obstacles
    assert 0 < len(obstacles) < 6000
    assert obstacles[:, 2].min() > mug[:, 2].min() - 0.01
    gap = np.linalg.norm(obstacles[:, None] - mug[None, ::8], axis=-1).min()
    assert gap > 0.005
    torch.manual_seed(0)
    policy = GraspPolicy(tiny_config(flow_steps=2)).eval()
    planner = GraspPlanner(policy, ContextStore(None), scene_collision=True)
    out = profile_plan(planner, mug, num_grasps=4, steps=2, repeats=1, obstacles=obstacles)
    assert "collide" in out["stages"]
