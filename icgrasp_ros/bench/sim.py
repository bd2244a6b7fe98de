"""Executor throughput: executed grasps per second on one core (``icgrasp bench sim``)."""

from __future__ import annotations

import time

import numpy as np

from icgrasp_ros.sim.antipodal import sample_antipodal
from icgrasp_ros.sim.executor import GraspExecutor, Protocol, Scene
from icgrasp_ros.sim.objects import BrokenMeshError, load_object

# The same candidates under variants of the protocol, to show what the touch window decides:
# a check at a single control step, and half a second more of holding still.
PROTOCOL_VARIANTS = {
    "one_step_touch": Protocol(touch_window=Protocol().timestep * Protocol().control_every),
    "hold_0.5s": Protocol(hold_time=0.5),
}


def bench_sim(
    names: list[str], grasps_per_object: int = 100, seed: int = 0, variants: bool = False
) -> dict:
    """Execute ``grasps_per_object`` antipodal candidates on each object (floating, the
    dataset's setting) in this one process; only the execution is timed, not the sampling
    or model compilation. Returns {"grasps_per_s", "objects", "grasps", "success_rate"}, with
    ``variants`` also the success rate of the same candidates under ``PROTOCOL_VARIANTS``."""
    rng = np.random.default_rng(seed)
    executed, successes, seconds, used = 0, 0, 0.0, 0
    variant_successes = dict.fromkeys(PROTOCOL_VARIANTS, 0) if variants else {}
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
        for key in variant_successes:
            other = GraspExecutor(Scene(obj, np.eye(4), table=False), PROTOCOL_VARIANTS[key])
            variant_successes[key] += sum(
                r.success for r in other.execute_many(cand.poses, cand.widths)
            )
    return {
        "grasps_per_s": executed / max(seconds, 1e-9),
        "objects": used,
        "grasps": executed,
        "success_rate": successes / max(executed, 1),
        "seed": seed,
        **{f"success_rate_{k}": v / max(executed, 1) for k, v in variant_successes.items()},
    }
