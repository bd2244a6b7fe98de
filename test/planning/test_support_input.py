"""The planner gives a policy trained with the table under the object that table, and only it."""

import numpy as np
import torch
from tiny_policy import tiny_config

from icgrasp_ros.model.policy import GraspPolicy
from icgrasp_ros.planning.context_store import ContextStore
from icgrasp_ros.planning.planner import GraspPlanner

PLANE = np.array([0.0, 0.0, 1.0, 0.0])


def _encoded_points(margin: float, plane: np.ndarray | None) -> list[np.ndarray]:
    torch.manual_seed(0)
    policy = GraspPolicy(tiny_config(flow_steps=2, support_margin=margin)).eval()
    seen = []
    encode = policy.encode_cloud
    policy.encode_cloud = lambda points, seed=0, **kw: (
        seen.append(points) or encode(points, seed, **kw)
    )
    cloud = np.random.default_rng(0).uniform([-0.03, -0.03, 0.0], [0.03, 0.03, 0.06], (300, 3))
    GraspPlanner(policy, ContextStore(None), learned_steering=False).plan(cloud, 4, 2, 0, plane)
    return seen


def test_a_policy_trained_with_the_table_gets_it_under_the_object():
    (points,) = _encoded_points(0.03, PLANE)
    assert len(points) == 450 and np.allclose(points[300:, 2], 0.0)


def test_a_policy_trained_without_it_or_a_plan_without_a_plane_gets_the_cloud():
    assert [len(p) for p in _encoded_points(0.0, PLANE)] == [300]
    assert [len(p) for p in _encoded_points(0.03, None)] == [300]


def test_only_the_shipped_table_checkpoint_takes_the_table():
    assert GraspPolicy.load("table").config.support_margin > 0
    assert GraspPolicy.load("table").success_scorer is not None
    for name in ("base", "incontext"):
        assert GraspPolicy.load(name).config.support_margin == 0
