"""Does the flow's own context encoder steer? (``icgrasp bench raw-steering``).

On the in-context evaluation's region tasks (``evaluation.context.make_region_tasks``, full
clouds) the policy samples grasps with the context queries of the first K entries (eqs. 1–5),
from pure noise and without clearance or ranking, and the figure is the share of the raw
samples that hit the region, by K. The control plans with the largest context of *another*
task (another object, another region): a context that steers lifts the hit rate above it; a
rate that the wrong context reaches as well is no steering.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from tqdm import tqdm

from icgrasp_ros.evaluation.context import encode_task_context, make_region_tasks


def raw_steering(
    policy,
    objects: list[str],
    num_tasks: int,
    sizes: tuple[int, ...],
    seed: int,
    dataset: str | Path,
    grasps: int = 32,
    progress: bool = True,
) -> dict:
    """Mean raw hit rate by context size and with another task's context (``shuffled``)."""
    if policy.context_encoder is None:
        raise ValueError("raw steering needs a checkpoint with a context encoder")
    tasks = make_region_tasks(objects, num_tasks, seed, dataset, max(sizes))
    hits = {k: [] for k in sizes}
    shuffled = []
    for i, task in enumerate(tqdm(tasks, desc="raw steering", disable=not progress)):
        cloud, s = task.world_cloud(), task.scene.seed
        encoded = encode_task_context(policy, task, max(sizes))
        for k in sizes:
            context = encoded.first(k).queries if k else None
            hits[k].append(task.hits(*policy.plan(cloud, grasps, seed=s, context=context)).mean())
        other = encode_task_context(policy, tasks[(i + 1) % len(tasks)], max(sizes))
        poses = policy.plan(cloud, grasps, seed=s, context=other.queries)
        shuffled.append(task.hits(*poses).mean())
    return {
        "seed": seed,
        "tasks": len(tasks),
        "grasps": grasps,
        "hit": {str(k): float(np.mean(v)) for k, v in hits.items()},
        "shuffled": {"size": max(sizes), "hit": float(np.mean(shuffled))},
    }
