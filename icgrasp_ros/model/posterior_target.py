"""The posterior-mean flow-matching target: E[displacement | x_t] over a scene's candidate grasps.

The conditional target (``flow_matching.displacement``) regresses x_t onto the one grasp x1 it
was drawn towards; most of its variance is the choice of x1, which x_t does not determine. When
a scene's grasp distribution is a finite candidate set (the dataset's verified grasps the scene
allows, each drawn with equal probability), the marginal target — the displacement to each
candidate weighted by the probability that x_t came from it — is computable in closed form.
Regressing onto it has the same minimiser as the conditional loss (conditional flow matching,
Lipman et al. 2023, Thm. 2) with less variance per sample.

Likelihood of x_t given the candidate x1 = (R1, p1, w1) under ``flow_matching.sample_prior`` and
its straight path, up to factors all candidates share:

- position: p0 = (p_t − t·p1)/(1 − t) ~ N(0, σ²I), so −|p_t − t·p1|² / (2σ²(1 − t)²);
- rotation: R0 = exp(−ω/(1 − t))·R1 with ω = log(R1·R_tᵀ) is Haar-uniform and the path scales
  its rotation vector by (1 − t), so the density is sin²(θ/2) / sin²(φ/2) with φ = |ω| and
  θ = φ/(1 − t); zero where θ > π (no shortest geodesic from such an R0);
- the jaw twin R1·Rz(π) is a candidate of its own, counted only where R0 lies nearer to it than
  to the other twin (``flow_matching.nearest_symmetric`` paired them that way);
- width: w0 = (w_t − t·w1)/(1 − t) must lie in [0, MAX_WIDTH], uniform there.
"""

from __future__ import annotations

import math

import torch

from icgrasp_ros.geometry import gripper, so3_exp_torch, so3_log_torch
from icgrasp_ros.model.flow_matching import ROT_Z_PI, FlowState, displacement

# slack for x_t given in float32, so that rounding never rules out the true candidate: on the
# rotation tests (radians, traces), and on the width (m; float32 rounds it to ~1e-9)
_TOL = 1e-4
_WIDTH_TOL = 1e-6


def posterior_displacement(
    xt: FlowState, t: torch.Tensor, x1: FlowState, pools: list[FlowState], noise_std: float
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """E[(log(R1 R_tᵀ), p1 − p_t, w1 − w_t) | x_t] over each scene's candidates.

    ``xt``, ``t`` and ``x1`` (the grasps the samples were drawn towards) hold S·G samples, G per
    scene in scene order; ``pools`` the S scenes' candidate grasps (K_s each, the set x1 was
    drawn from, same frame and units). A sample whose every candidate is ruled out by rounding
    keeps its conditional target. Returns float32 tensors shaped like ``displacement``.
    """
    num_scenes = len(pools)
    per_scene = len(t) // num_scenes
    with torch.no_grad():
        R1, p1, w1, valid = _twins(pools)  # (S, 2K, ...)
        Rt = xt.R.double().view(num_scenes, per_scene, 1, 3, 3)
        pt = xt.p.double().view(num_scenes, per_scene, 1, 3)
        wt = xt.w.double().view(num_scenes, per_scene, 1)
        tt = t.double().view(num_scenes, per_scene, 1)
        omega = so3_log_torch(R1[:, None] @ Rt.transpose(-1, -2))  # (S, G, 2K, 3)
        logw, ok = _log_likelihood(omega, R1, p1, w1, pt, wt, tt, noise_std)
        ok &= valid[:, None]
        weight = torch.softmax(logw.masked_fill(~ok, -math.inf), dim=-1).nan_to_num(0.0)
        mean = (
            (weight[..., None] * omega).sum(-2),
            (weight[..., None] * (p1[:, None] - pt)).sum(-2),
            (weight * (w1[:, None] - wt)).sum(-1),
        )
        known = ok.any(-1).reshape(-1)
        own = displacement(xt, x1)
        return tuple(
            torch.where(known.view(-1, *[1] * (o.dim() - 1)), m.reshape(o.shape).to(o), o)
            for m, o in zip(mean, own)
        )


def _twins(pools: list[FlowState]) -> tuple[torch.Tensor, ...]:
    """Candidates and their jaw twins padded to one length: R (S, 2K, 3, 3), p, w, valid."""
    size = max(len(pool.w) for pool in pools)
    like = {"dtype": torch.float64, "device": pools[0].w.device}
    flip = ROT_Z_PI.to(**like)
    R, p, w, valid = [], [], [], []
    for pool in pools:
        pad = size - len(pool.w)
        Rs = torch.cat([pool.R.double(), torch.eye(3, **like).expand(pad, 3, 3)])
        ps = torch.cat([pool.p.double(), torch.zeros(pad, 3, **like)])
        ws = torch.cat([pool.w.double(), torch.zeros(pad, **like)])
        used = torch.arange(size, device=like["device"]) < len(pool.w)
        R.append(torch.cat([Rs, Rs @ flip]))
        p.append(torch.cat([ps, ps]))
        w.append(torch.cat([ws, ws]))
        valid.append(torch.cat([used, used]))
    return torch.stack(R), torch.stack(p), torch.stack(w), torch.stack(valid)


def _log_likelihood(omega, R1, p1, w1, pt, wt, tt, noise_std):
    """log p(x_t | x1) up to shared terms and whether it is nonzero, per (scene, sample, twin)."""
    phi = omega.norm(dim=-1)
    theta = phi / (1 - tt)
    ok = theta <= math.pi + _TOL
    # R0 implied by each twin must be nearer to it than to the other twin
    R0 = so3_exp_torch(-omega / (1 - tt)[..., None]) @ R1[:, None]
    half = R1.shape[1] // 2
    other = torch.cat([R1[:, half:], R1[:, :half]], dim=1)
    ok &= (R0 * R1[:, None]).sum((-1, -2)) >= (R0 * other[:, None]).sum((-1, -2)) - _TOL
    rot = torch.where(
        phi > 1e-4,
        2 * torch.log(torch.sin(theta.clamp(max=math.pi) / 2).clamp_min(1e-12))
        - 2 * torch.log(torch.sin(phi / 2).clamp_min(1e-12)),
        -2 * torch.log(1 - tt).expand_as(phi),
    )
    pos = -((pt - tt[..., None] * p1[:, None]) ** 2).sum(-1) / (2 * (noise_std * (1 - tt)) ** 2)
    lo = tt * w1[:, None]
    ok &= (wt >= lo - _WIDTH_TOL) & (wt <= lo + (1 - tt) * gripper.MAX_WIDTH + _WIDTH_TOL)
    return rot + pos, ok
