"""SO(3)-equivariant layers in plain torch on the ``(..., (l_max+1)**2, C)`` layout.

All layers are exactly equivariant under proper rotations: f(D(R) x, R pos + t) =
D(R) f(x, pos). Parity is not tracked (SO(3), as in eSCN / EquiformerV2).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import nn

from icgrasp_ros.model.irreps import (
    check_l_max,
    degree_slice,
    expand_per_degree,
    m_major_order,
)
from icgrasp_ros.model.wigner import EDGE_EPS, edge_alignment_rotation, safe_norm, wigner_D


def sinusoidal_encoding(
    d: torch.Tensor, num: int, max_dist: float, max_ratio: float = 16.0
) -> torch.Tensor:
    """Transformer-style sinusoidal encoding (Vaswani et al. 2017) of distances or flow time.

    ``num / 2`` angular frequencies spaced geometrically from pi / max_dist (half a period
    over [0, max_dist], so the slowest pair is monotonic there) to ``max_ratio`` times that.
    Returns ``(..., num)``: the sines, then the cosines.
    """
    if num < 2 or num % 2:
        raise ValueError(f"num must be even and >= 2, got {num}")
    exponents = torch.linspace(0.0, 1.0, num // 2, dtype=d.dtype, device=d.device)
    angles = d[..., None] * ((math.pi / max_dist) * max_ratio**exponents)
    return torch.cat([angles.sin(), angles.cos()], dim=-1)


def _add_to_scalars(x: torch.Tensor, bias: torch.Tensor) -> torch.Tensor:
    """Add a per-channel bias to the l = 0 row only (a bias on l > 0 would break equivariance)."""
    return torch.cat([x[..., :1, :] + bias, x[..., 1:, :]], dim=-2)


class EquivariantLinear(nn.Module):
    """Per-degree channel mixing y_l = x_l W_l, bias on l = 0 only.

    By Schur's lemma these are all the equivariant linear maps of the layout.
    """

    def __init__(self, c_in: int, c_out: int, l_max: int = 2, bias: bool = True) -> None:
        super().__init__()
        self.l_max = check_l_max(l_max)
        self.weight = nn.Parameter(torch.randn(l_max + 1, c_in, c_out) / math.sqrt(c_in))
        self.bias = nn.Parameter(torch.zeros(c_out)) if bias else None

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``(..., (l_max+1)**2, c_in)`` -> ``(..., (l_max+1)**2, c_out)``."""
        blocks = [x[..., degree_slice(l), :] @ w for l, w in enumerate(self.weight)]
        out = torch.cat(blocks, dim=-2)
        return out if self.bias is None else _add_to_scalars(out, self.bias)


class EquivariantRMSNorm(nn.Module):
    """Equivariant RMS layer norm: each degree divided by its RMS over components and channels.

    x_l <- x_l / sqrt(mean_{m,c} x_lmc^2 + eps) * g_lc, with learned per-(l, channel)
    scale g and a bias on l = 0 only. The norm per l is rotation invariant.
    """

    def __init__(self, channels: int, l_max: int = 2, eps: float = 1e-6) -> None:
        super().__init__()
        self.l_max = check_l_max(l_max)
        self.eps = eps
        self.scale = nn.Parameter(torch.ones(l_max + 1, channels))
        self.bias = nn.Parameter(torch.zeros(channels))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``(..., (l_max+1)**2, C)`` -> same shape."""
        power = x.pow(2).mean(-1)
        degrees = range(self.l_max + 1)
        mean_sq = torch.stack([power[..., degree_slice(l)].mean(-1) for l in degrees], dim=-1)
        factor = torch.rsqrt(mean_sq + self.eps)[..., None] * self.scale
        return _add_to_scalars(x * expand_per_degree(factor, self.l_max), self.bias)


class Gate(nn.Module):
    """Gate nonlinearity (Weiler et al. 2018): SiLU on l = 0, x_l * sigmoid(g_l) on l > 0.

    The gates g_l are a linear map of the l = 0 channels (invariant, so scaling each l > 0
    irrep by them is equivariant). SiLU(s) = s * sigmoid(s), so both cases are one product.
    """

    def __init__(self, channels: int, l_max: int = 2) -> None:
        super().__init__()
        self.l_max = check_l_max(l_max)
        self.gates = nn.Linear(channels, l_max * channels)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``(..., (l_max+1)**2, C)`` -> same shape."""
        scalars = x[..., 0, :]
        logits = torch.cat([scalars, self.gates(scalars)], dim=-1)
        logits = logits.unflatten(-1, (self.l_max + 1, -1))
        return x * expand_per_degree(torch.sigmoid(logits), self.l_max)


@dataclass
class EdgeGeometry:
    """Per-edge quantities of one graph, shared by every SO(2) convolution on it.

    ``wigner`` is D(R_e) with its rows permuted to the m-major edge-frame order of
    :func:`icgrasp_ros.model.irreps.m_major_lm`: ``wigner @ x`` rotates node features
    into the edge frame, ``wigner^T @ y`` back. On edges shorter than EDGE_EPS (no
    direction, e.g. self-loops) its l > 0 rows are zero, so those edges only pass
    l = 0 -> l = 0 messages, the equivariant part of an undefined frame.
    """

    src: torch.Tensor
    dst: torch.Tensor
    num_dst: int
    length: torch.Tensor
    wigner: torch.Tensor


def edge_geometry(
    pos: torch.Tensor,
    edge_index: torch.Tensor,
    l_max: int = 2,
    pos_dst: torch.Tensor | None = None,
) -> EdgeGeometry:
    """Edge frames of a graph with edges ``edge_index = (src, dst)``, shape (2, E).

    ``pos`` (N_src, 3) are the source positions, ``pos_dst`` (N_dst, 3) the destination
    ones (default: the same node set). Only relative positions pos[src] - pos_dst[dst]
    enter, hence translation invariance.
    """
    pos_dst = pos if pos_dst is None else pos_dst
    src, dst = edge_index
    # aten::index is far slower on CPU
    vec = pos.index_select(0, src) - pos_dst.index_select(0, dst)
    directed = ((vec * vec).sum(-1) >= EDGE_EPS * EDGE_EPS).to(vec.dtype)[:, None, None]
    # D is a polynomial in R with constant part diag(1, 0, ..): R = 0 keeps only l = 0
    rot = edge_alignment_rotation(vec) * directed
    wigner = wigner_D(rot, check_l_max(l_max), rows=m_major_order(l_max))
    return EdgeGeometry(
        src=src, dst=dst, num_dst=pos_dst.shape[0], length=safe_norm(vec), wigner=wigner
    )


def _uniform_fan_in(shape: tuple[int, int]) -> nn.Parameter:
    """U(+-1/sqrt(fan_in)) as nn.Linear; fan_in = 2 * shape[0], the real form of A + iB."""
    return nn.Parameter((torch.rand(shape) * 2 - 1) / math.sqrt(2 * shape[0]))


class SO2Linear(nn.Module):
    """SO(2)-equivariant linear map on m-major edge-frame features (eSCN, Passaro & Zitnick 2023).

    m = 0: one real linear map mixing all l and channels (with bias: m = 0 rows are
    invariant about the edge axis). m > 0: the (-m, +m) rows of all l >= m form a complex
    vector z = x_- + i x_+ that a rotation about the axis multiplies by a phase; a complex
    matrix A + iB commutes with that, i.e. [y_-, y_+] = [x_-, x_+] [[A, B], [-B, A]].
    An optional per-edge input scale per (|m|, l, channel), shared by +-m, keeps this.
    """

    def __init__(self, c_in: int, c_out: int, l_max: int = 2) -> None:
        super().__init__()
        self.l_max = check_l_max(l_max)
        self.c_in, self.c_out = c_in, c_out
        self.m0 = nn.Linear((l_max + 1) * c_in, (l_max + 1) * c_out)
        sizes = [((l_max + 1 - m) * c_in, (l_max + 1 - m) * c_out) for m in range(1, l_max + 1)]
        self.real = nn.ParameterList(_uniform_fan_in(s) for s in sizes)
        self.imag = nn.ParameterList(_uniform_fan_in(s) for s in sizes)

    @staticmethod
    def num_scales(l_max: int) -> int:
        """Number of (|m|, l) groups, l >= |m|, i.e. per-channel input scales per edge."""
        return (l_max + 1) * (l_max + 2) // 2

    def forward(self, x: torch.Tensor, scale: torch.Tensor | None = None) -> torch.Tensor:
        """``(E, (l_max+1)**2, c_in)`` m-major -> ``(E, (l_max+1)**2, c_out)`` m-major.

        ``scale`` ``(E, num_scales * c_in)``, ordered by (|m|, l), multiplies the input.
        """
        e, degrees = x.shape[0], self.l_max + 1
        x0 = x[:, :degrees].reshape(e, -1)
        if scale is not None:
            x0 = x0 * scale[:, : degrees * self.c_in]
        out = [self.m0(x0).view(e, degrees, self.c_out)]
        row, col = degrees, degrees * self.c_in
        for a, b in zip(self.real, self.imag):
            degrees -= 1  # l = m..l_max
            xm = x[:, row : row + 2 * degrees].reshape(e, 2, -1)  # (-m rows, +m rows)
            if scale is not None:
                xm = xm * scale[:, None, col : col + degrees * self.c_in]
            w = torch.cat([torch.cat([a, b], 1), torch.cat([-b, a], 1)], 0)
            out.append((xm.reshape(e, -1) @ w).view(e, 2 * degrees, self.c_out))
            row, col = row + 2 * degrees, col + degrees * self.c_in
        return torch.cat(out, dim=1)


class SO2Convolution(nn.Module):
    """eSCN message passing: rotate to the edge frame, per-m SO(2) maps, rotate back, aggregate.

    Message on edge (src -> dst): m_e = D(R_e)^T SO2Linear(D(R_e) [x_src || x_dst]; g(|r_e|)),
    where R_e aligns r_e = pos_src - pos_dst with +y and g is a radial MLP of the sinusoidal
    distance encoding giving one input scale per (|m|, l, channel) (shared by +-m, so it
    commutes with rotations about the axis). This spans the SO(3) tensor-product
    convolutions with the edge's spherical harmonics (eSCN; parity not enforced) at
    O(L^3) instead of O(L^6) cost.
    Output at dst: sum (or mean) of incoming messages.
    """

    def __init__(
        self,
        c_in: int,
        c_out: int,
        l_max: int = 2,
        use_dst: bool = True,
        num_radial: int = 16,
        max_dist: float = 1.0,
        radial_hidden: int = 64,
        aggregate: str = "sum",
    ) -> None:
        super().__init__()
        if aggregate not in ("sum", "mean"):
            raise ValueError(f"aggregate must be 'sum' or 'mean', got {aggregate!r}")
        self.l_max = check_l_max(l_max)
        self.use_dst, self.aggregate = use_dst, aggregate
        self.num_radial, self.max_dist = num_radial, max_dist
        c_msg = 2 * c_in if use_dst else c_in
        self.radial = nn.Sequential(
            nn.Linear(num_radial, radial_hidden),
            nn.SiLU(),
            nn.Linear(radial_hidden, SO2Linear.num_scales(l_max) * c_msg),
        )
        self.so2 = SO2Linear(c_msg, c_out, l_max)

    def forward(
        self, x: torch.Tensor, geometry: EdgeGeometry, x_dst: torch.Tensor | None = None
    ) -> torch.Tensor:
        """Node features ``(N_src, n, c_in)`` -> ``(N_dst, n, c_out)``, n = (l_max+1)**2.

        ``x_dst`` are the destination features for ``use_dst`` (default: ``x``, same node set).
        """
        h = x.index_select(0, geometry.src)
        if self.use_dst:
            if x_dst is None and x.shape[0] != geometry.num_dst:
                raise ValueError("use_dst on a bipartite graph needs x_dst")
            x_dst = x if x_dst is None else x_dst
            h = torch.cat([h, x_dst.index_select(0, geometry.dst)], dim=-1)
        radial = self.radial(sinusoidal_encoding(geometry.length, self.num_radial, self.max_dist))
        y = self.so2(torch.bmm(geometry.wigner, h), radial)
        messages = torch.bmm(geometry.wigner.transpose(1, 2), y)
        out = messages.new_zeros(geometry.num_dst, *messages.shape[1:])
        out.index_add_(0, geometry.dst, messages)
        if self.aggregate == "mean":
            count = torch.bincount(geometry.dst, minlength=geometry.num_dst).clamp_min(1)
            out = out / count.to(out.dtype)[:, None, None]
        return out
