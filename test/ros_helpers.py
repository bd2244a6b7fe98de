"""Shared pieces of the in-process ROS tests: one context per module, deadlines, not sleeps."""

from __future__ import annotations

import os
import random
import time

import numpy as np
import rclpy
from rclpy.executors import SingleThreadedExecutor
from std_msgs.msg import Header
from tiny_policy import tiny_config

from icgrasp_ros.model.policy import GraspPolicy

TINY = tiny_config(flow_steps=4)


def init_context() -> rclpy.context.Context:
    os.environ["ROS_DOMAIN_ID"] = str(
        random.Random(os.getpid() ^ int(time.time())).randint(1, 100)
    )
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx)
    return ctx


def tiny_checkpoint(path) -> str:
    GraspPolicy(TINY).save(path)
    return str(path)


def spin_until(executor: SingleThreadedExecutor, predicate, timeout: float = 20.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        executor.spin_once(timeout_sec=0.05)
    return predicate()


def header(frame: str = "world", sec: int = 100, nanosec: int = 0) -> Header:
    h = Header(frame_id=frame)
    h.stamp.sec, h.stamp.nanosec = sec, nanosec
    return h


def box_cloud(n: int = 600, seed: int = 0) -> np.ndarray:
    """Points on a 5 x 8 x 10 cm box surface centred at (0, 0, 0.05)."""
    rng = np.random.default_rng(seed)
    half = np.array([0.025, 0.04, 0.05])
    p = rng.uniform(-1, 1, (n, 3))
    axis = rng.integers(0, 3, n)
    p[np.arange(n), axis] = np.sign(p[np.arange(n), axis])
    return p * half + [0, 0, 0.05]
