"""Quality against speed by the flow's sampler and step count (``icgrasp bench sampler``).

For each (sampler, steps) setting, on the same seeded scenes: the raw success of the flow's
samples on full clouds of floating objects (``evaluation.base``), and on objects at rest on the
table seen once by a robot camera (``evaluation.table``) the success of the first grasp and of
all the planner publishes, with the planner's wall time. Settings alternate scene by scene, so
their latency ratios see the same machine.
"""

from __future__ import annotations

import time

import numpy as np
from tqdm import tqdm

from icgrasp_ros.evaluation.base import make_scenes
from icgrasp_ros.evaluation.table import PLANE, make_table_scenes, table_cloud
from icgrasp_ros.planning.config import DEFAULTS
from icgrasp_ros.planning.context_store import ContextStore
from icgrasp_ros.planning.planner import GraspPlanner

SETTINGS = (("euler", 20), ("euler", 10), ("euler", 5), ("heun", 10), ("heun", 5), ("heun", 3))


def bench_sampler(
    policy,
    names: list[str],
    num_scenes: int,
    num_grasps: int = DEFAULTS.num_grasps,
    seed: int = 0,
    settings: tuple[tuple[str, int], ...] = SETTINGS,
    progress: bool = True,
) -> dict:
    """One row per setting (module docstring): ``raw_success`` (full clouds), ``first_success``
    and ``published_success`` (table), ``p50_ms`` of the table plans and ``speedup``, the first
    setting's p50 over this one's."""
    raw = {s: [] for s in settings}
    for scene in tqdm(make_scenes(names, num_scenes, seed), "full", disable=not progress):
        ex = scene.executor()
        cloud = scene.cloud("full", ex)
        encoded = policy.encode_cloud(cloud, scene.seed)
        for sampler, steps in settings:
            poses, widths = policy.plan(
                cloud, num_grasps, scene.seed, steps, encoded=encoded, sampler=sampler
            )
            raw[sampler, steps] += [r.success for r in ex.execute_many(poses, widths)]
    planners = {s: GraspPlanner(policy, ContextStore(None), sampler=s[0]) for s in settings}
    first, published, times = ({s: [] for s in settings} for _ in range(3))
    for scene in tqdm(make_table_scenes(names, num_scenes, seed), "table", disable=not progress):
        ex = scene.executor()
        cloud = table_cloud(scene, ex)
        for setting, planner in planners.items():
            start = time.perf_counter()
            plan = planner.plan(cloud, num_grasps, setting[1], scene.seed, PLANE)
            times[setting].append(1000 * (time.perf_counter() - start))
            ok = [r.success for r in ex.execute_many(plan.poses, plan.widths)]
            first[setting].append(bool(ok and ok[0]))
            published[setting] += ok
    p50 = {s: float(np.median(times[s])) for s in settings}
    rows = [
        {
            "sampler": s[0],
            "steps": s[1],
            "raw_success": float(np.mean(raw[s])),
            "first_success": float(np.mean(first[s])),
            "published_success": float(np.mean(published[s])) if published[s] else 0.0,
            "p50_ms": p50[s],
            "speedup": p50[settings[0]] / p50[s],
        }
        for s in settings
    ]
    return {"scenes": num_scenes, "grasps_per_scene": num_grasps, "rows": rows}


def markdown(result: dict) -> str:
    """The rows as a Markdown table."""
    lines = [
        "| sampler | steps | raw success (full) | first grasp (table) | published (table) "
        "| p50 ms | speed-up |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in result["rows"]:
        lines.append(
            f"| {r['sampler']} | {r['steps']} | {r['raw_success']:.3f} | "
            f"{r['first_success']:.3f} | {r['published_success']:.3f} | {r['p50_ms']:.0f} | "
            f"{r['speedup']:.2f}x |"
        )
    return "\n".join(lines)
