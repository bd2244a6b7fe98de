"""The planner node declares its parameters from ``PlannerConfig`` and applies a batch of
changes only when every change in it is valid."""

from __future__ import annotations

import pytest
import rclpy
from rclpy.parameter import Parameter
from ros_helpers import init_context, tiny_checkpoint

from icgrasp_ros.planning.config import FIELDS
from icgrasp_ros.ros.planner_node import PlannerNode


@pytest.fixture(scope="module")
def node(tmp_path_factory):
    ctx = init_context()
    path = tiny_checkpoint(tmp_path_factory.mktemp("ckpt") / "tiny.pt")
    planner = PlannerNode(
        context=ctx,
        parameter_overrides=[
            Parameter("checkpoint", value=path),
            Parameter("context_db", value=""),
        ],
    )
    yield planner
    planner.destroy_node()
    rclpy.shutdown(context=ctx)


def test_declared_parameters_are_the_config_fields(node):
    builtin = {"use_sim_time", "start_type_description_service"}
    declared = {n for n in node._parameters if not n.startswith("qos_overrides.")} - builtin
    assert declared == set(FIELDS)
    for name in ("num_grasps", "explore_factor", "plane_topup"):
        assert node.get_parameter(name).value == FIELDS[name].default
    desc = node.describe_parameter("num_grasps")
    assert desc.description == FIELDS["num_grasps"].metadata["description"]
    assert desc.integer_range[0].from_value == 1 and desc.integer_range[0].to_value == 512
    assert node.describe_parameter("context_db").read_only
    # the points subscription's QoS is set the standard way, not by a parameter of our own
    assert node.has_parameter("qos_overrides./points.subscription.reliability")


def test_a_batch_with_one_bad_change_changes_nothing(node):
    before = (node.planner.context_size, node.planner.explore_factor)
    result = node.set_parameters_atomically(
        [
            Parameter("context_size", value=3),
            Parameter("explore_factor", value=2),
            Parameter("context_selection", value="random"),
        ]
    )
    assert not result.successful and "context_selection" in result.reason
    assert (node.planner.context_size, node.planner.explore_factor) == before
    assert node.get_parameter("context_size").value == before[0]


def test_a_good_batch_reaches_the_planner(node):
    result = node.set_parameters_atomically(
        [
            Parameter("context_size", value=3),
            Parameter("context_transfer", value=0.5),
            Parameter("context_selection", value="fifo"),
        ]
    )
    assert result.successful
    assert node.planner.context_size == 3
    assert node.planner.transfer_t == 0.5
    assert node.planner.selection == "fifo"


def test_a_checkpoint_that_fails_to_load_leaves_the_policy(node):
    policy = node.planner.policy
    result = node.set_parameters_atomically([Parameter("checkpoint", value="/nope.pt")])
    assert not result.successful
    assert node.planner.policy is policy


def test_the_parameter_file_loads_into_a_node(tmp_path):
    """config/planner.yaml (for any node name, NaN entries included) through rcl's parser."""
    from icgrasp_ros.planning.config_files import YAML_PATH

    ctx = rclpy.context.Context()
    rclpy.init(
        context=ctx,
        args=[
            "--ros-args",
            "--params-file",
            str(YAML_PATH),
            "-p",
            f"checkpoint:={tiny_checkpoint(tmp_path / 't.pt')}",
            "-p",
            "context_db:=''",
            "-p",
            "explore_factor:=3",
        ],
    )
    try:
        planner = PlannerNode(context=ctx)
        assert planner.get_parameter("explore_factor").value == 3
        assert planner.get_parameter("num_grasps").value == FIELDS["num_grasps"].default
        assert all(v != v for v in planner.get_parameter("target_point").value)
        planner.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)


def test_the_sim_parameter_file_states_the_sim_nodes_defaults():
    """config/sim.yaml is not generated: it must say what the sim node declares."""
    import yaml

    from icgrasp_ros.planning.config import REPO
    from icgrasp_ros.ros.sim_node import SimNode

    ctx = init_context()
    try:
        sim = SimNode(context=ctx)
        stated = yaml.safe_load((REPO / "config" / "sim.yaml").read_text())["/**"]
        for name, value in stated["ros__parameters"].items():
            assert sim.get_parameter(name).value == value, name
        sim.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)
