"""Success scorer: the chance that a cleared grasp holds, learned from executed outcomes.

The flow proposes grasps, the clearance step (``planning.refinement``) makes them collision-free
against the cloud, and this ranks them, the role the discriminator plays in generate-then-rank
planners (GraspGen, GPD). It is a logistic model over

- ϕ's joint queries at the cleared grasp in the grasp's own frame (4 queries × all irreps
  components × channels): exactly what a context entry of that grasp would hold, and invariant
  to moving cloud and grasp together, so the score is too;
- the clearance step's cues (``CUES``): contact (cloud points between the pads, relative to the
  plan's most and absolute), consensus, the width, and how far the step widened the opening
  and backed the grasp off.

``scorer_training`` fits it on grasps the executor ran. It reads the ϕ of one checkpoint and
is stored in that checkpoint (``PolicyConfig.success_scorer``).
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from icgrasp_ros.geometry.gripper import NUM_QUERIES
from icgrasp_ros.model.context_encoder import raw_descriptors
from icgrasp_ros.model.irreps import num_components

CUES = ("contact", "enclosed", "consensus", "width", "widened", "retreat")


def feature_dim(channels: int, l_max: int) -> int:
    return len(CUES) + NUM_QUERIES * num_components(l_max) * channels


def grasp_features(
    policy, encoded, poses: np.ndarray, widths: np.ndarray, cues: np.ndarray
) -> np.ndarray:
    """(N, feature_dim) scorer inputs of N grasps (4x4 and widths in the frame of the cloud that
    ``policy.encode_cloud`` gave ``encoded``): their cues, then ϕ's joint queries in each grasp's
    frame."""
    return np.concatenate(
        [cues, raw_descriptors(policy.grasp_queries(encoded, poses, widths))], axis=1
    )


class SuccessScorer(nn.Module):
    """Logistic model on standardised features: logit = w · (x - mean) / std + b."""

    def __init__(self, dim: int):
        super().__init__()
        self.register_buffer("mean", torch.zeros(dim))
        self.register_buffer("std", torch.ones(dim))
        self.linear = nn.Linear(dim, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.linear((x - self.mean) / self.std).squeeze(-1)

    @torch.inference_mode()
    def probability(self, features: np.ndarray) -> np.ndarray:
        """(N,) success probabilities of (N, dim) features."""
        logits = self(torch.as_tensor(features, dtype=torch.float32)).double()
        # in float64: below 1, so a collision's -1 still ranks last
        return torch.sigmoid(logits).numpy()


def fit_scorer(features: np.ndarray, success: np.ndarray, l2: float = 1e-3) -> SuccessScorer:
    """Maximum likelihood with an L2 penalty ``l2``·|w|² on standardised features, full batch
    (L-BFGS, float64): a convex problem, so the fit does not depend on a seed."""
    x = torch.as_tensor(features, dtype=torch.float64)
    y = torch.as_tensor(success, dtype=torch.float64)
    if len(x) < 2 or y.min() == y.max():
        raise ValueError(
            f"fitting needs both outcomes among at least 2 grasps, got {len(x)} grasps, "
            f"{int(y.sum())} successes"
        )
    mean, std = x.mean(0), x.std(0) + 1e-6
    z = (x - mean) / std
    w = torch.zeros(x.shape[1], dtype=torch.float64, requires_grad=True)
    b = torch.zeros(1, dtype=torch.float64, requires_grad=True)
    opt = torch.optim.LBFGS(
        [w, b], max_iter=500, tolerance_grad=1e-9, line_search_fn="strong_wolfe"
    )

    def loss() -> torch.Tensor:
        opt.zero_grad()
        value = nn.functional.binary_cross_entropy_with_logits(z @ w + b, y) + l2 * w.pow(2).sum()
        value.backward()
        return value

    opt.step(loss)
    scorer = SuccessScorer(x.shape[1])
    with torch.no_grad():
        scorer.mean.copy_(mean)
        scorer.std.copy_(std)
        scorer.linear.weight.copy_(w[None])
        scorer.linear.bias.copy_(b)
    return scorer
