"""The planner node's ROS parameters, declared from ``planning.config.PlannerConfig``."""

from __future__ import annotations

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.node import Node

# PLANNER_ATTRIBUTES is re-exported: the planner node reads parameters.PLANNER_ATTRIBUTES
from icgrasp_ros.planning.config import FIELDS, PLANNER_ATTRIBUTES, PlannerConfig  # noqa: F401


def descriptor(name: str) -> ParameterDescriptor:
    """The ROS descriptor of planner parameter ``name`` from its ``PlannerConfig`` field."""
    meta = FIELDS[name].metadata
    desc = ParameterDescriptor(description=meta["description"], read_only=meta["read_only"])
    if meta["lo"] is not None and FIELDS[name].type == "int":
        desc.integer_range = [IntegerRange(from_value=meta["lo"], to_value=meta["hi"], step=1)]
    elif meta["lo"] is not None:
        desc.floating_point_range = [
            FloatingPointRange(from_value=meta["lo"], to_value=meta["hi"], step=0.0)
        ]
    return desc


def ros_default(name: str):
    """A field's default as a ROS parameter value (tuples become lists)."""
    value = FIELDS[name].default
    return list(value) if isinstance(value, tuple) else value


def declare(node: Node) -> None:
    """Declare every planner parameter on ``node``."""
    for name in FIELDS:
        node.declare_parameter(name, ros_default(name), descriptor(name))


def current(node: Node) -> PlannerConfig:
    """The node's parameters now, as a ``PlannerConfig``."""
    values = {}
    for name in FIELDS:
        value = node.get_parameter(name).value
        values[name] = tuple(value) if isinstance(value, (list, tuple)) else value
    return PlannerConfig(**values)
