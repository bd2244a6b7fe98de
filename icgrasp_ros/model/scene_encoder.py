"""The equivariant scene encoder: an FPS pyramid with kNN graphs and SO(2) convolutions.

Points -> level-1 nodes (FPS) -> level-2 nodes (FPS of level 1), the base method's pyramid
scaled down for a CPU (docs/how_it_works.md, section 2). The graph is built once per cloud
(numpy FPS, torch kNN) and the encoder runs once per plan: the flow steps only re-run the
gripper part.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from icgrasp_ros.geometry.point_cloud import farthest_point_sampling, knn
from icgrasp_ros.model.irreps import num_components
from icgrasp_ros.model.layers import (
    EdgeGeometry,
    EquivariantRMSNorm,
    Gate,
    SO2Convolution,
    edge_geometry,
)


@dataclass
class SceneGraph:
    """S scenes of equal sizes, positions in network units (centred, scaled)."""

    points: torch.Tensor  # (S, P, 3)
    level1: torch.Tensor  # (S, N1, 3)
    level2: torch.Tensor  # (S, N2, 3)

    @property
    def num_scenes(self) -> int:
        return self.points.shape[0]

    def to(self, device: torch.device) -> "SceneGraph":
        return SceneGraph(self.points.to(device), self.level1.to(device), self.level2.to(device))


@dataclass
class EncodedScene:
    """Both pyramid levels, concatenated per scene (level 1 first), as the queries see them."""

    graph: SceneGraph
    pos: torch.Tensor  # (S, N1 + N2, 3)
    feat: torch.Tensor  # (S, N1 + N2, n, C)


def _cyclic(idx: np.ndarray, size: int) -> np.ndarray:
    """Indices padded by repetition to ``size`` (tiny clouds give duplicate nodes, harmlessly)."""
    return np.resize(idx, size)


def build_scene_graph(
    clouds: list[np.ndarray], num_points: int, level_sizes: tuple[int, int]
) -> SceneGraph:
    """Pyramid node positions for each cloud (centred, scaled, at most ``num_points`` each:
    the caller subsamples). FPS picks the level nodes; it depends only on distances, so the
    graph moves rigidly with the cloud."""
    pts, l1, l2 = [], [], []
    for cloud in clouds:
        if len(cloud) > num_points:
            raise ValueError(f"cloud of {len(cloud)} points: subsample to {num_points} first")
        p = cloud[_cyclic(np.arange(len(cloud)), num_points)]
        n1 = p[_cyclic(farthest_point_sampling(p, level_sizes[0]), level_sizes[0])]
        n2 = n1[_cyclic(farthest_point_sampling(n1, level_sizes[1]), level_sizes[1])]
        pts.append(p)
        l1.append(n1)
        l2.append(n2)
    as_t = lambda xs: torch.as_tensor(np.stack(xs), dtype=torch.float32)
    return SceneGraph(as_t(pts), as_t(l1), as_t(l2))


def knn_edges(
    query: torch.Tensor, ref: torch.Tensor, k: int, skip_self: bool = False
) -> torch.Tensor:
    """Edges (2, S*Q*k) from the k nearest ``ref`` nodes (S, R, 3) to each ``query`` (S, Q, 3),
    as (src, dst) indices into the flattened (S*R) and (S*Q) node sets."""
    idx = knn(query, ref, k + int(skip_self))[..., int(skip_self) :]
    return edges_from_index(idx, ref.shape[1])


def edges_from_index(idx: torch.Tensor, num_ref: int) -> torch.Tensor:
    """Edges (2, S*Q*k) from per-scene neighbour indices ``idx`` (S, Q, k) into ``num_ref``
    nodes per scene, flattened over scenes."""
    s, q = idx.shape[:2]
    src = idx + (torch.arange(s, device=idx.device) * num_ref)[:, None, None]
    dst = torch.arange(s * q, device=idx.device).view(s, q, 1).expand_as(idx)
    return torch.stack([src.reshape(-1), dst.reshape(-1)])


class ConvBlock(nn.Module):
    """x_dst <- x_dst + SO2Conv(x_src); then norm and gate (a pre-activation residual block)."""

    def __init__(self, channels: int, l_max: int, use_dst: bool, max_dist: float):
        super().__init__()
        self.conv = SO2Convolution(
            channels, channels, l_max, use_dst=use_dst, max_dist=max_dist, aggregate="mean"
        )
        self.norm = EquivariantRMSNorm(channels, l_max)
        self.gate = Gate(channels, l_max)

    def forward(
        self, x_src: torch.Tensor, geo: EdgeGeometry, x_dst: torch.Tensor | None = None
    ) -> torch.Tensor:
        msg = self.conv(x_src, geo, x_dst)
        out = msg if x_dst is None else x_dst + msg
        return self.gate(self.norm(out))


class SceneEncoder(nn.Module):
    """Points -> level 1 (gather), level 1 <-> level 1, level 1 -> level 2, level 2 <-> level 2."""

    def __init__(self, channels: int, l_max: int, k_points: int, k_nodes: int):
        super().__init__()
        self.channels, self.l_max = channels, l_max
        self.k_points, self.k_nodes = k_points, k_nodes
        self.point_embedding = nn.Parameter(torch.ones(channels))
        self.gather1 = ConvBlock(channels, l_max, use_dst=False, max_dist=0.6)
        self.mix1 = ConvBlock(channels, l_max, use_dst=True, max_dist=1.0)
        self.gather2 = ConvBlock(channels, l_max, use_dst=False, max_dist=2.0)
        self.mix2 = ConvBlock(channels, l_max, use_dst=True, max_dist=3.0)

    def forward(self, graph: SceneGraph) -> EncodedScene:
        s, p = graph.points.shape[:2]
        n1, n2 = graph.level1.shape[1], graph.level2.shape[1]
        flat = lambda x: x.reshape(-1, 3)
        x0 = graph.points.new_zeros(s * p, num_components(self.l_max), self.channels)
        x0[:, 0] = self.point_embedding
        geo = lambda src, dst, edges: edge_geometry(
            flat(src), edges, self.l_max, pos_dst=flat(dst)
        )
        h1 = self.gather1(
            x0,
            geo(graph.points, graph.level1, knn_edges(graph.level1, graph.points, self.k_points)),
        )
        e11 = knn_edges(graph.level1, graph.level1, self.k_nodes, skip_self=True)
        h1 = self.mix1(h1, geo(graph.level1, graph.level1, e11), x_dst=h1)
        h2 = self.gather2(
            h1,
            geo(graph.level1, graph.level2, knn_edges(graph.level2, graph.level1, self.k_nodes)),
        )
        e22 = knn_edges(graph.level2, graph.level2, min(self.k_nodes, n2 - 1), skip_self=True)
        h2 = self.mix2(h2, geo(graph.level2, graph.level2, e22), x_dst=h2)
        feat = torch.cat([h1.view(s, n1, *h1.shape[1:]), h2.view(s, n2, *h2.shape[1:])], dim=1)
        return EncodedScene(graph, torch.cat([graph.level1, graph.level2], dim=1), feat)
