"""Feature layout for SO(3)-equivariant features (direct sums of irreps l = 0..l_max).

Layout (the one place it is defined)
------------------------------------
An equivariant feature is a tensor of shape ``(..., (l_max + 1) ** 2, C)``:

* dim -2 holds the m-components of every degree l stacked in increasing l, each degree
  a contiguous block of 2l + 1 rows: degree l occupies rows ``l**2 .. (l+1)**2 - 1``
  and order m in -l..l sits at row ``l**2 + l + m``;
* within a block the rows follow e3nn's real basis (``e3nn.o3.spherical_harmonics``,
  e3nn 0.6): for l = 1 that is (x, y, z); the m = 0 axis of this basis is +y, i.e.
  Y^l(+y) is non-zero only at m = 0;
* dim -1 holds C channels, the same C for every l (one dense tensor, no ragged blocks).

A rotation R acts as ``D(R) @ feature`` with the block-diagonal Wigner matrix of
:func:`icgrasp_ros.model.wigner.wigner_D`. Only proper rotations are modelled (SO(3), no parity).
"""

from __future__ import annotations

from collections.abc import Callable
from functools import lru_cache, wraps

import torch

L_MAX_SUPPORTED = (1, 2)


def check_l_max(l_max: int) -> int:
    """Return ``l_max`` after checking it is one of the supported degrees (1 or 2)."""
    if l_max not in L_MAX_SUPPORTED:
        raise ValueError(f"l_max must be one of {L_MAX_SUPPORTED}, got {l_max}")
    return l_max


def num_components(l_max: int) -> int:
    """Number of m-components of all degrees 0..l_max: (l_max + 1)**2."""
    return (l_max + 1) ** 2


def degree_slice(l: int) -> slice:
    """Rows of degree ``l`` along the component dimension."""
    return slice(l * l, (l + 1) ** 2)


def component_index(l: int, m: int) -> int:
    """Row of order ``m`` of degree ``l`` along the component dimension."""
    return l * l + l + m


def constant_cache(build: Callable[..., torch.Tensor]) -> Callable[..., torch.Tensor]:
    """``lru_cache`` for functions building constant tensors, built outside inference mode: the
    policy plans under ``torch.inference_mode`` (less overhead per op), and a constant first
    needed there must still serve training in the same process (inference tensors cannot be
    saved for backward)."""

    @lru_cache(maxsize=None)
    @wraps(build)
    def cached(*args):
        with torch.inference_mode(False):
            return build(*args)

    return cached


@constant_cache
def degree_of_components(l_max: int, device: torch.device | None = None) -> torch.Tensor:
    """Long tensor of length (l_max+1)**2 giving the degree l of each component row.

    Cached per (l_max, device): it is used as an index in every forward pass.
    """
    return torch.tensor([l for l in range(l_max + 1) for _ in range(2 * l + 1)], device=device)


def expand_per_degree(w: torch.Tensor, l_max: int) -> torch.Tensor:
    """Spread per-(l, channel) values ``(..., l_max+1, C)`` to ``(..., (l_max+1)**2, C)``.

    Each degree's value is repeated over its 2l + 1 components, so multiplying a feature
    by the result scales every irrep uniformly (equivariant; used for the per-channel,
    per-l context weights w_i^l of the paper's eq. 5, norms and gates).
    """
    return w.index_select(-2, degree_of_components(l_max, w.device))


def m_major_lm(l_max: int) -> list[tuple[int, int]]:
    """(l, m) of each row in the eSCN edge-frame order, rows grouped by |m|.

    Order: m = 0 for l = 0..l_max, then for each m = 1..l_max the -m rows (l = m..l_max)
    followed by the +m rows (l = m..l_max). In the edge frame a rotation about the m = 0
    axis turns each (-m, +m) pair by the angle m*phi with the same orientation for every
    l, which is what the per-m maps of the SO(2) convolution rely on.
    """
    rows = [(l, 0) for l in range(l_max + 1)]
    for m in range(1, l_max + 1):
        rows += [(l, -m) for l in range(m, l_max + 1)] + [(l, m) for l in range(m, l_max + 1)]
    return rows


def m_major_order(l_max: int) -> list[int]:
    """Permutation taking layout rows to the m-major order of :func:`m_major_lm`."""
    return [component_index(l, m) for l, m in m_major_lm(l_max)]


def vector_to_l1(v: torch.Tensor) -> torch.Tensor:
    """Cartesian vectors ``(..., C, 3)`` (x, y, z) -> l = 1 block ``(..., 3, C)``.

    e3nn 0.6's real l = 1 basis is (x, y, z) (Y^1(v) = sqrt(3) v / |v|), so this is a pure
    layout change; the test suite checks the convention against e3nn.
    """
    return v.transpose(-1, -2)


def l1_to_vector(x_l1: torch.Tensor) -> torch.Tensor:
    """l = 1 block ``(..., 3, C)`` -> Cartesian vectors ``(..., C, 3)``; inverts vector_to_l1."""
    return x_l1.transpose(-1, -2)
