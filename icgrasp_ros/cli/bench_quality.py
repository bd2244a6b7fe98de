"""``icgrasp bench sampler | stages``: what users get against speed and against each stage."""

from __future__ import annotations

import argparse

from icgrasp_ros.cli.common import JSON_HELP, load_policy, report
from icgrasp_ros.planning.assignment import argument_type, parse_assignment
from icgrasp_ros.planning.config import DEFAULTS


def _cmd_bench_sampler(args: argparse.Namespace) -> int:
    from icgrasp_ros.bench.sampler import Setting, bench_sampler, markdown
    from icgrasp_ros.sim.objects import resolve_objects

    checkpoints = args.checkpoint.split(",")
    policies = {c: load_policy(c, args.threads) for c in checkpoints}
    settings = tuple(
        Setting(c, sampler, steps, int(points), factor)
        for c in checkpoints
        for points in args.points.split(",")
        for sampler, steps, factor in map(_setting, args.settings.split(","))
    )
    result = bench_sampler(
        policies,
        resolve_objects(args.objects),
        args.scenes,
        args.grasps,
        args.seed,
        settings,
        not args.no_progress,
    )
    return report(result, args.json, markdown(result))


def _setting(text: str) -> tuple[str, int, int]:
    """``sampler:steps[:sample_factor]`` -> (sampler, steps, sample factor), each checked as the
    planner parameter it sets."""
    parts = text.split(":")
    if len(parts) not in (2, 3):
        raise SystemExit(f"--settings: expected sampler:steps[:sample_factor], got {text!r}")
    keys = ("flow_sampler", "flow_steps", "sample_factor")
    try:
        values = [parse_assignment(f"{k}={v}")[1] for k, v in zip(keys, parts)]
    except ValueError as err:
        raise SystemExit(f"--settings {text!r}: {err}") from err
    return (*values, DEFAULTS.sample_factor)[:3]


def _cmd_bench_stages(args: argparse.Namespace) -> int:
    from icgrasp_ros.bench.stages import bench_stages, markdown
    from icgrasp_ros.sim.objects import resolve_objects

    policy = load_policy(args.checkpoint, args.threads)
    result = {"sets": {}}
    for spec in args.objects.split(";"):
        result["sets"][spec] = bench_stages(
            policy,
            resolve_objects(spec),
            args.scenes,
            args.grasps,
            args.seed,
            not args.no_progress,
            args.flow_steps,
            tuple(args.variants.split(",")),
            args.sample_factor,
        )
    text = "\n\n".join(f"{spec}:\n{markdown(r)}" for spec, r in result["sets"].items())
    return report(result, args.json, text)


def add_quality_parsers(bench_sub: argparse._SubParsersAction) -> None:
    """The ``sampler`` and ``stages`` benchmarks under ``icgrasp bench``."""
    bsa = bench_sub.add_parser(
        "sampler",
        help="raw, first-grasp and published success and plan latency by checkpoint, points, "
        "flow sampler and steps",
    )
    bsa.add_argument("--objects", default="id", help="object selection (as in dataset build)")
    bsa.add_argument("--scenes", type=int, default=40, help="scenes, floating and on the table")
    bsa.add_argument(
        "--settings",
        default="euler:20,euler:10,euler:5,heun:10,heun:5,heun:3",
        help="comma-separated sampler:steps[:sample_factor] (factor default 1); the first "
        "setting is the reference of the speed-ups",
    )
    bsa.add_argument(
        "--checkpoint", default="base", help="comma-separated shipped names or paths, each a row"
    )
    bsa.add_argument(
        "--points",
        default="0",
        help="comma-separated points the encoder takes (0: each checkpoint's own num_points)",
    )
    bsa.add_argument("--grasps", type=int, default=32, help="grasps planned per scene")
    bsa.add_argument("--threads", type=int, default=2, help="torch threads")
    bsa.add_argument("--seed", type=int, default=0)
    bsa.add_argument("--json", nargs="?", const="-", default=None, help=JSON_HELP)
    bsa.add_argument("--no-progress", action="store_true")
    bsa.set_defaults(func=_cmd_bench_sampler)
    bsg = bench_sub.add_parser(
        "stages", help="what each hand-made planner stage adds on table scenes (ablation)"
    )
    bsg.add_argument("--objects", default="id;ood", help="object sets separated by ';'")
    bsg.add_argument("--scenes", type=int, default=100, help="table scenes per set")
    bsg.add_argument("--checkpoint", default="base", help="shipped name or path")
    bsg.add_argument("--grasps", type=int, default=32, help="grasps planned per scene")
    bsg.add_argument(
        "--flow-steps",
        type=int,
        default=DEFAULTS.flow_steps,
        help="the planner's flow steps (default: its own)",
    )
    bsg.add_argument(
        "--sample-factor",
        type=argument_type("sample_factor"),
        default=DEFAULTS.sample_factor,
        help="the planner's sample_factor in every variant (default: its own)",
    )
    bsg.add_argument(
        "--variants",
        default="all,topup,turn,refine,scorer",
        help="comma-separated: all (the whole planner, and the flow alone), topup, turn, refine "
        "(clearance moves), scorer: the stage each takes out",
    )
    bsg.add_argument("--threads", type=int, default=2, help="torch threads")
    bsg.add_argument("--seed", type=int, default=0)
    bsg.add_argument("--json", nargs="?", const="-", default=None, help=JSON_HELP)
    bsg.add_argument("--no-progress", action="store_true")
    bsg.set_defaults(func=_cmd_bench_stages)
