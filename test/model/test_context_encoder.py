"""The context encoder: invariance of cached context, equivariant modulation, B = 0..64."""

import numpy as np
import pytest
import torch
from tiny_policy import tiny_config

from icgrasp_ros.geometry import make_pose, random_rotations, rotation_angle_between
from icgrasp_ros.model.context_encoder import ContextEncoder
from icgrasp_ros.model.flow_matching import FlowState, sample_prior
from icgrasp_ros.model.policy import GraspPolicy
from icgrasp_ros.model.wigner import wigner_D
from icgrasp_ros.sim.objects import load_object

TINY = tiny_config(flow_steps=10, context=True)


@pytest.fixture(scope="module")
def policy():
    torch.manual_seed(0)
    p = GraspPolicy(TINY).eval()
    for param in p.context_encoder.out.parameters():  # leave the identity start: make it steer
        torch.nn.init.normal_(param, std=0.5)
    return p


@pytest.fixture(scope="module")
def scene():
    obj = load_object("proc/mug_002")
    pts, _ = obj.sample_surface(300, np.random.default_rng(0))
    grasp = make_pose(np.eye(3)[[0, 2, 1]] * [[1], [1], [-1]], np.array([0.0, 0.0, 0.15]))
    return pts, grasp


def random_motion(seed):
    rng = np.random.default_rng(seed)
    return make_pose(random_rotations(1, rng)[0], rng.uniform(-0.5, 0.5, 3))


def test_cached_context_is_invariant_to_moving_scene_and_grasp_together(policy, scene):
    pts, grasp = scene
    a = policy.encode_context([pts], grasp[None], np.array([0.05]))
    g = random_motion(1)
    b = policy.encode_context([pts @ g[:3, :3].T + g[:3, 3]], (g @ grasp)[None], np.array([0.05]))
    torch.testing.assert_close(a.pos, b.pos, atol=1e-4, rtol=0)
    torch.testing.assert_close(a.feat, b.feat, atol=1e-4, rtol=0)


def test_sampled_grasps_do_not_depend_on_where_the_context_scene_was(policy, scene):
    pts, grasp = scene
    g = random_motion(2)
    ctx_a = policy.encode_context([pts], grasp[None], np.array([0.05]))
    ctx_b = policy.encode_context(
        [pts @ g[:3, :3].T + g[:3, 3]], (g @ grasp)[None], np.array([0.05])
    )
    x0 = sample_prior(6, torch.Generator().manual_seed(0), TINY.noise_std)
    pa, _ = policy.plan(pts, 6, seed=0, noise=x0, context=ctx_a)
    pb, _ = policy.plan(pts, 6, seed=0, noise=x0, context=ctx_b)
    np.testing.assert_allclose(pa, pb, atol=1e-4)
    p0, _ = policy.plan(pts, 6, seed=0, noise=x0)
    assert np.abs(p0 - pa).max() > 1e-3  # the context does change the grasps


def test_conditioned_policy_is_equivariant(policy, scene):
    pts, grasp = scene
    ctx = policy.encode_context([pts], grasp[None], np.array([0.05]))
    g = random_motion(3)
    x0 = sample_prior(6, torch.Generator().manual_seed(1), TINY.noise_std)
    Rt = torch.tensor(g[:3, :3], dtype=torch.float32)
    x0g = FlowState(Rt @ x0.R, x0.p @ Rt.T, x0.w.clone())
    pa, wa = policy.plan(pts, 6, seed=0, noise=x0, context=ctx)
    pb, wb = policy.plan(pts @ g[:3, :3].T + g[:3, 3], 6, seed=0, noise=x0g, context=ctx)
    expected = g @ pa
    assert np.abs(expected[:, :3, 3] - pb[:, :3, 3]).max() < 1e-3
    assert rotation_angle_between(expected[:, :3, :3], pb[:, :3, :3]).max() < 1e-3
    np.testing.assert_allclose(wa, wb, atol=1e-4)


def test_modulation_weights_are_scalars_per_irrep():
    """Eq. 5 commutes with rotations: modulating rotated features = rotating modulated ones."""
    torch.manual_seed(0)
    feat = torch.randn(5, 4, 9, 8)
    w = torch.rand(5, 4, 3, 8) + 0.5
    R = torch.tensor(random_rotations(1, np.random.default_rng(4))[0], dtype=torch.float32)
    D = wigner_D(R, 2)
    rotated_then = ContextEncoder.modulate(torch.einsum("ij,gqjc->gqic", D, feat), w, 2)
    then_rotated = torch.einsum("ij,gqjc->gqic", D, ContextEncoder.modulate(feat, w, 2))
    torch.testing.assert_close(rotated_then, then_rotated, atol=1e-5, rtol=0)
    # a per-component (not per-irrep) scaling breaks it: the check can fail
    per_component = torch.rand(9, 8) + 0.5
    broken = torch.einsum("ij,gqjc->gqic", D, feat) * per_component
    assert (broken - torch.einsum("ij,gqjc->gqic", D, feat * per_component)).abs().max() > 1e-2


@pytest.mark.parametrize("size", [0, 1, 64])
def test_any_context_size_works(policy, scene, size):
    pts, grasp = scene
    ctx = (
        policy.encode_context([pts] * size, np.repeat(grasp[None], size, 0), np.full(size, 0.05))
        if size
        else policy.empty_context()
    )
    assert len(ctx) == size
    poses, widths = policy.plan(pts, 4, seed=0, context=ctx)
    assert np.all(np.isfinite(poses)) and np.all(np.isfinite(widths))


def test_context_checkpoint_round_trip(policy, scene, tmp_path):
    pts, grasp = scene
    policy.save(tmp_path / "c.pt")
    loaded = GraspPolicy.load(tmp_path / "c.pt")
    ctx = loaded.encode_context([pts], grasp[None], np.array([0.05]))
    np.testing.assert_array_equal(
        policy.plan(
            pts, 3, seed=2, context=policy.encode_context([pts], grasp[None], np.array([0.05]))
        )[0],
        loaded.plan(pts, 3, seed=2, context=ctx)[0],
    )


def test_factored_edge_layers_equal_the_concatenated_ones(policy):
    """The gate and message MLPs see [v, s, d, time, current invariants, context invariants];
    their first layer is applied without building that concatenation
    (context_encoder._first_layer)."""
    from icgrasp_ros.model.context_encoder import _first_layer

    torch.manual_seed(1)
    layer = policy.context_encoder.gate[0]
    e, q, x = 10, 7, layer.in_features - 17
    edge, per_q, per_c = torch.randn(2, 3, 4, 5, e), torch.randn(2, 3, 4, q), torch.randn(2, 5, x)
    full = torch.cat(
        [
            edge,
            per_q[:, :, :, None].expand(-1, -1, -1, 5, -1),
            per_c[:, None, None].expand(-1, 3, 4, -1, -1),
        ],
        dim=-1,
    )
    torch.testing.assert_close(
        _first_layer(layer.weight, layer.bias, edge, per_q, per_c),
        layer(full),
        atol=1e-5,
        rtol=1e-5,
    )


def test_empty_context_weights_equal_a_fully_masked_context(policy, scene):
    """B = 0 skips the edge MLPs (every gated sum is zero); a context whose only slot is masked
    out goes through them and must give the same w for every scene, grasp and query."""
    pts, grasp = scene
    ctx = policy.encode_context([pts], grasp[None], np.array([0.05]))
    x = sample_prior(6, torch.Generator().manual_seed(3), 1.0)
    t = torch.full((2, 3), 0.4)
    enc = policy.context_encoder
    with torch.no_grad():
        q = policy.joint_queries(policy.encode_cloud(pts).scene, x, torch.full((6,), 0.4))
        current = type(q)(q.pos.unflatten(0, (2, 3)), q.feat.unflatten(0, (2, 3)))
        masked = enc.weights(current, ctx.expand(2), t, torch.zeros(2, 1, dtype=torch.bool))
        empty = enc.weights(current, policy.empty_context().expand(2), t)
        used = enc.weights(current, ctx.expand(2), t)
    assert empty.shape == masked.shape == (2, 3, 4, 3, TINY.channels)
    torch.testing.assert_close(empty, masked, atol=1e-6, rtol=0)
    assert (used - empty).abs().max() > 1e-3  # a used slot does differ


def test_a_flow_step_without_context_moves_as_with_a_fully_masked_one(policy, scene):
    """Without a context the step skips the grasp frames and the edge MLPs (w is one
    constant); a context whose only slot is masked out goes through both, and must give the
    same displacement."""
    pts, grasp = scene
    ctx = policy.encode_context([pts], grasp[None], np.array([0.05]))
    x = sample_prior(6, torch.Generator().manual_seed(4), 1.0)
    t = torch.full((6,), 0.3)
    with torch.no_grad():
        encoded = policy.encode_cloud(pts).scene
        fast = policy.displacement(encoded, x, t)
        masked = policy.displacement(
            encoded, x, t, ctx.expand(1), torch.zeros(1, 1, dtype=torch.bool)
        )
        used = policy.displacement(encoded, x, t, ctx)
    for a, b in zip(fast, masked):
        torch.testing.assert_close(a, b, atol=1e-6, rtol=0)
    assert (fast[0] - used[0]).abs().max() > 1e-4  # a used slot does move the grasps
