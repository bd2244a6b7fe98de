"""What every on-policy round measures (``training.onpolicy``): raw success of the flow on the
held-out scenes of the table protocol, coverage of the verified grasps on full clouds, and the
plot of both by round and by core-hour.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from icgrasp_ros.evaluation.base import COVERAGE_RADIUS, coverage, reference_tcp
from icgrasp_ros.geometry.gripper import tcp_positions
from icgrasp_ros.sim.objects import resolve_objects
from icgrasp_ros.training.outcome_bank import BankScene, OutcomeBank, SceneView, collect

HOLDOUT_SETS = ("id", "ood")
HOLDOUT_SEED = 0  # the table protocol's seed: the held-out scenes are its first ones


def holdout_scenes(cfg) -> dict[str, list[BankScene]]:
    """Per set and each cloud kind the rounds train on, the first ``holdout`` scenes of its
    protocol (seed 0) as bank scenes (the same objects, poses and views): the table protocol's
    (``make_table_scenes``) under the set's name, the floating evaluation's (``make_scenes``)
    under the set and the kind."""
    from icgrasp_ros.evaluation.base import make_scenes
    from icgrasp_ros.evaluation.table import make_table_scenes

    out = {}
    for s in HOLDOUT_SETS:
        names = resolve_objects(s)
        for kind in cfg.kinds:
            if kind == "table":
                scenes = make_table_scenes(names, cfg.holdout, HOLDOUT_SEED)
            else:
                scenes = make_scenes(names, cfg.holdout, HOLDOUT_SEED) if cfg.holdout else []
            key = s if kind == "table" else f"{s} {kind}"
            out[key] = [BankScene(ev.obj.name, kind, ev.seed) for ev in scenes]
    return out


def coverage_scenes(cfg) -> list[BankScene]:
    """Full clouds of floating id objects, as the base evaluation draws them (seed 0)."""
    from icgrasp_ros.evaluation.base import make_scenes

    return [
        BankScene(ev.obj.name, "full", ev.seed)
        for ev in make_scenes(resolve_objects("id"), cfg.coverage_scenes, HOLDOUT_SEED)
    ]


def raw_coverage(policy, views: list[SceneView], cfg) -> float:
    """Mean coverage of the verified grasps by the flow's raw samples that held (within
    COVERAGE_RADIUS of a verified grasp's fingertip centre), on full clouds."""
    bank = OutcomeBank.empty()
    collect(policy, views, bank, 0, cfg.grasps, HOLDOUT_SEED)
    values = []
    # by the bank's own scene list: a view the policy could not use is not in it
    for i, scene in enumerate(bank.scenes):
        rows = np.flatnonzero((bank.scene == i) & bank.success)
        ref = reference_tcp(cfg.dataset, scene.eval_scene())
        if len(ref):
            values.append(coverage(tcp_positions(bank.poses(rows)), ref, COVERAGE_RADIUS))
    return float(np.mean(values)) if values else float("nan")


def measure(policy, holdout: dict, cover: list, cfg) -> dict:
    """Raw success per held-out set and coverage (None where there are no such scenes)."""
    raw = {
        name: collect(policy, views, OutcomeBank.empty(), 0, cfg.grasps, HOLDOUT_SEED)
        if views
        else None
        for name, views in holdout.items()
    }
    return {"raw": raw, "coverage_full": raw_coverage(policy, cover, cfg) if cover else None}


def rounds_markdown(rows: list[dict]) -> str:
    """The log's rows as a Markdown table: per round the core-hours so far, raw success on the
    training scenes before the round, on each held-out set, and the coverage."""
    sets = [k for k, v in rows[0]["raw"].items() if v is not None]
    head = ["round", "core-hours", "raw, its training scenes", *(f"raw, {s}" for s in sets)]
    lines = ["| " + " | ".join([*head, "coverage"]) + " |", "|" + "---|" * (len(head) + 1)]
    fmt = lambda v: "—" if v is None else f"{v:.3f}"
    for r in rows:
        cells = [str(r["round"]), f"{r['core_hours']:.2f}", fmt(r.get("train_raw"))]
        cells += [fmt(r["raw"][s]) for s in sets] + [fmt(r["coverage_full"])]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def plot_rounds(log: Path, png: Path) -> None:
    """Raw success on the held-out scenes (the table protocol's: ``id``, ``ood``) and the
    training scenes, and coverage, by round and by core-hour."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [json.loads(x) for x in log.read_text().splitlines() if x.strip()]
    fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharey=True)
    for ax, key, label in zip(axes, ("round", "core_hours"), ("round", "core-hours")):
        x = [r[key] for r in rows]
        for s, value in rows[0]["raw"].items():
            if value is not None:
                ax.plot(x, [r["raw"][s] for r in rows], "o-", label=f"raw, held-out {s}")
        if rows[0]["coverage_full"] is not None:
            ax.plot(x, [r["coverage_full"] for r in rows], "s--", label="coverage, full clouds")
        trained = [(r[key], r["train_raw"]) for r in rows if "train_raw" in r]
        if trained:
            ax.plot(*zip(*trained), "x:", label="raw, its training scenes (before)")
        ax.set_xlabel(label)
        ax.set_ylim(0, 1)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("share")
    axes[0].legend(loc="lower right", fontsize=8)
    fig.suptitle(f"on-policy rounds: {log.parent.name}")
    fig.tight_layout()
    fig.savefig(png, dpi=100)
    plt.close(fig)
