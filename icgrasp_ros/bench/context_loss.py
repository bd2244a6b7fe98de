"""How much the context tells the flow (``icgrasp bench context-loss``).

On seeded region-steering batches (training_data.draw_batch, paper §III-B) the flow-matching
loss of each checkpoint is taken twice on the same noise and times: with the batch's context
and with every context slot masked (the unconditioned policy). A ratio near 1 means the
context does not inform the velocity, whatever the architecture claims; steering shows as a
ratio well below 1. Figures are means over the batches, with the seed and objects printed."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from icgrasp_ros.training.data import Batch, draw_batch, load_samples
from icgrasp_ros.training.train import training_loss


def _losses(policy, batches: list[Batch], seed: int) -> list[float]:
    return [
        float(training_loss(policy, b, torch.Generator().manual_seed(seed + i)))
        for i, b in enumerate(batches)
    ]


@torch.no_grad()
def context_loss(
    policies: dict,
    dataset: Path,
    names: list[str],
    num_batches: int = 20,
    scenes: int = 8,
    grasps: int = 16,
    max_context: int = 16,
    partial_fraction: float = 0.5,
    seed: int = 0,
) -> dict:
    """Mean loss with and without context per named policy, on the same batches."""
    samples = load_samples(dataset, names, seed, progress=False)
    if not samples:
        raise ValueError(f"no objects with grasps in {dataset}")
    cfg = next(iter(policies.values())).config
    rng = np.random.default_rng(seed)
    batches = [
        draw_batch(
            samples,
            scenes,
            grasps,
            cfg.num_points,
            cfg.pos_scale,
            partial_fraction,
            rng,
            max_context,
        )
        for _ in range(num_batches)
    ]
    masked = [replace(b, context_mask=torch.zeros_like(b.context_mask)) for b in batches]
    rows = {}
    for name, policy in policies.items():
        with_ctx, without = (
            np.mean(_losses(policy, batches, seed)),
            np.mean(_losses(policy, masked, seed)),
        )
        rows[name] = {
            "loss_context": float(with_ctx),
            "loss_no_context": float(without),
            "ratio": float(with_ctx / without),
        }
    return {
        "seed": seed,
        "objects": len(samples),
        "batches": num_batches,
        "scenes_per_batch": scenes,
        "grasps_per_scene": grasps,
        "max_context": max_context,
        "policies": rows,
    }
