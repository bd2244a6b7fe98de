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

Two choices the paper leaves open (docs/how_it_works.md, section 3): the edge scalars also
carry the context queries' own invariants (the paper lists similarity, distance, direction and
time; without them the context barely informs the loss), and w = 1 + linear(·) is unbounded
and may change sign (a bounded 1 + tanh(·) in (0, 2) could only reweight, never flip, a
channel's vote, and does not learn to steer).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from icgrasp_ros.model.gripper_encoder import NUM_QUERIES, TIME_FEATURES, JointQueries, invariants
from icgrasp_ros.model.irreps import expand_per_degree
from icgrasp_ros.model.layers import sinusoidal_encoding
from icgrasp_ros.model.wigner import spherical_harmonics, wigner_D

DIST_FEATURES = 16


@dataclass
class ContextQueries:
    """B context entries' joint queries in their own grasp frames (network units)."""

    pos: torch.Tensor  # (B, 4, 3)
    feat: torch.Tensor  # (B, 4, n, C)

    def __len__(self) -> int:
        return self.pos.shape[0]

    def per_scene(self, num_scenes: int) -> "ContextQueries":
        """(S, B / S, 4, ...): entries grouped by the scene they condition (S * B in order)."""
        return ContextQueries(
            self.pos.unflatten(0, (num_scenes, -1)), self.feat.unflatten(0, (num_scenes, -1))
        )

    def expand(self, num_scenes: int) -> "ContextQueries":
        """(S, B, ...): the same B entries for each of S scenes (a view, no copy)."""
        return ContextQueries(
            self.pos.expand(num_scenes, *self.pos.shape),
            self.feat.expand(num_scenes, *self.feat.shape),
        )

    def select(self, index) -> "ContextQueries":
        """The entries at ``index`` (a slice, a list or a long tensor), in that order."""
        return ContextQueries(self.pos[index], self.feat[index])

    @staticmethod
    def cat(parts: list["ContextQueries"]) -> "ContextQueries":
        return ContextQueries(
            torch.cat([q.pos for q in parts]), torch.cat([q.feat for q in parts])
        )


def to_gripper_frame(
    q: JointQueries, R: torch.Tensor, p: torch.Tensor, l_max: int
) -> JointQueries:
    """Joint queries (world) of grasps at (R, p) expressed in each grasp's own frame:
    positions Rᵀ(x − p), features D(R)ᵀ φ. Invariant to moving scene and grasp together."""
    pos = torch.einsum("gji,gqj->gqi", R, q.pos - p[:, None])
    feat = torch.einsum("gji,gqjc->gqic", wigner_D(R, l_max), q.feat)
    return JointQueries(pos, feat)


def _first_layer(
    weight: torch.Tensor,
    bias: torch.Tensor,
    edge: torch.Tensor,
    per_query: torch.Tensor,
    per_context: torch.Tensor,
) -> torch.Tensor:
    """A linear layer on the edge scalars [edge, per_query, per_context] (S, g, 4, K, ·) without
    building them: the parts that depend only on the current query or only on the context
    query are multiplied once per node and broadcast."""
    e, q = edge.shape[-1], per_query.shape[-1]
    return (
        edge @ weight[:, :e].T
        + (per_query @ weight[:, e : e + q].T)[:, :, :, None]
        + (per_context @ weight[:, e + q :].T)[:, None, None]
        + bias
    )


def raw_descriptors(q: ContextQueries) -> np.ndarray:
    """(B, D) flattened features of B encoded grasps (the context affinity's and the success
    scorer's input)."""
    return q.feat.reshape(len(q), -1).double().numpy()


class ContextEncoder(nn.Module):
    def __init__(self, channels: int, l_max: int, heads: int, hidden: int | None = None):
        super().__init__()
        self.l_max = l_max
        hidden = hidden or 2 * channels
        # W_c^l, eq. 1
        self.w_similarity = nn.Parameter(torch.ones(l_max + 1, channels) / (l_max + 1))
        # M_c^l, eq. 4
        self.w_direction = nn.Parameter(torch.ones(l_max + 1, channels) / (l_max + 1))
        edge_in = 2 * channels + DIST_FEATURES + TIME_FEATURES + 2 * (l_max + 1) * channels
        self.gate = nn.Sequential(nn.Linear(edge_in, hidden), nn.SiLU(), nn.Linear(hidden, heads))
        self.message = nn.Sequential(
            nn.Linear(edge_in, hidden), nn.SiLU(), nn.Linear(hidden, channels)
        )
        self.heads = heads
        self.refine = nn.MultiheadAttention(channels, heads, batch_first=True)
        self.out = nn.Linear(channels, (l_max + 1) * channels)
        # near the identity modulation (w = 1) at the start, but not at it: with zero weights no
        # gradient reaches the gate and message MLPs
        nn.init.normal_(self.out.weight, std=0.05)
        nn.init.zeros_(self.out.bias)

    def weights(
        self,
        current: JointQueries,
        context: ContextQueries,
        t: torch.Tensor,
        mask: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """w_i^l (S, g, 4, l_max+1, C) for S scenes of g grasps each: current queries in their
        gripper frames (S, g, 4, ...), the scenes' context queries (S, B, 4, ...) and flow
        times t (S, g). ``mask`` (S, B) says which context slots are used (None: all)."""
        sc, g, b = current.pos.shape[0], current.pos.shape[1], context.pos.shape[1]
        k = b * NUM_QUERIES
        cur = current.feat  # (S, g, 4, n, C)
        if k == 0:
            return self.constant_weights(cur.new_zeros(0))[None].expand(sc, g, -1, -1, -1)
        ctx = context.feat.reshape(sc, k, *context.feat.shape[3:])  # (S, K, n, C)
        # eq. 1: Σ_l W_c^l Σ_m φ_cm(q_i) φ_cm(q̂_j), the per-degree weights folded into one product
        v = torch.einsum(
            "sgimc,skmc->sgikc", cur * expand_per_degree(self.w_similarity, self.l_max), ctx
        )
        rel = current.pos[:, :, :, None] - context.pos.reshape(sc, 1, 1, k, 3)  # (S, g, 4, K, 3)
        d = sinusoidal_encoding(rel.norm(dim=-1), DIST_FEATURES, 4.0)  # eq. 3
        Y = spherical_harmonics(rel, self.l_max)  # (S, g, 4, K, n)
        # eq. 4
        s = torch.einsum(
            "sgimc,sgikm->sgikc", cur * expand_per_degree(self.w_direction, self.l_max), Y
        )
        time = sinusoidal_encoding(t, TIME_FEATURES, 1.0)[:, :, None].expand(
            -1, -1, NUM_QUERIES, -1
        )
        per_query = torch.cat([time, invariants(cur, self.l_max)], dim=-1)  # (S, g, 4, Q)
        per_context = invariants(ctx, self.l_max)  # (S, K, X)
        edge = torch.cat([v, s, d], dim=-1)  # (S, g, 4, K, E)
        # one product for both MLPs
        first = (self.gate[0], self.message[0])
        hidden = _first_layer(
            torch.cat([f.weight for f in first]),
            torch.cat([f.bias for f in first]),
            edge,
            per_query,
            per_context,
        )
        h_gate, h_msg = (self.gate[1](h) for h in hidden.chunk(2, dim=-1))
        logits = self.gate[2](h_gate)  # (S, g, 4, K, heads)
        if mask is not None:
            used = mask.repeat_interleave(NUM_QUERIES, dim=1)  # (S, K)
            logits = logits.masked_fill(~used[:, None, None, :, None], float("-inf"))
        # no context: all zero
        alpha = torch.nan_to_num(torch.softmax(logits, dim=3))
        # gated sum of the message MLP's outputs; its last layer is linear, so it is applied
        # after the sum (per head: Σ_k α_k (W h_k + b) = W Σ_k α_k h_k + b Σ_k α_k)
        # (S, g, 4, heads, hidden)
        z = torch.einsum("sgikh,sgikd->sgihd", alpha, h_msg)
        last = self.message[2]
        # (heads, C/heads, hidden)
        w_last = last.weight.view(self.heads, -1, last.weight.shape[1])
        agg = torch.einsum("sgihd,hcd->sgihc", z, w_last) + alpha.sum(3)[
            ..., None
        ] * last.bias.view(self.heads, -1)
        return self._from_aggregate(agg.flatten(-2).flatten(0, 1)).unflatten(0, (sc, g))

    def constant_weights(self, like: torch.Tensor) -> torch.Tensor:
        """w (1, 4, l_max+1, C) without a context: every query aggregates 0, so w is one
        constant that needs no query (dtype and device of ``like``)."""
        zero = like.new_zeros(1, NUM_QUERIES, self.out.in_features)
        return self._from_aggregate(zero)

    def _from_aggregate(self, agg: torch.Tensor) -> torch.Tensor:
        """Gated sums (N, 4, C) -> w (N, 4, l_max+1, C): attention over the four queries, then
        eq. 5's weights."""
        agg = agg + self.refine(agg, agg, agg, need_weights=False)[0]
        return 1.0 + self.out(agg).unflatten(-1, (self.l_max + 1, -1))

    @staticmethod
    def modulate(feat: torch.Tensor, w: torch.Tensor, l_max: int) -> torch.Tensor:
        """Eq. 5: each irrep scaled uniformly over its 2l+1 components (equivariant)."""
        return feat * expand_per_degree(w, l_max)
