"""Learned context steering in the planner: the steered plan moves with the cloud, a scorer
trained on one object keeps grasps on the context's part, and transfer turns it off."""

from pathlib import Path

import numpy as np
import pytest
import torch
from motions import MovedNoise as _MovedNoise
from motions import moved_points as moved
from motions import random_motion as motion
from tiny_policy import tiny_config

from icgrasp_ros.geometry import gripper, make_pose, random_rotations
from icgrasp_ros.model.context_scorer import ContextScorer, phi_fingerprint
from icgrasp_ros.model.irreps import num_components
from icgrasp_ros.model.policy import GraspPolicy
from icgrasp_ros.planning.context_store import ContextEntry, ContextStore
from icgrasp_ros.planning.learned_steering import (
    best_order,
    entry_features,
    resample,
    steering_logits,
)
from icgrasp_ros.planning.planner import GraspPlanner
from icgrasp_ros.sim.dataset import file_for, load_object_grasps
from icgrasp_ros.sim.objects import load_object
from icgrasp_ros.sim.regions import enclosed_points, grasp_hits, named_region_mask
from icgrasp_ros.training.steering import fit
from icgrasp_ros.training.steering_bank import Bank, cloud_features, hit_matrix

DATASET = Path(__file__).resolve().parents[2] / "data" / "grasps"
TINY = tiny_config(flow_steps=3, context=True)
MovedNoise = lambda policy, R: _MovedNoise(policy, R, TINY.noise_std)


@pytest.fixture(scope="module")
def tiny():
    torch.manual_seed(0)
    policy = GraspPolicy(TINY).eval()
    torch.manual_seed(1)
    scorer = ContextScorer(4 * num_components(TINY.l_max) * TINY.channels, 32, 16)
    scorer.fingerprint = phi_fingerprint(policy)
    pts, _ = load_object("proc/mug_002").sample_surface(400, np.random.default_rng(0))
    return policy, scorer.eval(), pts


def steered_planner(policy, scorer, cloud, **kw) -> GraspPlanner:
    store = ContextStore(None, capacity=16)
    for i in (3, 150):
        pose = make_pose(np.eye(3), cloud[i] - [0.0, 0.0, gripper.TCP_Z])
        store.add(ContextEntry(cloud.astype(np.float32), pose, 0.05, "world", True))
    planner = GraspPlanner(policy, store, learned_steering=False, **kw)
    planner.steering = scorer
    return planner


def test_the_steered_plan_moves_with_the_cloud(tiny):
    policy, scorer, cloud = tiny
    T = motion(3)
    plan = lambda R, pts, **kw: steered_planner(
        MovedNoise(policy, R), scorer, cloud, transfer_t=0.0, **kw
    ).plan(pts, 8, steps=3, seed=4)
    base = plan(np.eye(3), cloud)
    other = plan(T[:3, :3], moved(cloud, T))
    expected = gripper.tcp_positions(T @ base.poses)
    gap = np.linalg.norm(expected[:, None] - gripper.tcp_positions(other.poses)[None], axis=-1)
    assert gap.min(1).max() < 1e-3
    unsteered = plan(np.eye(3), cloud, steer_factor=1, steer_rounds=1)
    tcp = lambda plan: np.sort(gripper.tcp_positions(plan.poses), axis=0)
    assert not np.allclose(tcp(unsteered), tcp(base))  # it kept others


def test_transfer_on_leaves_the_plan_as_without_a_scorer(tiny):
    policy, scorer, cloud = tiny
    with_scorer = steered_planner(policy, scorer, cloud, transfer_t=0.9).plan(cloud, 6, 3, 0)
    planner = steered_planner(policy, scorer, cloud, transfer_t=0.9)
    planner.steering = None
    np.testing.assert_allclose(with_scorer.poses, planner.plan(cloud, 6, 3, 0).poses)


def test_a_scorer_of_other_weights_is_refused(tiny):
    policy, scorer, cloud = tiny
    torch.manual_seed(9)
    other = GraspPolicy(TINY).eval()
    with pytest.raises(ValueError, match="trained on ϕ weights"):
        GraspPlanner(other, ContextStore(None), learned_steering=False).steering = scorer
    planner = steered_planner(policy, scorer, cloud, transfer_t=0.0)
    planner.policy = other
    with pytest.raises(ValueError, match="trained on ϕ weights"):
        planner.plan(cloud, 4, steps=2, seed=0)


@pytest.fixture(scope="module")
def hammer():
    """The shipped policy's ϕ and a scorer trained for a few hundred steps on proc/hammer_000
    with its two parts (handle, head) as the target regions."""
    policy = GraspPolicy.load("incontext")
    obj = load_object("proc/hammer_000")
    grasps = load_object_grasps(file_for(DATASET, obj.name)).grasps
    rng = np.random.default_rng(0)
    idx = rng.choice(len(grasps), 96, replace=False)
    poses, widths = grasps.poses[idx], grasps.widths[idx]
    clouds = [obj.sample_surface(1024, rng)[0] for _ in range(2)]
    f = [cloud_features(policy, c, poses, widths, i) for i, c in enumerate(clouds)]
    enclosed = [np.flatnonzero(enclosed_points(clouds[0], T, w)) for T, w in zip(poses, widths)]
    parts = np.stack([named_region_mask(obj, clouds[0], p) for p in ("handle", "head")])
    hits = hit_matrix(enclosed, parts)[None]
    bank = Bank([obj.name], f[0][None], f[1][None], f[1][None], np.array([False]), hits)
    cfg = dict(hidden=64, embed=32, lr=3e-3, weight_decay=0.0, episodes=8, queries=48)
    scorer, _ = fit(bank, phi_fingerprint(policy), {**cfg, "max_context": 4}, 0, 300)
    return policy, scorer, obj


def hammer_surface(obj, seed):
    """The verified grasps of ``obj``, a new surface sampling and which grasps hit a part of it
    (``on(part)``, over the verified grasps, or ``on(part, poses, widths)``)."""
    grasps = load_object_grasps(file_for(DATASET, obj.name)).grasps
    surface, _ = obj.sample_surface(1024, np.random.default_rng(seed))
    on = lambda part, P=grasps.poses, W=grasps.widths: grasp_hits(
        surface, named_region_mask(obj, surface, part), P, W
    )
    return grasps, surface, on


def test_context_on_one_part_keeps_grasps_on_that_part(hammer):
    """Registration off: candidates are the hammer's verified grasps on a new cloud in a new
    pose; two handle grasps as context (another pose, another sampling) keep mostly handle
    grasps, and the same count of head grasps keeps mostly head grasps."""
    policy, scorer, obj = hammer
    grasps, surface, hits = hammer_surface(obj, 5)
    rng = np.random.default_rng(6)
    handle, head = hits("handle"), hits("head")
    T, T_ctx = motion(11), motion(12)
    cand = rng.choice(len(handle), 128, replace=False)
    encoded = policy.encode_cloud(moved(surface, T), 1)
    context_cloud = moved(obj.sample_surface(1024, rng)[0], T_ctx).astype(np.float32)

    def kept_on_handle(part):
        entries = [
            ContextEntry(context_cloud, T_ctx @ grasps.poses[i], grasps.widths[i], "w", True)
            for i in rng.choice(np.flatnonzero(part), 2, replace=False)
        ]
        P, W = T @ grasps.poses[cand], grasps.widths[cand]
        logits = steering_logits(policy, scorer, encoded, P, W, entry_features(policy, entries))
        kept = best_order(logits, 32)
        return handle[cand][kept].mean()

    base = handle[cand].mean()
    assert kept_on_handle(handle) > base + 0.25
    assert kept_on_handle(head) < base - 0.15


def test_resampling_keeps_the_best_of_every_round_and_restarts_near_the_best(tiny):
    """Each round restarts near the ``seeds`` best so far; the result is the best of all the
    grasps drawn, by the logits on their union, best first."""
    policy, scorer, cloud = tiny
    encoded = policy.encode_cloud(cloud, 0)
    context = entry_features(policy, steered_planner(policy, scorer, cloud).store.entries())
    rng = np.random.default_rng(0)

    def draw(n):
        at = cloud[rng.choice(len(cloud), n)] - [0.0, 0.0, gripper.TCP_Z]
        return make_pose(random_rotations(n, rng), at), rng.uniform(0.02, 0.08, n)

    drawn, calls = [draw(16)], []

    def regenerate(best, r):
        calls.append((best, r))
        drawn.append(draw(16))
        return drawn[-1]

    poses, widths = resample(policy, scorer, encoded, context, drawn[0], regenerate, 8, 3, 4)
    assert [r for _, r in calls] == [1, 2] and len(widths) == 8
    first = steering_logits(policy, scorer, encoded, *drawn[0], context)
    np.testing.assert_allclose(calls[0][0][1], drawn[0][1][np.argsort(-first)[:4]])
    P, W = (np.concatenate(a) for a in zip(*drawn))
    best = np.argsort(-steering_logits(policy, scorer, encoded, P, W, context))[:8]
    np.testing.assert_allclose(widths, W[best])
    np.testing.assert_allclose(poses, P[best])


def test_planned_grasps_follow_the_context_part_with_registration_off(hammer):
    """The planner with the trained fixture, registration off, plans on a new cloud in a new
    pose: two handle grasps as context put more of its grasps on the handle than two head
    grasps do, and the resampling rounds move them further than selection alone."""
    policy, scorer, obj = hammer
    grasps, surface, on = hammer_surface(obj, 7)
    T, T_ctx = motion(21), motion(22)
    context_cloud = moved(obj.sample_surface(1024, np.random.default_rng(8))[0], T_ctx)

    def on_handle(part, rounds):
        store = ContextStore(None, capacity=16)
        for i in np.random.default_rng(3).choice(np.flatnonzero(on(part)), 2, replace=False):
            pose = T_ctx @ grasps.poses[i]
            cloud = context_cloud.astype(np.float32)
            store.add(ContextEntry(cloud, pose, grasps.widths[i], "w", True))
        planner = GraspPlanner(policy, store, transfer_t=0.0, learned_steering=False)
        planner.steering, planner.steer_rounds = scorer, rounds
        plan = planner.plan(moved(surface, T), 16, steps=10, seed=0)
        return on("handle", np.linalg.inv(T) @ plan.poses, plan.widths).mean()

    selected = {part: on_handle(part, 1) for part in ("handle", "head")}
    resampled = {part: on_handle(part, 4) for part in ("handle", "head")}
    assert selected["handle"] > selected["head"] + 0.3
    assert resampled["handle"] > resampled["head"] + 0.4
    assert resampled["handle"] > selected["handle"] + 0.1
