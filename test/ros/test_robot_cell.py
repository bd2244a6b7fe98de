"""The planner node in a robot cell: a whole scene cloud in a tilted camera frame, grasps in the
robot's base frame on the object asked for, the user's gripper link, one message per plan and
outcomes by id or in other frames."""

from __future__ import annotations

import numpy as np
import pytest
import rclpy
from cell_rig import CAMERA_IN_BASE, TABLE, latched, poses_of
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from ros_helpers import header, spin_until
from scenes import make_scene, to_table
from sensor_msgs.msg import PointCloud2

from icgrasp_ros.geometry import end_effector, gripper, pose_inverse
from icgrasp_ros.planning.refinement import above_plane
from icgrasp_ros.ros.conversions import cloud_to_xyz, matrix_to_pose, xyz_to_cloud
from icgrasp_ros.ros.plan_message import cloud_to_plan


@pytest.fixture(scope="module")
def scene():
    return make_scene(n_table=6000)


def test_a_scene_cloud_gives_grasps_on_the_target_object_in_the_base_frame(cell, scene):
    c = cell()
    msg = c.plan(scene.points)
    assert msg.header.frame_id == "base_link" and len(msg.poses) > 0
    poses = poses_of(msg)
    tcp = gripper.tcp_positions(poses)
    b, a = to_table(scene.b), to_table(scene.a)
    near_b = np.linalg.norm(tcp[:, None] - b[None], axis=-1).min(1)
    near_a = np.linalg.norm(tcp[:, None] - a[None], axis=-1).min(1)
    assert np.all(near_b < 0.05) and np.all(near_a > 0.1)
    assert np.all(above_plane(poses, np.full(len(poses), gripper.MAX_WIDTH), TABLE))
    planned = cloud_to_xyz(latched(c, "/icgrasp_planner/planned_cloud", PointCloud2))
    lo, hi = b.min(0) - 0.01, b.max(0) + 0.01
    assert len(planned) and np.all((planned >= lo) & (planned <= hi))


def test_a_scene_with_only_a_table_is_a_warning_not_a_plan(cell, scene):
    c = cell()
    table_only = make_scene(n_table=6000, objects=False).points
    rejected, plans = c.node.rejected, c.node.plans
    c.node._on_cloud(xyz_to_cloud(table_only, header("camera", sec=11)))
    assert c.node.rejected == rejected + 1 and c.node.plans == plans


def test_franka_hand_poses_are_the_design_poses_times_its_offset(cell, scene):
    design = poses_of(cell().plan(scene.points))
    franka = cell(ee_frame="franka_hand")
    hand = poses_of(franka.plan(scene.points))
    offset = end_effector.offset("franka_hand")
    np.testing.assert_allclose(hand, design @ offset, atol=1e-6)
    # an outcome reported in the hand's frame lands in the context as the planned grasp
    success = PoseStamped(header=header("base_link", sec=10), pose=matrix_to_pose(hand[0]))
    franka.node.outcome_inputs._pose(success, True)
    (entry,) = franka.node.planner.store.entries()
    np.testing.assert_allclose(entry.pose, design[0], atol=1e-6)


def test_an_outcome_in_the_camera_frame_is_transformed_not_rejected(cell, scene):
    c = cell()
    planned = poses_of(c.plan(scene.points))[0]
    in_camera = pose_inverse(CAMERA_IN_BASE) @ planned
    c.node.outcome_inputs._pose(
        PoseStamped(header=header("camera", sec=10), pose=matrix_to_pose(in_camera)), True
    )
    (entry,) = c.node.planner.store.entries()
    assert entry.frame_id == "base_link"
    np.testing.assert_allclose(entry.pose, planned, atol=1e-5)


def test_the_plan_message_agrees_with_the_pose_array_and_names_grasps_for_outcomes(cell, scene):
    c = cell(ee_frame="robotiq_2f85")
    msg = c.plan(scene.points)
    plan = latched(c, "/grasps/plan", PointCloud2)  # a late subscriber gets the last plan
    assert plan.header.frame_id == msg.header.frame_id and plan.header.stamp == msg.header.stamp
    poses, widths, scores, ids, _ = cloud_to_plan(plan)
    np.testing.assert_allclose(poses, poses_of(msg), atol=1e-5)
    assert len(set(ids.tolist())) == len(ids) == len(msg.poses)
    assert np.all(np.diff(scores) <= 1e-6) and np.all(widths > 0)
    assert spin_until(c.ex, lambda: c.widths and c.scores, timeout=5)
    np.testing.assert_allclose(widths, c.widths[-1].data, atol=1e-6)
    np.testing.assert_allclose(scores, c.scores[-1].data, atol=1e-6)
    c.node.outcome_inputs._by_id(KeyValue(key=str(ids[1]), value="success"))
    (entry,) = c.node.planner.store.entries()
    design = poses[1] @ pose_inverse(end_effector.offset("robotiq_2f85"))
    np.testing.assert_allclose(entry.pose, design, atol=1e-5)
    assert entry.width == pytest.approx(widths[1], abs=1e-6)
    rejected = c.node.rejected
    c.node.outcome_inputs._by_id(KeyValue(key="999999", value="success"))
    c.node.outcome_inputs._by_id(KeyValue(key=str(ids[0]), value="maybe"))
    assert c.node.rejected == rejected + 2


def test_grasps_wider_than_the_stroke_are_dropped(cell, scene):
    narrow = cell(max_width=0.02)
    msg = narrow.plan(scene.points)
    _, widths, _, _, _ = cloud_to_plan(latched(narrow, "/grasps/plan", PointCloud2))
    assert np.all(widths <= 0.02) and len(msg.poses) == len(widths)
    assert len(widths) < narrow.node.get_parameter("num_grasps").value


def test_diagnostics_warn_without_clouds_and_error_without_a_model(cell):
    silent = cell(cloud_timeout=0.1)
    statuses: list = []
    silent.probe.create_subscription(
        DiagnosticArray, "/diagnostics", lambda m: statuses.extend(m.status), 10
    )
    assert spin_until(
        silent.ex, lambda: any(s.level == DiagnosticStatus.WARN for s in statuses), timeout=5
    )
    broken = cell(checkpoint="/no/such.pt")
    assert broken.node.model_error and broken.node.planner.policy is None
    broken.node._diagnostics()
    assert spin_until(
        silent.ex, lambda: any(s.level == DiagnosticStatus.ERROR for s in statuses), timeout=5
    )
    rejected = broken.node.rejected
    broken.node._on_cloud(
        xyz_to_cloud(np.random.default_rng(0).normal(size=(500, 3)) * 0.05, header("base_link"))
    )
    assert broken.node.rejected == rejected + 1  # up, and saying why


def test_the_sim_does_not_send_its_cloud_again_to_a_planner_that_has_it(context):
    """A slow plan must not get a second cloud of its episode: once the planner echoed one, the
    sim stops republishing, however long no grasps come."""
    import time

    from icgrasp_ros.ros.sim_node import SimNode

    sim = SimNode(context=context, parameter_overrides=[Parameter("republish_after", value=0.2)])
    probe = rclpy.create_node("slow_planner", context=context)
    clouds: list = []
    probe.create_subscription(PointCloud2, "points", clouds.append, 10)
    echo = probe.create_publisher(PointCloud2, "/icgrasp_planner/planned_cloud", 10)
    ex = SingleThreadedExecutor(context=context)
    for n in (sim, probe):
        ex.add_node(n)
    try:
        assert spin_until(ex, lambda: len(clouds) >= 2, timeout=10)  # republishing, no echo
        echo.publish(clouds[-1])  # the planner has this episode's cloud
        assert spin_until(ex, lambda: sim.episode.planner_has_cloud, timeout=10)
        seen = len(clouds)
        spin_until(ex, lambda: False, timeout=1.0)
        assert len(clouds) == seen
        sim.reset()  # a new episode: the echo of the old cloud no longer counts
        assert not sim.episode.planner_has_cloud
        end = time.monotonic() + 1.0
        spin_until(ex, lambda: time.monotonic() > end, timeout=2.0)
        assert len(clouds) >= seen + 2
    finally:
        ex.shutdown()
        probe.destroy_node()
        sim.destroy_node()


def test_the_sim_sends_its_cloud_again_to_a_planner_that_came_late(context):
    from icgrasp_ros.ros.sim_node import SimNode

    sim = SimNode(context=context, parameter_overrides=[Parameter("republish_after", value=0.3)])
    probe = rclpy.create_node("late_planner", context=context)
    clouds: list = []
    probe.create_subscription(PointCloud2, "points", clouds.append, 10)
    ex = SingleThreadedExecutor(context=context)
    for n in (sim, probe):
        ex.add_node(n)
    try:
        assert spin_until(ex, lambda: len(clouds) >= 2, timeout=10)  # the first, then again
    finally:
        ex.shutdown()
        probe.destroy_node()
        sim.destroy_node()
