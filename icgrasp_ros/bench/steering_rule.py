"""Where registration should hand a plan to the learned locator: the steering decision's thresholds
measured on ``bench steering`` results (``icgrasp bench steering-rule``).

Each task of a result planned with both ``registration`` and ``learned`` modes at one context size
has both hit rates and the registration's fit (``residual_mm``, ``rival``, the ``transfer``
stage's notes). For every pair of thresholds of a grid (``steer_max_residual`` in mm and
``steer_min_rival``), the rule's hit rate is the mean over the tasks of the locator's hit where
the fit is poor or ambiguous (``steering_decision.decide``) and registration's elsewhere, with its
paired gain over registration alone and the gain's standard error. The rule chosen (``best``) is
the pair with the highest hit rate among those whose gain passes twice its standard error, else
registration everywhere (no pair hands a task to the locator): a handover costs the locator's
resampling rounds, and must buy more than noise.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

RESIDUALS_MM = (2.0, 3.0, 4.0, 5.0, 6.0, 8.0, 10.0, 15.0, 20.0, 30.0, 50.0, 1000.0)
RIVALS = (1.0, 1.02, 1.05, 1.1, 1.2, 1.5)
NEVER = {"residual_mm": RESIDUALS_MM[-1], "rival": RIVALS[0]}  # no task to the locator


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
    """The rule's hit rate, share of tasks handed to the locator and paired gain (with its
    standard error) for every (residual, rival) pair of the grid, the chosen pair (module
    docstring; ties: the one handing fewer tasks over) and either mode's own hit rate."""
    reg, loc, residual, rival = rows.T
    grid = []
    for r in RESIDUALS_MM:
        for a in RIVALS:
            to_locator = (residual > r) | (rival < a)
            gain = np.where(to_locator, loc - reg, 0.0)
            grid.append(
                {
                    "residual_mm": r,
                    "rival": a,
                    "hit": float(reg.mean() + gain.mean()),
                    "locator": float(to_locator.mean()),
                    "gain": float(gain.mean()),
                    "gain_sem": float(gain.std() / np.sqrt(len(gain))),
                }
            )
    passing = [g for g in grid if g["gain"] > 2 * g["gain_sem"] > 0]
    never = next(
        g
        for g in grid
        if g["residual_mm"] == NEVER["residual_mm"] and g["rival"] == NEVER["rival"]
    )
    best = max(passing, key=lambda g: (round(g["hit"], 6), -g["locator"])) if passing else never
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
