"""What each hand-made stage of the planner adds where users are (``icgrasp bench stages``).

The table evaluation (``evaluation.table``: objects at rest, one robot-camera view) with the
whole planner and with one stage's work taken out at a time, on the same seeded scenes: the
``flow`` stage's top-up batches (``plane_topup`` 0) and its turn of grasps through the table
(dropped instead), the ``clear`` stage's moves (the flow's grasps published unmoved, ranked as
cleared), the ``score`` stage's success scorer (ranking by consensus and contact instead), and
the flow alone (its first sample above the table, no clearance, no ranking). What each stage did
in every variant comes from the plans' own traces (``planning.trace.summarise``): the grasps in
and out per plan, the dropped and flagged by reason, and the median ms.
"""

from __future__ import annotations

from icgrasp_ros.evaluation.table import evaluate_table
from icgrasp_ros.planning.config import DEFAULTS
from icgrasp_ros.planning.trace import summarise

# key -> (row name, GraspPlanner options that take the work out)
VARIANTS = {
    "all": ("planner (all stages)", {}),
    "topup": ("without top-up", {"topup": 0}),
    "turn": ("without table turn", {"turn": False}),
    "refine": ("without clearance moves", {"refine": False}),
    "scorer": ("without success scorer", {"use_scorer": False}),
}
FLOW_ONLY = "flow only (first sample above the table)"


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
    others): first-grasp, best-4 and published success, grasps published per scene and the
    per-stage trace summary; with ``all``, also the flow-only row (the first grasp only).
    ``steps`` and ``sample_factor``: the planner's, in every variant."""
    unknown = set(variants) - set(VARIANTS)
    if unknown:
        raise ValueError(f"stage variants must be among {tuple(VARIANTS)}, got {sorted(unknown)}")
    rows = {}
    for name, options in (VARIANTS[v] for v in variants):
        traces: list = []
        r = evaluate_table(
            policy,
            names,
            num_scenes,
            num_grasps,
            seed,
            progress=progress,
            planner_options={"sample_factor": sample_factor, **options},
            steps=steps,
            traces=traces,
        )
        rows[name] = {
            k: r[k]
            for k in ("first_success", "top4_success", "published_success", "published_per_scene")
        }
        rows[name]["stages"] = summarise(traces)
        if not options:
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
    whole = result["rows"].get(VARIANTS["all"][0])
    if whole:
        lines += ["", stage_markdown(whole["stages"])]
    return "\n".join(lines)


def stage_markdown(stages: dict[str, dict]) -> str:
    """A ``trace.summarise`` result as a Markdown table: per stage, grasps in and out per plan,
    the dropped by reason and the median ms."""
    reasons = lambda d: "; ".join(f"{k}: {v:.1f}" for k, v in d.items()) or "-"
    lines = ["| stage | in | out | dropped per plan | ms (p50) |", "|---|---|---|---|---|"]
    for name, r in stages.items():
        lines.append(
            f"| {name} | {r['grasps_in']:.1f} | {r['grasps_out']:.1f} | "
            f"{reasons(r['dropped'])} | {r['ms_p50']:.1f} |"
        )
    return "\n".join(lines)
