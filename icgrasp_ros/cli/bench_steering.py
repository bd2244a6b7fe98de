"""``icgrasp bench steering`` (region hit rate and success by steering mode and context
source), ``icgrasp bench raw-steering`` (the flow's own context encoder, raw samples) and
``icgrasp bench steering-rule`` (the steering decision's thresholds, measured on ``bench
steering`` results)."""

from __future__ import annotations

import argparse

from icgrasp_ros.cli.common import JSON_HELP, load_policy, registration_bench_args, report
from icgrasp_ros.model.policy import DEFAULT_CHECKPOINT
from icgrasp_ros.planning.config import DEFAULTS


def _cmd_bench_steering(args: argparse.Namespace) -> int:
    from icgrasp_ros.bench.steering import bench_steering
    from icgrasp_ros.sim.objects import resolve_objects

    policy = load_policy(args.checkpoint, args.threads)
    sets = (
        {"proc 10-19": []}
        if args.context_from == "instance"
        else {spec: resolve_objects(spec) for spec in args.objects.split(";")}
    )
    sizes = tuple(int(k) for k in args.context.split(","))
    modes = tuple(args.modes.split(","))
    result = bench_steering(
        policy,
        sets,
        args.scenes,
        sizes,
        args.seed,
        args.dataset,
        args.grasps,
        not args.no_progress,
        args.context_from,
        modes,
        args.clouds == "partial",
        {
            "steer_rounds": args.steer_rounds,
            "steer_restart_t": args.steer_restart_t,
            "steer_seeds": args.steer_seeds,
        },
        args.steering,
        args.regions,
    )
    fmt = lambda v: "–" if v is None or v != v else f"{v:.3f}"
    lines = [
        f"{name} context {k}: "
        + ", ".join(
            f"{m} hit {fmt(r['hit'][f'{m}_{k}'])} zero-hit {fmt(r['zero_hit'][f'{m}_{k}'])} "
            f"success {fmt(r['success'][f'{m}_{k}'])}"
            for m in modes
        )
        + f" ({r['tasks']} tasks)"
        for name, r in result["sets"].items()
        for k in sizes
    ]
    return report(result, args.json, "\n".join(lines))


def _cmd_bench_raw_steering(args: argparse.Namespace) -> int:
    from icgrasp_ros.bench.raw_steering import raw_steering
    from icgrasp_ros.sim.objects import resolve_objects

    policy = load_policy(args.checkpoint, args.threads)
    sizes = tuple(int(k) for k in args.context.split(","))
    result = raw_steering(
        policy,
        resolve_objects(args.objects),
        args.scenes,
        sizes,
        args.seed,
        args.dataset,
        args.grasps,
        not args.no_progress,
    )
    line = ", ".join(f"context {k}: {v:.3f}" for k, v in result["hit"].items())
    line += f"; another task's context: {result['shuffled']['hit']:.3f} ({result['tasks']} tasks)"
    return report(result, args.json, "raw hit " + line)


def _cmd_bench_steering_rule(args: argparse.Namespace) -> int:
    from icgrasp_ros.bench.steering_rule import steering_rule

    try:
        result = steering_rule(args.results, args.context)
    except (OSError, ValueError, KeyError) as err:
        raise SystemExit(f"bench steering-rule: {err}") from None
    best = result["best"]
    lines = [
        f"{result['tasks']} tasks at context {args.context}: "
        f"registration {result['registration']:.3f}, learned {result['learned']:.3f}, "
        f"the better of the two per task {result['oracle']:.3f}",
        f"best rule: locator above {best['residual_mm']:g} mm or rival below {best['rival']:g}: "
        f"hit {best['hit']:.3f}, {best['locator']:.2f} of the tasks to the locator",
    ]
    return report(result, args.json, "\n".join(lines))


def add_steering_parser(bench_sub) -> None:
    """``bench steering``, ``bench raw-steering`` and ``bench steering-rule`` on the ``bench``
    subparsers."""
    raw = bench_sub.add_parser(
        "raw-steering",
        help="raw flow samples' region hit rate by context size against another task's "
        "context: does the flow's own context encoder steer?",
    )
    raw.add_argument("--objects", default="rand/0700-0799", help="object selection")
    raw.add_argument("--scenes", type=int, default=30, help="region tasks")
    raw.add_argument("--context", default="0,2,10", help="comma-separated context sizes")
    raw.add_argument("--checkpoint", default=DEFAULT_CHECKPOINT, help="shipped name or path")
    raw.add_argument("--grasps", type=int, default=32, help="raw samples per task")
    registration_bench_args(raw, seed=0)
    raw.set_defaults(func=_cmd_bench_raw_steering)
    bst = bench_sub.add_parser(
        "steering",
        help="region hit rate and success by context size: the flow's context encoder alone, "
        "the learned steering, registration; the context on the same object or another",
    )
    bst.add_argument(
        "--objects",
        default="id;ood",
        help="object sets separated by ';' (for --context-from stretch: the originals)",
    )
    bst.add_argument(
        "--context-from",
        default="same",
        choices=("same", "instance", "stretch", "everyday"),
        help="where the context grasps were made: the scene's object, a training instance of "
        "its procedural family (scenes on instances 10-19, named regions), the original of "
        "the stretched twin the scene shows, or the everyday protocol (grasps executed on a "
        "twin stretched ±10 %% per axis or, for every other household task, on another "
        "instance; symmetric shapes reported apart)",
    )
    bst.add_argument(
        "--regions",
        default="half",
        choices=("half", "patch", "named"),
        help="everyday protocol's target regions: the side of a random plane through the "
        "object's centre, Table I's random patch, or a family's named part",
    )
    bst.add_argument(
        "--clouds",
        default="full",
        choices=("full", "partial"),
        help="full surface clouds, or one camera view of the scene and of every context entry",
    )
    bst.add_argument(
        "--modes",
        default="off,learned,registration",
        help="comma-separated: off (context encoder alone), learned (learned steering), "
        "registration (registration alone), defaults (the planner's: registration or learned "
        "by the fit)",
    )
    bst.add_argument("--scenes", type=int, default=30, help="region tasks per set")
    bst.add_argument("--context", default="0,2,10", help="comma-separated context sizes")
    bst.add_argument("--checkpoint", default=DEFAULT_CHECKPOINT, help="shipped name or path")
    bst.add_argument("--grasps", type=int, default=32, help="grasps published per task")
    bst.add_argument(
        "--steering",
        default=None,
        help="learned and defaults modes: a context scorer file (icgrasp train-steering --out) "
        "instead of the shipped one",
    )
    for name, kind in (("steer_rounds", int), ("steer_restart_t", float), ("steer_seeds", int)):
        bst.add_argument(
            "--" + name.replace("_", "-"),
            type=kind,
            default=getattr(DEFAULTS, name),
            help=f"learned steering's {name} (default: the planner's)",
        )
    registration_bench_args(bst, seed=0)
    bst.set_defaults(func=_cmd_bench_steering)
    rule = bench_sub.add_parser(
        "steering-rule",
        help="the steering decision's thresholds measured on bench steering results planned "
        "with both registration and learned: the rule's hit rate over a grid of them",
    )
    rule.add_argument("results", nargs="+", help="bench steering JSON files")
    rule.add_argument("--context", type=int, default=4, help="context size of the tasks")
    rule.add_argument("--json", nargs="?", const="-", default=None, help=JSON_HELP)
    rule.set_defaults(func=_cmd_bench_steering_rule)
