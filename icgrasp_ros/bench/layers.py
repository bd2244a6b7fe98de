"""Benchmark: one SO2Convolution message-passing layer vs a standard e3nn convolution."""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable

import torch
from e3nn import o3
from torch import nn

from icgrasp_ros.model.irreps import num_components
from icgrasp_ros.model.layers import SO2Convolution, edge_geometry, sinusoidal_encoding
from icgrasp_ros.model.wigner import safe_norm

_L_MAX = 2
_NUM_RADIAL = 16
_RADIAL_HIDDEN = 64
_MAX_DIST = 2.0


class E3nnConvolution(nn.Module):
    """Standard e3nn equivariant convolution (Tensor Field Network / NequIP style).

    m_e = FullyConnectedTensorProduct(x_src, Y(r_e); w(|r_e|)) with per-edge weights from a
    radial MLP of the same sinusoidal encoding as ours, summed at the destination.
    """

    def __init__(self, irreps: o3.Irreps) -> None:
        super().__init__()
        self.sh_irreps = o3.Irreps.spherical_harmonics(_L_MAX)
        self.tp = o3.FullyConnectedTensorProduct(
            irreps, self.sh_irreps, irreps, shared_weights=False, internal_weights=False
        )
        self.radial = nn.Sequential(
            nn.Linear(_NUM_RADIAL, _RADIAL_HIDDEN),
            nn.SiLU(),
            nn.Linear(_RADIAL_HIDDEN, self.tp.weight_numel),
        )

    def forward(
        self, x: torch.Tensor, pos: torch.Tensor, edge_index: torch.Tensor
    ) -> torch.Tensor:
        """Features ``(N, irreps.dim)`` in e3nn's layout -> ``(N, irreps.dim)``."""
        src, dst = edge_index
        vec = pos[src] - pos[dst]
        sh = o3.spherical_harmonics(self.sh_irreps, vec, normalize=True, normalization="component")
        weights = self.radial(sinusoidal_encoding(safe_norm(vec), _NUM_RADIAL, _MAX_DIST))
        messages = self.tp(x.index_select(0, src), sh, weights)
        return messages.new_zeros(x.shape[0], messages.shape[1]).index_add_(0, dst, messages)


def _median_ms(step: Callable[[], None], repeats: int) -> float:
    """Median wall time of ``step`` in ms over ``repeats`` runs, after one warm-up run."""
    step()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        step()
        times.append(time.perf_counter() - start)
    return 1e3 * statistics.median(times)


def _fwd_and_fwdbwd_ms(forward: Callable[[], torch.Tensor], repeats: int) -> tuple[float, float]:
    """(forward without autograd, forward + backward of sum(out^2)) median times in ms."""

    def fwd() -> None:
        with torch.no_grad():
            forward()

    def fwdbwd() -> None:
        forward().square().sum().backward()

    return _median_ms(fwd, repeats), _median_ms(fwdbwd, repeats)


def bench_layers(
    edges: int = 8192,
    channels: int = 32,
    repeats: int = 5,
    threads: int = 1,
    nodes: int | None = None,
    seed: int = 0,
) -> dict:
    """Time one SO2Convolution layer against e3nn's FullyConnectedTensorProduct convolution.

    Both map ``channels``x0e + ``channels``x1o + ``channels``x2e node features to the same
    irreps over one random graph with ``edges`` edges on ``nodes`` nodes (default
    edges // 16), with messages from the source features and the edge geometry only
    (ours: ``use_dst=False``), the same radial MLP (16 sinusoidal features -> 64 -> weights)
    and sum aggregation. Each timing includes the per-edge geometry (our Wigner-D edge
    frames; e3nn's spherical harmonics). Ours uses the same C for every l, so the
    comparison is at equal C for all l. Forward runs under no_grad; forward+backward
    back-propagates sum(out^2) to all parameters. Median of ``repeats`` after a warm-up,
    with ``threads`` torch threads. Ratios are e3nn time / our time.
    """
    prev_threads = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        gen = torch.Generator().manual_seed(seed)
        n = nodes or max(edges // 16, 2)
        pos = torch.rand(n, 3, generator=gen)
        edge_index = torch.randint(0, n, (2, edges), generator=gen)
        irreps = o3.Irreps(f"{channels}x0e+{channels}x1o+{channels}x2e")

        ours = SO2Convolution(
            channels,
            channels,
            l_max=_L_MAX,
            use_dst=False,
            num_radial=_NUM_RADIAL,
            max_dist=_MAX_DIST,
            radial_hidden=_RADIAL_HIDDEN,
        )
        x_ours = torch.randn(n, num_components(_L_MAX), channels, generator=gen)
        ours_ms = _fwd_and_fwdbwd_ms(
            lambda: ours(x_ours, edge_geometry(pos, edge_index, _L_MAX)), repeats
        )

        theirs = E3nnConvolution(irreps)
        x_theirs = torch.randn(n, irreps.dim, generator=gen)
        e3nn_ms = _fwd_and_fwdbwd_ms(lambda: theirs(x_theirs, pos, edge_index), repeats)
    finally:
        torch.set_num_threads(prev_threads)
    return {
        "edges": edges,
        "irreps": str(irreps),
        "ours_fwd_ms": ours_ms[0],
        "e3nn_fwd_ms": e3nn_ms[0],
        "fwd_ratio": e3nn_ms[0] / ours_ms[0],
        "ours_fwdbwd_ms": ours_ms[1],
        "e3nn_fwdbwd_ms": e3nn_ms[1],
        "fwdbwd_ratio": e3nn_ms[1] / ours_ms[1],
    }
