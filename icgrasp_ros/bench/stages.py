"""What each hand-made stage of the planner adds where users are (``icgrasp bench stages``).

The table evaluation (``evaluation.table``: objects at rest, one robot-camera view) with the
whole planner and with one stage taken out at a time, on the same seeded scenes: the top-up
batches (``plane_topup`` 0), the turn of grasps through the table (dropped instead), the
clearance step's moves (the flow's grasps published unmoved, ranked as cleared), the learned
success scorer (ranking by consensus and contact instead), and the flow alone (its first sample
above the table, no clearance, no ranking).
"""

from __future__ import annotations

from contextlib import contextmanager

from icgrasp_ros.evaluation.table import evaluate_table
from icgrasp_ros.planning.config import DEFAULTS

# key -> (row name, GraspPlanner options, with the success scorer)
VARIANTS = {
    "all": ("planner (all stages)", {}, True),
    "topup": ("without top-up", {"topup": 0}, True),
    "turn": ("without table turn", {"turn": False}, True),
    "refine": ("without clearance moves", {"refine": False}, True),
    "scorer": ("without success scorer", {}, False),
}
FLOW_ONLY = "flow only (first sample above the table)"


@contextmanager
def _scorer(policy, keep: bool):
    """The policy with its success scorer, or without it for the block."""
    scorer = policy.success_scorer
    if not keep:
        policy.success_scorer = None
    try:
        yield policy
    finally:
        policy.success_scorer = scorer


def bench_stages(
    policy,
    names: list[str],
    num_scenes: int,
    num_grasps: int,
    seed: int,
    progress: bool = True,
    steps: int = DEFAULTS.flow_steps,
    variants: tuple[str, ...] = tuple(VARIANTS),
    sample_factor: int = DEFAULTS.sample_factor,
) -> dict:
    """One row per variant (module docstring; ``variants``: keys of VARIANTS, ValueError for
    others): first-grasp, best-4 and published success and grasps published per scene; with
    ``all``, also the flow-only row (the first grasp only). ``steps`` and ``sample_factor``:
    the planner's, in every variant."""
    unknown = set(variants) - set(VARIANTS)
    if unknown:
        raise ValueError(f"stage variants must be among {tuple(VARIANTS)}, got {sorted(unknown)}")
    rows = {}
    for name, options, scorer in (VARIANTS[v] for v in variants):
        with _scorer(policy, scorer):
            r = evaluate_table(
                policy,
                names,
                num_scenes,
                num_grasps,
                seed,
                progress=progress,
                planner_options={"sample_factor": sample_factor, **options},
                steps=steps,
            )
        rows[name] = {
            k: r[k]
            for k in ("first_success", "top4_success", "published_success", "published_per_scene")
        }
        if not options and scorer:
            rows[FLOW_ONLY] = {"first_success": r["raw_first_success"]}
    return {
        "scenes": num_scenes,
        "grasps_per_scene": num_grasps,
        "sample_factor": sample_factor,
        "rows": rows,
    }


def markdown(result: dict) -> str:
    """The rows as a Markdown table."""
    cell = lambda v: "" if v is None else f"{v:.3f}" if isinstance(v, float) else str(v)
    keys = ("first_success", "top4_success", "published_success", "published_per_scene")
    lines = [
        "| planner | first grasp | best 4 | all published | published per scene |",
        "|---|---|---|---|---|",
    ]
    for name, r in result["rows"].items():
        lines.append(f"| {name} | " + " | ".join(cell(r.get(k)) for k in keys) + " |")
    return "\n".join(lines)
