"""The equivariant flow policy: equivariance, checkpoints, malformed input, overfitting."""

import numpy as np
import pytest
import torch
from tiny_policy import tiny_config

from icgrasp_ros.geometry import make_pose, random_rotations, rotation_angle_between
from icgrasp_ros.model.flow_matching import FlowState, sample_prior
from icgrasp_ros.model.policy import GraspPolicy
from icgrasp_ros.sim.objects import load_object

TINY = tiny_config(flow_steps=20)


@pytest.fixture(scope="module")
def cloud():
    pts, _ = load_object("proc/mug_001").sample_surface(400, np.random.default_rng(0))
    return pts


def transformed_noise(x0: FlowState, R: np.ndarray) -> FlowState:
    Rt = torch.tensor(R, dtype=torch.float32)
    return FlowState(Rt @ x0.R, x0.p @ Rt.T, x0.w.clone())


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_sampled_grasps_are_se3_equivariant(cloud, seed):
    torch.manual_seed(seed)
    policy = GraspPolicy(TINY).eval()
    rng = np.random.default_rng(seed)
    g = make_pose(random_rotations(1, rng)[0], rng.uniform(-1, 1, 3))
    x0 = sample_prior(12, torch.Generator().manual_seed(seed), TINY.noise_std)
    poses, widths = policy.plan(cloud, 12, seed=seed, noise=x0)
    poses_g, widths_g = policy.plan(
        cloud @ g[:3, :3].T + g[:3, 3], 12, seed=seed, noise=transformed_noise(x0, g[:3, :3])
    )
    expected = g @ poses
    assert np.abs(expected[:, :3, 3] - poses_g[:, :3, 3]).max() < 1e-3
    assert rotation_angle_between(expected[:, :3, :3], poses_g[:, :3, :3]).max() < 1e-3
    np.testing.assert_allclose(widths, widths_g, atol=1e-4)


def test_equivariance_checker_can_fail(cloud):
    """Without transforming the noise the outputs differ: the test above is not vacuous."""
    policy = GraspPolicy(TINY).eval()
    g = make_pose(random_rotations(1, np.random.default_rng(9))[0], np.zeros(3))
    x0 = sample_prior(8, torch.Generator().manual_seed(0), TINY.noise_std)
    poses, _ = policy.plan(cloud, 8, seed=0, noise=x0)
    poses_g, _ = policy.plan(cloud @ g[:3, :3].T, 8, seed=0, noise=x0)
    assert np.abs(g @ poses - poses_g)[:, :3, 3].max() > 1e-2


def test_save_load_round_trip_gives_identical_samples(cloud, tmp_path):
    policy = GraspPolicy(TINY).eval()
    path = tmp_path / "p.pt"
    policy.save(path, meta={"note": "test"})
    loaded = GraspPolicy.load(path)
    a = policy.plan(cloud, 6, seed=3)
    b = loaded.plan(cloud, 6, seed=3)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    assert loaded.config == TINY and loaded.meta == {"note": "test"}


def test_corrupted_and_mismatched_checkpoints_are_clear_errors(tmp_path):
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"\x00garbage")
    with pytest.raises(ValueError, match="bad.pt"):
        GraspPolicy.load(bad)
    other = tmp_path / "other.pt"
    torch.save({"kind": "something else"}, other)
    with pytest.raises(ValueError, match="not an icgrasp"):
        GraspPolicy.load(other)
    policy = GraspPolicy(TINY)
    path = tmp_path / "p.pt"
    policy.save(path)
    blob = torch.load(path, weights_only=True)
    blob["config"]["channels"] = 12
    torch.save(blob, path)
    with pytest.raises(ValueError, match="do not match"):
        GraspPolicy.load(path)
    with pytest.raises(ValueError, match="no such"):
        GraspPolicy.load(tmp_path / "missing.pt")


@pytest.mark.parametrize(
    "points, match",
    [
        (np.zeros((0, 3)), "finite points"),
        (np.full((100, 3), np.nan), "finite points"),
        (np.zeros((100, 2)), "shape"),
        (np.array([["a", "b", "c"]] * 20), "numeric"),
    ],
)
def test_malformed_clouds_raise_value_error(points, match):
    with pytest.raises(ValueError, match=match):
        GraspPolicy(TINY).plan(points, 4)


def test_nan_points_are_dropped_not_fatal(cloud):
    pts = cloud.copy()
    pts[::3] = np.nan
    poses, widths = GraspPolicy(TINY).eval().plan(pts, 4, seed=0)
    assert np.all(np.isfinite(poses)) and np.all(np.isfinite(widths))


def test_training_works_after_planning_built_the_cached_constants(cloud):
    """plan() runs under inference mode; the constants it caches first (Wigner coefficients,
    degree indices) must still be usable by a training step in the same process."""
    from icgrasp_ros.model import irreps, wigner

    for cache in (irreps.degree_of_components, wigner._wigner_coefficients, wigner._l2_basis):
        cache.cache_clear()
    torch.manual_seed(0)
    policy = GraspPolicy(TINY)
    policy.plan(cloud, 2, seed=0)
    encoded = policy.encode_scene(policy.prepare(cloud, np.random.default_rng(0)).graph)
    x = sample_prior(2, torch.Generator().manual_seed(1), 1.0)
    loss = sum(
        part.square().sum() for part in policy.displacement(encoded, x, torch.full((2,), 0.5))
    )
    loss.backward()
    assert policy.gripper_encoder.embedding.grad is not None
