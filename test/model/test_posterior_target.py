"""The posterior-mean flow target: exact for one candidate, and E[target - posterior | x_t] = 0."""

import pytest
import torch

from icgrasp_ros.geometry import random_rotations_torch, so3_log_torch
from icgrasp_ros.model.flow_matching import (
    T_MAX,
    FlowState,
    displacement,
    interpolate,
    nearest_symmetric,
    sample_prior,
)
from icgrasp_ros.model.posterior_target import posterior_displacement


def _pool(k: int, gen: torch.Generator) -> FlowState:
    return FlowState(
        random_rotations_torch(k, gen, torch.float32),
        torch.randn(k, 3, generator=gen),
        torch.rand(k, generator=gen) * 0.08,
    )


def _draw(pools: list[FlowState], per_scene: int, gen: torch.Generator, noise_std=1.0):
    picks = [torch.randint(len(p.w), (per_scene,), generator=gen) for p in pools]
    x1 = FlowState(*(torch.cat([getattr(p, f)[c] for p, c in zip(pools, picks)]) for f in "Rpw"))
    x0 = sample_prior(len(x1.w), gen, noise_std)
    x1.R = nearest_symmetric(x0.R, x1.R)
    t = torch.rand(len(x1.w), generator=gen) * T_MAX
    return interpolate(x0, x1, t), t, x1


def test_one_candidate_gives_the_conditional_target():
    gen = torch.Generator().manual_seed(0)
    pools = [_pool(1, gen) for _ in range(3)]
    xt, t, x1 = _draw(pools, 8, gen)
    for post, own in zip(posterior_displacement(xt, t, x1, pools, 1.0), displacement(xt, x1)):
        torch.testing.assert_close(post, own, atol=1e-5, rtol=0)


def test_at_time_zero_every_candidate_is_equally_likely():
    gen = torch.Generator().manual_seed(1)
    pools = [_pool(5, gen) for _ in range(2)]
    xt, t, x1 = _draw(pools, 6, gen)
    t = torch.zeros_like(t)
    xt = interpolate(FlowState(xt.R, xt.p, xt.w), x1, t)
    _, v, dw = posterior_displacement(xt, t, x1, pools, 1.0)
    mean_p = torch.stack([p.p.mean(0) for p in pools]).repeat_interleave(6, 0)
    torch.testing.assert_close(v, mean_p - xt.p, atol=1e-5, rtol=0)
    mean_w = torch.stack([p.w.mean() for p in pools]).repeat_interleave(6)
    torch.testing.assert_close(dw, mean_w - xt.w, atol=1e-6, rtol=0)
    # rotations: the mean over candidates of the log to the jaw twin nearer x_t (= x_0)
    omega = posterior_displacement(xt, t, x1, pools, 1.0)[0]
    for i in range(len(t)):
        pool = pools[i // 6]
        twin = nearest_symmetric(xt.R[i].expand(len(pool.w), 3, 3), pool.R)
        expected = so3_log_torch(twin @ xt.R[i].T).mean(0)
        torch.testing.assert_close(omega[i], expected, atol=1e-5, rtol=0)


def _max_z(noise_std: float) -> float:
    """Largest |z| of E[(conditional − posterior) · f(x_t)] over features f and components: the
    conditional target minus its posterior mean is orthogonal to every function of x_t."""
    gen = torch.Generator().manual_seed(2)
    pools = [_pool(3, gen)]
    xt, t, x1 = _draw(pools, 20000, gen)
    feats = torch.cat([xt.p, xt.R.flatten(1), 10 * xt.w[:, None], torch.ones_like(t)[:, None]], 1)
    post = posterior_displacement(xt, t, x1, pools, noise_std)
    z = []
    for own, mean in zip(displacement(xt, x1), post):
        residual = (own - mean).reshape(len(t), -1)
        prod = feats[:, :, None] * residual[:, None, :]
        z.append(prod.mean(0) / (prod.std(0) / len(t) ** 0.5))
    return torch.cat([a.flatten() for a in z]).abs().max().item()


@pytest.mark.parametrize("wrong", [0.7, 1.5])
def test_residual_is_orthogonal_to_x_t_only_under_the_true_prior(wrong):
    assert _max_z(1.0) < 4.5
    assert _max_z(wrong) > 6.0  # a posterior under the wrong prior is caught
