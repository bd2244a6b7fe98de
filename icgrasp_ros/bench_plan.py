"""Planning latency, cloud in to grasps out (``icgrasp bench plan``)."""

from __future__ import annotations

import time

import numpy as np
import torch

from icgrasp_ros.objects import load_object


def bench_plan(policy, num_grasps: tuple[int, ...] = (8, 32, 128), points: tuple[int, ...] = (512, 1024, 4096),
               steps: int = 20, repeats: int = 10, obj: str = "proc/mug_000", seed: int = 0) -> dict:
    """p50/p95 wall time of ``policy.plan`` per (grasps, cloud size), after one warm-up call.
    The cloud is a seeded surface sample of ``obj``; each repeat uses another flow seed."""
    o = load_object(obj)
    configs = []
    for n_pts in points:
        cloud, _ = o.sample_surface(n_pts, np.random.default_rng(seed))
        for n in num_grasps:
            policy.plan(cloud, n, seed=seed, steps=steps)
            times = []
            for r in range(repeats):
                start = time.perf_counter()
                policy.plan(cloud, n, seed=seed + r, steps=steps)
                times.append(1000 * (time.perf_counter() - start))
            configs.append({"num_grasps": n, "points": n_pts, "context": 0, "steps": steps,
                            "p50_ms": float(np.percentile(times, 50)), "p95_ms": float(np.percentile(times, 95))})
    return {"threads": torch.get_num_threads(), "device": "cpu", "configs": configs}
