"""``icgrasp demo``: the planner and the sim node in one process, closing the loop.

Exactly what ``ros2 run icgrasp_ros planner`` and ``ros2 run icgrasp_ros sim`` do on their
own, driven episode by episode: the sim shows the object in a new resting pose, the planner
plans on its cloud, the sim executes the best grasps and reports outcomes, which the planner
stores as context. One table row per episode.
"""

from __future__ import annotations

import argparse
import os
import time

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter

from icgrasp_ros.ros.planner_node import PlannerNode
from icgrasp_ros.ros.sim_node import SimNode

TABLE_PLANE = [0.0, 0.0, 1.0, 0.0]   # the sim's table top, z = 0 in frame world
HEADER = f"{'episode':>7} {'object':>16} {'context':>7} {'executed':>8} {'success':>7} {'latency_ms':>10}"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--episodes", type=int, default=10, help="episodes (each a new resting pose)")
    parser.add_argument("--object", default="proc/mug_000", help="catalogue name or mesh path")
    parser.add_argument("--checkpoint", default="", help="policy checkpoint (empty: shipped default)")
    parser.add_argument("--execute-top-k", type=int, default=4, help="grasps executed per episode")
    parser.add_argument("--num-grasps", type=int, default=32, help="grasps planned per cloud")
    parser.add_argument("--context-db", default="", help="SQLite context file (empty: memory, a fresh start)")
    parser.add_argument("--seed", type=int, default=0, help="seed of poses, camera and flow noise")
    parser.add_argument("--timeout", type=float, default=60.0, help="seconds an episode may take")


def run_demo(args: argparse.Namespace) -> list[dict]:
    os.environ.setdefault("ROS_DOMAIN_ID", str(40 + os.getpid() % 50))  # keep demos off other graphs
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx)
    planner = PlannerNode(context=ctx, parameter_overrides=[
        Parameter("checkpoint", value=args.checkpoint), Parameter("context_db", value=args.context_db),
        Parameter("num_grasps", value=args.num_grasps), Parameter("seed", value=args.seed),
        Parameter("support_plane", value=TABLE_PLANE)])
    sim = SimNode(context=ctx, parameter_overrides=[
        Parameter("object", value=args.object), Parameter("seed", value=args.seed),
        Parameter("execute_top_k", value=args.execute_top_k)])
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(planner)
    executor.add_node(sim)
    rows = []
    print(HEADER, flush=True)
    try:
        for episode in range(args.episodes):
            if episode:
                sim.reset()
            context = planner.planner.store.count()
            _run_episode(executor, sim, args.execute_top_k, args.timeout)
            ep = sim.episode
            row = {"episode": episode, "object": ep.object, "context": context, "executed": len(ep.executed),
                   "success": ep.success_rate, "latency_ms": planner.last_latency_ms}
            rows.append(row)
            print(f"{episode:>7} {ep.object[-16:]:>16} {context:>7} {row['executed']:>8} {row['success']:>7.2f} "
                  f"{row['latency_ms']:>10.0f}", flush=True)
    finally:
        executor.shutdown()
        sim.destroy_node()
        planner.destroy_node()
        rclpy.shutdown(context=ctx)
    return rows


def _run_episode(executor: SingleThreadedExecutor, sim: SimNode, k: int, timeout: float) -> None:
    """Publish the cloud until the sim has executed k grasps (discovery may drop the first)."""
    deadline = time.monotonic() + timeout
    while len(sim.episode.executed) < k and time.monotonic() < deadline:
        sim.publish_cloud()
        resend = time.monotonic() + 2.0
        while len(sim.episode.executed) < k and time.monotonic() < min(resend, deadline):
            executor.spin_once(timeout_sec=0.05)
