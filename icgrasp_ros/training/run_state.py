"""A training run's state on disk: ``last.pt`` (the policy), ``train_state.pt`` (optimiser,
step, random generators) and ``log.jsonl`` (one row per step), so that ``--resume`` continues a
run exactly on another machine or another day; and for the runs configured by a settings
dataclass (on-policy rounds, reflow), its ``settings.json`` and the command-line options of its
fields."""

from __future__ import annotations

import json
from dataclasses import fields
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


def check_settings(out: Path, settings: dict, growing: str) -> None:
    """Keep ``settings`` (a settings dataclass as a dict) in ``out/settings.json``, or refuse a
    folder whose stored settings differ in anything but ``growing``: a resumed run may go on to
    more of that (rounds, steps)."""
    path = out / "settings.json"
    settings = json.loads(json.dumps(settings))  # tuples as the lists JSON reads back
    if path.exists():
        stored = json.loads(path.read_text())
        if {**stored, growing: settings[growing]} != settings:
            raise ValueError(
                f"{out} holds a run with other settings ({stored}); use another folder"
            )
    else:
        path.write_text(json.dumps(settings, indent=1) + "\n")


LIST_FIELDS = ("kinds",)  # settings given comma-separated on the command line


def add_settings_arguments(parser, defaults, helps: dict[str, str]) -> None:
    """One option per field named in ``helps`` (``--field-name``, its type and default shown
    from the ``defaults`` instance; None when not given), then ``--threads``, ``--no-progress``
    and ``--json``."""
    for name, text in helps.items():
        default = getattr(defaults, name)
        listed = name in LIST_FIELDS
        parser.add_argument(
            f"--{name.replace('_', '-')}",
            type=str if listed else type(default),
            default=None,
            help=f"{text} (default {','.join(default) if listed else default})",
        )
    parser.add_argument("--threads", type=int, default=2, help="torch threads")
    parser.add_argument("--no-progress", action="store_true")
    parser.add_argument("--json", default=None, help="write the result to this file too")


def settings_from_args(args, config_class, settings: dict | None = None) -> dict:
    """``settings`` (default none) with every field of ``config_class`` given on the command
    line laid over it, list fields split at commas."""
    out = dict(settings or {})
    for f in fields(config_class):
        value = getattr(args, f.name, None)
        if value is not None:
            out[f.name] = value.split(",") if f.name in LIST_FIELDS else value
    return out
