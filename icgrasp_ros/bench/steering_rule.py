"""Where registration should hand a plan to the learned locator: the steering decision's thresholds
measured on ``bench steering`` results (``icgrasp bench steering-rule``).

Each task of a result planned with both ``registration`` and ``learned`` modes at one context size
has both hit rates and the registration's fit (``residual_mm``, ``rival``, the ``transfer``
stage's notes). For every pair of thresholds of a grid (``steer_max_residual`` in mm and
``steer_min_rival``), the rule's hit rate is the mean over the tasks of the locator's hit where
the fit is poor or ambiguous (``steering_decision.decide``) and registration's elsewhere; the
best pair, and the hit rates of either mode alone, come with it.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

RESIDUALS_MM = (1.0, 1.5, 2.0, 2.5, 3.0, 4.0, 5.0, 6.0, 8.0, 1000.0)
RIVALS = (1.0, 1.02, 1.05, 1.1, 1.2, 1.5)


def task_rows(results: list[dict], size: int) -> np.ndarray:
    """(T, 4): each task's registration hit, locator hit, fit residual (mm) and rival, over
    every set of ``results`` (``bench steering`` JSON with per-task notes)."""
    reg, learned = f"registration_{size}", f"learned_{size}"
    rows = []
    for result in results:
        for s in result["sets"].values():
            for task in s["per_task"]:
                notes = task["notes"].get(reg)
                if notes and learned in task["hit"]:
                    fit = (notes["residual_mm"], notes["rival"])
                    rows.append((task["hit"][reg], task["hit"][learned], *fit))
    if not rows:
        raise ValueError(f"no task planned with registration and learned at context {size}")
    return np.array(rows)


def rule_grid(rows: np.ndarray) -> dict:
    """The rule's hit rate for every (residual, rival) pair of the grid, the best pair (ties:
    the one handing fewer tasks to the locator) and either mode's own hit rate."""
    reg, loc, residual, rival = rows.T
    grid = []
    for r in RESIDUALS_MM:
        for a in RIVALS:
            to_locator = (residual > r) | (rival < a)
            hit = np.where(to_locator, loc, reg).mean()
            grid.append({"residual_mm": r, "rival": a, "hit": hit, "locator": to_locator.mean()})
    best = max(grid, key=lambda g: (round(g["hit"], 6), -g["locator"]))
    return {
        "tasks": len(rows),
        "registration": float(reg.mean()),
        "learned": float(loc.mean()),
        "oracle": float(np.maximum(reg, loc).mean()),
        "best": best,
        "grid": grid,
    }


def steering_rule(paths: list[str | Path], size: int) -> dict:
    """``rule_grid`` over the tasks of the ``bench steering`` JSON files at ``paths``."""
    results = [json.loads(Path(p).read_text()) for p in paths]
    return {"files": [str(p) for p in paths], "size": size} | rule_grid(task_rows(results, size))
