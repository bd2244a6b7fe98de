"""``icgrasp eval``: the base evaluation, the table evaluation and the paper's Tables I and II."""

from __future__ import annotations

import argparse
import sys

from icgrasp_ros.cli.common import emit_json, load_policy


def run_eval(args: argparse.Namespace) -> int:
    """``--clouds table`` runs the table evaluation for any checkpoint; the other cloud kinds the
    base evaluation (no context encoder) or Tables I and II (with one)."""
    from icgrasp_ros.evaluation.table import TABLE

    policy = load_policy(args.checkpoint, args.threads)
    result = {"checkpoint": args.checkpoint, "seed": args.seed, "sets": {}}
    kinds = tuple(args.clouds.split(","))
    if TABLE in kinds:
        _eval_table(policy, args, result)
    kinds = tuple(k for k in kinds if k != TABLE)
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
