"""Learned steering against none, with registration off (``icgrasp bench steering``).

On the in-context evaluation's region tasks (``evaluation.context.make_region_tasks``: full
clouds, each context entry in its own pose and sampling), the planner with its defaults but
``transfer_t = 0`` plans ``grasps`` grasps per task and context size, with the shipped learned
steering (``planning.learned_steering``) and without it; the figure is the target-region hit
rate of the published grasps, mean and standard error over the tasks.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from tqdm import tqdm

from icgrasp_ros.bench.plan import successes_store
from icgrasp_ros.evaluation.context import RegionTask, make_region_tasks
from icgrasp_ros.planning.planner import GraspPlanner


def _planner(policy, task: RegionTask, size: int, steer: bool) -> GraspPlanner:
    store = successes_store(*task.context(size), capacity=64)
    return GraspPlanner(policy, store, transfer_t=0.0, learned_steering=steer)


def _hit(policy, task: RegionTask, size: int, steer: bool, grasps: int) -> float:
    planner = _planner(policy, task, size, steer)
    if steer and size and planner.steering is None:
        raise ValueError("no learned steering ships for this checkpoint")
    result = planner.plan(task.world_cloud(), grasps, policy.config.flow_steps, task.scene.seed)
    return float(task.hits(result.poses, result.widths).mean())


def bench_steering(
    policy,
    sets: dict[str, list[str]],
    tasks: int,
    sizes: tuple[int, ...],
    seed: int,
    dataset: str | Path,
    grasps: int = 32,
    progress: bool = True,
) -> dict:
    """Hit rates by set, context size and mode ('off' / 'learned'), with their standard errors."""
    result = {"seed": seed, "tasks": tasks, "grasps": grasps, "sizes": list(sizes), "sets": {}}
    for name, objects in sets.items():
        region_tasks = make_region_tasks(objects, tasks, seed, dataset, max(sizes))
        hits = {f"{mode}_{k}": [] for mode in ("off", "learned") for k in sizes}
        for task in tqdm(region_tasks, desc=f"steering {name}", disable=not progress):
            for k in sizes:
                hits[f"off_{k}"].append(_hit(policy, task, k, False, grasps))
                learned = _hit(policy, task, k, True, grasps) if k else hits[f"off_{k}"][-1]
                hits[f"learned_{k}"].append(learned)
        result["sets"][name] = {
            "tasks": len(region_tasks),
            "hit": {key: float(np.mean(v)) for key, v in hits.items()},
            "hit_sem": {key: float(np.std(v) / np.sqrt(len(v))) for key, v in hits.items()},
        }
    return result
