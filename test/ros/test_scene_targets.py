"""The planner node on a whole scene: a labelled cloud, every object at once, the neighbours kept
clear of, and ``~/plan_grasps`` answering with the grasps the topics publish."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest
from cell_rig import latched, poses_of
from diagnostic_msgs.msg import KeyValue
from rclpy.parameter import Parameter
from ros_helpers import header, spin_until
from scenes import make_scene
from scipy.spatial import cKDTree
from sensor_msgs.msg import PointCloud2

from icgrasp_ros.geometry import end_effector
from icgrasp_ros.geometry.transforms import transform_points
from icgrasp_ros.planning.scene_collision import CLEAR, scene_collisions, voxel_centres
from icgrasp_ros.ros import interfaces, plan_service
from icgrasp_ros.ros.conversions import (
    NO_LABEL,
    cloud_labels,
    cloud_to_xyz,
    pose_to_matrix,
    xyz_to_cloud,
)
from icgrasp_ros.ros.plan_message import cloud_to_plan

A, B = 1, 2  # the cylinder's and the box's labels; -1 the table


@pytest.fixture(scope="module")
def labelled():
    """The scene's cloud (camera frame) and per point its object: A, B, or -1 (table)."""
    whole = make_scene(n_table=6000)
    points = whole.points[np.all(np.isfinite(whole.points), axis=1)]
    labels = np.full(len(points), -1)
    for label, part in ((A, whole.a), (B, whole.b)):
        labels[cKDTree(points).query(part)[1]] = label
    return points, labels


def labelled_cloud(points: np.ndarray, labels: np.ndarray, sec: int = 10) -> PointCloud2:
    return xyz_to_cloud(points, header("camera", sec=sec), labels)


def test_a_cloud_label_field_reads_back(labelled):
    points, labels = labelled
    msg = labelled_cloud(points, labels)
    np.testing.assert_array_equal(cloud_labels(msg), labels)
    np.testing.assert_allclose(cloud_to_xyz(msg), points, atol=1e-6)
    assert cloud_labels(xyz_to_cloud(points, header("camera"))) is None


def test_a_labelled_cloud_is_planned_on_its_labelled_points_only(cell, labelled):
    points, labels = labelled
    c = cell(target="label", target_label=A, target_point=[float("nan")] * 3)
    c.node._on_cloud(labelled_cloud(points, labels))
    assert spin_until(c.ex, lambda: c.grasps, timeout=10)
    planned = cloud_to_xyz(latched(c, "/icgrasp_planner/planned_cloud", PointCloud2))
    camera = end_effector.pose_from_xyz_quat(c.node.get_parameter("camera_pose").value)
    a_in_base = transform_points(camera, points[labels == A])
    distance = np.linalg.norm(planned[:, None] - a_in_base[None], axis=-1).min(1)
    assert len(planned) and distance.max() < 1e-5


def test_a_missing_label_field_or_label_is_a_warning_and_the_node_goes_on(cell, labelled):
    points, labels = labelled
    c = cell(target="label", target_label=A)
    rejected = c.node.rejected
    c.node._on_cloud(xyz_to_cloud(points, header("camera", sec=10)))  # no label field
    c.node.set_parameters([Parameter("target_label", value=9)])
    c.node._on_cloud(labelled_cloud(points, labels))  # a label no point has
    assert c.node.rejected == rejected + 2 and c.node.plans == 0
    c.node.set_parameters([Parameter("target_label", value=B)])
    c.node._on_cloud(labelled_cloud(points, labels))
    assert spin_until(c.ex, lambda: c.grasps, timeout=10) and c.node.plans == 1


def test_target_any_plans_on_every_object(cell, labelled):
    points, _ = labelled
    c = cell(target="any", num_grasps=32)
    c.plan(points)
    _, _, _, _, clusters = cloud_to_plan(latched(c, "/grasps/plan", PointCloud2))
    assert len(set(clusters.tolist())) == 2


def test_scene_collision_checks_the_grasps_against_the_other_object(cell, labelled):
    points, labels = labelled
    c = cell(scene_collision=True)
    msg = c.plan(points)
    _, clouds = c.node.latest_cloud
    camera = end_effector.pose_from_xyz_quat(c.node.get_parameter("camera_pose").value)
    a_in_base = transform_points(camera, points[labels == A])
    # the other object (above the table's band) is what the grasps are kept clear of
    near_a = cKDTree(a_in_base).query(clouds[0].obstacles)[0] < 1e-5
    assert near_a.mean() > 0.9 and len(clouds[0].obstacles) > 0.5 * len(a_in_base)
    record = c.node.last_trace["collide"]
    assert len(msg.poses) and record.grasps_in == record.grasps_out + sum(record.dropped.values())
    poses, widths, _, _, _ = cloud_to_plan(latched(c, "/grasps/plan", PointCloud2))
    codes = scene_collisions(voxel_centres(a_in_base), poses, widths, 0.05, 0.003)
    assert np.all(codes == CLEAR)


needs_interfaces = pytest.mark.skipif(
    isinstance(interfaces.load(), str) and not os.environ.get("CI"),
    reason="icgrasp_msgs is not built (scripts/build_interfaces.sh); CI builds it",
)


@needs_interfaces
def test_the_service_answers_with_the_grasps_the_topics_publish(cell, labelled):
    loaded = interfaces.load()
    assert not isinstance(loaded, str), loaded
    _, srv = loaded
    points, _ = labelled
    c = cell(seed=5)
    topic = poses_of(c.plan(points))
    _, widths, scores, _, _ = cloud_to_plan(latched(c, "/grasps/plan", PointCloud2))
    # the next plan's seed is seed + plans: 4 + 1 gives the topics' plan again
    c.node.set_parameters([Parameter("seed", value=4)])
    client = c.probe.create_client(srv.PlanGrasps, "/icgrasp_planner/plan_grasps")
    assert client.wait_for_service(timeout_sec=5)
    request = srv.PlanGrasps.Request(cloud=xyz_to_cloud(points, header("camera", sec=10)))
    future = client.call_async(request)
    assert spin_until(c.ex, future.done, timeout=20)
    answer = future.result()
    assert answer.reason == "" and answer.header.frame_id == "base_link"
    served = np.stack([pose_to_matrix(g.pose) for g in answer.grasps])
    np.testing.assert_allclose(served, topic, atol=1e-6)
    np.testing.assert_allclose([g.width for g in answer.grasps], widths, atol=1e-6)
    np.testing.assert_allclose([g.score for g in answer.grasps], scores, atol=1e-5)
    assert [g.cluster for g in answer.grasps] == [0] * len(answer.grasps)


@needs_interfaces
def test_a_service_request_that_cannot_be_planned_says_why(cell, labelled):
    _, srv = interfaces.load()
    c = cell(segmentation="none")
    client = c.probe.create_client(
        srv.PlanGrasps, plan_service.SERVICE.replace("~", "/icgrasp_planner")
    )

    def ask(**request) -> object:
        future = client.call_async(srv.PlanGrasps.Request(**request))
        assert spin_until(c.ex, future.done, timeout=20)
        return future.result()

    empty = xyz_to_cloud(np.full((50, 3), np.nan), header("camera", sec=12))
    assert not ask(cloud=empty).grasps and ask(cloud=empty).reason
    scene = xyz_to_cloud(labelled[0], header("camera", sec=13))
    answer = ask(cloud=scene, use_target_point=True)
    assert not answer.grasps and "segmentation" in answer.reason


def test_without_the_interfaces_the_node_says_why_once_and_serves_its_topics(
    cell,
    labelled,
    monkeypatch,
):
    monkeypatch.setattr(interfaces, "load", lambda: "icgrasp_msgs is not built (test)")
    c = cell()
    assert not plan_service.offer(c.node)
    assert len(c.plan(labelled[0]).poses)


def test_an_install_that_is_not_there_is_a_reason_not_a_crash(tmp_path):
    script = "from icgrasp_ros.ros import interfaces; print(interfaces.load())"
    env = dict(os.environ, ICGRASP_MSGS_PREFIX=str(tmp_path / "none"), PYTHONPATH="")
    out = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True)
    # where the package is importable as it is (a sourced workspace) it loads from there
    assert "not built" in out.stdout or "icgrasp_msgs.msg" in out.stdout, out.stderr


def test_an_outcome_on_one_of_many_targets_keeps_that_targets_cloud(cell, labelled):
    points, labels = labelled
    c = cell(target="any", num_grasps=32)
    c.plan(points)
    _, _, _, ids, clusters = cloud_to_plan(latched(c, "/grasps/plan", PointCloud2))
    _, clouds = c.node.latest_cloud
    for k in (0, 1):
        grasp = int(ids[np.flatnonzero(clusters == k)[0]])
        c.node.outcome_inputs._by_id(KeyValue(key=str(grasp), value="success"))
        entry = c.node.planner.store.entries()[-1]
        near = cKDTree(clouds[k].points).query(entry.cloud)[0]
        assert near.max() < 1e-5  # every stored point is one of target k's


def test_nan_labels_name_no_object():
    cloud = xyz_to_cloud(np.zeros((3, 3)), header("camera"))
    cloud.fields[0].name = "label"  # x read as a float label
    raw = np.frombuffer(bytes(cloud.data), "<f4").copy().reshape(3, 3)
    raw[:, 0] = [2.0, np.nan, np.inf]
    cloud.data = raw.tobytes()
    assert cloud_labels(cloud).tolist() == [2, NO_LABEL, NO_LABEL]
