"""The flow head: remaining displacement to the grasp from the joint queries.

Rotation and translation come from the l = 1 parts of the two origin queries (equivariant
vectors in the world frame), the width from the rotation-invariant features of all queries."""

from __future__ import annotations

import torch
from torch import nn

from icgrasp_ros.model.gripper_encoder import NUM_QUERIES, JointQueries, invariants
from icgrasp_ros.model.irreps import degree_slice, l1_to_vector


class FlowHead(nn.Module):
    def __init__(self, channels: int, l_max: int):
        super().__init__()
        self.l_max = l_max
        # a bias on a vector would break equivariance
        self.rot = nn.Linear(channels, 1, bias=False)
        self.trans = nn.Linear(channels, 1, bias=False)
        self.width = nn.Sequential(
            nn.Linear(NUM_QUERIES * (l_max + 1) * channels, channels),
            nn.SiLU(),
            nn.Linear(channels, 1),
        )

    def forward(self, q: JointQueries) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(ω (G, 3) world rotation vector, v (G, 3) network units, δw (G,) metres)."""
        vectors = l1_to_vector(q.feat[..., degree_slice(1), :])  # (G, 4, C, 3)
        omega = self.rot(vectors[:, 2].transpose(-1, -2)).squeeze(-1)
        v = self.trans(vectors[:, 3].transpose(-1, -2)).squeeze(-1)
        dw = self.width(invariants(q.feat, self.l_max).flatten(1)).squeeze(-1) * 0.1
        return omega, v, dw
