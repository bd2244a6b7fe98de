"""Seeded outputs of the planner's users, to show that a change leaves behaviour as it was.

``python scripts/seeded_outputs.py run DIR`` runs short seeded versions of ``icgrasp eval``
(the table protocol and floating clouds with context), ``icgrasp demo``, ``icgrasp bench
steering`` (registration and learned steering) and ``icgrasp experiment self-improve``, one
JSON file each in DIR. ``python scripts/seeded_outputs.py diff A B`` compares two such folders
with what depends on the clock left out (latencies, provenance), prints every difference and
exits 1 if there is one.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

# the table protocol with the shipped table checkpoint, short and seeded
TABLE = "eval --checkpoint table --clouds table --scenes 6 --seed 0 --no-progress --threads 1"
RUNS = {
    "eval_table": [*TABLE.split(), "--objects", "id;ood"],
    "eval_table_preset": [
        *TABLE.split(),
        "--objects",
        "id",
        "--flow-steps",
        "5",
        "--sample-factor",
        "4",
    ],
    "eval_context": [
        "eval",
        "--objects",
        "id",
        "--clouds",
        "full",
        "--scenes",
        "4",
        "--context-sizes",
        "0,2",
        "--baseline",
        "",
        "--seed",
        "0",
        "--no-progress",
        "--threads",
        "1",
    ],
    "demo": ["demo", "--episodes", "4", "--seed", "0"],
    "bench_steering": [
        "bench",
        "steering",
        "--objects",
        "id",
        "--scenes",
        "4",
        "--context",
        "0,2",
        "--modes",
        "learned,registration",
        "--seed",
        "0",
    ],
    "experiment": [
        "experiment",
        "self-improve",
        "--num-objects",
        "2",
        "--rounds",
        "3",
        "--seed",
        "0",
        "--quiet",
    ],
}
# keys whose values depend on the clock or the machine, not on the planner's behaviour
CLOCK = ("latency", "_ms", "seconds", "provenance", "late_plans", "time")


def run(out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    for name, args in RUNS.items():
        path = out / f"{name}.json"
        print(f"icgrasp {' '.join(args)} --json {path}", flush=True)
        subprocess.run(
            [sys.executable, "-m", "icgrasp_ros.cli.main", *args, "--json", str(path)],
            check=True,
            stdout=subprocess.DEVNULL,
        )


def _strip(value):
    if isinstance(value, dict):
        return {k: _strip(v) for k, v in value.items() if not any(c in k for c in CLOCK)}
    if isinstance(value, list):
        return [_strip(v) for v in value]
    return value


def _differences(a, b, where: str = "") -> list[str]:
    if isinstance(a, dict) and isinstance(b, dict):
        keys = sorted(set(a) | set(b))
        return [d for k in keys for d in _differences(a.get(k), b.get(k), f"{where}.{k}")]
    if isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        return [
            d for i, (x, y) in enumerate(zip(a, b)) for d in _differences(x, y, f"{where}[{i}]")
        ]
    return [] if a == b else [f"{where}: {a!r} != {b!r}"]


def diff(a: Path, b: Path) -> int:
    found = 0
    for name in RUNS:
        left, right = (_strip(json.loads((d / f"{name}.json").read_text())) for d in (a, b))
        lines = _differences(left, right)
        print(f"{name}: {'identical' if not lines else f'{len(lines)} differences'}")
        for line in lines[:20]:
            print(f"  {line}")
        found += len(lines)
    return 1 if found else 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="action", required=True)
    sub.add_parser("run").add_argument("out", type=Path)
    d = sub.add_parser("diff")
    d.add_argument("a", type=Path)
    d.add_argument("b", type=Path)
    args = parser.parse_args()
    if args.action == "run":
        run(args.out)
        return 0
    return diff(args.a, args.b)


if __name__ == "__main__":
    sys.exit(main())
