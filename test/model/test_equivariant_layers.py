"""Exactness and equivariance of the irreps layout, closed-form SH / Wigner-D and layers."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Iterator
from contextlib import contextmanager

import pytest
import torch
from e3nn import o3
from torch import nn

from icgrasp_ros.model.irreps import (
    degree_slice,
    expand_per_degree,
    l1_to_vector,
    num_components,
    vector_to_l1,
)
from icgrasp_ros.model.layers import (
    EdgeGeometry,
    EquivariantLinear,
    EquivariantRMSNorm,
    Gate,
    SO2Convolution,
    edge_geometry,
    sinusoidal_encoding,
)
from icgrasp_ros.model.wigner import edge_alignment_rotation, spherical_harmonics, wigner_D

TOL = {torch.float32: 1e-5, torch.float64: 1e-10}
DTYPES = [torch.float32, torch.float64]
E3NN_IRREPS = {1: "1x0e+1x1o", 2: "1x0e+1x1o+1x2e"}
Y_AXIS = (0.0, 1.0, 0.0)


@contextmanager
def e3nn_float64() -> Iterator[None]:
    """e3nn builds its Wigner generators in the default dtype: float32 ones are only ~1e-6
    exact."""
    previous = torch.get_default_dtype()
    torch.set_default_dtype(torch.float64)
    try:
        yield
    finally:
        torch.set_default_dtype(previous)


def random_rotations(n: int, seed: int = 0) -> torch.Tensor:
    """Uniform random proper rotations (n, 3, 3) in float64, orthogonal to rounding."""
    gen = torch.Generator().manual_seed(seed)
    q, r = torch.linalg.qr(torch.randn(n, 3, 3, dtype=torch.float64, generator=gen))
    q = q * torch.sign(torch.diagonal(r, dim1=-2, dim2=-1))[..., None, :]
    return q * torch.linalg.det(q)[:, None, None]


def relative_error(a: torch.Tensor, b: torch.Tensor) -> float:
    """max |a - b| relative to the scale max |b| (features are O(1) but not normalised)."""
    return ((a - b).abs().max() / b.abs().max().clamp_min(1e-12)).item()


# --- spherical harmonics and Wigner-D against e3nn ------------------------------------------


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("normalize", [True, False])
def test_spherical_harmonics_match_e3nn(dtype: torch.dtype, normalize: bool) -> None:
    x = torch.randn(64, 3, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
    with e3nn_float64():
        ref = o3.spherical_harmonics([0, 1, 2], x, normalize=normalize, normalization="component")
    ours = spherical_harmonics(x.to(dtype), 2, normalize=normalize)
    assert ours.dtype == dtype
    for l in range(3):
        s = degree_slice(l)
        torch.testing.assert_close(ours[:, s].double(), ref[:, s], atol=TOL[dtype], rtol=0)


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("l_max", [1, 2])
def test_wigner_matches_e3nn(dtype: torch.dtype, l_max: int) -> None:
    rot = random_rotations(32, seed=2)
    with e3nn_float64():
        ref = o3.Irreps(E3NN_IRREPS[l_max]).D_from_matrix(rot)
    ours = wigner_D(rot.to(dtype), l_max)
    assert ours.shape == (32, num_components(l_max), num_components(l_max)) and ours.dtype == dtype
    torch.testing.assert_close(ours.double(), ref, atol=TOL[dtype], rtol=0)


def test_wigner_is_a_representation() -> None:
    r1, r2 = random_rotations(16, seed=3), random_rotations(16, seed=4)
    d1, d2 = wigner_D(r1, 2), wigner_D(r2, 2)
    torch.testing.assert_close(wigner_D(r1 @ r2, 2), d1 @ d2, atol=1e-12, rtol=0)
    torch.testing.assert_close(wigner_D(r1.mT, 2), d1.mT, atol=1e-12, rtol=0)
    torch.testing.assert_close(
        wigner_D(torch.eye(3, dtype=torch.float64), 2), torch.eye(9, dtype=torch.float64)
    )


def test_spherical_harmonics_rotate_with_wigner() -> None:
    rot = random_rotations(1, seed=5)[0]
    x = torch.randn(50, 3, dtype=torch.float64, generator=torch.Generator().manual_seed(6))
    torch.testing.assert_close(
        spherical_harmonics(x @ rot.T, 2),
        spherical_harmonics(x, 2) @ wigner_D(rot, 2).T,
        atol=1e-12,
        rtol=0,
    )


def test_vector_l1_conversion_follows_e3nn_basis() -> None:
    # (..., C, 3)
    v = torch.randn(4, 7, 3, dtype=torch.float64, generator=torch.Generator().manual_seed(7))
    l1 = vector_to_l1(v)  # (..., 3, C)
    with e3nn_float64():
        ref = o3.spherical_harmonics(1, v, normalize=False, normalization="component") / math.sqrt(
            3.0
        )
    torch.testing.assert_close(l1, ref.transpose(-1, -2), atol=1e-12, rtol=0)
    rot = random_rotations(1, seed=8)[0]
    torch.testing.assert_close(
        wigner_D(rot, 1)[1:, 1:] @ l1, vector_to_l1(v @ rot.T), atol=1e-12, rtol=0
    )
    torch.testing.assert_close(l1_to_vector(l1), v)


def test_expand_per_degree_scales_each_irrep_uniformly() -> None:
    w = torch.arange(6.0).view(3, 2)  # (l, channel)
    expanded = expand_per_degree(w, 2)
    assert expanded.shape == (9, 2)
    for l in range(3):
        assert torch.equal(expanded[degree_slice(l)], w[l].expand(2 * l + 1, 2))


# --- edge frames --------------------------------------------------------------------------------


@pytest.mark.parametrize("dtype", DTYPES)
def test_edge_alignment_maps_edges_onto_y(dtype: torch.dtype) -> None:
    gen = torch.Generator().manual_seed(9)
    special = torch.tensor(
        [
            Y_AXIS,
            (0.0, -1.0, 0.0),
            (0.0, -3.0, 0.0),
            (0.0, 2.0, 0.0),
            (1e-7, -1.0, 0.0),
            (0.0, -1.0, 1e-7),
            (1.0, 0.0, 0.0),
            (0.0, 0.0, -1.0),
        ],
        dtype=torch.float64,
    )
    vec = torch.cat([torch.randn(200, 3, dtype=torch.float64, generator=gen), special]).to(dtype)
    rot = edge_alignment_rotation(vec)
    tol = 1e-6 if dtype == torch.float32 else 1e-12
    eye = torch.eye(3, dtype=dtype).expand_as(rot)
    torch.testing.assert_close(rot @ rot.mT, eye, atol=tol, rtol=0)
    torch.testing.assert_close(
        torch.linalg.det(rot), torch.ones(len(vec), dtype=dtype), atol=tol, rtol=0
    )
    aligned = (rot @ (vec / vec.norm(dim=-1, keepdim=True))[..., None])[..., 0]
    torch.testing.assert_close(
        aligned, torch.tensor(Y_AXIS, dtype=dtype).expand_as(aligned), atol=tol, rtol=0
    )
    # only m = 0 is excited in the edge frame
    sh = spherical_harmonics(aligned, 2)
    assert sh[:, [1, 3, 4, 5, 7, 8]].abs().max() < 10 * tol


def test_edge_alignment_of_zero_vector_is_identity() -> None:
    rot = edge_alignment_rotation(torch.zeros(2, 3))
    torch.testing.assert_close(rot, torch.eye(3).expand(2, 3, 3))


# --- layer equivariance -------------------------------------------------------------------------

C = 6
N_NODES = 24


def random_graph(dtype: torch.dtype, seed: int = 10) -> tuple[torch.Tensor, torch.Tensor]:
    """Positions in [-1, 1]^3 and 96 random edges plus two self-loops (zero-length edges)
    and edges exactly along +-y in the unrotated frame."""
    gen = torch.Generator().manual_seed(seed)
    pos = torch.rand(N_NODES, 3, dtype=torch.float64, generator=gen) * 2 - 1
    pos[1] = pos[0] + torch.tensor([0.0, 0.5, 0.0], dtype=torch.float64)
    edges = torch.randint(0, N_NODES, (2, 96), generator=gen)
    special = torch.tensor([[3, 5, 0, 1], [3, 5, 1, 0]])
    return pos.to(dtype), torch.cat([special, edges], dim=1)


Layer = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]


def equivariance_error(
    layer: Layer, x: torch.Tensor, pos: torch.Tensor, rot: torch.Tensor, l_max: int
) -> float:
    """Relative error of f(D(R) x, R pos) = D(R) f(x, pos), R given in float64.

    Positions are rotated in float64 then rounded, so float32 only sees input rounding.
    """
    d = wigner_D(rot.to(x.dtype), l_max)
    rotated = layer(d @ x, (pos.double() @ rot.T).to(pos.dtype))
    return relative_error(rotated, d @ layer(x, pos))


def randomized(module: nn.Module) -> nn.Module:
    """Perturb every parameter so that trivial initial values (unit scales, zero biases) hide
    nothing."""
    with torch.no_grad():
        for p in module.parameters():
            p.add_(0.3 * torch.randn_like(p))
    return module


def conv_layer(l_max: int, dtype: torch.dtype, **kwargs: object) -> Layer:
    conv = randomized(SO2Convolution(C, C, l_max=l_max, max_dist=4.0, **kwargs).to(dtype))
    edges = random_graph(dtype)[1]
    return lambda x, pos: conv(x, edge_geometry(pos, edges, l_max))


def bipartite_conv_layer(l_max: int, dtype: torch.dtype) -> Layer:
    """Scene nodes 0..15 send to query nodes 16..23 with dst features (as the gripper queries)."""
    conv = randomized(SO2Convolution(C, C, l_max=l_max, max_dist=4.0, aggregate="mean").to(dtype))
    edges = torch.stack([torch.arange(48) % 16, torch.arange(48) % 8])

    def layer(x: torch.Tensor, pos: torch.Tensor) -> torch.Tensor:
        return conv(x[:16], edge_geometry(pos[:16], edges, l_max, pos_dst=pos[16:]), x_dst=x[16:])

    return layer


def pointwise(module_cls: type[nn.Module], dtype: torch.dtype, l_max: int, *args: int) -> Layer:
    module = randomized(module_cls(*args, l_max=l_max).to(dtype))
    return lambda x, pos: module(x)


LAYERS = {
    "so2conv": lambda l_max, dtype: conv_layer(l_max, dtype),
    "so2conv_src_only_mean": lambda l_max, dtype: conv_layer(
        l_max, dtype, use_dst=False, aggregate="mean"
    ),
    "so2conv_bipartite": bipartite_conv_layer,
    "rmsnorm": lambda l_max, dtype: pointwise(EquivariantRMSNorm, dtype, l_max, C),
    "gate": lambda l_max, dtype: pointwise(Gate, dtype, l_max, C),
    "linear": lambda l_max, dtype: pointwise(EquivariantLinear, dtype, l_max, C, 4),
}


@pytest.mark.parametrize("name", LAYERS)
@pytest.mark.parametrize("l_max", [1, 2])
@pytest.mark.parametrize("dtype", DTYPES)
def test_layer_equivariance(name: str, l_max: int, dtype: torch.dtype) -> None:
    torch.manual_seed(11)
    layer = LAYERS[name](l_max, dtype)
    pos, _ = random_graph(dtype)
    x = torch.randn(N_NODES, num_components(l_max), C, dtype=dtype)
    for rot in random_rotations(3, seed=12):
        assert equivariance_error(layer, x, pos, rot, l_max) < TOL[dtype]


class PerComponentLinear(nn.Module):
    """Not equivariant on purpose: a different channel mix for every m-component."""

    def __init__(self, l_max: int) -> None:
        super().__init__()
        self.weight = nn.Parameter(torch.randn(num_components(l_max), C, C))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.einsum("...ic,icd->...id", x, self.weight)


class FrameFreeConvolution(SO2Convolution):
    """Not equivariant on purpose: the SO(2) maps applied without rotating into the edge frame."""

    def forward(
        self, x: torch.Tensor, geometry: EdgeGeometry, x_dst: torch.Tensor | None = None
    ) -> torch.Tensor:
        eye = torch.eye(x.shape[-2], dtype=x.dtype).expand_as(geometry.wigner).contiguous()
        return super().forward(x, dataclasses.replace(geometry, wigner=eye), x_dst)


def test_checker_detects_broken_equivariance() -> None:
    torch.manual_seed(13)
    pos, edges = random_graph(torch.float32)
    x = torch.randn(N_NODES, 9, C)
    rot = random_rotations(1, seed=14)[0]
    per_component = PerComponentLinear(2)
    frame_free = FrameFreeConvolution(C, C, max_dist=4.0)
    assert equivariance_error(lambda x, p: per_component(x), x, pos, rot, 2) > 1e-2
    assert (
        equivariance_error(lambda x, p: frame_free(x, edge_geometry(p, edges)), x, pos, rot, 2)
        > 1e-2
    )


@pytest.mark.parametrize("dtype", DTYPES)
def test_convolution_is_translation_invariant(dtype: torch.dtype) -> None:
    torch.manual_seed(15)
    layer = conv_layer(2, dtype)
    pos, _ = random_graph(dtype)
    x = torch.randn(N_NODES, 9, C, dtype=dtype)
    shift = torch.tensor([0.3, -0.7, 0.2], dtype=dtype)
    assert relative_error(layer(x, pos + shift), layer(x, pos)) < TOL[dtype]


def test_gradients_are_finite_for_degenerate_and_axis_edges() -> None:
    torch.manual_seed(16)
    pos, edges = random_graph(torch.float32)
    pos.requires_grad_(True)
    x = torch.randn(N_NODES, 9, C, requires_grad=True)
    conv = SO2Convolution(C, C, max_dist=4.0)
    block = nn.ModuleList([EquivariantRMSNorm(C), Gate(C), EquivariantLinear(C, C)])
    y = conv(x, edge_geometry(pos, edges))
    for module in block:
        y = module(y)
    y.square().sum().backward()
    grads = [pos.grad, x.grad] + [p.grad for p in [*conv.parameters(), *block.parameters()]]
    assert all(g is not None and torch.isfinite(g).all() for g in grads)
    assert pos.grad.abs().sum() > 0 and all(p.grad.abs().sum() > 0 for p in conv.parameters())


def test_sinusoidal_encoding() -> None:
    d = torch.tensor([0.0, 0.5, 1.0])
    enc = sinusoidal_encoding(d, 8, max_dist=1.0)
    assert enc.shape == (3, 8)
    torch.testing.assert_close(enc[0], torch.tensor([0.0] * 4 + [1.0] * 4))
    # slowest: half a period over [0, max_dist]
    torch.testing.assert_close(enc[:, 0], torch.sin(math.pi * d))
    with pytest.raises(ValueError):
        sinusoidal_encoding(d, 7, 1.0)
