"""Property tests for icgrasp_ros.geometry.transforms (seeded, CPU, fast)."""

import math

import numpy as np
import pytest
import torch
from scipy import stats

from icgrasp_ros.geometry import transforms as g

SEED = 1234


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(SEED)


def _unit(rng: np.random.Generator, n: int) -> np.ndarray:
    v = rng.standard_normal((n, 3))
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _assert_rotations(R: np.ndarray, atol: float = 1e-10) -> None:
    eye = np.broadcast_to(np.eye(3), R.shape)
    np.testing.assert_allclose(np.swapaxes(R, -1, -2) @ R, eye, atol=atol)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=atol)


def _angle_cdf(theta: np.ndarray) -> np.ndarray:
    """CDF of the rotation angle of a Haar-uniform rotation: density (1 - cos)/pi."""
    return (theta - np.sin(theta)) / np.pi


# --- exp / log ---------------------------------------------------------------


def test_hat_is_cross_product(rng):
    a, b = rng.standard_normal((2, 10, 3))
    np.testing.assert_allclose((g.hat(a) @ b[..., None])[..., 0], np.cross(a, b), atol=1e-12)


def test_exp_known_rotation():
    R = g.so3_exp(np.array([0.0, 0.0, np.pi / 2]))
    np.testing.assert_allclose(R, [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-15)


def test_log_exp_round_trip(rng):
    # Angles across the whole range, including both sides of the Taylor
    # thresholds (0.05 for exp, sin = 0.01 for log) and exactly zero.
    special = np.array(
        [0.0, 1e-12, 1e-8, 1e-4, 0.0099, 0.0101, 0.049, 0.051, np.pi / 2, np.pi - 1e-3]
    )
    angles = np.concatenate([special, rng.uniform(0, np.pi - 1e-3, 500)])
    omega = _unit(rng, angles.size) * angles[:, None]
    R = g.so3_exp(omega)
    _assert_rotations(R)
    np.testing.assert_allclose(g.so3_log(R), omega, atol=1e-10, rtol=0)


def test_exp_log_round_trip_including_near_pi(rng):
    R_random = g.random_rotations(500, rng)
    deltas = np.array([1e-2, 1e-4, 1e-6, 1e-8, 1e-10, 1e-13, 0.0])
    axes = _unit(rng, deltas.size)
    R_near_pi = g.so3_exp(axes * (np.pi - deltas)[:, None])
    flips = np.array([np.diag([1.0, -1, -1]), np.diag([-1.0, 1, -1]), np.diag([-1.0, -1, 1])])
    R = np.concatenate([R_random, R_near_pi, flips, np.eye(3)[None]])
    omega = g.so3_log(R)
    assert np.all(np.linalg.norm(omega, axis=-1) <= np.pi + 1e-12)
    np.testing.assert_allclose(g.so3_exp(omega), R, atol=1e-6, rtol=0)
    # The recovered angle near pi is accurate too, not just the matrix.
    np.testing.assert_allclose(
        np.linalg.norm(omega[500 : 500 + deltas.size], axis=-1), np.pi - deltas, atol=1e-9, rtol=0
    )


def test_batch_shapes_and_float32(rng):
    omega = (_unit(rng, 10) * rng.uniform(0, 3.0, (10, 1))).reshape(2, 5, 3).astype(np.float32)
    R = g.so3_exp(omega)
    assert R.shape == (2, 5, 3, 3) and R.dtype == np.float32
    np.testing.assert_allclose(g.so3_log(R), omega, atol=1e-5)
    assert g.matrix_to_quat_xyzw(R).shape == (2, 5, 4)
    assert g.so3_exp(np.zeros(3, dtype=np.int64)).dtype == np.float64


# --- quaternions ---------------------------------------------------------------


def test_quat_known_rotations():
    s = math.sqrt(0.5)
    R_z90 = g.so3_exp(np.array([0.0, 0.0, np.pi / 2]))
    np.testing.assert_allclose(g.matrix_to_quat_xyzw(R_z90), [0, 0, s, s], atol=1e-15)
    np.testing.assert_allclose(g.quat_xyzw_to_matrix(np.array([0, 0, s, s])), R_z90, atol=1e-15)
    np.testing.assert_allclose(g.matrix_to_quat_xyzw(np.eye(3)), [0, 0, 0, 1], atol=1e-15)
    R_x180 = np.diag([1.0, -1, -1])
    np.testing.assert_allclose(g.matrix_to_quat_xyzw(R_x180), [1, 0, 0, 0], atol=1e-15)


def test_quat_round_trips(rng):
    q = rng.standard_normal((1000, 4))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    R = g.quat_xyzw_to_matrix(q)
    _assert_rotations(R)
    q2 = g.matrix_to_quat_xyzw(R)
    assert np.all(q2[:, 3] >= 0)
    # Equal up to the double-cover sign.
    np.testing.assert_allclose(q2 * np.sign((q2 * q).sum(-1, keepdims=True)), q, atol=1e-12)
    np.testing.assert_allclose(g.quat_xyzw_to_matrix(q2), R, atol=1e-12)
    # Angles near pi exercise the non-w Shepperd branches.
    R_pi = g.so3_exp(_unit(rng, 50) * (np.pi - 1e-9))
    np.testing.assert_allclose(
        g.quat_xyzw_to_matrix(g.matrix_to_quat_xyzw(R_pi)), R_pi, atol=1e-12
    )


def test_quat_is_normalised(rng):
    q = rng.standard_normal((20, 4))
    np.testing.assert_allclose(
        g.quat_xyzw_to_matrix(3.7 * q), g.quat_xyzw_to_matrix(q), atol=1e-12
    )


@pytest.mark.parametrize(
    "bad", [[0.0, 0, 0, 0], [np.nan, 0, 0, 1], [np.inf, 0, 0, 1], [1e200, 1e200, 0, 0]]
)
def test_quat_invalid_raises(bad):
    batch = np.array([[0.0, 0, 0, 1], bad])
    with pytest.raises(ValueError):
        g.quat_xyzw_to_matrix(batch)
    with pytest.raises(ValueError):
        g.quat_xyzw_to_matrix_torch(torch.tensor(batch))


# --- interpolation, poses, angles ---------------------------------------------------


def test_geodesic_interpolation(rng):
    R0, R1 = g.random_rotations(100, rng), g.random_rotations(100, rng)
    np.testing.assert_allclose(g.geodesic_interpolate(R0, R1, 0.0), R0, atol=1e-12)
    np.testing.assert_allclose(g.geodesic_interpolate(R0, R1, 1.0), R1, atol=1e-10)
    mid = g.geodesic_interpolate(R0, R1, 0.5)
    full = g.rotation_angle_between(R0, R1)
    np.testing.assert_allclose(g.rotation_angle_between(R0, mid), full / 2, atol=1e-10)
    np.testing.assert_allclose(g.rotation_angle_between(mid, R1), full / 2, atol=1e-10)
    # Per-sample t broadcasts over the batch.
    t = rng.uniform(0, 1, 100)
    np.testing.assert_allclose(
        g.rotation_angle_between(R0, g.geodesic_interpolate(R0, R1, t)), t * full, atol=1e-10
    )


def test_rotation_angle_between(rng):
    R = g.random_rotations(50, rng)
    angles = rng.uniform(0, np.pi, 50)
    R2 = R @ g.so3_exp(_unit(rng, 50) * angles[:, None])
    np.testing.assert_allclose(g.rotation_angle_between(R, R2), angles, atol=1e-10)
    np.testing.assert_allclose(g.rotation_angle_between(R2, R), angles, atol=1e-10)


def test_poses(rng):
    R, p = g.random_rotations(8, rng), rng.standard_normal((8, 3))
    T = g.make_pose(R, p)
    assert T.shape == (8, 4, 4)
    eye = np.broadcast_to(np.eye(4), T.shape)
    np.testing.assert_allclose(T @ g.pose_inverse(T), eye, atol=1e-12)
    pts = rng.standard_normal((8, 20, 3))
    homo = np.concatenate([pts, np.ones((8, 20, 1))], axis=-1)
    expected = (homo @ np.swapaxes(T, -1, -2))[..., :3]
    np.testing.assert_allclose(g.transform_points(T, pts), expected, atol=1e-12)
    # One pose applied to a batch of point clouds.
    np.testing.assert_allclose(g.transform_points(T[0], pts), pts @ R[0].T + p[0], atol=1e-12)
    back = g.transform_points(g.pose_inverse(T), g.transform_points(T, pts))
    np.testing.assert_allclose(back, pts, atol=1e-12)
    assert g.make_pose(R[0], p).shape == (8, 4, 4)


def test_orthonormalize(rng):
    R = g.random_rotations(50, rng)
    noisy = R + 1e-3 * rng.standard_normal(R.shape)
    fixed = g.orthonormalize(noisy)
    _assert_rotations(fixed)
    np.testing.assert_allclose(fixed, R, atol=1e-2)
    np.testing.assert_allclose(g.orthonormalize(R), R, atol=1e-12)
    # A reflection must come back as a proper rotation, not a reflection.
    _assert_rotations(g.orthonormalize(np.diag([1.0, 1.0, -1.0])[None]))


# --- torch -------------------------------------------------------------------


@pytest.mark.parametrize("dtype,atol", [(torch.float64, 1e-12), (torch.float32, 2e-5)])
def test_numpy_torch_agree(rng, dtype, atol):
    R = g.random_rotations(200, rng)
    omega = g.so3_log(R)
    q = g.matrix_to_quat_xyzw(R)
    Rt = torch.tensor(R, dtype=dtype)
    np.testing.assert_allclose(g.so3_log_torch(Rt).numpy(), omega, atol=atol * 10)
    omega_t, q_t = torch.tensor(omega, dtype=dtype), torch.tensor(q, dtype=dtype)
    np.testing.assert_allclose(g.so3_exp_torch(omega_t).numpy(), R, atol=atol)
    np.testing.assert_allclose(g.matrix_to_quat_xyzw_torch(Rt).numpy(), q, atol=atol)
    np.testing.assert_allclose(g.quat_xyzw_to_matrix_torch(q_t).numpy(), R, atol=atol)
    R1 = g.random_rotations(200, rng)
    np.testing.assert_allclose(
        g.geodesic_interpolate_torch(Rt, torch.tensor(R1, dtype=dtype), 0.3).numpy(),
        g.geodesic_interpolate(R, R1, 0.3),
        atol=atol * 10,
    )
    assert g.so3_log_torch(Rt).dtype == dtype


def test_torch_gradcheck(rng):
    # Generic angles, a small angle (Taylor branches) and one above pi/2.
    omega = torch.tensor(_unit(rng, 3) * np.array([[0.7], [1e-3], [2.5]]), requires_grad=True)
    assert torch.autograd.gradcheck(g.so3_exp_torch, (omega,))
    R = g.so3_exp_torch(omega.detach()).requires_grad_(True)
    assert torch.autograd.gradcheck(g.so3_log_torch, (R,))
    assert torch.autograd.gradcheck(g.matrix_to_quat_xyzw_torch, (R,))
    q = torch.tensor(rng.standard_normal((3, 4)), requires_grad=True)
    assert torch.autograd.gradcheck(g.quat_xyzw_to_matrix_torch, (q,))


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_torch_gradients_finite_at_identity(dtype):
    omega = torch.zeros(2, 3, dtype=dtype)
    omega[1, 0] = 1e-9
    omega.requires_grad_(True)
    R = g.so3_exp_torch(omega)
    log = g.so3_log_torch(R)
    log.sum().backward()
    assert torch.isfinite(omega.grad).all()
    # log(exp(w)) = w, so d sum(log) / d w = 1 near the identity.
    torch.testing.assert_close(omega.grad, torch.ones_like(omega), atol=1e-5, rtol=0)

    R_id = torch.eye(3, dtype=dtype).repeat(2, 1, 1).requires_grad_(True)
    (g.so3_log_torch(R_id).sum() + g.matrix_to_quat_xyzw_torch(R_id).sum()).backward()
    assert torch.isfinite(R_id.grad).all()


# --- uniform sampling -----------------------------------------------------------


def test_random_rotations_uniform():
    R = g.random_rotations(5000, np.random.default_rng(SEED))
    _assert_rotations(R)
    angles = g.rotation_angle_between(np.eye(3), R)
    assert stats.kstest(angles, _angle_cdf).pvalue > 0.01
    # E[R e_z] = 0 for a Haar-uniform R; the sample std per axis is ~0.008.
    assert np.linalg.norm(R[:, :, 2].mean(axis=0)) < 0.05


def test_uniformity_test_rejects_nonuniform_sampler():
    # Uniform axis with uniform angle over-samples small rotations: not Haar.
    rng = np.random.default_rng(SEED)
    R = g.so3_exp(_unit(rng, 5000) * rng.uniform(0, np.pi, (5000, 1)))
    angles = g.rotation_angle_between(np.eye(3), R)
    assert stats.kstest(angles, _angle_cdf).pvalue < 1e-6


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_random_rotations_torch_uniform(dtype):
    gen = torch.Generator().manual_seed(SEED)
    R = g.random_rotations_torch(5000, gen, dtype)
    assert R.shape == (5000, 3, 3) and R.dtype == dtype
    angles = g.rotation_angle_between(np.eye(3), R.double().numpy())
    assert stats.kstest(angles, _angle_cdf).pvalue > 0.01
    # Same seed, same samples.
    again = g.random_rotations_torch(5000, torch.Generator().manual_seed(SEED), dtype)
    assert torch.equal(R, again)


def test_retreated_moves_against_the_approach_only():
    from icgrasp_ros.geometry import gripper

    rng = np.random.default_rng(0)
    poses = np.tile(np.eye(4), (5, 1, 1))
    poses[:, :3, :3] = g.random_rotations(5, rng)
    poses[:, :3, 3] = rng.normal(size=(5, 3))
    depths = np.array([0.0, 0.01, 0.02, -0.01, 0.03])
    for d in (0.01, depths):
        back = gripper.retreated(poses, d)
        moved = np.einsum("gi,gi->g", back[:, :3, 3] - poses[:, :3, 3], poses[:, :3, 2])
        np.testing.assert_allclose(moved, -np.broadcast_to(d, 5), atol=1e-12)
        np.testing.assert_allclose(
            np.linalg.norm(back[:, :3, 3] - poses[:, :3, 3], axis=1),
            np.abs(np.broadcast_to(d, 5)),
            atol=1e-12,
        )
        np.testing.assert_array_equal(back[:, :3, :3], poses[:, :3, :3])
