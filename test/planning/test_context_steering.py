"""On a small synthetic case the context measurably steers: a tiny model trained on one mug
whose two regions are its handle and its body; with four handle grasps as context (seen in
another pose) the planner's best grasps land on the handle far more often than at context 0.

What is asserted is the planner's output (the flow conditioned on the context, then ranked
with the affinity to it). The flow's own share is printed beside it: in a few hundred steps
the tiny model's modulation moves it little (docs/how_it_works.md, section 3)."""

from pathlib import Path

import numpy as np
import torch
from tiny_policy import TINY as TINY_POLICY

from icgrasp_ros.geometry import make_pose, random_rotations
from icgrasp_ros.model.policy import GraspPolicy, PolicyConfig
from icgrasp_ros.planning.context_store import ContextEntry, ContextStore
from icgrasp_ros.planning.planner import GraspPlanner
from icgrasp_ros.sim.objects import load_object
from icgrasp_ros.sim.regions import grasp_hits, named_region_mask
from icgrasp_ros.training.data import draw_batch, load_samples
from icgrasp_ros.training.train import training_loss

DATASET = Path(__file__).resolve().parents[2] / "data" / "grasps"
OBJECT = "proc/mug_001"  # 39 of its 256 verified grasps hit the handle
TINY = TINY_POLICY | dict(l_max=1, num_points=256, level_sizes=[64, 16], context=True)
STEPS = 300
CONTEXT = 4
TOP = 4  # the grasps a robot runs (the sim's execute_top_k)
# handle share of the top 4 with handle context minus at context 0
MARGIN = 0.3


def _train(samples) -> tuple[GraspPolicy, list[float]]:
    torch.manual_seed(0)
    policy = GraspPolicy(PolicyConfig.from_dict(TINY)).train()
    opt = torch.optim.Adam(policy.parameters(), lr=3e-3)
    rng, gen = np.random.default_rng(0), torch.Generator().manual_seed(0)
    losses = []
    for _ in range(STEPS):
        batch = draw_batch(
            samples,
            4,
            8,
            TINY["num_points"],
            policy.config.pos_scale,
            0.0,
            rng,
            max_context=CONTEXT,
        )
        loss = training_loss(policy, batch, gen)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    return policy.eval(), losses


def _handle_shares(
    policy, s, handle: np.ndarray, store: ContextStore, seed: int
) -> tuple[float, float]:
    """(planner's top-TOP share, the flow's share over all grasps) on the handle, object in a
    random pose."""
    rng = np.random.default_rng(seed)
    P = make_pose(random_rotations(1, rng)[0], rng.uniform(-0.1, 0.1, 3))
    result = GraspPlanner(policy, store).plan(
        s.surface @ P[:3, :3].T + P[:3, 3], 32, steps=10, seed=seed
    )
    hits = grasp_hits(s.surface, handle, np.linalg.inv(P) @ result.poses, result.widths)
    return float(hits[:TOP].mean()), float(hits.mean())


def test_handle_context_puts_more_grasps_on_the_handle():
    obj = load_object(OBJECT)
    samples = load_samples(DATASET, [OBJECT], seed=0, progress=False)
    s = samples[0]
    handle = named_region_mask(obj, s.surface, "handle")
    s.regions = [handle, named_region_mask(obj, s.surface, "body") & ~handle]
    policy, losses = _train(samples)
    assert np.mean(losses[-50:]) < 0.8 * np.mean(losses[:50])
    on_handle = np.flatnonzero(s.hits(handle))
    rng = np.random.default_rng(1)
    with_ctx, without = [], []
    for seed in range(4):
        store = ContextStore(None)
        # context seen in another pose
        Q = make_pose(random_rotations(1, rng)[0], rng.uniform(-0.2, 0.2, 3))
        for i in rng.choice(on_handle, CONTEXT, replace=False):
            grasp = Q @ make_pose(s.rotations[i], s.positions[i])
            store.add(
                ContextEntry(
                    (s.surface @ Q[:3, :3].T + Q[:3, 3]).astype(np.float32),
                    grasp,
                    float(s.widths[i]),
                )
            )
        with_ctx.append(_handle_shares(policy, s, handle, store, seed))
        without.append(_handle_shares(policy, s, handle, ContextStore(None), seed))
    top_with, top_without = np.mean([w[0] for w in with_ctx]), np.mean([w[0] for w in without])
    print(
        f"handle share, top {TOP}: {top_with:.2f} with context vs {top_without:.2f} without; "
        f"flow only: {np.mean([w[1] for w in with_ctx]):.2f} "
        f"vs {np.mean([w[1] for w in without]):.2f}"
    )
    assert top_with - top_without >= MARGIN, (with_ctx, without)
