"""``icgrasp eval``: the base evaluation, the table evaluation and the paper's Tables I and II."""

from __future__ import annotations

import argparse
import sys

from icgrasp_ros.cli.common import DEFAULT_DATASET, emit_json, load_policy
from icgrasp_ros.model.policy import DEFAULT_CHECKPOINT
from icgrasp_ros.planning.assignment import add_param_argument, argument_type
from icgrasp_ros.planning.config import DEFAULTS, REPO

TABLE_PRESET = REPO / "config" / "planner_table.yaml"


def add_eval_parser(sub) -> None:
    """The ``icgrasp eval`` command on the subparsers ``sub``."""
    ev = sub.add_parser(
        "eval",
        help="success and coverage beside the antipodal baseline; with a context encoder, "
        "the paper's Tables I and II by context size",
    )
    ev.add_argument(
        "--checkpoint",
        default=DEFAULT_CHECKPOINT,
        help="shipped name (incontext, base, fast, table) or path",
    )
    ev.add_argument(
        "--objects",
        default="id;ood",
        help="object sets separated by ';' (each a selection as in dataset build)",
    )
    ev.add_argument(
        "--scenes",
        type=int,
        default=200,
        help="scenes per set (objects cycle, each scene a new random pose)",
    )
    ev.add_argument(
        "--context-sizes",
        default="0,2,4,10,20,40",
        help="context sizes for a checkpoint with a context encoder (Tables I and II)",
    )
    ev.add_argument(
        "--baseline",
        default="base",
        help="checkpoint without a context encoder for the `wo` column ('' to skip)",
    )
    ev.add_argument(
        "--transfer-t",
        type=float,
        default=DEFAULTS.context_transfer,
        help="context transfer: flow time at which planning starts near the context grasps "
        "carried onto "
        "the cloud, as the planner node does (0: pure noise, the learned context encoder alone)",
    )
    ev.add_argument("--plot", default=None, help="PNG of hit rate and success by context size")
    ev.add_argument(
        "--examples",
        default=None,
        help="PNG of three scenes of the first set: grasps at context 0, and at the largest size "
        "without and with transfer",
    )
    ev.add_argument("--grasps", type=int, default=32, help="grasps planned and executed per scene")
    ev.add_argument(
        "--clouds",
        default="full,partial",
        help="cloud kinds, comma-separated: full (surface samples), partial (one camera view "
        "of the floating object), table (at rest on the table, one robot-camera view, the "
        "planner's published grasps; for any checkpoint), clutter (a target among 2-4 "
        "neighbours on the table, the whole scene in view, planned with --params-file)",
    )
    ev.add_argument(
        "--dataset",
        default=DEFAULT_DATASET,
        help="dataset folder: coverage reference, and the verified grasps the context is drawn "
        "from",
    )
    ev.add_argument(
        "--flow-steps",
        type=int,
        default=DEFAULTS.flow_steps,
        help="flow steps of the planner in the table evaluation (default: the planner's)",
    )
    ev.add_argument(
        "--sample-factor",
        type=argument_type("sample_factor"),
        default=DEFAULTS.sample_factor,
        help="planner sample_factor in the table evaluation (default: the planner's)",
    )
    ev.add_argument(
        "--edge-mix",
        type=float,
        default=0.0,
        help="table evaluation: share of the object's edge pixels whose depth mixes with the "
        "table behind them (flying pixels; 0: none)",
    )
    ev.add_argument(
        "--params-file",
        default=str(TABLE_PRESET),
        metavar="FILE",
        help="clutter evaluation: the planner's parameter file (default: the table preset)",
    )
    add_param_argument(ev, "clutter evaluation: a planner parameter over the file's; repeatable")
    ev.add_argument("--threads", type=int, default=2, help="torch threads")
    ev.add_argument(
        "--hold-time",
        type=float,
        default=0.0,
        help="s the executor holds still after the shake before its last check: a stricter "
        "protocol "
        "than the documented one (0), for checkpoints without a context encoder",
    )
    ev.add_argument("--seed", type=int, default=0)
    ev.add_argument("--json", default=None, help="write the JSON result to this file too")
    ev.add_argument("--no-progress", action="store_true")
    ev.set_defaults(func=run_eval)


def run_eval(args: argparse.Namespace) -> int:
    """``--clouds table`` and ``clutter`` run the table and clutter evaluations for any
    checkpoint; the other cloud kinds the base evaluation (no context encoder) or Tables I and
    II (with one)."""
    from icgrasp_ros.evaluation.clutter import CLUTTER
    from icgrasp_ros.evaluation.table import TABLE

    policy = load_policy(args.checkpoint, args.threads)
    result = {"checkpoint": args.checkpoint, "seed": args.seed, "sets": {}}
    kinds = tuple(args.clouds.split(","))
    if TABLE in kinds:
        _eval_table(policy, args, result)
    if CLUTTER in kinds:
        _eval_clutter(policy, args, result)
    kinds = tuple(k for k in kinds if k not in (TABLE, CLUTTER))
    if kinds and policy.context_encoder is None:
        _eval_base(policy, args, kinds, result)
    elif kinds and args.hold_time:
        raise SystemExit(
            "--hold-time applies to a checkpoint without a context encoder (the base evaluation)"
        )
    elif kinds:
        _eval_context(policy, args, result)
    emit_json(result, args.json)
    return 0


def _eval_base(policy, args: argparse.Namespace, kinds: tuple[str, ...], result: dict) -> None:
    """The base evaluation (``evaluation.base``) of every object set on the cloud ``kinds``."""
    from icgrasp_ros.evaluation.base import evaluate_base
    from icgrasp_ros.sim.executor import Protocol
    from icgrasp_ros.sim.objects import resolve_objects

    result["hold_time"] = args.hold_time
    for spec in args.objects.split(";"):
        result["sets"][spec] = evaluate_base(
            policy,
            resolve_objects(spec),
            args.scenes,
            args.grasps,
            args.seed,
            kinds,
            args.dataset,
            progress=not args.no_progress,
            protocol=Protocol(hold_time=args.hold_time),
        )
        for kind, r in result["sets"][spec]["clouds"].items():
            _summary(f"{spec:>8s} {kind:>7s}", r)


def _eval_table(policy, args: argparse.Namespace, result: dict) -> None:
    """The table evaluation (``evaluation.table``) of every object set, in ``result["table"]``."""
    from icgrasp_ros.evaluation.table import evaluate_table, families_markdown
    from icgrasp_ros.sim.camera import RobotView
    from icgrasp_ros.sim.objects import resolve_objects

    result["table"] = {}
    result["edge_mix"] = args.edge_mix
    for spec in args.objects.split(";"):
        r = evaluate_table(
            policy,
            resolve_objects(spec),
            args.scenes,
            args.grasps,
            args.seed,
            progress=not args.no_progress,
            planner_options={"sample_factor": args.sample_factor},
            steps=args.flow_steps,
            view=RobotView(edge_mix=args.edge_mix),
        )
        result["table"][spec] = r
        _summary(f"{spec:>8s}   table", r)
        print(families_markdown(r), file=sys.stderr)


def _eval_clutter(policy, args: argparse.Namespace, result: dict) -> None:
    """The clutter evaluation (``evaluation.clutter``) of every object set, planned with the
    parameter file and ``-p`` (the checkpoint is ``--checkpoint``'s), in ``result["clutter"]``."""
    from icgrasp_ros.evaluation.clutter import evaluate_clutter
    from icgrasp_ros.planning.assignment import read_params_file
    from icgrasp_ros.sim.objects import resolve_objects

    config = DEFAULTS.replace(**read_params_file(args.params_file)).replace(**dict(args.param))
    config = config.replace(checkpoint=args.checkpoint)
    result["clutter"] = {"params_file": args.params_file, "params": dict(args.param)}
    for spec in args.objects.split(";"):
        r = evaluate_clutter(
            policy,
            resolve_objects(spec),
            args.scenes,
            config,
            args.seed,
            progress=not args.no_progress,
        )
        result["clutter"][spec] = r
        _summary(f"{spec:>8s} clutter", r)


def _eval_context(policy, args: argparse.Namespace, result: dict) -> None:
    """Tables I and II (``context_evaluation``), the curves and, if asked, the Fig. 1-like view."""
    from icgrasp_ros.evaluation.context import evaluate_context, make_region_tasks, tables_markdown
    from icgrasp_ros.evaluation.figures import plot_curves, plot_examples
    from icgrasp_ros.model.policy import GraspPolicy
    from icgrasp_ros.sim.objects import resolve_objects

    sizes = tuple(int(b) for b in args.context_sizes.split(","))
    baseline = GraspPolicy.load(args.baseline) if args.baseline else None
    for spec in args.objects.split(";"):
        result["sets"][spec] = evaluate_context(
            policy,
            baseline,
            resolve_objects(spec),
            sizes,
            args.scenes,
            args.grasps,
            args.seed,
            args.dataset,
            not args.no_progress,
            transfer_t=args.transfer_t,
        )
    result["transfer_t"] = args.transfer_t
    print(tables_markdown(result), file=sys.stderr)
    if args.plot:
        plot_curves(result, args.plot)
    if args.examples:
        spec = args.objects.split(";")[0]
        tasks = make_region_tasks(
            resolve_objects(spec), args.scenes, args.seed, args.dataset, max(sizes)
        )
        columns = [(0, 0.0), (max(sizes), 0.0)] + (
            [(max(sizes), args.transfer_t)] if args.transfer_t > 0 else []
        )
        plot_examples(policy, tasks[:3], columns, args.grasps, args.examples)


def _summary(label: str, figures: dict) -> None:
    """One stderr line: ``label`` and the numbers of ``figures`` (not flags, dicts or missing
    figures)."""
    numbers = (
        f"{k} {v:.3f}"
        for k, v in figures.items()
        if isinstance(v, (int, float)) and not isinstance(v, bool)
    )
    print(f"{label}: " + ", ".join(numbers), file=sys.stderr)
