"""Pictures of in-context steering: hit-rate curves (Table I as a plot) and a Fig. 1-like view
of an object's cloud, its target region and the grasps planned without and with context."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from icgrasp_ros.evaluation.context import PAPER_HIT, RegionTask, run_task
from icgrasp_ros.geometry import gripper


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_curves(result: dict, out_png: str | Path) -> None:
    """Hit rate (mean ± std over scenes) and success by context size, per set, with the paper's
    hit rates dashed and the ``wo`` success dotted."""
    plt = _pyplot()
    fig, (ax_hit, ax_ok) = plt.subplots(1, 2, figsize=(10, 4))
    for k, (name, r) in enumerate(result["sets"].items()):
        color = f"C{k}"
        sizes = [int(b) for b in r["context_sizes"]]
        x = np.arange(len(sizes))
        cs = [r["context_sizes"][str(b)] for b in sizes]
        mean = np.array([c["hit_mean"] for c in cs])
        std = np.array([c["hit_std"] for c in cs])
        ax_hit.plot(x, mean, "o-", color=color, label=f"{name} (ours, {r['scenes']} scenes)")
        ax_hit.fill_between(
            x, np.clip(mean - std, 0, 1), np.clip(mean + std, 0, 1), color=color, alpha=0.15
        )
        if name in PAPER_HIT:
            ax_hit.plot(
                x,
                [PAPER_HIT[name].get(b, np.nan) for b in sizes],
                "--",
                color=color,
                label=f"{name} (paper)",
            )
        ax_ok.plot(
            x, [c["success"] for c in cs], "o-", color=color, label=f"{name} with context encoder"
        )
        if r.get("wo_success") is not None:
            ax_ok.axhline(r["wo_success"], color=color, ls=":", label=f"{name} wo (base)")
    for ax, title in ((ax_hit, "target-region hit rate"), (ax_ok, "grasp success")):
        ax.set_xticks(x, [str(b) for b in sizes])
        ax.set_xlabel("context size")
        ax.set_ylim(0, 1.02)
        ax.set_title(title)
        ax.legend(fontsize=7)
    how = (
        f", context transfer from t = {result['transfer_t']:g}"
        if result.get("transfer_t")
        else ", learned encoder only"
    )
    fig.suptitle(f"in-context steering ({result['checkpoint']}{how}), seed {result['seed']}")
    fig.tight_layout()
    fig.savefig(out_png, dpi=110)
    plt.close(fig)


def _draw_grasps(
    ax, poses: np.ndarray, widths: np.ndarray, hits: np.ndarray, top_k: int = 4
) -> None:
    """Grasps best first; the ``top_k`` a robot would run drawn bold."""
    for i, (seg, h) in enumerate(zip(gripper.posed_segments(poses, widths), hits)):
        for a, b in seg:
            ax.plot(
                *zip(a, b), color="tab:green" if h else "tab:orange", lw=2.2 if i < top_k else 0.6
            )


def plot_examples(
    policy,
    tasks: list[RegionTask],
    columns: list[tuple[int, float]],
    num_grasps: int,
    out_png: str | Path,
) -> None:
    """One row per task: the object's cloud (target region red) with the published grasps for
    each column (context size, transfer time; 0: learned encoder alone) (green: hits the
    region, orange: misses; the best 4 bold)."""
    plt = _pyplot()
    fig = plt.figure(figsize=(4 * len(columns), 3.6 * len(tasks)))
    for row, task in enumerate(tasks):
        cloud = task.world_cloud()
        for col, (size, transfer_t) in enumerate(columns):
            ax = fig.add_subplot(
                len(tasks), len(columns), row * len(columns) + col + 1, projection="3d"
            )
            ax.scatter(*cloud[~task.region].T, s=1, c="0.6")
            ax.scatter(*cloud[task.region].T, s=2, c="tab:red")
            poses, widths, hits, _ = run_task(
                policy, task, size, num_grasps, transfer_t=transfer_t or None
            )
            _draw_grasps(ax, poses, widths, hits)
            centre, span = cloud.mean(0), 0.12
            for setlim, c in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), centre):
                setlim(c - span, c + span)
            ax.set_axis_off()
            how = f", transfer {transfer_t:g}" if size and transfer_t else ""
            ax.set_title(
                f"{task.scene.obj.name}, context {size}{how}:\nhit {hits.mean():.2f}, "
                f"top 4 {hits[:4].mean():.2f}",
                fontsize=9,
            )
    fig.tight_layout()
    fig.savefig(out_png, dpi=110)
    plt.close(fig)
