"""What the ``icgrasp`` subcommands share: JSON output, benchmark reports, loading a policy."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from icgrasp_ros.provenance import provenance

DEFAULT_DATASET = "data/grasps"
JSON_HELP = "print the result as one JSON line last (and write it to the file if one is given)"


def emit_json(result: dict, path: str | None) -> None:
    """The result as one JSON object, the last line on stdout, and in the file when given
    (``-`` means stdout only), with its ``provenance`` block added."""
    line = json.dumps({**result, "provenance": provenance()})
    if path and path != "-":
        Path(path).write_text(line + "\n")
    print(line)


def report(result: dict, path: str | None, summary: str) -> int:
    """A benchmark's figures: the human summary, or with ``--json`` the JSON line (and file)."""
    if path:
        emit_json(result, path)
    else:
        print(summary)
    return 0


def load_policy(name: str, threads: int):
    import torch

    from icgrasp_ros.model.policy import GraspPolicy

    torch.set_num_threads(threads)
    return GraspPolicy.load(name)


def registration_bench_args(parser: argparse.ArgumentParser, seed: int) -> None:
    """The options the registration benchmarks share: dataset, seed, threads, progress, JSON."""
    parser.add_argument("--dataset", default=DEFAULT_DATASET, help="grasp dataset directory")
    parser.add_argument("--seed", type=int, default=seed)
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--json", nargs="?", const="-", default=None, help=JSON_HELP)
