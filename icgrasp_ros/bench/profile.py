"""Where a plan's time goes (``icgrasp bench plan --profile``).

Three levels, all wall time on this process's torch threads:

- per stage of the planner's pipeline (``planning.pipeline``), from each plan's own trace;
- per network evaluation of the flow (one Euler step is one, a Heun step two): how many a plan
  makes and what one costs;
- per part of one evaluation: ϕ's edge frames and query embedding, its gather from the scene,
  its messages among the four queries, its attention, its feed-forward block, the context
  modulation (eq. 5) and the flow head.

Each figure is the median over the timed plans and its share is of the plan's median.
"""

from __future__ import annotations

import time
from collections import defaultdict
from contextlib import contextmanager
from typing import Iterator

import numpy as np

from icgrasp_ros.bench.plan import PROFILE_OBJECT, bench_context, successes_store
from icgrasp_ros.planning.config import DEFAULTS
from icgrasp_ros.planning.planner import GraspPlanner
from icgrasp_ros.planning.trace import summarise
from icgrasp_ros.sim.objects import load_object

EVALUATION = "network evaluation"
# the modules of one query layer of ϕ, by the part of an evaluation each is
LAYER_PARTS = {
    "gather": "gather from the scene",
    "q2q": "messages among the queries",
    "attention": "attention over the queries",
    "ffn": "feed-forward",
}


@contextmanager
def _timed_parts(policy, seconds: dict[str, float]) -> Iterator[None]:
    """Add into ``seconds`` the time of every flow evaluation (``EVALUATION``, with a count
    under ``'evaluations'``) and of its parts, while the block runs. Only calls inside an
    evaluation count: the score stage runs ϕ too, at the finished grasps."""
    starts: dict[str, float] = {}
    handles, inside = [], [False]

    def hook(module, name: str) -> None:
        pre = lambda *_: starts.__setitem__(name, time.perf_counter())

        def post(*_) -> None:
            if inside[0]:
                seconds[name] += time.perf_counter() - starts[name]

        handles.extend([module.register_forward_pre_hook(pre), module.register_forward_hook(post)])

    for layer in policy.gripper_encoder.layers:
        for attribute, name in LAYER_PARTS.items():
            hook(getattr(layer, attribute), name)
    hook(policy.gripper_encoder, "ϕ")
    hook(policy.flow_head, "flow head")
    displacement = policy.displacement

    def timed(*args, **kwargs):
        inside[0], start = True, time.perf_counter()
        out = displacement(*args, **kwargs)
        seconds[EVALUATION] += time.perf_counter() - start
        seconds["evaluations"] += 1
        inside[0] = False
        return out

    policy.displacement = timed
    try:
        yield
    finally:
        del policy.displacement  # the instance attribute shadowed the method
        for handle in handles:
            handle.remove()


def _per_evaluation_ms(per_plan: list[dict[str, float]], key: str) -> float:
    """Median over the plans of ``key``'s ms per flow evaluation."""
    return float(np.median([1000 * p[key] / max(p["evaluations"], 1) for p in per_plan]))


def _evaluation_parts(per_plan: list[dict[str, float]]) -> dict[str, float]:
    """Median ms per evaluation of each part; what ϕ spends outside its layers is its edge
    frames and embedding, what an evaluation spends outside ϕ and the head is the context."""
    ms = lambda key: _per_evaluation_ms(per_plan, key)
    layers = LAYER_PARTS.values()
    parts = {"edge frames and embedding": ms("ϕ") - sum(ms(k) for k in layers)}
    parts.update({k: ms(k) for k in layers})
    parts["context modulation"] = ms(EVALUATION) - ms("ϕ") - ms("flow head")
    parts["flow head"] = ms("flow head")
    return parts


def profiled_planner(
    policy,
    context: int,
    transfer_t: float,
    sample_factor: int,
    sampler: str,
    scene_collision: bool = False,
) -> GraspPlanner:
    """A planner with the given settings whose store holds ``context`` successes on the
    profiled object (``bench.plan.bench_context``), chosen as its context; for 0 an empty store
    and the default ``context_size``, as a node's first plan."""
    entries = bench_context(policy, load_object(PROFILE_OBJECT), context, 0)
    clouds, poses, widths = entries[1] if entries else ((), (), ())
    return GraspPlanner(
        policy,
        successes_store(clouds, poses, widths, capacity=max(context, 1)),
        context_size=context or DEFAULTS.context_size,
        transfer_t=transfer_t,
        sample_factor=sample_factor,
        sampler=sampler,
        scene_collision=scene_collision,
    )


def profile_plan(
    planner,
    cloud: np.ndarray,
    num_grasps: int,
    steps: int,
    repeats: int = 10,
    seed: int = 0,
    obstacles: np.ndarray | None = None,
) -> dict:
    """Profile ``repeats`` plans of ``planner`` on ``cloud`` (N, 3; each plan another seed,
    after one warm-up; ``obstacles`` (K, 3) the rest of the scene): the plan's p50 ms, per stage
    its p50 ms and share of that, the flow's evaluations per plan with the p50 ms of one, and
    per part of one evaluation its p50 ms and share of an evaluation."""
    planner.plan(cloud, num_grasps, steps, seed, obstacles=obstacles)
    traces, latencies, per_plan = [], [], []
    for r in range(repeats):
        seconds: dict[str, float] = defaultdict(float)
        with _timed_parts(planner.policy, seconds):
            result = planner.plan(cloud, num_grasps, steps, seed + r, obstacles=obstacles)
        traces.append(result.trace)
        latencies.append(result.latency_ms)
        per_plan.append(seconds)
    plan_ms = float(np.median(latencies))
    stages = {
        name: {"ms": s["ms_p50"], "share": s["ms_p50"] / plan_ms}
        for name, s in summarise(traces).items()
    }
    evaluation_ms = _per_evaluation_ms(per_plan, EVALUATION)
    parts = {
        name: {"ms": ms, "share": ms / evaluation_ms}
        for name, ms in _evaluation_parts(per_plan).items()
    }
    return {
        "plan_p50_ms": plan_ms,
        "stages": stages,
        "evaluations_per_plan": float(np.median([p["evaluations"] for p in per_plan])),
        "evaluation_p50_ms": evaluation_ms,
        "evaluation_parts": parts,
    }


def profile_table(profile: dict) -> str:
    """The profile as two Markdown tables: stages, then the parts of one evaluation."""
    lines = [
        f"plan p50 {profile['plan_p50_ms']:.1f} ms; the flow makes "
        f"{profile['evaluations_per_plan']:g} network evaluations of "
        f"{profile['evaluation_p50_ms']:.2f} ms each",
        "",
        "| stage | p50 ms | share of the plan |",
        "|---|---|---|",
    ]
    lines += [
        f"| `{k}` | {v['ms']:.1f} | {v['share']:.0%} |" for k, v in profile["stages"].items()
    ]
    lines += ["", "| part of one evaluation | p50 ms | share |", "|---|---|---|"]
    lines += [
        f"| {k} | {v['ms']:.2f} | {v['share']:.0%} |"
        for k, v in profile["evaluation_parts"].items()
    ]
    return "\n".join(lines)
