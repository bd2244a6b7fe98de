"""``icgrasp experiment self-improve``: does the planner get better while it works?

Per object, starting from an empty context: R rounds of plan → execute → feed back through
the real nodes (``closed_loop``), each round a new resting pose. Plain mode counts lift
success; with ``--task`` a grasp succeeds only if it holds and hits the task region, so only
those enter the context. With ``--demonstrations N``, after round 0 the context is cleared and
N grasps that hit the task region and hold in the object's current pose are published on
``grasp_success`` by hand, as a user would; round 1 plans the next grasps on the object as it
was demonstrated on (a fresh camera view), later rounds in new poses show where the planner
goes from there. ``--demonstrate-on instance`` gives the demonstrations on another instance of
the object's family instead (a mug the user has at hand steering grasps on a new mug); every
round is then in a new pose. In task mode each round also records whether its pose allows the
task at all (``_reachable``: a mug's handle under it allows no grasp), and the round means give
task hit and success over the poses that do, beside those over all.
"""

from __future__ import annotations

import argparse
import sys
import zlib
from dataclasses import asdict, replace
from functools import lru_cache
from pathlib import Path

import numpy as np

from icgrasp_ros.planning.assignment import add_param_argument
from icgrasp_ros.planning.config import DEFAULTS
from icgrasp_ros.planning.refinement import above_plane
from icgrasp_ros.ros.closed_loop import ClosedLoop, EpisodeRow
from icgrasp_ros.ros.demo import HEADER, add_loop_arguments, format_row, sim_parameters
from icgrasp_ros.sim.antipodal import Grasps, sample_antipodal
from icgrasp_ros.sim.dataset import file_for, load_object_grasps
from icgrasp_ros.sim.executor import TABLE_PLANE
from icgrasp_ros.sim.objects import (
    PROC_PER_FAMILY,
    BrokenMeshError,
    load_object,
    resolve_objects,
)
from icgrasp_ros.sim.procedural import parse_procedural_name, procedural_name
from icgrasp_ros.sim.regions import grasp_hits

WORST_FRACTION = 0.2  # the objects whose round 0 is worst, reported apart
DEMONSTRATION_POSES = 5  # resting poses tried for showing the demonstrations
# verified region grasps above the table executed to tell whether a pose allows the task
REACH_TRIES = 20
ANTIPODAL_PAIRS = 2048  # mesh contact pairs sampled for an object without dataset grasps


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--objects",
        default="ood",
        help="object selection (see dataset build), e.g. ood, id, proc:1",
    )
    parser.add_argument(
        "--num-objects", type=int, default=30, help="objects drawn (seeded) from the selection"
    )
    parser.add_argument(
        "--rounds", type=int, default=6, help="rounds per object (round 0 has no context)"
    )
    parser.add_argument(
        "--demonstrations",
        type=int,
        default=0,
        help="after round 0, clear the context and publish this many verified in-region grasps; "
        "round 1 then plans on the object as demonstrated (a fresh view), later rounds in new "
        "poses",
    )
    parser.add_argument(
        "--demonstrate-on",
        default="same",
        help="the object the demonstrations are given on: same (the object itself; round 1 "
        "plans on it as demonstrated), instance (another instance of its procedural family "
        "with dataset grasps, seeded; every round in a new pose), or an object name",
    )
    parser.add_argument(
        "--selection",
        default="diverse",
        help="planner context_selection: diverse (the default), fifo or clean",
    )
    parser.add_argument(
        "--context-size",
        type=int,
        default=16,
        help="planner context_size; 0 is the control run (outcomes stored, never used)",
    )
    parser.add_argument(
        "--transfer-t",
        type=float,
        default=DEFAULTS.context_transfer,
        help="planner context_transfer (0: the learned context encoder alone)",
    )
    parser.add_argument(
        "--steer-rounds",
        type=int,
        default=DEFAULTS.steer_rounds,
        help="planner steer_rounds: the learned steering's resampling rounds (context_transfer 0)",
    )
    parser.add_argument(
        "--explore-factor",
        type=int,
        default=DEFAULTS.explore_factor,
        help="planner explore_factor: times num_grasps sampled while only failures are stored "
        "(1: as many as asked)",
    )
    parser.add_argument(
        "--dataset", default="data/grasps", help="verified grasps for --demonstrations"
    )
    add_loop_arguments(parser)
    add_param_argument(parser, "another planner parameter (docs/configuration.md); repeatable")
    parser.add_argument(
        "--json",
        nargs="?",
        const="-",
        default=None,
        help="print the result as JSON (last stdout line) and write it to this file",
    )
    parser.add_argument("--plot", default=None, help="PNG of the per-round curves")
    parser.add_argument("--quiet", action="store_true", help="no table row per round")


def draw_objects(spec: str, count: int, seed: int) -> list[str]:
    """``count`` objects of the selection, seeded; one whose mesh is broken (the sim could not
    load it and would keep the previous object) is left out with a warning and replaced by the
    next loadable one of the rest, in a seeded order."""
    names = resolve_objects(spec)
    rng = np.random.default_rng(seed)
    drawn = rng.choice(names, min(count, len(names)), replace=False).tolist()
    kept = [n for n in drawn if _loads(n)]
    spare = [n for n in rng.permutation(names).tolist() if n not in drawn]
    while len(kept) < len(drawn) and spare:
        name = spare.pop(0)
        if _loads(name):
            kept.append(name)
    return sorted(kept)


def _loads(name: str) -> bool:
    try:
        load_object(name)
    except BrokenMeshError as err:
        print(f"warning: {err}; left out", file=sys.stderr)
        return False
    return True


def _region_grasps(loop: ClosedLoop, dataset: str) -> Grasps | None:
    """Object-frame grasps to demonstrate from and to tell reachability by: the sim object's
    verified dataset grasps, or for an object without them (an instance training never saw)
    antipodal candidates from its mesh; each is executed before it counts. None in plain mode."""
    if loop.sim.region is None:
        return None
    path = file_for(Path(dataset), loop.sim.obj.name)
    return load_object_grasps(path).grasps if path.exists() else _antipodal(loop.sim.obj.name)


@lru_cache(maxsize=8)
def _antipodal(name: str) -> Grasps:
    rng = np.random.default_rng(zlib.crc32(name.encode()))
    return sample_antipodal(load_object(name), ANTIPODAL_PAIRS, rng)


def _demonstration_poses(
    loop: ClosedLoop, dataset: str, count: int, seed: int, tries: int | None = None
) -> np.ndarray:
    """Up to ``count`` world-frame grasps a user could show on the sim's object as it lies now:
    grasps (``_region_grasps``) that hit its task region, stay above the table and hold in the
    sim (of at most ``tries`` of them executed, in a seeded order)."""
    sim = loop.sim
    grasps = _region_grasps(loop, dataset)
    if grasps is None:
        return np.zeros((0, 4, 4))
    hit = np.flatnonzero(grasp_hits(sim.surface, sim.region, grasps.poses, grasps.widths))
    world, widths = sim.object_pose @ grasps.poses[hit], grasps.widths[hit]
    shown = []
    for i in np.random.default_rng(seed).permutation(
        np.flatnonzero(above_plane(world, widths, TABLE_PLANE))
    )[:tries]:
        if len(shown) == count:
            break
        if sim.executor_.execute(world[i], float(widths[i])).success:
            shown.append(world[i])
    return np.array(shown).reshape(-1, 4, 4)


def _reachable(loop: ClosedLoop, dataset: str, seed: int) -> bool | None:
    """Whether the object's current pose allows the task at all: one of REACH_TRIES grasps that
    hit the region and clear the table holds (a mug on its side with the handle under it
    allows none). None in plain mode."""
    if loop.sim.region is None:
        return None
    return len(_demonstration_poses(loop, dataset, 1, seed, REACH_TRIES)) > 0


def _demonstrate(loop: ClosedLoop, dataset: str, count: int, seed: int) -> int:
    """Clear the context and publish ``count`` demonstrations; where the object's pose allows
    fewer (a handle under the object), it is put down anew, up to DEMONSTRATION_POSES - 1 times,
    as a user would turn it, and the last pose shows what it allows. Returns how many were
    stored."""
    loop.clear_context()
    if loop.sim.region is None:
        return 0
    for attempt in range(DEMONSTRATION_POSES):
        poses = _demonstration_poses(loop, dataset, count, seed)
        if len(poses) == count:
            break
        if attempt < DEMONSTRATION_POSES - 1:
            loop.sim.reset()
    return loop.demonstrate(poses) if len(poses) else 0


def demonstration_object(name: str, demonstrate_on: str, seed: int) -> str:
    """The object the demonstrations for ``name`` are given on: ``name`` itself (``same``), a
    seeded other instance of its procedural family among the dataset's (``instance``;
    ValueError for an object outside the procedural families), or the named object (loaded
    here, so that a bad name fails before the first round: BrokenMeshError)."""
    if demonstrate_on == "same":
        return name
    if demonstrate_on != "instance":
        return load_object(demonstrate_on).name
    family, index = parse_procedural_name(name)
    others = [i for i in range(PROC_PER_FAMILY) if i != index]
    return procedural_name(family, int(np.random.default_rng(seed).choice(others)))


def self_improve(args: argparse.Namespace) -> dict:
    names = draw_objects(args.objects, args.num_objects, args.seed)
    planner = {
        "checkpoint": args.checkpoint,
        "num_grasps": args.num_grasps,
        "seed": args.seed,
        "context_selection": args.selection,
        "context_size": args.context_size,
        "context_transfer": args.transfer_t,
        "steer_rounds": args.steer_rounds,
        "explore_factor": args.explore_factor,
        **dict(args.param),
    }
    sim = sim_parameters(args, names[0])
    per_object: list[list[EpisodeRow]] = []
    if not args.quiet:
        print(HEADER, file=sys.stderr, flush=True)
    with ClosedLoop(planner, sim, args.timeout) as loop:
        for k, name in enumerate(names):
            shown_on = demonstration_object(name, args.demonstrate_on, args.seed + k)
            loop.clear_context()
            rows = []
            for r in range(args.rounds):
                # the next grasps: the object as demonstrated
                in_place = bool(args.demonstrations) and r == 1 and shown_on == name
                if in_place:
                    loop.sim.reset(keep_pose=True)
                rows.append(
                    replace(
                        loop.episode(r, object_name=name, new_pose=not in_place),
                        task_reachable=_reachable(loop, args.dataset, args.seed + k),
                    )
                )
                if r == 0 and args.demonstrations:
                    if shown_on != name:
                        loop.sim.reset(shown_on)
                    _demonstrate(loop, args.dataset, args.demonstrations, args.seed + k)
                if not args.quiet:
                    print(format_row(rows[-1]), file=sys.stderr, flush=True)
            per_object.append(rows)
        longest = loop.longest_repeat_run
    return {**summarise(per_object, args), "longest_repeat_run": longest}


def _executed_mean(rows: list[EpisodeRow], key: str, empty: float | None) -> float | None:
    """``key`` averaged over ``rows`` weighted by grasps executed; ``empty`` if none were."""
    w = np.array([x.executed for x in rows], float)
    return float(np.average([getattr(x, key) for x in rows], weights=w)) if w.sum() else empty


def _round_means(per_object: list[list[EpisodeRow]], rounds: int) -> list[dict]:
    out = []
    for r in range(rounds):
        rows = [obj[r] for obj in per_object]
        out.append(
            {
                "round": r,
                **{
                    k: _executed_mean(rows, k, 0.0)
                    for k in ("lift_success", "task_hit", "task_success")
                },
                "context_size": float(np.mean([x.context for x in rows])),
                "repeats": int(sum(x.repeats for x in rows)),
                "latency_ms": float(np.median([x.latency_ms for x in rows])),
            }
        )
        if any(x.task_reachable is not None for x in rows):
            out[-1].update(_reachable_means(rows))
    return out


def _reachable_means(rows: list[EpisodeRow]) -> dict:
    """Task hit and success over the objects whose pose allows the task (``_reachable``), and
    their share: what steering can reach, apart from poses where no grasp could."""
    reach = [x for x in rows if x.task_reachable]
    return {
        "reachable_share": len(reach) / len(rows),
        "task_hit_reachable": _executed_mean(reach, "task_hit", None),
        "task_success_reachable": _executed_mean(reach, "task_success", None),
    }


def summarise(per_object: list[list[EpisodeRow]], args: argparse.Namespace) -> dict:
    """Per-round means over objects, and the same for the worst WORST_FRACTION at round 0."""
    key = "task_success" if args.task else "lift_success"
    first = np.array([getattr(obj[0], key) for obj in per_object])
    worst = np.argsort(first, kind="stable")[
        : max(1, int(round(WORST_FRACTION * len(per_object))))
    ]
    return {
        "seed": args.seed,
        "set": args.objects,
        "objects": [obj[0].object for obj in per_object],
        "task_region": args.task,
        "demonstrations": args.demonstrations,
        "demonstrate_on": args.demonstrate_on,
        "selection": args.selection,
        "context_size": args.context_size,
        "context_transfer": args.transfer_t,
        "steer_rounds": args.steer_rounds,
        "explore_factor": args.explore_factor,
        "camera_views": args.camera_views,
        "execute_top_k": args.execute_top_k,
        "planner_parameters": dict(args.param),
        "rounds": _round_means(per_object, args.rounds),
        "late_plans": sum(x.late_plans for obj in per_object for x in obj),
        "worst": {
            "objects": [per_object[i][0].object for i in worst],
            "rounds": _round_means([per_object[i] for i in worst], args.rounds),
        },
        "per_object": [[asdict(x) for x in obj] for obj in per_object],
    }


def plot_rounds(result: dict, out_png: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    rounds = [r["round"] for r in result["rounds"]]
    ax.plot(rounds, [r["lift_success"] for r in result["rounds"]], "o-", label="lift success")
    ax.plot(
        rounds,
        [r["lift_success"] for r in result["worst"]["rounds"]],
        "o--",
        label=f"lift success, worst {int(WORST_FRACTION * 100)} % at round 0",
    )
    if result["task_region"]:
        ax.plot(rounds, [r["task_hit"] for r in result["rounds"]], "s-", label="task-region hit")
        if "task_hit_reachable" in result["rounds"][0]:
            ax.plot(
                rounds,
                [r["task_hit_reachable"] for r in result["rounds"]],
                "s:",
                label="task-region hit, poses that allow the task",
            )
    ax.set_xlabel("round")
    ax.set_ylim(0, 1.02)
    ax.set_title(
        f"self-improvement: {result['set'][:24]}, {len(result['objects'])} objects, seed "
        f"{result['seed']}, {result['selection']}, context {result['context_size']}",
        fontsize=9,
    )
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out_png, dpi=110)
    plt.close(fig)


def run(args: argparse.Namespace) -> dict:
    result = self_improve(args)
    for r in result["rounds"]:
        reach = ""
        if "reachable_share" in r:
            hit = "-" if r["task_hit_reachable"] is None else f"{r['task_hit_reachable']:.3f}"
            reach = f" (poses that allow the task: {r['reachable_share']:.2f}, their hit {hit})"
        print(
            f"round {r['round']}: lift {r['lift_success']:.3f}, task hit {r['task_hit']:.3f}"
            f"{reach}, context {r['context_size']:.1f}, latency {r['latency_ms']:.0f} ms",
            file=sys.stderr,
        )
    if result["late_plans"]:
        print(
            f"warning: {result['late_plans']} plans finished after their episode had timed out "
            "and were not executed (run on an idle machine or raise --timeout)",
            file=sys.stderr,
        )
    if args.plot:
        plot_rounds(result, args.plot)
    return result
