"""``NAME=VALUE`` planner settings from a command line (``icgrasp demo -p``), typed and checked
against ``PlannerConfig``."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from typing import Any

import yaml

from icgrasp_ros.planning.config import FIELDS, check

BOOLS = {"true": True, "false": False}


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
