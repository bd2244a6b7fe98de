"""``icgrasp bench plan``: planning latency, and with ``--profile`` where a plan's time goes."""

from __future__ import annotations

import argparse

from icgrasp_ros.cli.common import JSON_HELP, load_policy, report
from icgrasp_ros.model.flow_matching import SAMPLERS
from icgrasp_ros.model.policy import DEFAULT_CHECKPOINT
from icgrasp_ros.planning.assignment import argument_type
from icgrasp_ros.planning.config import DEFAULTS


def add_plan_parser(bench_sub) -> None:
    """``plan`` on the bench subparsers ``bench_sub``."""
    bp = bench_sub.add_parser("plan", help="planning latency p50/p95, cloud in to grasps out")
    bp.add_argument(
        "--checkpoint",
        default=DEFAULT_CHECKPOINT,
        help="shipped name (incontext, base, fast, table) or path",
    )
    bp.add_argument("--grasps", default="8,32,128", help="comma-separated grasp counts")
    bp.add_argument("--points", default="512,1024,4096", help="comma-separated cloud sizes")
    bp.add_argument("--steps", type=int, default=DEFAULTS.flow_steps, help="flow steps")
    bp.add_argument(
        "--context",
        default="0,40",
        help="comma-separated context sizes (encoded once, as the planner caches them; "
        "sizes > 0 only for a checkpoint with a context encoder)",
    )
    bp.add_argument(
        "--transfer-t",
        type=float,
        default=DEFAULTS.context_transfer,
        help="with context: include context transfer from this flow time, as the planner node "
        "does "
        "(0: the learned context encoder alone)",
    )
    bp.add_argument(
        "--ranked",
        action="store_true",
        help="time the planner's whole plan (flow, clearance, ranking with the success scorer if "
        "the checkpoint has one) instead of the flow alone; context 0 only",
    )
    bp.add_argument(
        "--profile",
        action="store_true",
        help="profile the planner's whole plan at the first --grasps, --points and --context: "
        "time per stage, per network evaluation of the flow and per part of one, with shares",
    )
    bp.add_argument(
        "--sample-factor",
        type=argument_type("sample_factor"),
        default=DEFAULTS.sample_factor,
        help="with --profile: the planner's sample_factor",
    )
    bp.add_argument(
        "--sampler",
        default=DEFAULTS.flow_sampler,
        choices=SAMPLERS,
        help="with --profile: the flow integrator",
    )
    bp.add_argument(
        "--scene-points",
        type=int,
        default=0,
        metavar="N",
        help="with --profile: plan with scene_collision against N points of a cluttered table "
        "around the object (table and four neighbours; 0: no scene)",
    )
    bp.add_argument("--repeats", type=int, default=10)
    bp.add_argument("--threads", type=int, default=2, help="torch threads")
    bp.add_argument("--json", nargs="?", const="-", default=None, help=JSON_HELP)
    bp.set_defaults(func=_cmd_bench_plan)


def _cmd_bench_plan(args: argparse.Namespace) -> int:
    from icgrasp_ros.bench.plan import bench_plan

    policy = load_policy(args.checkpoint, args.threads)
    args.steps = args.steps or policy.config.flow_steps  # 0: the checkpoint's own
    ints = lambda s: tuple(int(x) for x in s.split(","))
    if args.profile:
        first = lambda s: ints(s)[0]
        return _profile_plan(
            policy, first(args.grasps), first(args.points), first(args.context), args
        )
    result = bench_plan(
        policy,
        ints(args.grasps),
        ints(args.points),
        args.steps,
        args.repeats,
        context_sizes=ints(args.context),
        transfer_t=args.transfer_t,
        ranked=args.ranked,
    )
    return report(
        result,
        args.json,
        "\n".join(
            f"{c['num_grasps']:4d} grasps, {c['points']:5d} points, context {c['context']:2d} "
            "(transfer "
            f"{c['transfer_t']:g}), {c['steps']} steps: p50 {c['p50_ms']:.0f} ms, p95 "
            f"{c['p95_ms']:.0f} ms"
            + (
                f" (without the scorer p50 {c['p50_ms_without_scorer']:.0f} ms)"
                if "p50_ms_without_scorer" in c
                else ""
            )
            for c in result["configs"]
        ),
    )


def _profile_plan(
    policy, num_grasps: int, points: int, context: int, args: argparse.Namespace
) -> int:
    from icgrasp_ros.bench.plan import profile_cloud, scene_obstacles
    from icgrasp_ros.bench.profile import profile_plan, profile_table, profiled_planner

    scene = args.scene_points
    planner = profiled_planner(
        policy, context, args.transfer_t, args.sample_factor, args.sampler, scene > 0
    )
    obstacles = scene_obstacles(scene) if scene else None
    cloud = profile_cloud(points)
    result = profile_plan(planner, cloud, num_grasps, args.steps, args.repeats, 0, obstacles)
    result.update(
        scene_points=scene,
        checkpoint=args.checkpoint,
        num_grasps=num_grasps,
        points=points,
        context=context,
        transfer_t=args.transfer_t if context else 0.0,
        steps=args.steps,
        sampler=args.sampler,
        sample_factor=args.sample_factor,
        threads=args.threads,
    )
    return report(result, args.json, profile_table(result))
