"""The one steering decision: registration where its fit holds, the learned locator where the fit
is poor (a mirrored, chiral fixture no rigid motion lands on its context) or ambiguous."""

import numpy as np
import pytest
import torch
from motions import MovedNoise as _MovedNoise
from motions import moved_points as moved
from motions import random_motion as motion
from tiny_policy import tiny_config

from icgrasp_ros.geometry import gripper, make_pose
from icgrasp_ros.model.context_scorer import ContextScorer, phi_fingerprint
from icgrasp_ros.model.irreps import num_components
from icgrasp_ros.model.policy import GraspPolicy
from icgrasp_ros.planning.context_store import ContextEntry, ContextStore
from icgrasp_ros.planning.learned_steering import entry_features
from icgrasp_ros.planning.planner import GraspPlanner
from icgrasp_ros.planning.registration import Registration
from icgrasp_ros.planning.stages.propose import NOT_STEERED
from icgrasp_ros.planning.steering_decision import (
    LOCATOR,
    REGISTRATION,
    TransferFit,
    decide,
    rival_ratio,
)
from icgrasp_ros.sim.objects import GraspObject
from icgrasp_ros.sim.shapes import box_at

TINY = tiny_config(flow_steps=3, context=True)
MovedNoise = lambda policy, R: _MovedNoise(policy, R, TINY.noise_std)
MIRROR = np.diag([-1.0, 1.0, 1.0])


@pytest.fixture(scope="module")
def chiral():
    """A tiny policy, a scorer on its ϕ and a chiral fixture (three arms of 12, 7 and 4 cm
    along +x, +y, +z): no rotation lands its mirror image on it."""
    torch.manual_seed(0)
    policy = GraspPolicy(TINY).eval()
    torch.manual_seed(1)
    scorer = ContextScorer(4 * num_components(TINY.l_max) * TINY.channels, 32, 16)
    scorer.fingerprint = phi_fingerprint(policy)
    arms = [
        box_at(np.array([0.12, 0.02, 0.02]), np.array([0.06, 0.0, 0.0])),
        box_at(np.array([0.02, 0.07, 0.02]), np.array([0.0, 0.035, 0.0])),
        box_at(np.array([0.02, 0.02, 0.04]), np.array([0.0, 0.0, 0.02])),
    ]
    obj = GraspObject("chiral", [np.asarray(a.vertices) for a in arms], 0.1, {})
    cloud, _ = obj.sample_surface(600, np.random.default_rng(0))
    return policy, scorer.eval(), cloud


def planner_with(policy, scorer, context_cloud, **kw) -> GraspPlanner:
    """Two context grasps on ``context_cloud`` (on the long arm), the locator ``scorer``, and a
    rule that hands a fit above 4 mm or with a rival within 1.1 to it."""
    store = ContextStore(None, capacity=8)
    for x in (0.08, 0.10):
        pose = make_pose(np.eye(3), np.array([x, 0.0, -gripper.TCP_Z]))
        store.add(ContextEntry(context_cloud.astype(np.float32), pose, 0.03, "w", True))
    rule = dict(steer_max_residual=0.004, steer_min_rival=1.1)
    planner = GraspPlanner(policy, store, learned_steering=False, transfer_t=0.9, **rule, **kw)
    planner.steering = scorer
    return planner


def test_decide_takes_the_locator_for_a_poor_or_ambiguous_fit():
    rule = lambda fit, locator=True: decide(fit, locator, 0.004, 1.1).kind
    assert rule(TransferFit(0.002, 3.0)) == REGISTRATION
    assert rule(TransferFit(0.006, 3.0)) == LOCATOR  # poor
    assert rule(TransferFit(0.002, 1.05)) == LOCATOR  # ambiguous
    assert rule(TransferFit(0.006, 1.05), locator=False) == REGISTRATION
    assert "poor fit (residual 6.0 mm" in decide(TransferFit(0.006, 3.0), True, 0.004, 1.1).reason


def test_a_rival_is_an_alternative_that_carries_the_grasp_elsewhere():
    grasp = make_pose(np.eye(3), np.zeros(3))
    shift = lambda d: make_pose(np.eye(3), np.array([d, 0.0, 0.0]))
    near, far = Registration(shift(0.01), 0.0101), Registration(shift(0.05), 0.0105)
    reg = Registration(np.eye(4), 0.01, alternatives=(near, far))
    assert rival_ratio(reg, grasp) == pytest.approx(1.05)
    assert rival_ratio(Registration(np.eye(4), 0.01, alternatives=(near,)), grasp) == np.inf


def test_a_mirrored_context_hands_the_plan_to_the_locator(chiral):
    policy, scorer, cloud = chiral
    T = motion(2)
    same = planner_with(policy, scorer, moved(cloud, T)).plan(cloud, 6, 3, 0)
    assert same.trace["transfer"].notes["decision"].startswith(REGISTRATION)
    assert "steer" not in same.trace.names() or not same.trace["steer"].dropped
    mirrored = planner_with(policy, scorer, moved(cloud @ MIRROR, T)).plan(cloud, 6, 3, 0)
    notes = mirrored.trace["transfer"].notes
    assert notes["decision"].startswith(LOCATOR) and notes["residual_mm"] > 4.0
    assert mirrored.trace["steer"].dropped[NOT_STEERED] > 0  # the locator chose among more
    assert mirrored.trace["flow"].grasps_in >= 6 * 4  # steer_factor times as many, from noise


def test_the_locator_score_is_invariant_to_moving_the_context_scene(chiral):
    policy, scorer, cloud = chiral
    entry = lambda T: ContextEntry(
        moved(cloud, T).astype(np.float32),
        T @ make_pose(np.eye(3), np.array([0.09, 0.0, -gripper.TCP_Z])),
        0.03,
        "w",
        True,
    )
    queries = entry_features(policy, [entry(np.eye(4))])[0]  # (2, D): both jaw twins
    here, there = (entry_features(policy, [entry(motion(s))]) for s in (5, 6))
    np.testing.assert_allclose(here, there, atol=2e-4)
    np.testing.assert_allclose(
        scorer.scores(queries, here), scorer.scores(queries, there), atol=1e-4
    )


def test_the_grasps_the_locator_steers_move_with_the_cloud(chiral):
    policy, scorer, cloud = chiral
    T = motion(3)
    context = cloud @ MIRROR
    plan = lambda R, pts: planner_with(MovedNoise(policy, R), scorer, context).plan(pts, 6, 3, 4)
    base, other = plan(np.eye(3), cloud), plan(T[:3, :3], moved(cloud, T))
    assert other.trace["transfer"].notes["decision"].startswith(LOCATOR)
    expected = gripper.tcp_positions(T @ base.poses)
    gap = np.linalg.norm(expected[:, None] - gripper.tcp_positions(other.poses)[None], axis=-1)
    assert gap.min(1).max() < 1e-3
