"""``icgrasp plan CLOUD``: cloud files read as written, the same grasps as the planner node on the
same points, one-line errors with exit code 2, a PNG that shows the grippers and a browser view
that answers."""

from __future__ import annotations

import argparse
import json
import socket
import urllib.request

import numpy as np
import pytest
from ros_helpers import box_cloud

from icgrasp_ros.cli.plan import add_plan_parser, planner_config
from icgrasp_ros.io import CloudFileError, read_cloud
from icgrasp_ros.planning.assignment import read_params_file
from icgrasp_ros.planning.config import DEFAULTS, FIELDS, REPO
from icgrasp_ros.planning.config_files import YAML_PATH
from icgrasp_ros.visual import colours

# float32 as every file and PointCloud2 here stores them: all inputs are the same numbers
POINTS = box_cloud(1024).astype(np.float32).astype(np.float64)
PARAMS = {"num_grasps": 12, "flow_steps": 6, "segmentation": "none", "context_db": ""}


def write_ply(path, points: np.ndarray) -> str:
    from plyfile import PlyData, PlyElement

    vertex = np.empty(len(points), dtype=[("x", "f4"), ("y", "f4"), ("z", "f4")])
    for i, axis in enumerate("xyz"):
        vertex[axis] = points[:, i]
    PlyData([PlyElement.describe(vertex, "vertex")]).write(str(path))
    return str(path)


def write_pcd(path, points: np.ndarray) -> str:
    from pypcd4 import PointCloud

    PointCloud.from_xyz_points(points.astype(np.float32)).save(path)
    return str(path)


def icgrasp_plan(capsys, *argv: str) -> tuple[int, str, str]:
    """``icgrasp plan ARGV`` through its parser: exit code, stdout, stderr."""
    parser = argparse.ArgumentParser(prog="icgrasp")
    add_plan_parser(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(["plan", *argv])
    code = args.func(args)
    out, err = capsys.readouterr()
    return code, out, err


def planned(capsys, cloud: str, *extra: str) -> dict:
    """The JSON line of a successful plan on ``cloud`` with ``PARAMS``."""
    params = [a for k, v in PARAMS.items() if k != "context_db" for a in ("-p", f"{k}={v}")]
    code, out, err = icgrasp_plan(capsys, cloud, *params, *extra)
    assert code == 0, err
    return json.loads(out.strip().splitlines()[-1])


def link_poses(result: dict) -> np.ndarray:
    from icgrasp_ros.geometry import make_pose, quat_xyzw_to_matrix

    return np.stack(
        [
            make_pose(
                quat_xyzw_to_matrix(np.array(g["pose"]["orientation"])), g["pose"]["position"]
            )
            for g in result["grasps"]
        ]
    )


def test_ply_and_pcd_files_give_the_points_written(tmp_path):
    for path in (write_ply(tmp_path / "c.ply", POINTS), write_pcd(tmp_path / "c.pcd", POINTS)):
        points = read_cloud(path)
        assert points.dtype == np.float64 and points.shape == POINTS.shape
        np.testing.assert_array_equal(points, POINTS)


def test_npy_and_npz_take_xyz_of_wider_arrays(tmp_path):
    wide = np.concatenate([POINTS, np.ones((len(POINTS), 3))], axis=1)  # xyz and a colour
    np.save(tmp_path / "c.npy", wide)
    np.savez(tmp_path / "c.npz", points=wide, labels=np.zeros(len(POINTS)))
    np.testing.assert_array_equal(read_cloud(tmp_path / "c.npy"), POINTS)
    np.testing.assert_array_equal(read_cloud(tmp_path / "c.npz"), POINTS)


def test_a_ply_and_a_pcd_of_the_same_points_give_the_same_grasps(tmp_path, capsys):
    ply = planned(capsys, write_ply(tmp_path / "c.ply", POINTS))
    pcd = planned(capsys, write_pcd(tmp_path / "c.pcd", POINTS))
    assert len(ply["grasps"]) > 0
    assert [g | {"id": 0} for g in ply["grasps"]] == [g | {"id": 0} for g in pcd["grasps"]]
    assert [g["id"] for g in ply["grasps"]] == list(range(len(ply["grasps"])))
    assert ply["frame"] == "" and ply["checkpoint"] == "incontext"
    assert "flow" in [s["name"] for s in ply["trace"]]


def test_the_plan_is_the_planner_nodes_first_plan_on_the_same_points(tmp_path, capsys, context):
    import rclpy
    from geometry_msgs.msg import PoseArray
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from rclpy.qos import qos_profile_sensor_data
    from ros_helpers import header, spin_until
    from sensor_msgs.msg import PointCloud2
    from std_msgs.msg import Float32MultiArray

    from icgrasp_ros.ros.conversions import pose_to_matrix, xyz_to_cloud
    from icgrasp_ros.ros.planner_node import PlannerNode

    cli = planned(capsys, write_ply(tmp_path / "c.ply", POINTS))
    overrides = [Parameter(k, value=v) for k, v in PARAMS.items()]
    node = PlannerNode(context=context, parameter_overrides=overrides)
    probe = rclpy.create_node("plan_probe", context=context)
    got: dict[str, list] = {"grasps": [], "widths": []}
    probe.create_subscription(PoseArray, "grasps", got["grasps"].append, 10)
    probe.create_subscription(Float32MultiArray, "grasps/widths", got["widths"].append, 10)
    points = probe.create_publisher(PointCloud2, "points", qos_profile_sensor_data)
    ex = SingleThreadedExecutor(context=context)
    ex.add_node(node)
    ex.add_node(probe)
    try:
        assert spin_until(ex, lambda: points.get_subscription_count() > 0)
        points.publish(xyz_to_cloud(POINTS, header("camera")))
        assert spin_until(ex, lambda: got["grasps"] and got["widths"])
    finally:
        ex.shutdown()
        probe.destroy_node()
        node.destroy_node()
    ros_poses = np.stack([pose_to_matrix(p) for p in got["grasps"][0].poses])
    np.testing.assert_allclose(link_poses(cli), ros_poses, atol=1e-6)
    widths = [g["width"] for g in cli["grasps"]]
    np.testing.assert_allclose(widths, got["widths"][0].data, atol=1e-6)


def _garbage_ply(path):
    path.write_bytes(np.random.default_rng(0).bytes(256))
    return path


def _xyz_text(path):
    path.write_text("0 0 0\n")
    return path


def _empty_npy(path):
    np.save(path, np.zeros((0, 3)))
    return path


@pytest.mark.parametrize(
    "name, make, why",
    [
        ("garbage.ply", _garbage_ply, "not a readable .ply file"),
        ("empty.npy", _empty_npy, "has no points"),
        ("missing.pcd", lambda p: p, "no such file"),
        ("cloud.txt", _xyz_text, "unknown cloud file type '.txt'"),
    ],
)
def test_an_unusable_file_exits_2_naming_it_and_the_problem(tmp_path, capsys, name, make, why):
    path = make(tmp_path / name)
    code, out, err = icgrasp_plan(capsys, str(path))
    assert code == 2 and out == ""
    assert err.startswith("icgrasp plan: error: ") and str(path) in err and why in err
    with pytest.raises(CloudFileError, match=why):
        read_cloud(path)


def test_a_cloud_the_crop_box_empties_exits_2(tmp_path, capsys):
    np.save(tmp_path / "c.npy", POINTS)
    crop = "crop_box=[1, 2, 1, 2, 1, 2]"  # 1 m away from the box
    code, _, err = icgrasp_plan(capsys, str(tmp_path / "c.npy"), "-p", crop)
    assert code == 2 and "icgrasp plan: error: no points left to plan on" in err


def test_view_without_viser_names_the_extra(tmp_path, capsys, monkeypatch):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda name, *a: None if name == "viser" else real(name, *a)
    )
    np.save(tmp_path / "c.npy", POINTS)
    code, _, err = icgrasp_plan(capsys, str(tmp_path / "c.npy"), "--view")
    assert code == 2 and "pip install icgrasp_ros[view]" in err


def test_settings_are_the_defaults_then_the_params_file_then_p(capsys):
    parser = argparse.ArgumentParser()
    add_plan_parser(parser.add_subparsers())
    table = str(REPO / "config" / "planner_table.yaml")
    args = parser.parse_args(["plan", "c.ply", "--params-file", table, "-p", "flow_steps=7"])
    config = planner_config(args)
    assert (config.checkpoint, config.segmentation, config.flow_steps) == (
        "table",
        "plane_cluster",
        7,
    )
    assert config.sample_factor == 4 and config.scene_collision
    assert config.num_grasps == DEFAULTS.num_grasps
    shipped = read_params_file(YAML_PATH)
    # every parameter but the per-user context_db
    assert shipped["support_plane"] == DEFAULTS.support_plane and len(shipped) == len(FIELDS) - 1


def test_a_params_file_with_unknown_names_is_refused_naming_them(tmp_path):
    path = tmp_path / "p.yaml"
    path.write_text("icgrasp_planner:\n  ros__parameters:\n    num_grasp: 3\n    seeds: 1\n")
    with pytest.raises(ValueError, match="unknown planner parameters: num_grasp, seeds"):
        read_params_file(path)


def test_the_png_shows_the_best_grasp_in_its_colour(tmp_path, capsys):
    from matplotlib.image import imread

    np.save(tmp_path / "c.npy", POINTS)
    png = tmp_path / "plan.png"
    result = planned(capsys, str(tmp_path / "c.npy"), "--png", str(png), "--top", "4")
    assert result["grasps"]
    rgb = imread(png)[..., :3]
    assert (rgb < 0.9).any(axis=-1).mean() > 0.01  # not blank
    views = rgb[: int(0.85 * len(rgb))]  # above the legend, which has both grasp colours
    near = lambda colour: (np.abs(views - colour) < 0.06).all(axis=-1).sum()
    assert near(colours.BEST) > 200 and near(colours.OTHERS) > 200
    assert near(colours.CLOUD) > 1000


def test_the_view_answers_http_on_localhost_and_stops(tmp_path):
    from icgrasp_ros.planning.cell import plan_points
    from icgrasp_ros.visual.view import serve

    plan = plan_points(POINTS, DEFAULTS.replace(num_grasps=4, flow_steps=2))
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    server = serve(plan, port)
    try:
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=10) as page:
            assert page.status == 200 and b"<html" in page.read().lower()
    finally:
        server.stop()
