"""How well context transfer carries grasps (``icgrasp bench transfer``), on the region tasks of
the in-context evaluation (``context_evaluation``), whose true motions are known.

Per task and context size: each registered entry's error at its grasp (fingertip centre of the
estimated against the true motion), the target-region hit rate of the transferred grasps with
the estimated motions and with the true ones (the registration's share of the misses), and the
time per entry. With ``start_times`` the planner's published grasps from each flow start time
too: hit rate, success in the executor and how many distinct grasps (5 mm and 10° apart) there
are, the trade-off that chose ``TRANSFER_T``.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from icgrasp_ros.evaluation.context import (
    DEFAULT_SIZES,
    encode_task_context,
    make_region_tasks,
    run_task,
)
from icgrasp_ros.geometry import gripper
from icgrasp_ros.planning.context_transfer import (
    carry_grasps,
    register_entries,
    transferred_entries,
)

# m: a registration that puts the grasp farther off than this is counted wrong
OFF = 0.01
# m, degrees: grasps closer than both in fingertip centre and approach are one
DISTINCT = (0.005, 10.0)


def distinct_grasps(poses: np.ndarray) -> int:
    """Grasps left after greedily merging each with all that lie within DISTINCT of it."""
    tcp, z = gripper.tcp_positions(poses), poses[:, :3, 2]
    near = (np.linalg.norm(tcp[:, None] - tcp[None], axis=-1) < DISTINCT[0]) & (
        np.degrees(np.arccos(np.clip(z @ z.T, -1.0, 1.0))) < DISTINCT[1]
    )
    left, count = np.ones(len(poses), bool), 0
    for i in range(len(poses)):
        if left[i]:
            count += 1
            left &= ~near[i]
    return count


def _planned(
    policy, task, encoded, size: int, start_t: float, num_grasps: int
) -> tuple[float, list[bool], int]:
    """Hit rate, outcomes and distinct count of the published grasps
    (``context_evaluation.run_task``)."""
    poses, _, hits, ok = run_task(policy, task, size, num_grasps, encoded, start_t)
    return float(hits.mean()) if len(hits) else 0.0, list(ok), distinct_grasps(poses)


def bench_transfer(
    names: list[str],
    num_scenes: int,
    sizes: tuple[int, ...],
    seed: int,
    dataset_dir: str | Path,
    policy=None,
    start_times: tuple[float, ...] = (),
    num_grasps: int = 16,
    progress: bool = True,
    min_hits: int = max(DEFAULT_SIZES),
) -> dict:
    """Figures per context size (module docstring); ``policy`` is needed for ``start_times``.
    ``min_hits`` is what the region draw asks of a region, by default as ``icgrasp eval`` asks
    with its default sizes, so the tasks are the evaluation's first ones."""
    from tqdm import tqdm

    tasks = make_region_tasks(names, num_scenes, seed, dataset_dir, max(min_hits, max(sizes)))
    rows = {
        b: {
            "errors": [],
            "hit": [],
            "hit_true": [],
            "seconds": 0.0,
            "entries": 0,
            **{f"t={t:g}": {"hit": [], "ok": [], "distinct": []} for t in start_times},
        }
        for b in sizes
    }
    for task in tqdm(tasks, desc="transfer", unit="scene", disable=not progress):
        cloud, s = task.world_cloud(), task.scene.seed
        clouds, poses, widths = task.context(max(sizes))
        encoded = encode_task_context(policy, task, max(sizes)) if start_times else None
        for b in sizes:
            r, last = rows[b], list(transferred_entries(b))  # the entries a transfer registers
            T_true = task.true_motions(b)[last]
            t0 = time.perf_counter()
            regs = register_entries(cloud, [clouds[i] for i in last], poses[last], s, last)
            r["seconds"] += time.perf_counter() - t0
            r["entries"] += len(regs)
            estimated = np.stack([reg.T for reg in regs]) @ poses[last]
            r["errors"] += list(
                np.linalg.norm(
                    gripper.tcp_positions(estimated) - gripper.tcp_positions(T_true @ poses[last]),
                    axis=1,
                )
            )
            r["hit"].append(
                float(task.hits(*carry_grasps(regs, poses[last], widths[last])).mean())
            )
            r["hit_true"].append(float(task.hits(T_true @ poses[last], widths[last]).mean()))
            for t in start_times:
                hit, ok, n = _planned(policy, task, encoded, b, t, num_grasps)
                p = r[f"t={t:g}"]
                p["hit"].append(hit)
                p["ok"] += ok
                p["distinct"].append(n)
    return {
        "scenes": len(tasks),
        "seed": seed,
        "grasps": num_grasps,
        "sizes": {str(b): _summary(rows[b], start_times) for b in sizes},
    }


def _summary(r: dict, start_times: tuple[float, ...]) -> dict:
    e = np.array(r["errors"])
    out = {
        "entries": int(r["entries"]),
        "off_share": float(np.mean(e > OFF)),
        "median_error_mm": 1000 * float(np.median(e)),
        "transferred_hit": float(np.mean(r["hit"])),
        "transferred_hit_true_motion": float(np.mean(r["hit_true"])),
        "ms_per_entry": 1000 * r["seconds"] / max(r["entries"], 1),
    }
    for t in start_times:
        p = r[f"t={t:g}"]
        out[f"planned_t={t:g}"] = {
            "hit": float(np.mean(p["hit"])),
            "success": float(np.mean(p["ok"])),
            "distinct": float(np.mean(p["distinct"])),
        }
    return out
