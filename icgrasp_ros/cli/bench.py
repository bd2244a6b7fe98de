"""``icgrasp bench``: benchmarks that print figures (one JSON line last with ``--json``)."""

from __future__ import annotations

import argparse
from pathlib import Path

from icgrasp_ros.cli.bench_plan import add_plan_parser
from icgrasp_ros.cli.bench_quality import add_quality_parsers
from icgrasp_ros.cli.bench_steering import add_steering_parser
from icgrasp_ros.cli.common import (
    JSON_HELP,
    load_policy,
    registration_bench_args,
    report,
)
from icgrasp_ros.model.policy import DEFAULT_CHECKPOINT


def _cmd_bench_sim(args: argparse.Namespace) -> int:
    from icgrasp_ros.bench.sim import bench_sim
    from icgrasp_ros.sim.objects import resolve_objects

    result = bench_sim(
        resolve_objects(args.objects), args.grasps, args.seed, args.protocol_variants
    )
    variants = "".join(
        f", {k[len('success_rate_') :]} {v:.3f}"
        for k, v in result.items()
        if k.startswith("success_rate_")
    )
    return report(
        result,
        args.json,
        f"{result['grasps_per_s']:.1f} grasps/s on one core over {result['grasps']} "
        f"grasps, {result['objects']} objects (success rate "
        f"{result['success_rate']:.3f}{variants})",
    )


def _cmd_bench_layers(args: argparse.Namespace) -> int:
    try:
        from icgrasp_ros.bench.layers import bench_layers
    except ImportError as err:  # e3nn is the reference and comes with the bench extra
        raise SystemExit(f"bench layers needs e3nn: pip install 'icgrasp_ros[bench]' ({err})")

    result = bench_layers(
        edges=args.edges, channels=args.channels, repeats=args.repeats, threads=args.threads
    )
    return report(
        result,
        args.json,
        f"{result['edges']} edges, {result['irreps']}: forward {result['ours_fwd_ms']:.1f} ms vs "
        "e3nn "
        f"{result['e3nn_fwd_ms']:.1f} ms ({result['fwd_ratio']:.1f}x); forward+backward "
        f"{result['ours_fwdbwd_ms']:.1f} vs {result['e3nn_fwdbwd_ms']:.1f} ms "
        f"({result['fwdbwd_ratio']:.1f}x)",
    )


def _cmd_bench_transfer(args: argparse.Namespace) -> int:
    from icgrasp_ros.bench.transfer import bench_transfer
    from icgrasp_ros.sim.objects import resolve_objects

    start_times = tuple(float(t) for t in args.start_times.split(",")) if args.start_times else ()
    # sets the torch threads the registration uses too
    policy = load_policy(args.checkpoint, args.threads)
    result = bench_transfer(
        resolve_objects(args.objects),
        args.scenes,
        tuple(int(b) for b in args.context.split(",")),
        args.seed,
        args.dataset,
        policy,
        start_times,
        args.grasps,
        not args.no_progress,
    )
    lines = []
    for b, r in result["sizes"].items():
        lines.append(
            f"context {b}: {r['entries']} entries, {r['off_share']:.3f} off by > 1 cm (median "
            f"{r['median_error_mm']:.1f} mm), transferred hit {r['transferred_hit']:.3f} (true "
            "motions "
            f"{r['transferred_hit_true_motion']:.3f}), {r['ms_per_entry']:.1f} ms per entry"
        )
        lines += [
            f"  {k}: hit {v['hit']:.3f}, success {v['success']:.3f}, distinct {v['distinct']:.1f} "
            "of "
            f"{result['grasps']}"
            for k, v in r.items()
            if k.startswith("planned_")
        ]
    return report(result, args.json, "\n".join(lines))


def _cmd_bench_view_pairs(args: argparse.Namespace) -> int:
    import torch

    from icgrasp_ros.bench.view_pairs import TASK_OBJECTS, bench_view_pairs
    from icgrasp_ros.sim.objects import resolve_objects

    torch.set_num_threads(args.threads)
    result = bench_view_pairs(
        resolve_objects(args.objects or TASK_OBJECTS),
        args.poses,
        args.camera_views,
        args.region,
        args.dataset,
        args.seed,
        not args.no_visibility,
        not args.no_progress,
    )
    return report(
        result,
        args.json,
        "\n".join(
            f"{key}: {r['count']} pairs, on the {result['region']} {r['on_region']:.2f}, and "
            "turnable off the table "
            f"{r['on_region_off_table']:.2f}; the true motion allows the grasp in "
            f"{r['allowed']:.2f}, "
            f"of those {_share(r['on_region_off_table_allowed'])}"
            for key, r in result["pairs"].items()
        ),
    )


def _share(x: float | None) -> str:
    return "-" if x is None else f"{x:.2f}"


def _cmd_bench_context_loss(args: argparse.Namespace) -> int:
    from icgrasp_ros.bench.context_loss import context_loss
    from icgrasp_ros.sim.objects import resolve_objects

    policies = {name: load_policy(name, args.threads) for name in args.checkpoints.split(",")}
    result = context_loss(
        policies, Path(args.dataset), resolve_objects(args.objects), args.batches, seed=args.seed
    )
    lines = [
        f"{result['batches']} region batches on {result['objects']} objects, seed "
        f"{result['seed']}:"
    ]
    lines += [
        f"  {name}: loss with context {r['loss_context']:.3f}, context masked "
        f"{r['loss_no_context']:.3f}, "
        f"ratio {r['ratio']:.3f}"
        for name, r in result["policies"].items()
    ]
    return report(result, args.json, "\n".join(lines))


def _cmd_bench_ros(args: argparse.Namespace) -> int:
    from icgrasp_ros.ros.bench_ros import bench_ros

    result = bench_ros(
        args.checkpoint, args.grasps, args.points, args.repeats, args.rate, args.duration
    )
    return report(
        result,
        args.json,
        f"end to end p50 {result['e2e_p50_ms']:.0f} ms / p95 {result['e2e_p95_ms']:.0f} ms; "
        "in-process "
        f"plan p50 {result['plan_p50_ms']:.0f} / p95 {result['plan_p95_ms']:.0f} ms; load "
        f"{result['load_rate_hz']:.0f} Hz for {result['load_duration_s']:.0f} s: "
        f"{result['plans_completed']} "
        f"plans, {result['clouds_dropped']} clouds dropped, RSS {result['rss_start_mb']:.0f} -> "
        f"{result['rss_end_mb']:.0f} MB",
    )


def add_bench_parser(sub: argparse._SubParsersAction) -> None:
    """The ``bench`` command and its subcommands."""

    bench = sub.add_parser("bench", help="benchmarks that print figures")
    bench_sub = bench.add_subparsers(dest="bench", required=True, metavar="BENCH")
    bs = bench_sub.add_parser("sim", help="executor throughput in grasps per second on one core")
    bs.add_argument(
        "--objects", default="rand/0000-0019", help="object selection (see dataset build)"
    )
    bs.add_argument("--grasps", type=int, default=100, help="grasps executed per object")
    bs.add_argument("--seed", type=int, default=0)
    bs.add_argument(
        "--protocol-variants",
        action="store_true",
        help="also run the same candidates with the touch checked at one control step and with "
        "0.5 s "
        "more holding still, and report their success rates",
    )
    bs.add_argument("--json", nargs="?", const="-", default=None, help=JSON_HELP)
    bs.set_defaults(func=_cmd_bench_sim)
    bl = bench_sub.add_parser(
        "layers", help="one SO(2) message-passing layer against e3nn's tensor-product convolution"
    )
    bl.add_argument("--edges", type=int, default=8192)
    bl.add_argument(
        "--channels", type=int, default=32, help="channels per l (both sides: Cx0e+Cx1o+Cx2e)"
    )
    bl.add_argument("--repeats", type=int, default=5)
    bl.add_argument("--threads", type=int, default=1)
    bl.add_argument("--json", nargs="?", const="-", default=None, help=JSON_HELP)
    bl.set_defaults(func=_cmd_bench_layers)
    add_plan_parser(bench_sub)
    bt = bench_sub.add_parser(
        "transfer",
        help="context transfer on the in-context evaluation's region tasks: "
        "registration errors against the true motions, hits of the transferred grasps, time",
    )
    bt.add_argument("--objects", default="ood", help="object selection (see dataset build)")
    bt.add_argument(
        "--scenes",
        type=int,
        default=40,
        help="region tasks: the first of those icgrasp eval draws with its default sizes",
    )
    bt.add_argument("--context", default="2,10", help="comma-separated context sizes")
    bt.add_argument(
        "--start-times",
        default="",
        help="comma-separated flow start times: also plan from each and report the published "
        "grasps' "
        "hit rate, success and distinct count (e.g. 0.95,0.975,1)",
    )
    bt.add_argument("--checkpoint", default=DEFAULT_CHECKPOINT, help="policy for --start-times")
    bt.add_argument(
        "--grasps", type=int, default=16, help="grasps planned per scene for --start-times"
    )
    registration_bench_args(bt, seed=0)
    bt.set_defaults(func=_cmd_bench_transfer)
    bv = bench_sub.add_parser(
        "view-pairs",
        help="context transfer between single camera views on the sim's table: "
        "a region grasp carried onto a fresh view of the unmoved object and onto a new pose, "
        "and the share of pairs whose true motion leaves that grasp executable at all",
    )
    bv.add_argument(
        "--objects",
        default=None,
        help="object selection (see dataset build); default the 10 mugs, hammers and dumbbells",
    )
    bv.add_argument("--poses", type=int, default=6, help="seeded resting poses per object")
    bv.add_argument("--camera-views", type=int, default=1, help="camera views fused per cloud")
    bv.add_argument(
        "--region",
        default="handle",
        help="task region the shown grasp hits (sim node task_region)",
    )
    bv.add_argument(
        "--no-visibility",
        action="store_true",
        help="leave out the support's normal: points one view could not see count against a "
        "motion",
    )
    registration_bench_args(bv, seed=7)
    bv.set_defaults(func=_cmd_bench_view_pairs)
    add_steering_parser(bench_sub)
    add_quality_parsers(bench_sub)
    bc = bench_sub.add_parser(
        "context-loss",
        help="flow loss with the context against the context masked, "
        "on the same region batches: does the context inform the velocity?",
    )
    bc.add_argument(
        "--checkpoints", default=DEFAULT_CHECKPOINT, help="comma-separated shipped names or paths"
    )
    bc.add_argument(
        "--objects", default="rand/0000-0039", help="object selection (see dataset build)"
    )
    bc.add_argument("--dataset", default="data/grasps", help="grasp dataset directory")
    bc.add_argument(
        "--batches", type=int, default=20, help="region batches of 8 scenes x 16 grasps"
    )
    bc.add_argument("--seed", type=int, default=0)
    bc.add_argument("--threads", type=int, default=2, help="torch threads")
    bc.add_argument("--json", nargs="?", const="-", default=None, help=JSON_HELP)
    bc.set_defaults(func=_cmd_bench_context_loss)
    br = bench_sub.add_parser(
        "ros", help="cloud-to-PoseArray latency through DDS and a sustained 30 Hz load run"
    )
    br.add_argument("--checkpoint", default="", help="policy checkpoint (empty: shipped default)")
    br.add_argument("--grasps", type=int, default=32)
    br.add_argument("--points", type=int, default=1024)
    br.add_argument("--repeats", type=int, default=20, help="latency samples")
    br.add_argument("--rate", type=float, default=30.0, help="cloud rate of the load run (Hz)")
    br.add_argument("--duration", type=float, default=60.0, help="length of the load run (s)")
    br.add_argument("--json", nargs="?", const="-", default=None, help=JSON_HELP)
    br.set_defaults(func=_cmd_bench_ros)
