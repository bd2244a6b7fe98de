"""SO(3) / SE(3) math, batched over leading dimensions ``...``.

Conventions: right-handed frames, metres, radians, rotation matrices act on
column vectors (``p_world = R @ p_body``), quaternions ordered (x, y, z, w).

The rotation maps are implemented once in torch (differentiable, float32 or
float64); the numpy functions of the same name convert to torch without
copying where possible, call them, and convert back, so both APIs share one
implementation of the numerically delicate branches. Float inputs keep their
dtype, other inputs are promoted to float64.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

__all__ = [
    "hat",
    "so3_exp",
    "so3_log",
    "geodesic_interpolate",
    "random_rotations",
    "quat_xyzw_to_matrix",
    "matrix_to_quat_xyzw",
    "make_pose",
    "pose_inverse",
    "transform_points",
    "rotation_angle_between",
    "orthonormalize",
    "so3_exp_torch",
    "so3_log_torch",
    "geodesic_interpolate_torch",
    "random_rotations_torch",
    "quat_xyzw_to_matrix_torch",
    "matrix_to_quat_xyzw_torch",
]

# Below these thresholds the closed forms lose accuracy or divide 0 by 0, so
# Taylor series are used; the truncation error is below float64 epsilon there.
_EXP_TAYLOR_THETA_SQ = 0.05**2  # exp: theta < 0.05, series up to theta^6
_LOG_TAYLOR_SIN_SQ = 0.01**2  # log: sin(theta) < 0.01, series up to sin^6


# ----------------------------------------------------------------------------
# torch implementation
# ----------------------------------------------------------------------------


def _hat_torch(v: Tensor) -> Tensor:
    x, y, z = v.unbind(-1)
    o = torch.zeros_like(x)
    return torch.stack([o, -z, y, z, o, -x, -y, x, o], dim=-1).reshape(*v.shape[:-1], 3, 3)


def _vee_antisym(R: Tensor) -> Tensor:
    """vee(R - R^T); equals 2 sin(theta) * axis for a rotation matrix."""
    return torch.stack(
        [R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]],
        dim=-1,
    )


def _safe_sqrt(x: Tensor) -> Tensor:
    """sqrt(max(x, 0)) with zero (not NaN) gradient where x <= 0."""
    pos = x > 0
    # Inner where keeps sqrt away from 0 so its infinite derivative never
    # meets a zero upstream gradient (inf * 0 = NaN).
    root = torch.sqrt(torch.where(pos, x, torch.ones_like(x)))
    return torch.where(pos, root, torch.zeros_like(x))


def so3_exp_torch(omega: Tensor) -> Tensor:
    """Axis-angle vectors (..., 3) -> rotation matrices (..., 3, 3) (Rodrigues)."""
    theta_sq = (omega * omega).sum(-1)
    small = theta_sq < _EXP_TAYLOR_THETA_SQ
    # Placeholder 1 in the Taylor region keeps sqrt and the divisions finite,
    # so the unused branch cannot inject NaN gradients.
    theta = torch.sqrt(torch.where(small, torch.ones_like(theta_sq), theta_sq))
    half = 0.5 * theta
    t2 = theta_sq
    # A = sin(t)/t, B = (1 - cos t)/t^2 written as 2 sin^2(t/2)/t^2 to avoid
    # the cancellation in 1 - cos t.
    a = torch.where(small, 1 - t2 / 6 * (1 - t2 / 20 * (1 - t2 / 42)), torch.sin(theta) / theta)
    b = torch.where(
        small,
        0.5 * (1 - t2 / 12 * (1 - t2 / 30 * (1 - t2 / 56))),
        0.5 * (torch.sin(half) / half) ** 2,
    )
    K = _hat_torch(omega)
    eye = torch.eye(3, dtype=omega.dtype, device=omega.device)
    return eye + a[..., None, None] * K + b[..., None, None] * (K @ K)


def so3_log_torch(R: Tensor) -> Tensor:
    """Rotation matrices (..., 3, 3) -> axis-angle vectors (..., 3), |omega| <= pi.

    Three branches: Taylor series near 0 (NaN-free gradients at the identity),
    the antisymmetric part for moderate angles, and the symmetric part for
    angles above pi/2, where the antisymmetric part vanishes as theta -> pi.
    """
    v = _vee_antisym(R)  # 2 sin(theta) * axis
    cos = 0.5 * (R.diagonal(dim1=-2, dim2=-1).sum(-1) - 1)
    sin_sq = 0.25 * (v * v).sum(-1)
    small = (cos > 0) & (sin_sq < _LOG_TAYLOR_SIN_SQ)
    near_pi = cos < 0
    general = ~small & ~near_pi
    one = torch.ones_like(cos)

    # Small angles: omega = v/2 * theta/sin(theta), series of asin(s)/s in s^2.
    s2 = sin_sq
    om_small = 0.5 * v * (1 + s2 / 6 * (1 + 9 * s2 / 20 * (1 + 25 * s2 / 42)))[..., None]

    # Moderate angles: axis = v/|v|, theta from atan2 (accurate everywhere).
    sin = torch.sqrt(torch.where(general, sin_sq, one))
    om_general = v * (torch.atan2(sin, cos) / (2 * sin))[..., None]

    # Large angles: (R + R^T)/2 = cos I + (1 - cos) a a^T; read the axis off
    # the column with the largest diagonal (a_k^2 >= 1/3, well conditioned)
    # and take its sign from v.
    eye = torch.eye(3, dtype=R.dtype, device=R.device)
    sym = 0.5 * (R + R.transpose(-1, -2)) - cos[..., None, None] * eye
    aat = sym / torch.where(near_pi, 1 - cos, one)[..., None, None]
    diag = aat.diagonal(dim1=-2, dim2=-1)
    k = diag.argmax(-1, keepdim=True)
    col = torch.take_along_dim(aat, k[..., None, :].expand(*k.shape[:-1], 3, 1), dim=-1)[..., 0]
    diag_k = torch.take_along_dim(diag, k, dim=-1)[..., 0]
    axis = col / torch.sqrt(torch.where(near_pi, diag_k, one))[..., None]
    dot = (axis * v).sum(-1)
    axis = axis * torch.where(dot < 0, -one, one)[..., None]
    # |a . v| / 2 = sin(theta): smooth in R, unlike |v| / 2 at theta = pi.
    om_pi = axis * torch.atan2(0.5 * dot.abs(), cos)[..., None]

    omega = torch.where(near_pi[..., None], om_pi, om_general)
    return torch.where(small[..., None], om_small, omega)


def geodesic_interpolate_torch(R0: Tensor, R1: Tensor, t: float | Tensor) -> Tensor:
    """R0 @ exp(t * log(R0^T R1)); t broadcasts against the batch dims."""
    t = torch.as_tensor(t, dtype=R0.dtype, device=R0.device)
    omega = so3_log_torch(R0.transpose(-1, -2) @ R1)
    return R0 @ so3_exp_torch(t[..., None] * omega)


def quat_xyzw_to_matrix_torch(q: Tensor) -> Tensor:
    """Quaternions (..., 4) ordered (x, y, z, w) -> rotation matrices (..., 3, 3).

    Quaternions are normalised first. Raises ValueError if any is non-finite
    or has zero norm (this check synchronises when q is on a GPU).
    """
    norm = torch.linalg.vector_norm(q, dim=-1, keepdim=True)
    if not bool(torch.isfinite(q).all()) or not bool(((norm > 0) & torch.isfinite(norm)).all()):
        raise ValueError("quaternions must be finite with non-zero norm")
    x, y, z, w = (q / norm).unbind(-1)
    rows = [
        1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
        2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
        2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y),
    ]  # fmt: skip
    return torch.stack(rows, dim=-1).reshape(*q.shape[:-1], 3, 3)


def matrix_to_quat_xyzw_torch(R: Tensor) -> Tensor:
    """Rotation matrices (..., 3, 3) -> unit quaternions (..., 4), (x, y, z, w), w >= 0.

    Shepperd's method: of the four algebraically equivalent formulas, use the
    one whose divisor (2|q_k| for the largest component) is largest.
    """
    m = R.reshape(*R.shape[:-2], 9).unbind(-1)
    m00, m01, m02, m10, m11, m12, m20, m21, m22 = m
    # 2|x|, 2|y|, 2|z|, 2|w|; their squares sum to 4, so the largest is >= 1.
    q_abs = _safe_sqrt(
        torch.stack(
            [1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22, 1 + m00 + m11 + m22],
            dim=-1,
        )
    )
    qx2, qy2, qz2, qw2 = (q_abs * q_abs).unbind(-1)
    # Row k holds 2|q_k| * q (given q_k > 0); rows are stacked along dim -2.
    cands = torch.stack(
        [
            torch.stack([qx2, m01 + m10, m02 + m20, m21 - m12], dim=-1),
            torch.stack([m01 + m10, qy2, m12 + m21, m02 - m20], dim=-1),
            torch.stack([m02 + m20, m12 + m21, qz2, m10 - m01], dim=-1),
            torch.stack([m21 - m12, m02 - m20, m10 - m01, qw2], dim=-1),
        ],
        dim=-2,
    )
    # The clamp only affects rows that are never selected; it keeps them finite.
    cands = cands / (2 * q_abs.clamp_min(0.1))[..., None]
    k = q_abs.argmax(-1)[..., None, None].expand(*q_abs.shape[:-1], 1, 4)
    q = torch.take_along_dim(cands, k, dim=-2)[..., 0, :]
    return q * torch.where(q[..., 3:] < 0, -1.0, 1.0).to(q.dtype)


def random_rotations_torch(
    n: int, generator: torch.Generator | None = None, dtype: torch.dtype = torch.float32
) -> Tensor:
    """n rotation matrices (n, 3, 3) uniform (Haar) on SO(3).

    A normalised 4-D Gaussian is uniform on S^3, and S^3 -> SO(3) preserves
    uniformity. Sampled on the generator's device.
    """
    device = generator.device if generator is not None else None
    q = torch.randn(n, 4, generator=generator, dtype=dtype, device=device)
    return quat_xyzw_to_matrix_torch(q)


# ----------------------------------------------------------------------------
# numpy API
# ----------------------------------------------------------------------------


def _to_torch(a: np.ndarray | float) -> Tensor:
    a = np.asarray(a)
    dtype = a.dtype if np.issubdtype(a.dtype, np.floating) else np.float64
    # Contiguous and writeable: torch.from_numpy then shares memory without warning.
    return torch.from_numpy(np.require(a, dtype=dtype, requirements="CW"))


def hat(v: np.ndarray) -> np.ndarray:
    """Vectors (..., 3) -> skew-symmetric matrices (..., 3, 3) with hat(a) @ b = a x b."""
    return _hat_torch(_to_torch(v)).numpy()


def so3_exp(omega: np.ndarray) -> np.ndarray:
    """Axis-angle vectors (..., 3) -> rotation matrices (..., 3, 3)."""
    return so3_exp_torch(_to_torch(omega)).numpy()


def so3_log(R: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) -> axis-angle vectors (..., 3), |omega| <= pi."""
    return so3_log_torch(_to_torch(R)).numpy()


def geodesic_interpolate(R0: np.ndarray, R1: np.ndarray, t: float | np.ndarray) -> np.ndarray:
    """R0 @ exp(t * log(R0^T R1)); t broadcasts against the batch dims."""
    R0_t = _to_torch(R0)
    return geodesic_interpolate_torch(R0_t, _to_torch(R1).to(R0_t.dtype), _to_torch(t)).numpy()


def random_rotations(n: int, rng: np.random.Generator | None = None) -> np.ndarray:
    """n float64 rotation matrices (n, 3, 3) uniform (Haar) on SO(3)."""
    rng = np.random.default_rng() if rng is None else rng
    return quat_xyzw_to_matrix(rng.standard_normal((n, 4)))


def quat_xyzw_to_matrix(q: np.ndarray) -> np.ndarray:
    """Quaternions (..., 4) ordered (x, y, z, w) -> rotation matrices (..., 3, 3).

    Normalises; raises ValueError for non-finite or zero-norm quaternions.
    """
    return quat_xyzw_to_matrix_torch(_to_torch(q)).numpy()


def matrix_to_quat_xyzw(R: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) -> unit quaternions (..., 4), (x, y, z, w), w >= 0."""
    return matrix_to_quat_xyzw_torch(_to_torch(R)).numpy()


def make_pose(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Rotations (..., 3, 3) and translations (..., 3) -> homogeneous poses (..., 4, 4)."""
    R, p = np.asarray(R), np.asarray(p)
    batch = np.broadcast_shapes(R.shape[:-2], p.shape[:-1])
    T = np.zeros((*batch, 4, 4), dtype=np.result_type(R, p, 1.0))
    T[..., :3, :3] = R
    T[..., :3, 3] = p
    T[..., 3, 3] = 1
    return T


def pose_inverse(T: np.ndarray) -> np.ndarray:
    """Inverse of rigid poses (..., 4, 4), using R^T instead of a general inverse."""
    T = np.asarray(T)
    Rt = np.swapaxes(T[..., :3, :3], -1, -2)
    return make_pose(Rt, -(Rt @ T[..., :3, 3:])[..., 0])


def transform_points(T: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Apply poses T (..., 4, 4) to points pts (..., N, 3) -> (..., N, 3)."""
    T, pts = np.asarray(T), np.asarray(pts)
    return pts @ np.swapaxes(T[..., :3, :3], -1, -2) + T[..., None, :3, 3]


def rotation_angle_between(R1: np.ndarray, R2: np.ndarray) -> np.ndarray:
    """Geodesic angle in [0, pi] between rotations (..., 3, 3) -> (...)."""
    rel = np.swapaxes(np.asarray(R1), -1, -2) @ np.asarray(R2)
    return np.linalg.norm(so3_log(rel), axis=-1)


def orthonormalize(R: np.ndarray) -> np.ndarray:
    """Nearest rotation (Frobenius norm) to each matrix (..., 3, 3), via SVD.

    Flips the last singular direction when needed so that det = +1.
    """
    U, _, Vt = np.linalg.svd(np.asarray(R))
    # where() rather than sign(): a singular input must not zero a column.
    U[..., :, -1] *= np.where(np.linalg.det(U @ Vt) < 0, -1.0, 1.0)[..., None]
    return U @ Vt
