"""Stored failures steer away: a grasp on a failure loses score, a distant one keeps it."""

import numpy as np
import pytest
import torch
from tiny_policy import tiny_config

from icgrasp_ros.geometry import gripper, make_pose
from icgrasp_ros.model.policy import GraspPolicy
from icgrasp_ros.planning.context_affinity import HALF_TURN
from icgrasp_ros.planning.context_store import ContextEntry, ContextStore
from icgrasp_ros.planning.planner import GraspPlanner
from icgrasp_ros.planning.stages.avoid import NEAR, PENALTY, failure_kernel
from icgrasp_ros.sim.objects import load_object


def rot_z(deg: float) -> np.ndarray:
    a = np.radians(deg)
    return np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])


def test_the_kernel_is_one_on_a_failure_and_falls_off_with_distance_and_angle():
    failure = make_pose(np.eye(3), np.zeros(3))[None]
    grasps = np.stack(
        [
            failure[0],
            failure[0] @ HALF_TURN,  # the same grasp, fingers swapped
            make_pose(np.eye(3), [0.01, 0.0, 0.0]),
            make_pose(np.eye(3), [0.05, 0.0, 0.0]),
            make_pose(rot_z(15.0), np.zeros(3)),
            make_pose(rot_z(90.0), np.zeros(3)),
        ]
    )
    k = failure_kernel(grasps, failure, 0.01, 15.0)
    assert k[:2] == pytest.approx([1.0, 1.0])
    assert k[2] == pytest.approx(np.exp(-0.5)) and k[4] == pytest.approx(np.exp(-0.5))
    assert k[3] < 1e-5 and k[5] < 1e-5
    assert not failure_kernel(grasps, np.zeros((0, 4, 4)), 0.01, 15.0).any()


@pytest.fixture(scope="module")
def policy():
    torch.manual_seed(0)
    return GraspPolicy(tiny_config(flow_steps=2)).eval()


@pytest.fixture(scope="module")
def cloud():
    pts, _ = load_object("proc/mug_002").sample_surface(700, np.random.default_rng(0))
    return pts


def test_a_stored_failure_lowers_a_grasp_at_its_pose_and_leaves_a_distant_one(policy, cloud):
    first = GraspPlanner(policy, ContextStore(None), context_size=0).plan(cloud, 16, 2, 0)
    failed = first.poses[0]
    store = ContextStore(None)
    store.add(ContextEntry(cloud.astype(np.float32), failed, 0.05, "world", False))
    plans = {
        n: GraspPlanner(policy, store, context_size=0, avoid_failures=n).plan(cloud, 16, 2, 0)
        for n in (0, 8)
    }
    off, on = plans[0], plans[8]
    assert "avoid" in on.trace.names() and "avoid" not in off.trace.names()
    score_on = {tuple(np.round(P[:3, 3], 9)): s for P, s in zip(on.poses, on.scores)}
    lowered = kept = 0
    for P, s in zip(off.poses, off.scores):
        d = np.linalg.norm(gripper.tcp_positions(P[None]) - gripper.tcp_positions(failed[None]))
        now = score_on[tuple(np.round(P[:3, 3], 9))]
        if d < 1e-3:
            assert now == pytest.approx(s - PENALTY, abs=0.05)
            lowered += 1
        elif d > 0.05:
            assert now == pytest.approx(s, abs=1e-6)
            kept += 1
    assert lowered >= 1 and kept >= 1
    assert on.trace["avoid"].flagged.get(NEAR, 0) >= 1
    # it no longer comes first
    assert not np.allclose(on.poses[0], failed)


def test_a_success_that_failed_since_is_no_start_for_the_flow(policy, cloud):
    from icgrasp_ros.planning.stages.propose import FAILED_HERE

    pose = make_pose(np.eye(3), cloud[5] - [0.0, 0.0, gripper.TCP_Z])
    far = make_pose(np.eye(3), cloud[np.argmax(np.linalg.norm(cloud - cloud[5], axis=1))])
    for failure, dropped in ((pose, 1), (far, 0)):
        store = ContextStore(None)
        store.add(ContextEntry(cloud.astype(np.float32), pose, 0.05, "world", True))
        store.add(ContextEntry(cloud.astype(np.float32), failure, 0.05, "world", False))
        planner = GraspPlanner(policy, store, learned_steering=False, avoid_failures=8)
        plan = planner.plan(cloud, 8, 2, 0)
        assert plan.trace["transfer"].dropped.get(FAILED_HERE, 0) == dropped
        assert "recall" in plan.trace.names()
