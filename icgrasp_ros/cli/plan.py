"""``icgrasp plan CLOUD``: grasps on a cloud file, planned as the planner node plans on the same
points (``planning.cell.plan_points``), with a picture or a browser view of them.

The settings are the node's parameters: their defaults, then ``--params-file`` (the node's
YAML), then each ``-p NAME=VALUE``. The cloud (.ply, .pcd, .npy, .npz; metres) is taken to be
in a frame whose pose in the planning frame is ``--camera-pose`` (default: the camera_pose
parameter). The plan is a fresh node's first: no stored context (``context_db`` is not read),
on the CPU. The grasps are printed as poses of the user's link (``ee_frame``) in the planning
frame, with their widths in metres, their scores and the plan's stages, as one JSON line last.
"""

from __future__ import annotations

import argparse
import importlib.util
import sys
import time
from typing import TYPE_CHECKING

from icgrasp_ros.cli.common import emit_json
from icgrasp_ros.geometry import matrix_to_quat_xyzw
from icgrasp_ros.io import read_cloud
from icgrasp_ros.model.policy import DEFAULT_CHECKPOINT
from icgrasp_ros.planning.assignment import add_param_argument, read_params_file
from icgrasp_ros.planning.config import DEFAULTS, PlannerConfig

if TYPE_CHECKING:  # planning.cell loads the planner: imported when a plan is made
    from icgrasp_ros.planning.cell import CellPlan

HOST = "127.0.0.1"  # the view is served to this machine only


def add_plan_parser(sub: argparse._SubParsersAction) -> None:
    """The ``plan`` command."""
    parser = sub.add_parser(
        "plan",
        help="plan grasps on a cloud file (.ply, .pcd, .npy, .npz) as the planner node would",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_arguments(parser)
    parser.set_defaults(func=run)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("cloud", metavar="CLOUD", help="cloud file: .ply, .pcd, .npy or .npz")
    parser.add_argument(
        "--params-file",
        metavar="FILE",
        help="the planner node's ROS 2 parameter file (as config/planner.yaml)",
    )
    add_param_argument(
        parser, "a planner parameter (docs/configuration.md), over the file's; repeatable"
    )
    parser.add_argument(
        "--camera-pose",
        nargs=7,
        type=float,
        metavar=("X", "Y", "Z", "QX", "QY", "QZ", "QW"),
        help="the cloud file's frame in the planning frame (m; default: camera_pose)",
    )
    parser.add_argument(
        "--json",
        metavar="OUT",
        default="-",
        help="also write the JSON line to this file (default -: stdout only)",
    )
    parser.add_argument("--png", metavar="OUT.png", help="draw the cloud and the best grasps")
    parser.add_argument("--top", type=int, default=8, metavar="K", help="grasps drawn in the PNG")
    parser.add_argument(
        "--view",
        action="store_true",
        help="serve a 3D view in the browser until Ctrl-C (pip install icgrasp_ros[view])",
    )
    parser.add_argument(
        "--port", type=int, default=8080, metavar="N", help="port of the --view server"
    )


def run(args: argparse.Namespace) -> int:
    """Plan, print, draw and serve as ``args`` ask; 2 with a one-line error on stderr for a
    cloud, parameter or checkpoint it cannot plan with."""
    from icgrasp_ros.planning.cell import plan_points

    if args.view and importlib.util.find_spec("viser") is None:
        return _fail("--view needs viser: pip install icgrasp_ros[view]")
    if args.top < 0:
        return _fail(f"--top must be 0 or more, got {args.top}")
    try:  # CloudFileError is a ValueError
        config = planner_config(args)
        plan = plan_points(read_cloud(args.cloud), config)
    except ValueError as err:
        return _fail(str(err))
    result = plan_json(plan, config)
    print(
        f"{len(plan.widths)} grasps on {len(plan.cloud.points)} points of {args.cloud} in "
        f"{plan.result.latency_ms:.0f} ms"
    )
    print(plan.result.trace.table())
    try:
        emit_json({"cloud": args.cloud, **result}, args.json)
        if args.png:
            from icgrasp_ros.visual.picture import save_plan_png

            save_plan_png(plan, args.png, args.top)
    except OSError as err:  # a folder that is not there or not writable
        return _fail(f"cannot write {err.filename}: {err.strerror}")
    if args.view:
        _serve_until_interrupted(plan, args.port)
    return 0


def planner_config(args: argparse.Namespace) -> PlannerConfig:
    """The defaults, then ``--params-file``, then ``-p``, then ``--camera-pose``; ValueError for
    a file or value that is not allowed."""
    config = DEFAULTS
    if args.params_file:
        config = config.replace(**read_params_file(args.params_file))
    config = config.replace(**dict(args.param))
    if args.camera_pose is not None:
        config = config.replace(camera_pose=tuple(args.camera_pose))
    return config


def plan_json(plan: CellPlan, config: PlannerConfig) -> dict:
    """A ``CellPlan`` as JSON: its grasps (``id``; ``pose``: ``position`` [x, y, z] in metres
    and ``orientation`` [qx, qy, qz, qw] of the user's link in the planning frame; ``width`` in
    metres; ``score``), ``frame`` (the planning frame; '': the cloud file's own), the link, the
    checkpoint and the plan's stages (``trace``)."""
    quats = matrix_to_quat_xyzw(plan.link_poses[:, :3, :3]) if len(plan.ids) else []
    grasps = [
        {
            "id": int(i),
            "pose": {"position": T[:3, 3].tolist(), "orientation": q.tolist()},
            "width": float(w),
            "score": float(s),
        }
        for i, T, q, w, s in zip(plan.ids, plan.link_poses, quats, plan.widths, plan.scores)
    ]
    return {
        "frame": config.planning_frame,
        "link": config.ee_frame,
        "checkpoint": config.checkpoint or DEFAULT_CHECKPOINT,
        "points": len(plan.cloud.points),
        "latency_ms": plan.result.latency_ms,
        "grasps": grasps,
        "trace": plan.result.trace.as_dicts(),
    }


def _serve_until_interrupted(plan: CellPlan, port: int) -> None:
    from icgrasp_ros.visual.view import serve

    server = serve(plan, port, HOST)
    print(f"view at http://{HOST}:{server.get_port()} (Ctrl-C ends it)", flush=True)
    try:
        while True:
            time.sleep(1.0)
    except KeyboardInterrupt:
        pass
    finally:
        server.stop()


def _fail(message: str) -> int:
    print(f"icgrasp plan: error: {message}", file=sys.stderr)
    return 2
