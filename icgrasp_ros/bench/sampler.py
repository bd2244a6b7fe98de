"""Quality against speed by checkpoint, points, sampler and steps (``icgrasp bench sampler``).

For each setting (a checkpoint, the points its encoder takes, the flow's integrator and step
count, and the planner's ``sample_factor``), on the same seeded scenes: the raw success of the
flow's samples on full clouds of floating objects (``evaluation.base``), and on objects at rest
on the table seen once by a robot camera (``evaluation.table``) the raw success of the flow's
samples, the success of the planner's first grasp and of all it publishes, with the planner's
wall time. Settings alternate scene by scene, so their latency ratios see the same machine.
"""

from __future__ import annotations

import copy
import dataclasses
import time
from dataclasses import dataclass

import numpy as np
from tqdm import tqdm

from icgrasp_ros.evaluation.base import make_scenes
from icgrasp_ros.evaluation.table import PLANE, make_table_scenes, policy_cloud, table_cloud
from icgrasp_ros.planning.config import DEFAULTS
from icgrasp_ros.planning.context_store import ContextStore
from icgrasp_ros.planning.planner import GraspPlanner

SAMPLER_STEPS = (
    ("euler", 20),
    ("euler", 10),
    ("euler", 5),
    ("heun", 10),
    ("heun", 5),
    ("heun", 3),
)


@dataclass(frozen=True)
class Setting:
    """One row of the trade-off: ``checkpoint`` names a policy of the run, ``points`` the
    encoder's subset size (0: the checkpoint's own ``num_points``), ``sample_factor`` the
    planner's (the raw samples are ``num_grasps`` either way)."""

    checkpoint: str
    sampler: str
    steps: int
    points: int = 0
    sample_factor: int = DEFAULTS.sample_factor


def with_points(policy, points: int):
    """``policy`` encoding ``points`` points instead of its own ``num_points`` (the weights are
    shared, not copied; 0 returns ``policy``)."""
    if not points or points == policy.config.num_points:
        return policy
    other = copy.copy(policy)
    other.config = dataclasses.replace(policy.config, num_points=points)
    return other


def evaluations(steps: int, sampler: str) -> int:
    """Network evaluations of a plan: one per Euler step, two per Heun step but the last."""
    return steps if sampler == "euler" else 2 * steps - 1


def bench_sampler(
    policies: dict,
    names: list[str],
    num_scenes: int,
    num_grasps: int = DEFAULTS.num_grasps,
    seed: int = 0,
    settings: tuple[Setting, ...] = tuple(Setting("base", *s) for s in SAMPLER_STEPS),
    progress: bool = True,
) -> dict:
    """One row per setting (module docstring): ``raw_success`` (full clouds), ``raw_table``,
    ``first_success`` and ``published_success`` (table), ``p50_ms`` of the table plans and
    ``speedup``, the first setting's p50 over this one's. ``policies`` maps each setting's
    ``checkpoint`` to its loaded policy."""
    encoders = {(s.checkpoint, s.points) for s in settings}
    policy_of = {k: with_points(policies[k[0]], k[1]) for k in encoders}
    posed = {s: policy_of[s.checkpoint, s.points] for s in settings}
    raw = {s: [] for s in settings}
    for scene in tqdm(make_scenes(names, num_scenes, seed), "full", disable=not progress):
        ex = scene.executor()
        cloud = scene.cloud("full", ex)
        # one encoding per (checkpoint, points), shared by the settings that differ in sampler
        encoded = {k: p.encode_cloud(cloud, scene.seed) for k, p in policy_of.items()}
        for s, policy in posed.items():
            poses, widths = policy.plan(
                cloud,
                num_grasps,
                scene.seed,
                s.steps,
                encoded=encoded[s.checkpoint, s.points],
                sampler=s.sampler,
            )
            raw[s] += [r.success for r in ex.execute_many(poses, widths)]
    planners = {
        s: GraspPlanner(p, ContextStore(None), sampler=s.sampler, sample_factor=s.sample_factor)
        for s, p in posed.items()
    }
    raw_table, first, published, times = ({s: [] for s in settings} for _ in range(4))
    for scene in tqdm(make_table_scenes(names, num_scenes, seed), "table", disable=not progress):
        ex = scene.executor()
        cloud = table_cloud(scene, ex)
        seen = {k: policy_cloud(p, cloud, scene.seed) for k, p in policy_of.items()}
        encoded = {k: policy_of[k].encode_cloud(c, scene.seed) for k, c in seen.items()}
        for s, planner in planners.items():
            key = s.checkpoint, s.points
            poses, widths = posed[s].plan(
                seen[key], num_grasps, scene.seed, s.steps, encoded=encoded[key], sampler=s.sampler
            )
            raw_table[s] += [r.success for r in ex.execute_many(poses, widths)]
            start = time.perf_counter()
            plan = planner.plan(cloud, num_grasps, s.steps, scene.seed, PLANE)
            times[s].append(1000 * (time.perf_counter() - start))
            ok = [r.success for r in ex.execute_many(plan.poses, plan.widths)]
            first[s].append(bool(ok and ok[0]))
            published[s] += ok
    p50 = {s: float(np.median(times[s])) for s in settings}
    rows = [
        {
            "checkpoint": s.checkpoint,
            "channels": posed[s].config.channels,
            "points": posed[s].config.num_points,
            "scorer": posed[s].success_scorer is not None,
            "sampler": s.sampler,
            "steps": s.steps,
            "sample_factor": s.sample_factor,
            "evaluations": evaluations(s.steps, s.sampler),
            "raw_success": float(np.mean(raw[s])),
            "raw_table": float(np.mean(raw_table[s])),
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
        "| checkpoint | channels | points | sampler | steps | sample factor | raw (full) "
        "| raw (table) | first grasp (table) | published (table) | p50 ms | speed-up |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in result["rows"]:
        lines.append(
            f"| {r['checkpoint']} | {r['channels']} | {r['points']} | {r['sampler']} | "
            f"{r['steps']} | {r['sample_factor']} | {r['raw_success']:.3f} | "
            f"{r['raw_table']:.3f} | {r['first_success']:.3f} | "
            f"{r['published_success']:.3f} | {r['p50_ms']:.0f} | "
            f"{r['speedup']:.2f}x |"
        )
    return "\n".join(lines)
