"""Flow matching on SE(3) x width (the base method, the paper's reference [8]).

State x = (R, p, w): world rotation, position in network units (centred on the cloud,
divided by ``pos_scale``), width in metres. Prior: R0 uniform on SO(3), p0 ~ N(0, σ²I),
w0 ~ U[0, max]. Path: geodesic R_t = exp(t log(R1 R0ᵀ)) R0 (equal to R0 exp(t log(R0ᵀR1))),
linear p_t and w_t. The network predicts the remaining displacement to x1,
(log(R1 R_tᵀ), p1 − p_t, w1 − w_t); the loss weights it by 1/(1 − t) with t clipped.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch

from icgrasp_ros.geometry import (
    geodesic_interpolate_torch,
    gripper,
    random_rotations_torch,
    so3_exp_torch,
    so3_log_torch,
)

T_MAX = 0.99  # t ~ U[0, T_MAX)
WEIGHT_CLIP = 0.1  # 1 / max(1 - t, WEIGHT_CLIP)
ROT_Z_PI = torch.diag(torch.tensor([-1.0, -1.0, 1.0]))  # the jaw's symmetry: fingers swapped


@dataclass
class FlowState:
    R: torch.Tensor  # (G, 3, 3)
    p: torch.Tensor  # (G, 3)
    w: torch.Tensor  # (G,)

    def to(self, device: torch.device | str) -> "FlowState":
        return FlowState(self.R.to(device), self.p.to(device), self.w.to(device))


def sample_prior(n: int, generator: torch.Generator, noise_std: float) -> FlowState:
    R = random_rotations_torch(n, generator, torch.float32)
    p = torch.randn(n, 3, generator=generator, device=generator.device) * noise_std
    w = torch.rand(n, generator=generator, device=generator.device) * gripper.MAX_WIDTH
    return FlowState(R, p, w)


def nearest_symmetric(R0: torch.Tensor, R1: torch.Tensor) -> torch.Tensor:
    """R1 or R1·Rz(π), whichever is closer to R0: both close the jaw on the same contacts, and
    the nearer one gives the shorter, easier flow path (an invariant choice)."""
    flipped = R1 @ ROT_Z_PI.to(R1)
    # larger trace = smaller angle
    closer = (R0 * flipped).sum((-1, -2)) > (R0 * R1).sum((-1, -2))
    return torch.where(closer[:, None, None], flipped, R1)


def interpolate(x0: FlowState, x1: FlowState, t: torch.Tensor) -> FlowState:
    R = geodesic_interpolate_torch(x0.R, x1.R, t)
    return FlowState(R, x0.p + t[:, None] * (x1.p - x0.p), x0.w + t * (x1.w - x0.w))


def displacement(xt: FlowState, x1: FlowState) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The regression target: (log(R1 R_tᵀ), p1 − p_t, w1 − w_t)."""
    return so3_log_torch(x1.R @ xt.R.transpose(-1, -2)), x1.p - xt.p, x1.w - xt.w


def flow_loss(
    pred: tuple,
    target: tuple,
    t: torch.Tensor,
    width_weight: float = 100.0,
    weights: torch.Tensor | None = None,
) -> torch.Tensor:
    """Weighted squared displacement error; the width (metres, ≤ 0.08) is scaled to matter.
    ``weights`` (N,) ≥ 0 weigh the targets (reward-weighted flow matching: the loss is their
    weighted mean, so weights of 1 give the plain loss); None weighs all alike."""
    err = (
        ((pred[0] - target[0]) ** 2).sum(-1)
        + ((pred[1] - target[1]) ** 2).sum(-1)
        + width_weight * (pred[2] - target[2]) ** 2
    )
    err = err / (1 - t).clamp_min(WEIGHT_CLIP)
    if weights is None:
        return err.mean()
    return (weights * err).sum() / weights.sum().clamp_min(1e-12)


SAMPLERS = ("euler", "heun")


def euler_step(x: FlowState, pred: tuple, t: float, dt: float) -> FlowState:
    """Move a fraction dt / (1 − t) of the predicted remaining displacement (the velocity of
    the straight path); on the last step (t + dt ≥ 1) that is the jump to the predicted x1."""
    return _moved(x, pred, min(dt / max(1.0 - t, 1e-6), 1.0))


def _moved(x: FlowState, pred: tuple, frac: float) -> FlowState:
    """x moved by ``frac`` of the displacement ``pred`` (rotation vector applied on the left)."""
    omega, v, dw = pred
    R = so3_exp_torch(frac * omega) @ x.R
    return FlowState(R, x.p + frac * v, (x.w + frac * dw).clamp(0.0, gripper.MAX_WIDTH))


def heun_step(
    x: FlowState, pred: tuple, t: float, dt: float, predict: Callable[[FlowState, float], tuple]
) -> FlowState:
    """Heun's second-order step: the Euler step's velocity (predicted displacement over 1 − t)
    averaged with the velocity ``predict(x', t + dt)`` at the point it reaches, applied from x
    (rotations as world-frame rotation vectors, as in ``euler_step``); the last step (t + dt ≥ 1)
    is the Euler jump to the predicted x1."""
    if t + dt >= 1.0 - 1e-6:
        return euler_step(x, pred, t, dt)
    ahead = euler_step(x, pred, t, dt)
    second = predict(ahead, t + dt)
    a, b = 1.0 / (1.0 - t), 1.0 / (1.0 - t - dt)
    velocity = tuple(0.5 * (a * u + b * v) for u, v in zip(pred, second))
    return _moved(x, velocity, dt)
