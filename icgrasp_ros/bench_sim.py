"""Executor throughput: executed grasps per second on one core (``icgrasp bench sim``)."""

from __future__ import annotations

import time

import numpy as np

from icgrasp_ros.antipodal import sample_antipodal
from icgrasp_ros.executor import GraspExecutor, Scene
from icgrasp_ros.objects import BrokenMeshError, load_object


def bench_sim(names: list[str], grasps_per_object: int = 100, seed: int = 0) -> dict:
    """Execute ``grasps_per_object`` antipodal candidates on each object (floating, the
    dataset's setting) in this one process; only the execution is timed, not the sampling
    or model compilation. Returns {"grasps_per_s", "objects", "grasps", "success_rate"}."""
    rng = np.random.default_rng(seed)
    executed, successes, seconds, used = 0, 0, 0.0, 0
    for name in names:
        try:
            obj = load_object(name)
        except BrokenMeshError:
            continue
        cand = sample_antipodal(obj, grasps_per_object, rng)
        cand = cand.subset(np.arange(min(len(cand), grasps_per_object)))
        if not len(cand):
            continue
        executor = GraspExecutor(Scene(obj, np.eye(4), table=False))
        start = time.perf_counter()
        results = executor.execute_many(cand.poses, cand.widths)
        seconds += time.perf_counter() - start
        executed += len(results)
        successes += sum(r.success for r in results)
        used += 1
    return {"grasps_per_s": executed / max(seconds, 1e-9), "objects": used, "grasps": executed,
            "success_rate": successes / max(executed, 1), "seed": seed}
