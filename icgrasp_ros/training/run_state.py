"""A training run's state on disk: ``last.pt`` (the policy), ``train_state.pt`` (optimiser,
step, random generators) and ``log.jsonl`` (one row per step), so that ``--resume`` continues a
run exactly on another machine or another day."""

from __future__ import annotations

import json
from pathlib import Path

import torch


def save_state(
    policy, opt, step: int, rng, gen, config: dict, ckpt_path: Path, state_path: Path
) -> None:
    """Write the policy (``ckpt_path``, with the step and the training ``config`` as metadata)
    and the optimiser, step and both random generators (``state_path``, atomically)."""
    policy.save(ckpt_path, meta={"step": step, "train_config": config})
    tmp = state_path.with_suffix(".tmp")
    torch.save(
        {
            "optimizer": opt.state_dict(),
            "step": step,
            "rng": rng.bit_generator.state,
            "generator": gen.get_state(),
            "device": gen.device.type,
        },
        tmp,
    )
    tmp.replace(state_path)


def truncate_log(log_path: Path, step: int) -> None:
    """Drop the log rows after ``step``, and a last row cut short: a run stopped between
    checkpoints logged steps that its resumption runs again. Rewritten atomically."""
    if not log_path.exists():
        return
    rows = log_path.read_text().splitlines(keepends=True)
    kept = [r for r in rows if (logged := _logged_step(r)) is not None and logged <= step]
    if len(kept) < len(rows):
        tmp = log_path.with_suffix(".tmp")
        tmp.write_text("".join(kept))
        tmp.replace(log_path)


def _logged_step(row: str) -> int | None:
    try:
        return int(json.loads(row)["step"])
    except (ValueError, KeyError, TypeError):
        return None
