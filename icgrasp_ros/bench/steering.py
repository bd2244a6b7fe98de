"""Context steering by mode, on the scene's own object or across instances
(``icgrasp bench steering``).

On region tasks (full clouds, each context entry in its own pose and sampling; the context made
on the scene's own object, ``evaluation.context.make_region_tasks``, or on another instance or a
stretched twin, ``evaluation.cross_instance``) the planner plans ``grasps`` grasps per task and
context size, its store holding the context grasps as successes, in three modes:

- ``off``: registration off (``transfer_t`` 0) and no learned steering: the flow's own context
  encoder (eqs. 1–5) alone;
- ``learned``: registration off, the shipped learned steering (``planning.learned_steering``);
- ``registration``: context transfer by registration alone (no learned steering);
- ``defaults``: the planner's defaults, registration or the learned steering by the fit
  (``planning.steering_decision``).

Figures: target-region hit rate of the published grasps (mean and standard error over the
tasks) and their success in the executor; on full clouds, or with ``views`` on one camera view
of the scene and one of every context entry.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from tqdm import tqdm

from icgrasp_ros.bench.plan import successes_store
from icgrasp_ros.evaluation.context import RegionTask, make_region_tasks
from icgrasp_ros.evaluation.cross_instance import make_instance_tasks, make_stretch_tasks
from icgrasp_ros.evaluation.everyday import make_everyday_tasks
from icgrasp_ros.model.context_scorer import ContextScorer
from icgrasp_ros.planning.config import DEFAULTS
from icgrasp_ros.planning.planner import GraspPlanner

MODES = {
    "off": {"transfer_t": 0.0, "learned_steering": False},
    "learned": {"transfer_t": 0.0, "learned_steering": True},
    "registration": {"transfer_t": DEFAULTS.context_transfer, "learned_steering": False},
    "defaults": {"transfer_t": DEFAULTS.context_transfer, "learned_steering": True},
}
CONTEXT_FROM = ("same", "instance", "stretch", "everyday")


def region_tasks(
    source: str,
    objects: list[str],
    count: int,
    seed: int,
    dataset,
    min_hits: int,
    regions: str = "half",
) -> list[RegionTask]:
    """``count`` tasks whose context is made on the scene's object (``same``), on another
    procedural instance (``instance``; ``objects`` unused), on the original of a stretched
    twin (``stretch``), or on the everyday protocol (``everyday``: executed context grasps
    on a stretched twin or, for household objects, every other task on another instance; the
    ``regions`` kind of ``evaluation.everyday``)."""
    if source == "everyday":
        return make_everyday_tasks(objects, count, seed, regions, "mixed")
    if source == "same":
        return make_region_tasks(objects, count, seed, dataset, min_hits)
    if source == "instance":
        return make_instance_tasks(count, seed, dataset)
    if source == "stretch":
        return make_stretch_tasks(objects, count, seed, dataset, min_hits)
    raise ValueError(f"context source must be one of {CONTEXT_FROM}, got {source!r}")


def _run(
    policy,
    task: RegionTask,
    size: int,
    mode: str,
    grasps: int,
    view: bool,
    settings: dict,
    steering: ContextScorer | None = None,
) -> tuple[np.ndarray, np.ndarray, list, dict]:
    """Hit mask, the mask of grasps that miss the region but hit a turned image of it
    (``RegionTask.turned_hits``), per-grasp success and the
    ``transfer`` stage's notes (the fit and the steering decision; empty without it) of one
    plan with ``size`` context entries in ``mode``, on
    full clouds or (``view``) single camera views of the scene and of every context entry;
    ``settings``: more ``GraspPlanner`` keyword arguments; ``steering``: the learned mode's
    scorer if not the shipped one."""
    store = successes_store(*task.context(size, view), capacity=64)
    planner = GraspPlanner(policy, store, **MODES[mode], **settings)
    if mode in ("learned", "defaults") and steering is not None:
        planner.steering = steering
    if mode == "learned" and size and planner.steering is None:
        raise ValueError("no learned steering ships for this checkpoint")
    cloud = task.world_cloud(view)
    result = planner.plan(cloud, grasps, policy.config.flow_steps, task.scene.seed)
    outcomes = task.scene.executor().execute_many(result.poses, result.widths)
    P, W = result.poses, result.widths
    hit = task.hits(P, W)
    notes = result.trace["transfer"].notes if "transfer" in result.trace.names() else {}
    return hit, task.turned_hits(P, W) & ~hit, [r.success for r in outcomes], notes


def bench_steering(
    policy,
    sets: dict[str, list[str]],
    tasks: int,
    sizes: tuple[int, ...],
    seed: int,
    dataset: str | Path,
    grasps: int = 32,
    progress: bool = True,
    context_from: str = "same",
    modes: tuple[str, ...] = tuple(MODES),
    views: bool = False,
    settings: dict | None = None,
    steering: str | Path | None = None,
    regions: str = "half",
) -> dict:
    """Hit rates (with standard errors), the share of tasks without a hit and success by set,
    mode and context size (keys ``<mode>_<size>``; at size 0 every mode plans the same, so it
    is planned once), with each task's hit rates (``per_task``) and, where a task's shape cannot
    tell its region from a turned image (the everyday protocol), the symmetric and the other
    tasks apart (``_split``); ``views``: single camera views instead of full clouds;
    ``settings``: planner keyword arguments every mode plans with (the learned steering's
    ``steer_rounds``, ...); ``steering``: a scorer file the learned mode uses instead of the
    shipped one; ``regions``: the everyday protocol's region kind. ValueError for an unknown
    mode, or a scorer not trained on ``policy``'s ϕ."""
    unknown = set(modes) - set(MODES)
    if unknown or not modes:
        raise ValueError(f"steering modes must be among {tuple(MODES)}, got {modes}")
    result = {
        "seed": seed,
        "tasks": tasks,
        "grasps": grasps,
        "sizes": list(sizes),
        "context_from": context_from,
        "clouds": "partial" if views else "full",
        "settings": settings or {},
        "steering": str(steering) if steering else "shipped",
        "sets": {},
    }
    if context_from == "everyday":
        result["regions"] = regions
    scorer = ContextScorer.load(steering) if steering else None
    if scorer is not None:
        scorer.check(policy)
    keys = [f"{m}_{k}" for m in modes for k in sizes]
    for name, objects in sets.items():
        todo = region_tasks(context_from, objects, tasks, seed, dataset, max(sizes), regions)
        rows = []
        for task in tqdm(todo, desc=f"steering {name}", disable=not progress):
            row = {"object": task.scene.obj.name, "symmetric": task.symmetric}
            row["hit"], row["turned"], row["ok"], row["notes"] = {}, {}, {}, {}
            for k in sizes:
                run = lambda m: _run(policy, task, k, m, grasps, views, settings or {}, scorer)
                once = run(modes[0]) if not k else None
                for m in modes:
                    hit, turned, ok, notes = once or run(m)
                    key = f"{m}_{k}"
                    row["hit"][key], row["turned"][key] = _rate(hit), _rate(turned)
                    row["ok"][key] = ok
                    if notes:
                        row["notes"][key] = notes
            rows.append(row)
        result["sets"][name] = _summary(rows, keys)
    return result


def _rate(mask: np.ndarray) -> float:
    """Share of a plan's grasps in ``mask``; 0 for a plan without grasps."""
    return float(mask.mean()) if len(mask) else 0.0


def _hit_figures(rows: list[dict], keys: list[str]) -> dict:
    """Task count, mean hit rate (with its standard error) and zero-hit share of ``rows``."""
    hits = {key: np.array([r["hit"][key] for r in rows]) for key in keys}
    mean = lambda v: float(np.mean(v)) if len(v) else None
    return {
        "tasks": len(rows),
        "hit": {key: mean(v) for key, v in hits.items()},
        "hit_sem": {
            key: float(np.std(v) / np.sqrt(len(v))) if len(v) else None for key, v in hits.items()
        },
        "zero_hit": {key: mean(v == 0) for key, v in hits.items()},
    }


def _summary(rows: list[dict], keys: list[str]) -> dict:
    """A set's figures from its tasks' rows (``bench_steering``)."""
    success = {key: sum((r["ok"][key] for r in rows), []) for key in keys}
    out = _hit_figures(rows, keys)
    out["success"] = {key: float(np.mean(v)) if v else None for key, v in success.items()}
    if any(r["symmetric"] for r in rows):
        out |= _split(rows, keys)
    out["per_task"] = [
        {k: r[k] for k in ("object", "symmetric", "notes")}
        | {"hit": {key: round(r["hit"][key], 4) for key in keys}}
        for r in rows
    ]
    return out


def _split(rows: list[dict], keys: list[str]) -> dict:
    """``_hit_figures`` of the tasks whose shape tells the region apart (``asymmetric``) and of
    the others (``symmetric``, with the hit rate on a turned image of the region)."""
    out = {}
    for part, sym in (("asymmetric", False), ("symmetric", True)):
        sub = [r for r in rows if r["symmetric"] is sym]
        out[part] = _hit_figures(sub, keys)
        if sym:
            out[part]["turned_hit"] = {
                key: float(np.mean([r["turned"][key] for r in sub])) if sub else None
                for key in keys
            }
    return out
