"""Closed-form real spherical harmonics and Wigner-D matrices for l <= 2, batched in torch.

Conventions are e3nn 0.6's (see :mod:`icgrasp_ros.model.irreps` for the layout):
``spherical_harmonics`` equals ``e3nn.o3.spherical_harmonics([0..l_max], x,
normalize=True, normalization='component')`` and ``wigner_D`` equals
``e3nn.o3.Irreps('1x0e+1x1o+1x2e').D_from_matrix(R)`` for proper rotations R, so that
Y(R x) = D(R) Y(x). No Euler angles are involved:

* D^0 = 1;
* D^1 = R, because e3nn's real l = 1 basis is (x, y, z) with Y^1(x) = sqrt(3) x;
* D^2 from products of entries of R: Y^2_i(x) = x^T B_i x with B_i symmetric traceless and
  mutually orthogonal of equal Frobenius norm, hence Y^2_i(R x) = x^T R^T B_i R x and
  D^2_ij = <R^T B_i R, B_j>_F / |B|_F^2.

All of D is thus linear in the monomials (1, R_ab, R_ab R_cd): one GEMM per batch.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch

from icgrasp_ros.model.irreps import check_l_max, constant_cache, num_components

EDGE_EPS = 1e-9
"""Edges shorter than this have no direction: identity frame, only l = 0 messages in the conv."""

_L2_NORM_SQ = 7.5  # |B_i|_F^2 of every l = 2 basis matrix below (15/4 * 2)


@constant_cache
def _l2_basis(dtype: torch.dtype, device: torch.device) -> torch.Tensor:
    """(5, 9) flattened B_i with Y^2_i(x) = x^T B_i x (e3nn's l = 2 order, component norm)."""
    h15 = math.sqrt(15.0) / 2.0
    s5 = math.sqrt(5.0)
    b = [[0.0] * 9 for _ in range(5)]  # python floats: exact in float64 whatever the default dtype
    b[0][2] = b[0][6] = h15  # sqrt(15) x z
    b[1][1] = b[1][3] = h15  # sqrt(15) x y
    b[2][0], b[2][4], b[2][8] = -s5 / 2, s5, -s5 / 2  # sqrt(5) (y^2 - (x^2 + z^2) / 2)
    b[3][5] = b[3][7] = h15  # sqrt(15) y z
    b[4][0], b[4][8] = -h15, h15  # sqrt(15) / 2 (z^2 - x^2)
    return torch.tensor(b, dtype=torch.float64).to(dtype=dtype, device=device)


def safe_norm(x: torch.Tensor, eps: float = EDGE_EPS) -> torch.Tensor:
    """|x| over the last dim, clamped below at ``eps`` so that its gradient is finite at 0."""
    return (x * x).sum(-1).clamp_min(eps * eps).sqrt()


def spherical_harmonics(x: torch.Tensor, l_max: int, normalize: bool = True) -> torch.Tensor:
    """Real spherical harmonics Y^0..Y^l_max of vectors ``(..., 3)`` -> ``(..., (l_max+1)**2)``.

    Component normalisation (|Y^l(u)|^2 = 2l + 1 for unit u), e3nn basis. With
    ``normalize=False`` the homogeneous polynomials r^l Y^l(x/r) are returned (as e3nn).
    """
    if not 0 <= l_max <= 2:
        raise ValueError(f"closed-form spherical harmonics only for l <= 2, got {l_max}")
    if normalize:
        x = x / safe_norm(x)[..., None]
    parts = [torch.ones_like(x[..., :1]), math.sqrt(3.0) * x][: l_max + 1]
    if l_max >= 2:
        xx = (x[..., :, None] * x[..., None, :]).flatten(-2)
        parts.append(xx @ _l2_basis(x.dtype, x.device).T)
    return torch.cat(parts, dim=-1)


def _monomials(rot: torch.Tensor, l_max: int) -> torch.Tensor:
    """Monomials of degree <= l_max in the entries of R: v = (1, R_ab), then v (x) v for l_max = 2.

    Entries of D(R) are linear in them; v (x) v holds 1, R_ab and R_ab R_cd in one product.
    """
    v = torch.cat([torch.ones_like(rot[..., :1, 0]), rot.flatten(-2)], dim=-1)
    return v if l_max < 2 else (v[..., :, None] * v[..., None, :]).flatten(-2)


@constant_cache
def _wigner_coefficients(
    l_max: int, rows: tuple[int, ...], dtype: torch.dtype, device: torch.device
) -> torch.Tensor:
    """Constant T with D(R)[rows].flatten() = monomials(R) @ T.

    D^0 = 1, D^1 = R, D^2 = b (R x R) b^T / |B|^2 with b the flattened l = 2 basis.
    """
    n = num_components(l_max)
    t = torch.zeros(10, 10, n, n, dtype=torch.float64)  # indexed by v (x) v, v = (1, R_ab)
    t[0, 0, 0, 0] = 1.0
    t[0, 1:, 1:4, 1:4] = torch.eye(9, dtype=torch.float64).view(9, 3, 3)
    if l_max >= 2:
        b = _l2_basis(torch.float64, torch.device("cpu")).view(5, 3, 3)
        # D2_ij = sum_{abcd} b_i[a,b] b_j[c,d] R_ac R_bd; R_ac R_bd sits at (1+3a+c, 1+3b+d)
        t[1:, 1:, 4:, 4:] = torch.einsum("iab,jcd->acbdij", b, b).reshape(9, 9, 5, 5) / _L2_NORM_SQ
    t = t[:, :, list(rows)]
    return (t[0] if l_max < 2 else t).reshape(-1, len(rows) * n).to(dtype=dtype, device=device)


def wigner_D(rot: torch.Tensor, l_max: int, rows: Sequence[int] | None = None) -> torch.Tensor:
    """Block-diagonal D(R) = D^0 + ... + D^l_max of rotations ``(..., 3, 3)``, l_max in {1, 2}.

    Returns ``(..., len(rows), (l_max+1)**2)``: the given rows of D (default: all, in the
    layout order), e.g. ``m_major_order`` rows for edge frames. ``D @ x`` rotates a
    feature x by R. One GEMM against constant coefficients: D is a polynomial in R
    (constant, linear and quadratic for l = 0, 1, 2), so R = 0 gives diag(1, 0, ..., 0).
    """
    rows = tuple(range(num_components(check_l_max(l_max)))) if rows is None else tuple(rows)
    coeff = _wigner_coefficients(l_max, rows, rot.dtype, rot.device)
    return (_monomials(rot, l_max) @ coeff).unflatten(-1, (len(rows), num_components(l_max)))


def edge_alignment_rotation(vec: torch.Tensor, eps: float = EDGE_EPS) -> torch.Tensor:
    """Rotation R_e ``(..., 3, 3)`` with R_e @ (vec / |vec|) = +y, e3nn's m = 0 axis.

    +y is the axis with Y^l(+y) non-zero only at m = 0, so in the rotated frame the
    edge direction only excites m = 0 and rotations about the edge become rotations
    about +y, which act on each (-m, +m) pair as a 2D rotation (eSCN, Passaro & Zitnick
    2023). Minimal rotation (Rodrigues) for n_y >= 0; for n_y < 0 the minimal rotation
    onto -y followed by a half turn about x, so no denominator gets below 1/2 and edges
    exactly (anti)parallel to y are exact. Edges shorter than ``eps`` get the identity.
    The roll about the edge is arbitrary (it jumps at n_y = 0): SO(2)-equivariant edge
    maps are insensitive to it.
    """
    norm = safe_norm(vec, eps)
    degenerate = (vec * vec).sum(-1) < eps * eps
    y_axis = torch.tensor([0.0, 1.0, 0.0], dtype=vec.dtype, device=vec.device)
    n = torch.where(degenerate[..., None], y_axis, vec / norm[..., None])
    nx, c, nz = n.unbind(-1)
    s = torch.where(c >= 0, 1.0, -1.0).to(vec.dtype)
    h = 1.0 / (1.0 + c.abs())
    rows = [
        c.abs() + nz * nz * h,
        -s * nx,
        -nx * nz * h,
        nx,
        c,
        nz,
        -s * nx * nz * h,
        -nz,
        c + s * nx * nx * h,
    ]
    return torch.stack(rows, dim=-1).reshape(*vec.shape[:-1], 3, 3)
