"""The gripper-scene encoder ϕ (paper §II): joint queries of the gripper at its current pose.

Four queries (``gripper.query_positions``): the two finger pads, whose positions follow the
width, then two anchored at the gripper-frame origin. Each starts from a learned embedding
rotated into the world by the gripper's rotation (Wigner-D of R), gathers its nearest scene
nodes on both pyramid levels, exchanges messages with the other queries, and passes a scalar
multi-head attention. The returned ``JointQueries`` are what the context encoder modulates.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from icgrasp_ros.geometry import gripper
from icgrasp_ros.geometry.point_cloud import knn
from icgrasp_ros.model.irreps import degree_slice, num_components
from icgrasp_ros.model.layers import (
    EdgeGeometry,
    EquivariantLinear,
    EquivariantRMSNorm,
    Gate,
    edge_geometry,
    sinusoidal_encoding,
)
from icgrasp_ros.model.scene_encoder import ConvBlock, EncodedScene, edges_from_index
from icgrasp_ros.model.wigner import wigner_D

NUM_QUERIES = gripper.NUM_QUERIES
TIME_FEATURES = 16


@dataclass
class JointQueries:
    """Per grasp, the joint queries: positions (G, 4, 3) and features (G, 4, n, C)."""

    pos: torch.Tensor
    feat: torch.Tensor


def query_positions_torch(
    R: torch.Tensor, p: torch.Tensor, width: torch.Tensor, pos_scale: float
) -> torch.Tensor:
    """World positions (G, 4, 3), network units, of the pads and the two origin queries."""
    half = 0.5 * width.clamp(0.0, gripper.MAX_WIDTH) / pos_scale
    tcp = torch.full_like(half, gripper.TCP_Z / pos_scale)
    zero = torch.zeros_like(half)
    local = torch.stack(
        [
            torch.stack([half, zero, tcp], -1),
            torch.stack([-half, zero, tcp], -1),
            torch.stack([zero, zero, zero], -1),
            torch.stack([zero, zero, zero], -1),
        ],
        dim=1,
    )
    return torch.einsum("gij,gqj->gqi", R, local) + p[:, None]


def invariants(x: torch.Tensor, l_max: int) -> torch.Tensor:
    """Rotation-invariant summary (..., (l_max+1)*C): the l = 0 channels, then each l > 0 norm."""
    norms = [
        x[..., degree_slice(l), :].pow(2).sum(-2).add(1e-8).sqrt() for l in range(1, l_max + 1)
    ]
    return torch.cat([x[..., 0, :], *norms], dim=-1)


class QueryAttention(nn.Module):
    """Scalar multi-head attention over the four queries of each grasp; adds to l = 0."""

    def __init__(self, channels: int, l_max: int, heads: int):
        super().__init__()
        self.l_max = l_max
        self.inp = nn.Linear((l_max + 1) * channels, channels)
        self.attn = nn.MultiheadAttention(channels, heads, batch_first=True)
        self.out = nn.Linear(channels, channels)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(G, 4, n, C) -> (G, 4, n, C)."""
        tokens = self.inp(invariants(x, self.l_max))
        upd = self.out(self.attn(tokens, tokens, tokens, need_weights=False)[0])
        return torch.cat([x[..., :1, :] + upd[..., None, :], x[..., 1:, :]], dim=-2)


class QueryLayer(nn.Module):
    """Gather scene nodes (both levels), query-to-query messages, scalar attention, gated FFN."""

    def __init__(self, channels: int, l_max: int, heads: int):
        super().__init__()
        self.l_max = l_max
        self.gather = ConvBlock(channels, l_max, use_dst=True, max_dist=6.0)
        self.q2q = ConvBlock(channels, l_max, use_dst=True, max_dist=2.0)
        self.attention = QueryAttention(channels, l_max, heads)
        self.ffn = nn.Sequential(
            EquivariantRMSNorm(channels, l_max),
            EquivariantLinear(channels, channels, l_max),
            Gate(channels, l_max),
            EquivariantLinear(channels, channels, l_max),
        )

    def forward(
        self,
        x: torch.Tensor,
        scene: EncodedScene,
        to_queries: EdgeGeometry,
        among_queries: EdgeGeometry,
    ) -> torch.Tensor:
        """x (G, 4, n, C); edge geometries from scene nodes to queries and among queries."""
        flat_x = x.reshape(-1, *x.shape[2:])
        flat_x = self.gather(
            scene.feat.reshape(-1, *scene.feat.shape[2:]), to_queries, x_dst=flat_x
        )
        flat_x = self.q2q(flat_x, among_queries, x_dst=flat_x)
        x = self.attention(flat_x.view_as(x))
        return x + self.ffn(x)


def scene_edges(scene: EncodedScene, pos: torch.Tensor, k1: int, k2: int) -> torch.Tensor:
    """Edges from the k1 nearest level-1 and k2 nearest level-2 nodes to each query; grasps
    grouped by scene (G = S * grasps per scene, scene-major)."""
    s, n1 = scene.graph.num_scenes, scene.graph.level1.shape[1]
    by_scene = pos.reshape(s, -1, 3)
    idx = torch.cat(
        [knn(by_scene, scene.graph.level1, k1), knn(by_scene, scene.graph.level2, k2) + n1], dim=-1
    )
    return edges_from_index(idx, scene.pos.shape[1])


def _query_edges(num_grasps: int, device: torch.device) -> torch.Tensor:
    """Complete directed graph among the four queries of each grasp (no self-loops)."""
    src, dst = zip(*[(i, j) for i in range(NUM_QUERIES) for j in range(NUM_QUERIES) if i != j])
    base = torch.arange(num_grasps, device=device)[:, None] * NUM_QUERIES
    return torch.stack(
        [
            (base + torch.tensor(src, device=device)).reshape(-1),
            (base + torch.tensor(dst, device=device)).reshape(-1),
        ]
    )


class GripperSceneEncoder(nn.Module):
    """ϕ: (encoded scene, gripper pose R, p, width, flow time) -> joint queries."""

    def __init__(
        self,
        channels: int,
        l_max: int,
        layers: int,
        heads: int,
        k_query: int,
        k_query_coarse: int,
        pos_scale: float,
    ):
        super().__init__()
        self.channels, self.l_max, self.pos_scale = channels, l_max, pos_scale
        self.k1, self.k2 = k_query, k_query_coarse
        self.embedding = nn.Parameter(
            torch.randn(NUM_QUERIES, num_components(l_max), channels) * 0.5
        )
        self.state = nn.Sequential(
            nn.Linear(2 * TIME_FEATURES, channels), nn.SiLU(), nn.Linear(channels, channels)
        )
        self.layers = nn.ModuleList(QueryLayer(channels, l_max, heads) for _ in range(layers))

    def forward(
        self,
        scene: EncodedScene,
        R: torch.Tensor,
        p: torch.Tensor,
        width: torch.Tensor,
        t: torch.Tensor,
    ) -> JointQueries:
        """R (G, 3, 3), p (G, 3) network units, width (G,) metres, t (G,) flow time; the grasps
        are grouped by scene (G = S * grasps per scene, scene-major)."""
        pos = query_positions_torch(R, p, width, self.pos_scale)
        x = torch.einsum("gij,qjc->gqic", wigner_D(R, self.l_max), self.embedding)
        state = torch.cat(
            [
                sinusoidal_encoding(t, TIME_FEATURES, 1.0),
                sinusoidal_encoding(width / gripper.MAX_WIDTH, TIME_FEATURES, 1.0),
            ],
            dim=-1,
        )
        x = torch.cat([x[..., :1, :] + self.state(state)[:, None, None, :], x[..., 1:, :]], dim=-2)
        flat_pos = pos.reshape(-1, 3)
        # one edge geometry per step, shared by every query layer
        to_queries = edge_geometry(
            scene.pos.reshape(-1, 3),
            scene_edges(scene, pos, self.k1, self.k2),
            self.l_max,
            pos_dst=flat_pos,
        )
        among = edge_geometry(flat_pos, _query_edges(len(pos), pos.device), self.l_max)
        for layer in self.layers:
            x = layer(x, scene, to_queries, among)
        return JointQueries(pos, x)
