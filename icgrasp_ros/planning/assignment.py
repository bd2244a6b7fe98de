"""Planner settings from a command line (``NAME=VALUE``, ``icgrasp demo -p``) or a ROS 2
parameter file (``--params-file``), typed and checked against ``PlannerConfig``."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path
from typing import Any

import yaml

from icgrasp_ros.planning.config import FIELDS, check

BOOLS = {"true": True, "false": False}
# the sections of a parameter file the planner node (named icgrasp_planner) takes
NODE_KEYS = ("/**", "icgrasp_planner", "/icgrasp_planner")
# parameters every ROS node has, which say nothing about planning
ROS_PARAMETERS = {"use_sim_time", "qos_overrides"}


def parse_assignment(text: str) -> tuple[str, Any]:
    """``NAME=VALUE`` or ``NAME:=VALUE`` (as ``ros2 run ... -p`` takes it) -> (name, value of
    the parameter's type), checked (``config.check``); ValueError for an unknown name, a value
    of another type or out of range. Tuples are written as YAML lists (``[0, 0, 1, 0]``)."""
    name, sep, raw = text.partition("=")
    name = name.removesuffix(":")
    if not sep or name not in FIELDS:
        raise ValueError(f"expected NAME=VALUE with a planner parameter's name, got {text!r}")
    value = _typed(FIELDS[name].type, raw.strip())
    if value is None:
        raise ValueError(f"{name} takes {FIELDS[name].type} values, got {raw!r}")
    check(name, value)
    return name, value


def argument_type(name: str | None = None) -> Callable[[str], Any]:
    """An argparse ``type``: ``NAME=VALUE`` -> (name, value) with ``name`` None, else a value of
    parameter ``name``; a bad one is argparse's one-line error."""

    def parse(text: str) -> Any:
        try:
            if name is None:
                return parse_assignment(text)
            return parse_assignment(f"{name}={text}")[1]
        except ValueError as err:  # argparse shows an ArgumentTypeError's own message
            raise argparse.ArgumentTypeError(str(err)) from err

    return parse


def add_param_argument(parser: argparse.ArgumentParser, help: str) -> None:
    """The repeatable ``-p/--param NAME=VALUE`` option (``argument_type``), collected in
    ``args.param`` as (name, value) pairs."""
    parser.add_argument(
        "-p",
        "--param",
        action="append",
        default=[],
        type=argument_type(),
        metavar="NAME=VALUE",
        help=help,
    )


def read_params_file(path: str | Path) -> dict[str, Any]:
    """The planner parameters of a ROS 2 parameter file as the planner node takes it: the
    ``ros__parameters`` of its ``/**`` and ``icgrasp_planner`` sections, a later section over an
    earlier one, as name -> value of the parameter's type (lists as tuples), each checked
    (``config.check``). ValueError naming the file: unreadable, no planner section, unknown
    names (all of them), a value of another type or out of range."""
    try:
        doc = yaml.safe_load(Path(path).read_text())
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as err:
        raise ValueError(f"{path}: not a readable parameter file ({err})") from err
    sections = [doc[key] for key in doc if key in NODE_KEYS] if isinstance(doc, dict) else []
    if not sections:
        raise ValueError(f"{path}: no section for the planner ({', '.join(NODE_KEYS)})")
    params: dict[str, Any] = {}
    for section in sections:
        if not isinstance(section, dict) or not isinstance(section.get("ros__parameters"), dict):
            raise ValueError(f"{path}: a node's section needs a ros__parameters mapping")
        params.update(section["ros__parameters"])
    unknown = sorted(set(params) - set(FIELDS) - ROS_PARAMETERS)
    if unknown:
        raise ValueError(f"{path}: unknown planner parameters: {', '.join(unknown)}")
    try:
        return {k: _from_yaml(k, v) for k, v in params.items() if k not in ROS_PARAMETERS}
    except ValueError as err:
        raise ValueError(f"{path}: {err}") from err


def _from_yaml(name: str, value: Any) -> Any:
    """A parameter file's ``value`` (as YAML read it) as parameter ``name``'s type, checked; an
    integer is taken for a float."""
    kind = FIELDS[name].type
    number = isinstance(value, (int, float)) and not isinstance(value, bool)
    typed = None
    if kind == "bool" and isinstance(value, bool) or kind == "str" and isinstance(value, str):
        typed = value
    elif kind == "int" and number and isinstance(value, int):
        typed = value
    elif kind == "float" and number:
        typed = float(value)
    elif kind.startswith("tuple") and isinstance(value, list):
        try:
            typed = tuple(_number(v) for v in value)
        except (TypeError, ValueError):
            pass
    if typed is None:
        raise ValueError(f"{name} takes {kind} values, got {value!r}")
    check(name, typed)
    return typed


def _typed(kind: str, raw: str) -> Any:
    """``raw`` as a value of the field type ``kind``, or None if it is not one."""
    if kind == "str":
        return raw
    if kind == "bool":
        return BOOLS.get(raw.lower())
    if kind in ("int", "float"):
        try:
            return int(raw) if kind == "int" else float(raw)
        except ValueError:
            return None
    try:
        items = yaml.safe_load(raw)
    except yaml.YAMLError:
        return None
    if not isinstance(items, list):
        return None
    try:  # a bool is no number here, though Python counts it as one
        return tuple(_number(v) for v in items)
    except (TypeError, ValueError):
        return None


def _number(v: Any) -> float:
    """A list item as a float (YAML reads ``1e-3`` as a string); ``config.check`` judges NaNs."""
    if isinstance(v, bool) or not isinstance(v, (int, float, str)):
        raise TypeError(f"not a number: {v!r}")
    return float(v)
