"""The training log's plot: the smoothed flow loss and the validation figures by step."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np


def plot_losses(log_path: Path, out_png: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [json.loads(l) for l in log_path.read_text().splitlines() if l.strip()]
    steps = [r["step"] for r in rows if "loss" in r]
    loss = [r["loss"] for r in rows if "loss" in r]
    val = [(r["step"], r["val_success"]) for r in rows if "val_success" in r]
    table = [(r["step"], r["val_table_raw"]) for r in rows if "val_table_raw" in r]
    fig, ax = plt.subplots(figsize=(7, 4))
    k = max(1, len(loss) // 100)
    smooth = np.convolve(loss, np.ones(k) / k, mode="valid") if loss else []
    ax.plot(steps[k - 1 :], smooth, label="flow loss (smoothed)")
    ax.set_yscale("log")
    ax.set_xlabel("step")
    ax.set_ylabel("loss")
    if val:
        ax2 = ax.twinx()
        ax2.plot(*zip(*val), "o-", color="tab:green", label="raw, full clouds")
        if table:
            ax2.plot(*zip(*table), "s-", color="tab:red", label="raw, one view on the table")
        ax2.set_ylim(0, 1)
        ax2.set_ylabel("validation success")
        ax2.legend(loc="upper right")
    ax.set_title(log_path.parent.name)
    fig.tight_layout()
    fig.savefig(out_png, dpi=100)
    plt.close(fig)
