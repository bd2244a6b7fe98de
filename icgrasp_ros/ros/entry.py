"""Console-script entry for a node: init, spin until Ctrl-C or shutdown, clean up."""

from __future__ import annotations

import sys

import rclpy
from rclpy.executors import ExternalShutdownException

from icgrasp_ros.allocator import keep_freed_memory


def spin_node(node_class, args: list[str] | None = None) -> int:
    keep_freed_memory()
    rclpy.init(args=args if args is not None else sys.argv)
    node = None
    try:
        node = node_class()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return 0
