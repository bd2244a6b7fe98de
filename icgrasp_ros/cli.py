"""The ``icgrasp`` command line: datasets, benchmarks (later: training, evaluation, demo)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

DEFAULT_DATASET = "data/grasps"


def _emit_json(result: dict, path: str | None) -> None:
    """DESIGN §6: one JSON object as the last line on stdout, and in the file when given."""
    line = json.dumps(result)
    if path:
        Path(path).write_text(line + "\n")
    print(line)


def _cmd_dataset_build(args: argparse.Namespace) -> int:
    from icgrasp_ros import dataset
    from icgrasp_ros.objects import resolve_objects

    names = dataset.shard(resolve_objects(args.objects), args.shard)
    cfg = dataset.BuildConfig(max_grasps=args.max_grasps, max_candidates=args.max_candidates, seed=args.seed)
    rows = dataset.build(names, Path(args.out), cfg, workers=args.workers, progress=not args.no_progress)
    for r in rows:
        if r["error"]:
            print(f"rejected {r['error']}", file=sys.stderr)
    print(f"built {len(rows)} objects ({len(names) - len(rows)} already done) in {args.out}")
    print(dataset.stats_table(dataset.family_stats(dataset.dataset_rows(Path(args.out), names))))
    dataset.write_summary(Path(args.out))
    return 0


def _cmd_dataset_stats(args: argparse.Namespace) -> int:
    from icgrasp_ros import dataset

    stats = dataset.write_summary(Path(args.out))
    print(dataset.stats_table(stats))
    if args.json:
        _emit_json(stats, None)
    return 0


def _cmd_bench_sim(args: argparse.Namespace) -> int:
    from icgrasp_ros.bench_sim import bench_sim
    from icgrasp_ros.objects import resolve_objects

    result = bench_sim(resolve_objects(args.objects), args.grasps, args.seed)
    if not args.json:
        print(f"{result['grasps_per_s']:.1f} grasps/s on one core over {result['grasps']} grasps, "
              f"{result['objects']} objects (success rate {result['success_rate']:.3f})")
    _emit_json(result, args.json if isinstance(args.json, str) else None) if args.json else None
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="icgrasp", description="icgrasp_ros: equivariant in-context grasp planning.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    ds = sub.add_parser("dataset", help="build or summarise the verified grasp dataset")
    ds_sub = ds.add_subparsers(dest="action", required=True, metavar="ACTION")
    b = ds_sub.add_parser("build", help="sample antipodal grasps, verify them in MuJoCo, store per object (resumable)")
    b.add_argument("--objects", default="id,ood", help="selection: id, ood, proc, rand, proc:N, rand/A-B, names or mesh paths (comma-separated)")
    b.add_argument("--out", default=DEFAULT_DATASET, help="dataset folder (objects already there are skipped)")
    b.add_argument("--workers", type=int, default=2, help="parallel worker processes")
    b.add_argument("--shard", default=None, help="i/n: build only every n-th object starting at i (for batch schedulers)")
    b.add_argument("--max-grasps", type=int, default=256, help="verified grasps kept per object")
    b.add_argument("--max-candidates", type=int, default=1500, help="candidates executed per object at most")
    b.add_argument("--seed", type=int, default=0, help="base seed (each object's seed also depends on its name)")
    b.add_argument("--no-progress", action="store_true", help="no progress bar")
    b.set_defaults(func=_cmd_dataset_build)
    s = ds_sub.add_parser("stats", help="per-family table of a built dataset (writes summary.json)")
    s.add_argument("--out", default=DEFAULT_DATASET, help="dataset folder")
    s.add_argument("--json", action="store_true", help="also print the stats as one JSON line")
    s.set_defaults(func=_cmd_dataset_stats)

    bench = sub.add_parser("bench", help="benchmarks that print figures")
    bench_sub = bench.add_subparsers(dest="bench", required=True, metavar="BENCH")
    bs = bench_sub.add_parser("sim", help="executor throughput in grasps per second on one core")
    bs.add_argument("--objects", default="rand/0000-0019", help="object selection (see dataset build)")
    bs.add_argument("--grasps", type=int, default=100, help="grasps executed per object")
    bs.add_argument("--seed", type=int, default=0)
    bs.add_argument("--json", nargs="?", const=True, default=False, help="print one JSON line (and write it to the file if given)")
    bs.set_defaults(func=_cmd_bench_sim)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
