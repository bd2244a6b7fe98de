"""The context encoder (paper §III-A, eqs. 1–5): context joint queries modulate the current ones.

Context entries are encoded once by the same ϕ at their own (successful) grasp and stored in
that grasp's frame (``ContextQueries``), so only the grasp–scene geometry counts, not where the
context scene was. At every flow step the current joint queries are expressed in the current
gripper frame, which is where the context queries are placed too (eq. 2: both sides meet in a
common gripper frame). On the complete bipartite graph current × context queries:
eq. 1 per-channel, per-l feature similarity with learned weights; eq. 3 a sinusoidal encoding
of the aligned distance; eq. 4 per-channel products of the current features with the real
spherical harmonics of the relative position; plus the flow time. A gate picks the relevant
context queries per current query, a message MLP enriches the edge scalars, the gated sum is
refined by multi-head attention over the four current queries, and the result gives one
weight w_i^l per channel and degree that scales each irrep uniformly (eq. 5).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from icgrasp_ros.equivariant_layers import sinusoidal_encoding
from icgrasp_ros.gripper_encoder import NUM_QUERIES, TIME_FEATURES, JointQueries, invariants
from icgrasp_ros.irreps import degree_slice, expand_per_degree
from icgrasp_ros.wigner import spherical_harmonics, wigner_D

DIST_FEATURES = 16


@dataclass
class ContextQueries:
    """B context entries' joint queries in their own grasp frames (network units)."""

    pos: torch.Tensor    # (B, 4, 3)
    feat: torch.Tensor   # (B, 4, n, C)

    def __len__(self) -> int:
        return self.pos.shape[0]


def to_gripper_frame(q: JointQueries, R: torch.Tensor, p: torch.Tensor, l_max: int) -> JointQueries:
    """Joint queries (world) of grasps at (R, p) expressed in each grasp's own frame:
    positions Rᵀ(x − p), features D(R)ᵀ φ. Invariant to moving scene and grasp together."""
    pos = torch.einsum("gji,gqj->gqi", R, q.pos - p[:, None])
    feat = torch.einsum("gji,gqjc->gqic", wigner_D(R, l_max), q.feat)
    return JointQueries(pos, feat)


class ContextEncoder(nn.Module):
    def __init__(self, channels: int, l_max: int, heads: int, hidden: int | None = None):
        super().__init__()
        self.l_max = l_max
        hidden = hidden or 2 * channels
        self.w_similarity = nn.Parameter(torch.ones(l_max + 1, channels) / (l_max + 1))     # W_c^l, eq. 1
        self.w_direction = nn.Parameter(torch.ones(l_max + 1, channels) / (l_max + 1))      # M_c^l, eq. 4
        edge_in = 2 * channels + DIST_FEATURES + TIME_FEATURES + (l_max + 1) * channels
        self.gate = nn.Sequential(nn.Linear(edge_in, hidden), nn.SiLU(), nn.Linear(hidden, heads))
        self.message = nn.Sequential(nn.Linear(edge_in, hidden), nn.SiLU(), nn.Linear(hidden, channels))
        self.heads = heads
        self.refine = nn.MultiheadAttention(channels, heads, batch_first=True)
        self.out = nn.Linear(channels, (l_max + 1) * channels)
        nn.init.zeros_(self.out.weight)   # start as the identity modulation: w = 1
        nn.init.zeros_(self.out.bias)

    def weights(self, current: JointQueries, context: ContextQueries, t: torch.Tensor,
                context_of: torch.Tensor | None = None) -> torch.Tensor:
        """w_i^l (G, 4, l_max+1, C) from current queries in their gripper frames (G, 4, ...)
        and context queries (B, 4, ...). ``context_of`` (G, B) masks which context entries
        each grasp may use (None: all)."""
        g, b = current.pos.shape[0], len(context)
        cur = current.feat                                                   # (G, 4, n, C)
        ctx = context.feat.reshape(b * NUM_QUERIES, *context.feat.shape[2:])  # (K, n, C)
        sim = torch.stack([torch.einsum("gimc,kmc->gikc", cur[..., degree_slice(l), :], ctx[:, degree_slice(l)])
                           for l in range(self.l_max + 1)], dim=-1)          # (G, 4, K, C, L)
        v = (sim * self.w_similarity.T).sum(-1)                              # eq. 1
        rel = current.pos[:, :, None] - context.pos.reshape(1, 1, -1, 3)     # (G, 4, K, 3)
        d = sinusoidal_encoding(rel.norm(dim=-1), DIST_FEATURES, 4.0)        # eq. 3
        Y = spherical_harmonics(rel, self.l_max)                             # (G, 4, K, n)
        s = torch.stack([torch.einsum("gimc,gikm->gikc", cur[..., degree_slice(l), :], Y[..., degree_slice(l)])
                         for l in range(self.l_max + 1)], dim=-1)
        s = (s * self.w_direction.T).sum(-1)                                 # eq. 4
        k = rel.shape[2]
        time = sinusoidal_encoding(t, TIME_FEATURES, 1.0)[:, None, None].expand(g, NUM_QUERIES, k, -1)
        inv = invariants(cur, self.l_max)[:, :, None].expand(-1, -1, k, -1)
        edge = torch.cat([v, s, d, time, inv], dim=-1)                        # (G, 4, K, E)
        logits = self.gate(edge)                                             # (G, 4, K, heads)
        if context_of is not None:
            mask = context_of.repeat_interleave(NUM_QUERIES, dim=1)          # (G, K)
            logits = logits.masked_fill(~mask[:, None, :, None], float("-inf"))
        alpha = torch.nan_to_num(torch.softmax(logits, dim=2))               # no context: all zero
        msg = self.message(edge).unflatten(-1, (self.heads, -1))             # (G, 4, K, heads, C/heads)
        agg = (alpha[..., None] * msg).sum(2).flatten(-2)                    # (G, 4, C)
        agg = agg + self.refine(agg, agg, agg, need_weights=False)[0]
        w = 1.0 + torch.tanh(self.out(agg)).unflatten(-1, (self.l_max + 1, -1))
        return w

    @staticmethod
    def modulate(feat: torch.Tensor, w: torch.Tensor, l_max: int) -> torch.Tensor:
        """Eq. 5: each irrep scaled uniformly over its 2l+1 components (equivariant)."""
        return feat * expand_per_degree(w, l_max)
