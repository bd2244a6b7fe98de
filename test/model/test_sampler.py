"""The flow's samplers: Heun's few-step mode stays near the 20-step Euler grasps."""

import numpy as np
import pytest
import torch
from tiny_policy import tiny_config

from icgrasp_ros.geometry.gripper import tcp_positions
from icgrasp_ros.model.policy import GraspPolicy
from icgrasp_ros.sim.objects import load_object

FEW_STEPS = 5
MEDIAN_MM = 12.0  # the stated distance of the few-step mode from the 20-step grasps


@pytest.fixture(scope="module")
def base_and_cloud():
    torch.set_num_threads(1)
    points, _ = load_object("proc/mug_000").sample_surface(1024, np.random.default_rng(0))
    return GraspPolicy.load("base").eval(), points


def _offsets_mm(policy, cloud, sampler: str, steps: int) -> np.ndarray:
    reference = policy.plan(cloud, 64, seed=1, steps=20)[0]
    poses = policy.plan(cloud, 64, seed=1, steps=steps, sampler=sampler)[0]
    return 1000 * np.linalg.norm(tcp_positions(poses) - tcp_positions(reference), axis=1)


def test_heun_few_steps_stay_near_the_twenty_step_euler_grasps(base_and_cloud):
    heun = _offsets_mm(*base_and_cloud, "heun", FEW_STEPS)
    euler = _offsets_mm(*base_and_cloud, "euler", FEW_STEPS)
    assert np.median(heun) < MEDIAN_MM
    # second order: closer than Euler at the same step count
    assert np.quantile(heun, 0.9) < np.quantile(euler, 0.9)


def test_one_heun_step_is_the_euler_jump_and_unknown_samplers_are_refused():
    torch.manual_seed(0)
    policy = GraspPolicy(tiny_config()).eval()
    cloud = np.random.default_rng(0).normal(scale=0.03, size=(200, 3))
    euler = policy.plan(cloud, 4, seed=2, steps=1)
    heun = policy.plan(cloud, 4, seed=2, steps=1, sampler="heun")
    np.testing.assert_allclose(euler[0], heun[0]), np.testing.assert_allclose(euler[1], heun[1])
    assert not np.allclose(
        policy.plan(cloud, 4, 2, 3, sampler="heun")[0], policy.plan(cloud, 4, 2, 3)[0]
    )
    with pytest.raises(ValueError, match="sampler"):
        policy.plan(cloud, 4, seed=2, sampler="rk4")


def test_the_table_presets_few_euler_steps_stay_near_its_twenty_step_grasps(base_and_cloud):
    """The table preset plans at the step count its file names; with the same noise those
    grasps stay within MEDIAN_MM of the twenty-step ones, and the preset's count is few."""
    import yaml

    from icgrasp_ros.planning.config import REPO

    preset = yaml.safe_load((REPO / "config" / "planner_table.yaml").read_text())
    params = preset["/**"]["ros__parameters"]
    steps, sampler = params["flow_steps"], params.get("flow_sampler", "euler")
    offsets = _offsets_mm(
        GraspPolicy.load(params["checkpoint"]).eval(), base_and_cloud[1], sampler, steps
    )
    assert steps <= FEW_STEPS and np.median(offsets) < MEDIAN_MM
