"""``icgrasp demo``: the planner and the sim node in one process, closing the loop.

Exactly what ``ros2 run icgrasp_ros planner`` and ``ros2 run icgrasp_ros sim`` do on their
own, driven episode by episode (``closed_loop``): the sim shows the object in a new resting
pose, the planner plans on its cloud, the sim executes the best grasps and reports outcomes,
which the planner stores as context. With ``--clutter N`` neighbours stand around the object
and the planner plans on the whole labelled scene. With ``--task`` only grasps that hold *and*
hit the task region count as successes, so the context, empty at the start, pulls the later
episodes' grasps into the region. One table row per episode.
"""

from __future__ import annotations

import argparse
from dataclasses import asdict

from icgrasp_ros.planning.assignment import add_param_argument
from icgrasp_ros.ros.closed_loop import ClosedLoop, EpisodeRow

# the planner on the sim's labelled scene: the table removed, the object by its label (0), the
# grasps kept clear of the neighbours
CLUTTER_PARAMS = {
    "segmentation": "plane",
    "target": "label",
    "target_label": 0,
    "scene_collision": True,
}
HEADER = (
    f"{'episode':>7} {'object':>16} {'context':>7} {'executed':>8} "
    f"{'lift':>5} {'hit':>5} {'task':>5} {'repeats':>7} {'latency_ms':>10}"
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--episodes", type=int, default=10, help="episodes (each a new resting pose)"
    )
    parser.add_argument("--object", default="proc/mug_000", help="catalogue name or mesh path")
    parser.add_argument(
        "--context-db", default="", help="SQLite context file (empty: memory, a fresh start)"
    )
    parser.add_argument(
        "--clutter",
        type=int,
        default=0,
        choices=range(7),
        metavar="N",
        help="N neighbours (0-6) stand 1-5 cm around the object: the sim publishes the whole "
        "scene with a label field, the planner plans on the labelled object and keeps clear of "
        "the rest (CLUTTER_PARAMS; -p overrides them)",
    )
    add_param_argument(
        parser,
        "a planner parameter (docs/configuration.md; NAME:=VALUE as ros2 run takes it works "
        "too); repeatable",
    )
    add_loop_arguments(parser)


def add_loop_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of the closed loop shared by the demo and the experiments."""
    parser.add_argument(
        "--task",
        default="",
        help="task region (e.g. handle; see the sim's task_region); empty: plain mode",
    )
    parser.add_argument(
        "--checkpoint", default="", help="policy checkpoint (empty: shipped default)"
    )
    parser.add_argument("--execute-top-k", type=int, default=4, help="grasps executed per episode")
    parser.add_argument("--num-grasps", type=int, default=32, help="grasps planned per cloud")
    parser.add_argument(
        "--camera-views",
        type=int,
        default=1,
        help="sim camera viewpoints merged into each cloud (1: one depth camera, a partial view)",
    )
    parser.add_argument(
        "--seed", type=int, default=0, help="seed of objects, poses, camera and flow noise"
    )
    parser.add_argument("--timeout", type=float, default=60.0, help="seconds an episode may take")


def sim_parameters(args: argparse.Namespace, object_name: str) -> dict:
    """The sim node's parameters for a closed loop run with ``add_loop_arguments``' options."""
    return {
        "object": object_name,
        "seed": args.seed,
        "execute_top_k": args.execute_top_k,
        "task_region": args.task,
        "camera_views": args.camera_views,
    }


def format_row(r: EpisodeRow) -> str:
    return (
        f"{r.episode:>7} {r.object[-16:]:>16} {r.context:>7} {r.executed:>8} "
        f"{r.lift_success:>5.2f} {r.task_hit:>5.2f} {r.task_success:>5.2f} {r.repeats:>7} "
        f"{r.latency_ms:>10.0f}"
    )


def run_demo(args: argparse.Namespace) -> tuple[list[dict], int]:
    """The episodes' rows, and the most executed grasps in a row that repeated a failure."""
    planner = {
        "checkpoint": args.checkpoint,
        "context_db": args.context_db,
        "num_grasps": args.num_grasps,
        "seed": args.seed,
        **(CLUTTER_PARAMS if args.clutter else {}),
        **dict(args.param),
    }
    sim = sim_parameters(args, args.object) | {"clutter": args.clutter}
    rows = []
    print(HEADER, flush=True)
    with ClosedLoop(planner, sim, args.timeout) as loop:
        for episode in range(args.episodes):
            row = loop.episode(episode, new_pose=episode > 0)
            rows.append(asdict(row))
            print(format_row(row), flush=True)
        return rows, loop.longest_repeat_run
