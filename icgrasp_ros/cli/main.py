"""The ``icgrasp`` command line: datasets, training, evaluation, benchmarks."""

from __future__ import annotations

import argparse
import importlib
import sys
from pathlib import Path

from icgrasp_ros.allocator import keep_freed_memory
from icgrasp_ros.cli.bench import add_bench_parser
from icgrasp_ros.cli.common import DEFAULT_DATASET, JSON_HELP, emit_json
from icgrasp_ros.cli.evaluate import add_eval_parser
from icgrasp_ros.provenance import record_start


def _cmd_dataset_build(args: argparse.Namespace) -> int:
    from icgrasp_ros.sim import dataset
    from icgrasp_ros.sim.objects import resolve_objects

    names = dataset.shard(resolve_objects(args.objects), args.shard)
    cfg = dataset.BuildConfig(
        max_grasps=args.max_grasps, max_candidates=args.max_candidates, seed=args.seed
    )
    rows = dataset.build(
        names, Path(args.out), cfg, workers=args.workers, progress=not args.no_progress
    )
    for r in rows:
        if r["error"]:
            print(f"rejected {r['error']}", file=sys.stderr)
    print(f"built {len(rows)} objects ({len(names) - len(rows)} already done) in {args.out}")
    print(dataset.stats_table(dataset.family_stats(dataset.dataset_rows(Path(args.out), names))))
    dataset.write_summary(Path(args.out))
    return 0


def _cmd_dataset_stats(args: argparse.Namespace) -> int:
    from icgrasp_ros.sim import dataset

    stats = dataset.write_summary(Path(args.out))
    print(dataset.stats_table(stats))
    if args.json:
        emit_json(stats, None)
    return 0


def _cmd_train(args: argparse.Namespace) -> int:
    from icgrasp_ros.training import train

    return train.run(args)


def _emitting(module: str):
    """A command that runs ``module.run(args)`` and emits its result as JSON with ``--json``."""

    def command(args: argparse.Namespace) -> int:
        result = importlib.import_module(module).run(args)
        if args.json:
            emit_json(result, args.json)
        return 0

    return command


def _cmd_train_scorer(args: argparse.Namespace) -> int:
    from icgrasp_ros.training.scorer import run

    result = run(args)
    print(
        f"success scorer fitted on {result['grasps']} grasps of {result['plans']} plans (success "
        "rate "
        f"{result['success_rate']:.3f}): within-plan AUROC {result['fit_auroc']:.3f}, best 4 by "
        "score "
        f"{result['fit_top4_success']:.3f}; wrote {result['out']}",
        file=sys.stderr,
    )
    emit_json(result, args.json)
    return 0


def _cmd_demo(args: argparse.Namespace) -> int:
    import numpy as np

    from icgrasp_ros.ros.demo import run_demo

    rows, longest = run_demo(args)
    executed = sum(r["executed"] for r in rows)
    rate = lambda key: sum(r[key] * r["executed"] for r in rows) / max(executed, 1)
    task = (
        f", task hit {rate('task_hit'):.2f}, task success {rate('task_success'):.2f}"
        if args.task
        else ""
    )
    latency = float(np.median([r["latency_ms"] for r in rows]))
    repeats = sum(r["repeats"] for r in rows)
    print(
        f"{len(rows)} episodes, {executed} grasps executed, lift success "
        f"{rate('lift_success'):.2f}{task}, median latency {latency:.0f} ms; {repeats} grasps "
        f"within 1 cm / 15° of an earlier failure, at most {longest} in a row"
    )
    if args.json:
        summary = {
            "episodes": len(rows),
            "grasps": executed,
            "lift_success": rate("lift_success"),
            "median_latency_ms": latency,
            "repeats": repeats,
            "longest_repeat_run": longest,
            "object": args.object,
            "seed": args.seed,
        }
        emit_json({**summary, "rows": rows}, args.json)
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="icgrasp", description="icgrasp_ros: equivariant in-context grasp planning."
    )
    parser.add_argument(
        "--default-allocator",
        action="store_true",
        help="leave glibc's allocator as it is (by default freed memory is kept in the heap, "
        "which "
        "made planning 1.3-1.6x faster here; this flag is for comparing)",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    ds = sub.add_parser("dataset", help="build or summarise the verified grasp dataset")
    ds_sub = ds.add_subparsers(dest="action", required=True, metavar="ACTION")
    b = ds_sub.add_parser(
        "build",
        help="sample antipodal grasps, verify them in MuJoCo, store per object (resumable)",
    )
    b.add_argument(
        "--objects",
        default="id,ood",
        help="selection: id, ood, proc, rand, proc:N, proc:A-B, rand/A-B, names or mesh paths "
        "(comma-separated)",
    )
    b.add_argument(
        "--out", default=DEFAULT_DATASET, help="dataset folder (objects already there are skipped)"
    )
    b.add_argument("--workers", type=int, default=2, help="parallel worker processes")
    b.add_argument(
        "--shard",
        default=None,
        help="i/n: build only every n-th object starting at i (for batch schedulers)",
    )
    b.add_argument("--max-grasps", type=int, default=256, help="verified grasps kept per object")
    b.add_argument(
        "--max-candidates", type=int, default=1500, help="candidates executed per object at most"
    )
    b.add_argument(
        "--seed",
        type=int,
        default=0,
        help="base seed (each object's seed also depends on its name)",
    )
    b.add_argument("--no-progress", action="store_true", help="no progress bar")
    b.set_defaults(func=_cmd_dataset_build)
    s = ds_sub.add_parser(
        "stats", help="per-family table of a built dataset (writes summary.json)"
    )
    s.add_argument("--out", default=DEFAULT_DATASET, help="dataset folder")
    s.add_argument("--json", action="store_true", help="also print the stats as one JSON line")
    s.set_defaults(func=_cmd_dataset_stats)

    tr = sub.add_parser(
        "train", help="train a policy (resumable, logged, plotted; torchrun for several processes)"
    )
    from icgrasp_ros.training.train import add_arguments

    add_arguments(tr)
    tr.set_defaults(func=_cmd_train)

    ts = sub.add_parser(
        "train-scorer",
        help="fit the success scorer that ranks grasps, on outcomes the executor "
        "reports (resumable collection), and save it with the policy",
    )
    from icgrasp_ros.training.scorer import add_arguments as scorer_arguments

    scorer_arguments(ts)
    ts.set_defaults(func=_cmd_train_scorer)
    top = sub.add_parser(
        "train-onpolicy",
        help="fine-tune the flow on its own executed grasps, round by round (resumable, "
        "logged, plotted)",
    )
    from icgrasp_ros.training.onpolicy import add_arguments as onpolicy_arguments

    onpolicy_arguments(top)
    top.set_defaults(func=_emitting("icgrasp_ros.training.onpolicy"))
    trf = sub.add_parser(
        "train-reflow",
        help="distil a checkpoint's flow for fewer steps on its own samples (resumable)",
    )
    from icgrasp_ros.training.reflow import add_arguments as reflow_arguments

    reflow_arguments(trf)
    trf.set_defaults(func=_emitting("icgrasp_ros.training.reflow"))
    tst = sub.add_parser(
        "train-steering",
        help="train the learned context steering on a checkpoint's frozen features",
    )
    from icgrasp_ros.training.steering import add_arguments as steering_arguments

    steering_arguments(tst)
    tst.set_defaults(func=_emitting("icgrasp_ros.training.steering"))

    add_eval_parser(sub)

    de = sub.add_parser(
        "demo", help="closed loop: planner + MuJoCo sim nodes in one process, a table per episode"
    )
    from icgrasp_ros.ros.demo import add_arguments as demo_arguments

    demo_arguments(de)
    de.add_argument("--json", nargs="?", const="-", default=None, help=JSON_HELP)
    de.set_defaults(func=_cmd_demo)

    exp = sub.add_parser("experiment", help="closed-loop experiments through the real nodes")
    exp_sub = exp.add_subparsers(dest="experiment", required=True, metavar="EXPERIMENT")
    from icgrasp_ros.ros import experiment

    si = exp_sub.add_parser(
        "self-improve",
        help="rounds of plan, execute, feed back per object: does success climb?",
        description=experiment.__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    from icgrasp_ros.ros.experiment import add_arguments as experiment_arguments

    experiment_arguments(si)
    si.set_defaults(func=_emitting("icgrasp_ros.ros.experiment"))

    from icgrasp_ros.cli.plan import add_plan_parser

    add_plan_parser(sub)
    add_bench_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    record_start()
    if not args.default_allocator:
        keep_freed_memory()
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
