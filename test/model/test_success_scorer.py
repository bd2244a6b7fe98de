"""The success scorer (success_scorer.py, scorer_training.py): the fit, invariance of its
features, the checkpoint round trip, the ranking, and the resumable outcome collection."""

import numpy as np
import pytest
import torch
from ros_helpers import TINY

from icgrasp_ros.geometry import make_pose, random_rotations
from icgrasp_ros.model.policy import GraspPolicy
from icgrasp_ros.model.success_scorer import CUES, feature_dim, fit_scorer, grasp_features
from icgrasp_ros.planning.ranking import clear_against_cloud, rank_against_cloud
from icgrasp_ros.sim.objects import load_object, resolve_objects
from icgrasp_ros.training.scorer import collect_outcomes, fit_outcomes, shifted_copies


@pytest.fixture(scope="module")
def planned():
    """An untrained tiny policy, a mug's cloud, and 8 grasps planned and cleared on it with their
    cues."""
    torch.manual_seed(0)
    policy = GraspPolicy(TINY).eval()
    cloud, _ = load_object("proc/mug_001").sample_surface(400, np.random.default_rng(0))
    poses, widths = policy.plan(cloud, 8, seed=0)
    return (policy, cloud, *clear_against_cloud(cloud, poses, widths, seed=0))


def test_the_fit_orders_grasps_by_the_feature_that_decides_them():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(400, 5))
    y = (x[:, 2] + 0.3 * rng.normal(size=400)) > 0
    prob = fit_scorer(x, y).probability(x)
    assert np.corrcoef(prob, x[:, 2])[0, 1] > 0.9
    assert ((prob > 0.5) == y).mean() > 0.85
    with pytest.raises(ValueError, match="both outcomes"):
        fit_scorer(x, np.ones(400, bool))


def test_scorer_features_are_invariant_to_moving_cloud_and_grasps_together(planned):
    policy, cloud, refined, cues = planned
    rng = np.random.default_rng(1)
    g = make_pose(random_rotations(1, rng)[0], rng.uniform(-0.5, 0.5, 3))
    moved = cloud @ g[:3, :3].T + g[:3, 3]
    before = grasp_features(
        policy, policy.encode_cloud(cloud, 0), refined.poses, refined.widths, cues
    )
    after = grasp_features(
        policy, policy.encode_cloud(moved, 0), g @ refined.poses, refined.widths, cues
    )
    assert before.shape == (8, feature_dim(TINY.channels, TINY.l_max))
    np.testing.assert_allclose(after, before, atol=1e-4)
    assert np.abs(before[:, len(CUES) :]).max() > 1e-3  # not trivially zero


def test_a_checkpoint_keeps_its_scorer_and_one_without_says_so(planned, tmp_path):
    policy, cloud, refined, cues = planned
    encoded = policy.encode_cloud(cloud, 0)
    with pytest.raises(ValueError, match="no success scorer"):
        policy.success_probability(encoded, refined.poses, refined.widths, cues)
    feats = grasp_features(policy, encoded, refined.poses, refined.widths, cues)
    scored = GraspPolicy(TINY).eval()
    scored.load_state_dict(policy.state_dict(), strict=False)
    scored.attach_scorer(fit_scorer(feats, np.arange(8) % 2 == 0))
    scored.save(tmp_path / "scored.pt")
    loaded = GraspPolicy.load(tmp_path / "scored.pt")
    assert loaded.config.success_scorer
    np.testing.assert_allclose(
        loaded.success_probability(
            loaded.encode_cloud(cloud, 0), refined.poses, refined.widths, cues
        ),
        scored.success_probability(encoded, refined.poses, refined.widths, cues),
        atol=1e-6,
    )


@pytest.mark.parametrize("favoured", [0, 1])
def test_ranking_follows_the_scorer_and_puts_colliding_grasps_last(favoured):
    """Two clear grasps on two blobs and one inside a blob (collides): the scorer's favourite of
    the clear two comes first whichever it is, the colliding one last."""
    down = np.diag([1.0, -1.0, -1.0])
    tcps = [np.array([0.0, 0.0, 0.3]), np.array([0.3, 0.0, 0.3])]
    rng = np.random.default_rng(1)
    cloud = np.concatenate(
        [t + rng.normal(0, 0.002, (30, 3)) for t in tcps] + [rng.normal(0, 0.01, (200, 3))]
    )
    poses = np.stack(
        [make_pose(down, t + [0.0, 0.0, 0.1]) for t in tcps] + [make_pose(down, np.zeros(3))]
    )
    prob = np.zeros(3)
    prob[favoured] = 0.9
    prob[2] = 0.99  # the scorer likes it, but it collides
    ranked, _, scores, clear = rank_against_cloud(
        cloud,
        poses,
        np.full(3, 0.04),
        seed=0,
        # input order
        success_of=lambda P, W, C: prob.copy(),
    )
    assert list(clear) == [True, True, False]
    assert scores[0] == pytest.approx(0.9) and scores[-1] < 0
    np.testing.assert_allclose(ranked[0, :3, 3], poses[favoured, :3, 3], atol=0.02)
    # with a context of equal affinity to both, the scorer still decides
    ranked, _, scores, _ = rank_against_cloud(
        cloud,
        poses,
        np.full(3, 0.04),
        seed=0,
        success_of=lambda P, W, C: prob.copy(),
        affinity_of=lambda P, W: np.zeros(len(P)),
    )
    assert scores[0] == pytest.approx(0.5 * (0.9 + 0.5))
    np.testing.assert_allclose(ranked[0, :3, 3], poses[favoured, :3, 3], atol=0.02)


def test_outcome_collection_resumes_where_it_stopped_and_refuses_other_settings(tmp_path):
    # a trained ϕ: an untrained one leaves hardly any grasp clear
    policy = GraspPolicy.load("base")
    names = ["proc/box_000", "proc/cylinder_000"]
    path = tmp_path / "outcomes.npz"
    whole = collect_outcomes(
        policy, names, 2, seed=0, path=tmp_path / "whole.npz", num_grasps=6, progress=False
    )
    collect_outcomes(policy, names, 1, seed=0, path=path, num_grasps=6, progress=False)
    resumed = collect_outcomes(policy, names, 2, seed=0, path=path, num_grasps=6, progress=False)
    for key in ("features", "success", "plan"):
        np.testing.assert_array_equal(resumed[key], whole[key])
    assert len(np.unique(whole["plan"])) >= 3 and len(whole["success"]) > 0
    with pytest.raises(ValueError, match="other settings"):
        collect_outcomes(policy, names, 2, seed=1, path=path, num_grasps=6, progress=False)
    path.write_bytes(b"not an npz")
    with pytest.raises(ValueError, match="not a readable outcome file"):
        collect_outcomes(policy, names, 2, seed=0, path=path, num_grasps=6, progress=False)


def test_fit_report_measures_the_ranking_on_the_collected_plans():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(400, 3))
    plans = np.repeat(np.arange(50), 8)
    shifted = np.tile(np.arange(8) >= 4, 50)
    outcomes = {"features": x, "success": x[:, 0] > 0, "plan": plans, "shifted": shifted}
    _, report = fit_outcomes(outcomes, l2=1e-3)
    assert report["fit_auroc"] > 0.9 and report["plans"] == 50 and report["grasps"] == 400
    # the held-out report fits without the last scenes' plans (25 scenes of 2 kinds here)
    assert report["heldout_scenes"] == 5 and report["heldout"]["partial"]["auroc"] > 0.9
    assert report["shifted"] == 200
    # a scorer that has learned nothing orders the held-out plans about as well as chance
    noise = {**outcomes, "success": rng.random(400) > 0.5}
    _, chance = fit_outcomes(noise, l2=1e-3)
    assert abs(chance["heldout"]["original_samples"]["auroc"] - 0.5) < 0.2


def test_shifted_copies_move_1_to_3_cm_along_the_approach_either_way():
    rng = np.random.default_rng(0)
    poses = np.repeat(make_pose(random_rotations(1, rng)[0], [0.1, 0.0, 0.2])[None], 200, axis=0)
    moved = shifted_copies(poses, rng)
    step = moved[:, :3, 3] - poses[:, :3, 3]
    along = np.einsum("ni,ni->n", step, poses[:, :3, 2])
    np.testing.assert_allclose(np.linalg.norm(step, axis=1), np.abs(along), atol=1e-12)
    assert (np.abs(along) >= 0.01).all() and (np.abs(along) <= 0.03).all()
    assert (along > 0).any() and (along < 0).any()
    np.testing.assert_array_equal(moved[:, :3, :3], poses[:, :3, :3])


def test_procedural_index_ranges_select_those_instances_of_every_family():
    names = resolve_objects("proc:10-11")
    assert len(names) == 2 * len(resolve_objects("proc:1"))
    assert all(n.endswith(("_010", "_011")) for n in names)


def test_table_outcomes_are_collected_beside_floating_ones_and_recorded(tmp_path):
    policy = GraspPolicy.load("base")
    names = ["proc/box_005", "proc/bottle_000"]
    kinds = ("partial", "table")
    path = tmp_path / "t.npz"
    out = collect_outcomes(policy, names, 2, 0, path, num_grasps=16, progress=False, kinds=kinds)
    table_plans = out["plan"] % len(kinds) == 1
    assert table_plans.any() and (~table_plans).any()  # both kinds collected, told apart
    assert len(out["success"]) == len(out["features"]) > 0
    with pytest.raises(ValueError, match="other settings"):  # the kinds are part of the file
        collect_outcomes(policy, names, 2, 0, path, num_grasps=16, progress=False)
    shifted = collect_outcomes(
        policy, names, 2, 0, tmp_path / "s.npz", 16, progress=False, kinds=kinds, shifts=True
    )
    assert shifted["shifted"].any() and (~shifted["shifted"]).any()
    # the originals are cleared and executed as without the copies
    np.testing.assert_array_equal(shifted["success"][~shifted["shifted"]], out["success"])
