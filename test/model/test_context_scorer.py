"""The learned context scorer: invariance to moving either scene with its grasps, checkpoints,
and the refusal of a policy with other ϕ weights."""

import numpy as np
import pytest
import torch
from tiny_policy import tiny_config

from icgrasp_ros.geometry import make_pose, random_rotations
from icgrasp_ros.model.context_scorer import ContextScorer, phi_fingerprint
from icgrasp_ros.model.irreps import num_components
from icgrasp_ros.model.policy import GraspPolicy
from icgrasp_ros.planning import learned_steering
from icgrasp_ros.planning.context_affinity import raw_descriptors
from icgrasp_ros.planning.context_store import ContextEntry
from icgrasp_ros.planning.learned_steering import entry_features, shipped_steering
from icgrasp_ros.sim.objects import load_object

TINY = tiny_config(flow_steps=3)


@pytest.fixture(scope="module")
def policy():
    torch.manual_seed(0)
    return GraspPolicy(TINY).eval()


@pytest.fixture(scope="module")
def scorer(policy, scene):
    torch.manual_seed(1)
    dim = 4 * num_components(TINY.l_max) * TINY.channels
    s = ContextScorer(dim, hidden=32, embed=16, fingerprint=phi_fingerprint(policy))
    current, _, poses, widths = scene
    s.standardise_on(torch.as_tensor(query_features(policy, current, poses, widths)))
    return s.eval()


@pytest.fixture(scope="module")
def scene():
    obj = load_object("rand/0810")
    rng = np.random.default_rng(0)
    current, _ = obj.sample_surface(400, rng)
    other, _ = obj.sample_surface(400, rng)
    # grasps whose fingertip centres sit on cloud points, random orientations
    idx = rng.choice(len(current), 24, replace=False)
    R = random_rotations(24, rng)
    poses = make_pose(R, current[idx] - R[:, :, 2] * 0.1034)
    return current, other, poses, np.full(24, 0.04)


def motion(seed):
    rng = np.random.default_rng(seed)
    return make_pose(random_rotations(1, rng)[0], rng.uniform(-0.3, 0.3, 3))


def query_features(policy, cloud, poses, widths, seed=3):
    q = policy.grasp_queries(policy.encode_cloud(cloud, seed), poses, widths)
    return raw_descriptors(q).astype(np.float32)


def entry(cloud, pose, width=0.04) -> ContextEntry:
    return ContextEntry(cloud.astype(np.float32), pose, width, "world", True)


def logits(policy, scorer, scene, T_current=np.eye(4), T_context=np.eye(4), ctx=(0, 5)):
    current, other, poses, widths = scene
    moved = current @ T_current[:3, :3].T + T_current[:3, 3]
    q = query_features(policy, moved, T_current @ poses, widths)
    entries = [
        entry(other @ T_context[:3, :3].T + T_context[:3, 3], T_context @ poses[i]) for i in ctx
    ]
    return scorer.scores(q, entry_features(policy, entries))


def test_scores_are_invariant_to_moving_the_context_scene_with_its_grasp(policy, scorer, scene):
    base = logits(policy, scorer, scene)
    moved = logits(policy, scorer, scene, T_context=motion(1))
    assert np.ptp(base) > 1e-2  # the scores tell grasps apart
    np.testing.assert_allclose(moved, base, atol=2e-3 * np.ptp(base))


def test_scores_are_invariant_to_moving_the_current_scene_with_its_grasps(policy, scorer, scene):
    base = logits(policy, scorer, scene)
    moved = logits(policy, scorer, scene, T_current=motion(2))
    np.testing.assert_allclose(moved, base, atol=2e-3 * np.ptp(base))


def test_the_invariance_checks_can_fail(policy, scorer, scene):
    """Another context (other grasps) or grasps moved without their scene change the scores."""
    base = logits(policy, scorer, scene)
    other = logits(policy, scorer, scene, ctx=(7, 9))
    assert np.abs(other - base).max() > 0.05 * np.ptp(base)
    current, other_cloud, poses, widths = scene
    T = motion(2)
    q = query_features(policy, current, T @ poses, widths)  # grasps moved, the cloud not
    ctx = entry_features(policy, [entry(other_cloud, poses[i]) for i in (0, 5)])
    assert np.abs(scorer.scores(q, ctx) - base).max() > 0.05 * np.ptp(base)


def test_context_of_one_or_two_twins_and_no_context(policy, scorer, scene):
    current, other, poses, widths = scene
    q = query_features(policy, current, poses, widths)
    f = entry_features(policy, [entry(other, poses[0]), entry(other, poses[3])])
    assert f.shape == (2, 2, q.shape[1])
    assert scorer.scores(q, f).shape == (len(q),)
    assert scorer.scores(q, f[:, 0]).shape == (len(q),)
    np.testing.assert_allclose(scorer.scores(q, f[:0]), float(scorer.b.detach()))


def test_save_load_round_trip_and_a_mismatched_policy_is_refused(policy, scorer, scene, tmp_path):
    scorer.save(tmp_path / "s.pt", {"note": "x"})
    back = ContextScorer.load(tmp_path / "s.pt")
    current, other, poses, widths = scene
    q = query_features(policy, current, poses, widths)
    f = entry_features(policy, [entry(other, poses[0])])
    # the MLP is stored in half precision
    np.testing.assert_allclose(back.scores(q, f), scorer.scores(q, f), atol=2e-3)
    assert back.meta == {"note": "x"} and back.fingerprint == phi_fingerprint(policy)
    back.check(policy)
    torch.manual_seed(5)
    other_policy = GraspPolicy(TINY).eval()
    with pytest.raises(ValueError, match="trained on ϕ weights"):
        back.check(other_policy)
    assert shipped_steering(other_policy, tmp_path / "s.pt") is None
    assert shipped_steering(policy, tmp_path / "s.pt") is not None
    assert shipped_steering(policy, tmp_path / "absent.pt") is None
    (tmp_path / "bad.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="not a readable context scorer"):
        ContextScorer.load(tmp_path / "bad.pt")


def test_each_shipped_policy_finds_its_own_steering_file(policy, scorer, tmp_path, monkeypatch):
    torch.manual_seed(5)
    other_policy = GraspPolicy(TINY).eval()
    mark = phi_fingerprint(other_policy)
    other = ContextScorer(scorer.dim, hidden=32, embed=16, fingerprint=mark)
    other.save(tmp_path / "steering.pt", {"for": "other"})
    scorer.save(tmp_path / "steering_table.pt", {"for": "policy"})
    monkeypatch.setattr(learned_steering, "CHECKPOINT_DIR", tmp_path)
    assert shipped_steering(policy).meta == {"for": "policy"}
    assert shipped_steering(other_policy).meta == {"for": "other"}
    (tmp_path / "steering_table.pt").unlink()
    assert shipped_steering(policy) is None


@pytest.mark.parametrize("name", ["incontext", "table"])
def test_every_shipped_context_checkpoint_has_its_steering(name):
    scorer = shipped_steering(GraspPolicy.load(name))
    assert scorer is not None
    scorer.check(GraspPolicy.load(name))
