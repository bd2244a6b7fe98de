"""``icgrasp bench ros``: end-to-end latency through DDS and a sustained-load run.

Latency: a probe node publishes a cloud and waits for the PoseArray, beside the in-process
``plan()`` time on the same cloud. Load: the probe publishes clouds at ``rate_hz`` from its own
thread for ``duration_s``; the planner (depth-1 subscription) plans on the latest and drops
the rest. Memory is the process's resident size after warm-up and at the end.
"""

from __future__ import annotations

import os
import threading
import time

import numpy as np
import rclpy
from geometry_msgs.msg import PoseArray
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import Header

from icgrasp_ros.ros.conversions import xyz_to_cloud
from icgrasp_ros.ros.planner_node import PlannerNode
from icgrasp_ros.sim.objects import load_object


def _rss_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def bench_ros(
    checkpoint: str = "",
    num_grasps: int = 32,
    points: int = 1024,
    repeats: int = 20,
    rate_hz: float = 30.0,
    duration_s: float = 60.0,
    seed: int = 0,
) -> dict:
    os.environ.setdefault("ROS_DOMAIN_ID", str(60 + os.getpid() % 30))
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx)
    planner = PlannerNode(
        context=ctx,
        parameter_overrides=[
            Parameter("checkpoint", value=checkpoint),
            Parameter("context_db", value=""),
            Parameter("num_grasps", value=num_grasps),
        ],
    )
    probe = rclpy.create_node("bench_probe", context=ctx)
    pub = probe.create_publisher(PointCloud2, "points", qos_profile_sensor_data)
    received: list[tuple[float, int]] = []
    probe.create_subscription(
        PoseArray,
        "grasps",
        lambda m: received.append((time.perf_counter(), m.header.stamp.nanosec)),
        10,
    )
    cloud, _ = load_object("proc/mug_000").sample_surface(points, np.random.default_rng(seed))
    main_ex = SingleThreadedExecutor(context=ctx)
    main_ex.add_node(planner)
    main_ex.add_node(probe)
    try:
        e2e = _latency(main_ex, pub, cloud, received, repeats)
        inproc = []
        for r in range(repeats):
            start = time.perf_counter()
            planner.planner.plan(
                cloud, num_grasps, planner.get_parameter("flow_steps").value, seed + r
            )
            inproc.append(1000 * (time.perf_counter() - start))
        load = _load(ctx, planner, probe, pub, cloud, received, rate_hz, duration_s)
    finally:
        main_ex.shutdown()
        probe.destroy_node()
        planner.destroy_node()
        rclpy.shutdown(context=ctx)
    pct = lambda xs, q: float(np.percentile(xs, q))
    return {
        "num_grasps": num_grasps,
        "points": points,
        "repeats": repeats,
        "e2e_p50_ms": pct(e2e, 50),
        "e2e_p95_ms": pct(e2e, 95),
        "plan_p50_ms": pct(inproc, 50),
        "plan_p95_ms": pct(inproc, 95),
        **load,
    }


def _stamped(cloud: np.ndarray, k: int) -> PointCloud2:
    h = Header(frame_id="world")
    h.stamp.sec, h.stamp.nanosec = 1 + k // 1000, k % 1000  # the nanosec field tags the cloud
    return xyz_to_cloud(cloud, h)


def _latency(ex, pub, cloud, received, repeats: int) -> list[float]:
    """Publish-to-receipt times; the first exchanges (discovery) are discarded."""
    out = []
    for k in range(repeats + 3):
        msg = _stamped(cloud, k)
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:
            start = time.perf_counter()
            pub.publish(msg)
            got = False
            while time.monotonic() < deadline and time.perf_counter() - start < 2.0:
                ex.spin_once(timeout_sec=0.01)
                if received and received[-1][1] == k % 1000:
                    got = True
                    break
            if got:
                if k >= 3:
                    out.append(1000 * (received[-1][0] - start))
                break
    return out


def _load(ctx, planner, probe, pub, cloud, received, rate_hz: float, duration_s: float) -> dict:
    """Clouds at ``rate_hz`` from a publisher thread; the planner spins in this thread."""
    plans_before, n0, mem_start = planner.plans, len(received), _rss_mb()
    stop = threading.Event()
    sent = [0]

    def publish() -> None:
        period, nxt = 1.0 / rate_hz, time.monotonic()
        while not stop.is_set():
            pub.publish(_stamped(cloud, sent[0]))
            sent[0] += 1
            nxt += period
            time.sleep(max(0.0, nxt - time.monotonic()))

    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(planner)
    ex.add_node(probe)
    thread = threading.Thread(target=publish, daemon=True)
    thread.start()
    end = time.monotonic() + duration_s
    while time.monotonic() < end:
        ex.spin_once(timeout_sec=0.01)
    stop.set()
    thread.join()
    ex.shutdown()
    plans = planner.plans - plans_before
    return {
        "load_rate_hz": rate_hz,
        "load_duration_s": duration_s,
        "clouds_sent": sent[0],
        "plans_completed": plans,
        "clouds_dropped": sent[0] - plans,
        "grasps_received": len(received) - n0,
        "rss_start_mb": mem_start,
        "rss_end_mb": _rss_mb(),
    }
