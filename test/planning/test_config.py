"""The planner's settings have one source: the node's parameter file and the docs' parameter
table are generated from ``PlannerConfig``, and every value is checked against its metadata."""

import argparse
import dataclasses

import numpy as np
import pytest
import yaml

from icgrasp_ros.planning import config_files
from icgrasp_ros.planning.assignment import argument_type, parse_assignment
from icgrasp_ros.planning.config import DEFAULTS, FIELDS, PlannerConfig, check
from icgrasp_ros.planning.planner import GraspPlanner


def test_parameter_file_is_generated_from_the_config():
    assert config_files.YAML_PATH.read_text() == config_files.yaml_text()
    params = yaml.safe_load(config_files.yaml_text())["/**"]["ros__parameters"]
    for name, value in params.items():
        expected = FIELDS[name].default
        if isinstance(expected, tuple):  # NaN entries (a point not given) compare equal
            assert np.array_equal(value, expected, equal_nan=True), name
        else:
            assert value == expected, name
    assert set(FIELDS) - set(params) == {"context_db"}  # a per-user path, left to the default


def test_docs_table_is_generated_from_the_config():
    table = config_files.table_in(config_files.TABLE_PATH.read_text())
    assert table == config_files.markdown_table()
    assert all(f"| `{name}` |" in table for name in FIELDS)


def test_every_field_says_what_it_is():
    for f in dataclasses.fields(PlannerConfig):
        assert len(f.metadata["description"]) > 10, f.name


@pytest.mark.parametrize(
    "name, value",
    [
        ("num_grasps", 0),
        ("flow_steps", 201),
        ("context_transfer", 1.5),
        ("context_transfer", float("nan")),
        ("context_selection", "random"),
        ("device", "tpu"),
        ("support_plane", (0.0, 1.0)),
        ("support_plane", (float("nan"), 0.0, 1.0, 0.0)),
        ("crop_box", (1.0, 0.0, 0.0, 0.0, 0.0, 0.0)),
        ("target_point", (0.0, float("nan"), float("nan"))),
        ("camera_pose", (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)),
        ("ee_offset", (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)),
        ("nope", 1),
    ],
)
def test_bad_values_are_refused(name, value):
    with pytest.raises(ValueError):
        check(name, value)


def test_replace_checks_and_keeps_the_default_untouched():
    assert DEFAULTS.replace(num_grasps=8).num_grasps == 8
    with pytest.raises(ValueError):
        DEFAULTS.replace(explore_factor=0)
    assert DEFAULTS.num_grasps == 32


def test_planner_defaults_come_from_the_config():
    planner = GraspPlanner(policy=None, store=None)
    assert planner.context_size == DEFAULTS.context_size
    assert planner.selection == DEFAULTS.context_selection
    assert planner.transfer_t == DEFAULTS.context_transfer
    assert planner.topup == DEFAULTS.plane_topup
    assert planner.explore_factor == DEFAULTS.explore_factor


def test_a_point_not_given_and_an_open_box_are_allowed():
    check("target_point", (float("nan"),) * 3)
    check("crop_box", (0.0,) * 6)
    check("crop_box", (-0.5, 0.5, -0.5, 0.5, 0.0, 0.4))


def test_assignments_parse_to_each_parameters_type():
    assert parse_assignment("sample_factor=4") == ("sample_factor", 4)
    assert parse_assignment("sample_factor:=4") == ("sample_factor", 4)  # as ros2 run's -p
    assert parse_assignment("context_transfer=0") == ("context_transfer", 0.0)
    assert parse_assignment("steer_restart_t=1e-3") == ("steer_restart_t", 0.001)
    assert parse_assignment("checkpoint=table") == ("checkpoint", "table")
    assert parse_assignment("learned_steering=false") == ("learned_steering", False)
    plane = parse_assignment("support_plane=[0, 0, 1, 0]")
    assert plane == ("support_plane", (0.0, 0.0, 1.0, 0.0))
    assert np.isnan(parse_assignment("target_point=[.nan, .nan, .nan]")[1]).all()
    for bad, why in (
        ("sample_factor", "NAME=VALUE"),
        ("no_such=1", "NAME=VALUE"),
        ("flow_steps=2.5", "int"),
        ("flow_steps=true", "int"),
        ("learned_steering=2", "bool"),
        ("sample_factor=0", r"\[1, 16\]"),
        ("support_plane=[0, 0, 1", "tuple"),
        ("support_plane=[true, 0, 1, 0]", "tuple"),
        ("support_plane=[[0], 0, 1, 0]", "tuple"),
        ("support_plane=[0, 0, 1]", "4 numbers"),
    ):
        with pytest.raises(ValueError, match=why):
            parse_assignment(bad)


def test_the_table_preset_sets_known_parameters_to_allowed_values():
    preset = yaml.safe_load((config_files.YAML_PATH.parent / "planner_table.yaml").read_text())
    values = preset["/**"]["ros__parameters"]
    assert values["checkpoint"] == "table" and values["sample_factor"] > 1
    for name, value in values.items():
        assert parse_assignment(f"{name}={value}") == (name, value)


def test_command_line_values_are_typed_and_refused_as_argparse_errors():
    assert argument_type("sample_factor")("4") == 4
    assert argument_type()("flow_steps=5") == ("flow_steps", 5)
    for parse, bad in ((argument_type("sample_factor"), "0"), (argument_type(), "nope=1")):
        with pytest.raises(argparse.ArgumentTypeError):
            parse(bad)
