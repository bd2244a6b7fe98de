"""The planner and sim nodes in-process: outputs, context, bad input, closed loop."""

from __future__ import annotations

import json

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseArray, PoseStamped
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, qos_profile_sensor_data
from ros_helpers import box_cloud, header, spin_until
from sensor_msgs.msg import PointCloud2, PointField
from std_msgs.msg import Float32MultiArray, String
from std_srvs.srv import Trigger
from visualization_msgs.msg import MarkerArray

from icgrasp_ros.ros.conversions import cloud_to_xyz, matrix_to_pose, xyz_to_cloud
from icgrasp_ros.ros.planner_node import PlannerNode
from icgrasp_ros.ros.sim_node import FRAME, SimNode


class Probe:
    """A test node: publishes clouds and outcomes, records everything the planner publishes."""

    def __init__(self, context):
        self.node = rclpy.create_node("probe", context=context)
        self.points = self.node.create_publisher(PointCloud2, "points", qos_profile_sensor_data)
        self.success = self.node.create_publisher(PoseStamped, "grasp_success", 10)
        self.failure = self.node.create_publisher(PoseStamped, "grasp_failure", 10)
        self.got: dict[str, list] = {"grasps": [], "widths": [], "scores": [], "markers": []}
        for topic, kind, key in (
            ("grasps", PoseArray, "grasps"),
            ("grasps/widths", Float32MultiArray, "widths"),
            ("grasps/scores", Float32MultiArray, "scores"),
            ("grasps/markers", MarkerArray, "markers"),
        ):
            self.node.create_subscription(kind, topic, lambda m, k=key: self.got[k].append(m), 10)


@pytest.fixture
def rig(context, checkpoint, tmp_path):
    planner = make_planner(context, checkpoint, tmp_path / "ctx.sqlite")
    probe = Probe(context)
    ex = SingleThreadedExecutor(context=context)
    ex.add_node(planner)
    ex.add_node(probe.node)
    yield planner, probe, ex
    ex.shutdown()
    probe.node.destroy_node()
    planner.destroy_node()


def make_planner(context, checkpoint, db, **params) -> PlannerNode:
    overrides = [
        Parameter("checkpoint", value=checkpoint),
        Parameter("context_db", value=str(db)),
        Parameter("num_grasps", value=6),
        Parameter("flow_steps", value=4),
        *(Parameter(k, value=v) for k, v in params.items()),
    ]
    return PlannerNode(context=context, parameter_overrides=overrides)


def send_cloud(probe: Probe, ex, msg: PointCloud2, expect_plan: bool = True) -> bool:
    """Publish until the planner answers (discovery takes a moment); True if a plan came."""
    before = len(probe.got["grasps"])
    for _ in range(40):
        probe.points.publish(msg)
        if spin_until(
            ex, lambda: len(probe.got["grasps"]) > before, timeout=0.5 if expect_plan else 0.1
        ):
            return True
        if not expect_plan:
            return False
    return False


def test_cloud_in_gives_grasps_widths_scores_markers(rig):
    planner, probe, ex = rig
    h = header(sec=5)
    assert send_cloud(probe, ex, xyz_to_cloud(box_cloud(), h))
    assert spin_until(
        ex, lambda: probe.got["markers"] and probe.got["scores"] and probe.got["widths"]
    )
    grasps, widths, scores = (
        probe.got["grasps"][-1],
        probe.got["widths"][-1],
        probe.got["scores"][-1],
    )
    assert grasps.header.frame_id == "world" and grasps.header.stamp.sec == 5
    assert len(grasps.poses) == len(widths.data) == len(scores.data) == 6
    assert list(scores.data) == sorted(scores.data, reverse=True)
    q = np.array(
        [
            [p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w]
            for p in grasps.poses
        ]
    )
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-5)
    pos = np.array([[p.position.x, p.position.y, p.position.z] for p in grasps.poses])
    # untrained test model: loosely near
    assert np.linalg.norm(pos - box_cloud().mean(0), axis=1).max() < 1.0
    markers = probe.got["markers"][-1].markers
    assert len(markers) == 7 and all(m.header.frame_id == "world" for m in markers[1:])


def test_the_last_plans_trace_is_latched_and_its_stages_are_in_the_diagnostics(rig):
    planner, probe, ex = rig
    assert send_cloud(probe, ex, xyz_to_cloud(box_cloud(), header(sec=7)))
    traces, diagnostics = [], []
    latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    # subscribed after the plan: transient local hands over the last one
    probe.node.create_subscription(
        String, "/icgrasp_planner/plan_trace", lambda m: traces.append(m), latched
    )
    probe.node.create_subscription(
        DiagnosticArray, "/diagnostics", lambda m: diagnostics.append(m), 10
    )
    assert spin_until(ex, lambda: traces and diagnostics, timeout=5.0)
    trace = json.loads(traces[-1].data)
    assert trace["frame_id"] == "world" and trace["stamp_ns"] == 7_000_000_000
    stages = trace["stages"]
    assert [s["name"] for s in stages][:4] == ["scene", "context", "encode", "transfer"]
    assert all(s["grasps_in"] == s["grasps_out"] + sum(s["dropped"].values()) for s in stages)
    assert stages[-1]["grasps_out"] == len(probe.got["grasps"][-1].poses)
    values = {kv.key: kv.value for kv in diagnostics[-1].status[0].values}
    assert values["stage.select"].startswith(f"{stages[-2]['grasps_in']}/")


def test_a_stages_notes_are_diagnostics_values():
    from icgrasp_ros.planning.trace import PlanTrace
    from icgrasp_ros.ros.plan_message import stage_values

    trace = PlanTrace()
    with trace.stage("transfer") as record:
        record.note("decision", "registration: fit holds (residual 2.5 mm, rival 3.00)")
        record.note("residual_mm", 2.5)
    values = {kv.key: kv.value for kv in stage_values(trace)}
    assert values["stage.transfer.decision"].startswith("registration: fit holds")
    assert values["stage.transfer.residual_mm"] == "2.5" and "stage.transfer" in values


def success_at(T: np.ndarray, sec: int, frame: str = "world") -> PoseStamped:
    return PoseStamped(header=header(frame, sec=sec), pose=matrix_to_pose(T))


def grasp_on_box() -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = [[1, 0, 0], [0, -1, 0], [0, 0, -1]]
    T[:3, 3] = [0, 0, 0.08 + 0.1034]
    return T


def test_success_grows_context_and_survives_restart(context, checkpoint, tmp_path):
    db = tmp_path / "ctx.sqlite"
    planner = make_planner(context, checkpoint, db)
    probe = Probe(context)
    ex = SingleThreadedExecutor(context=context)
    for n in (planner, probe.node):
        ex.add_node(n)
    assert send_cloud(probe, ex, xyz_to_cloud(box_cloud(), header(sec=7)))
    for _ in range(40):
        probe.success.publish(success_at(grasp_on_box(), sec=7))
        if spin_until(ex, lambda: planner.planner.store.count() >= 1, timeout=0.25):
            break
    assert planner.planner.store.count() >= 1
    count = planner.planner.store.count()
    ex.remove_node(planner)
    planner.destroy_node()
    again = make_planner(context, checkpoint, db)
    assert again.planner.store.count() == count
    (entry, *_) = again.planner.store.entries()
    # width estimated from the box (5 cm)
    assert entry.frame_id == "world" and 0.04 < entry.width <= 0.08
    ex.shutdown()
    probe.node.destroy_node()
    again.destroy_node()


def padded_big_endian_cloud(points: np.ndarray, h) -> PointCloud2:
    """x, y, z as big-endian float64 with padding in each point and at each row's end."""
    width = 20
    rows = len(points) // width
    pts = points[: rows * width]
    point_step, row_step = 32, 32 * width + 16
    buf = np.zeros((rows, row_step), np.uint8)
    for r in range(rows):
        rec = np.zeros(
            width,
            dtype=np.dtype(
                {
                    "names": list("xyz"),
                    "formats": [">f8"] * 3,
                    "offsets": [4, 12, 20],
                    "itemsize": point_step,
                }
            ),
        )
        for i, n in enumerate("xyz"):
            rec[n] = pts[r * width : (r + 1) * width, i]
        buf[r, : width * point_step] = np.frombuffer(rec.tobytes(), np.uint8)
    msg = PointCloud2(
        header=h,
        height=rows,
        width=width,
        is_bigendian=True,
        point_step=point_step,
        row_step=row_step,
        is_dense=True,
    )
    msg.fields = [
        PointField(name=n, offset=4 + 8 * i, datatype=PointField.FLOAT64, count=1)
        for i, n in enumerate("xyz")
    ]
    msg.data = buf.tobytes()
    return msg


def test_padded_big_endian_cloud_decodes_exactly():
    pts = box_cloud(200)
    np.testing.assert_allclose(cloud_to_xyz(padded_big_endian_cloud(pts, header())), pts, atol=0)


def bad_clouds():
    h = header(sec=20)
    no_xyz = xyz_to_cloud(box_cloud(), h)
    no_xyz.fields[0].name = "intensity"
    int_fields = xyz_to_cloud(box_cloud(), h)
    for f in int_fields.fields:
        f.datatype = PointField.INT32
    truncated = xyz_to_cloud(box_cloud(), h)
    truncated.data = bytes(truncated.data)[:100]
    return {
        "empty": xyz_to_cloud(np.zeros((0, 3)), h),
        "all_nan": xyz_to_cloud(np.full((50, 3), np.nan), h),
        "no_xyz": no_xyz,
        "int_fields": int_fields,
        "truncated": truncated,
    }


@pytest.mark.parametrize("name", list(bad_clouds()))
def test_bad_clouds_are_rejected_and_the_node_keeps_planning(rig, name):
    planner, probe, ex = rig
    rejected = planner.rejected
    assert not send_cloud(probe, ex, bad_clouds()[name], expect_plan=False)
    spin_until(ex, lambda: planner.rejected > rejected, timeout=5)
    assert planner.rejected > rejected
    assert send_cloud(probe, ex, xyz_to_cloud(box_cloud(), header(sec=21)))


def test_unusual_but_valid_clouds_are_planned(rig):
    planner, probe, ex = rig
    assert send_cloud(probe, ex, padded_big_endian_cloud(box_cloud(), header(sec=30)))
    planner.set_parameters([Parameter("max_points", value=5000)])
    big = np.vstack([box_cloud(1_000_000, seed=1)])
    assert send_cloud(probe, ex, xyz_to_cloud(big, header(sec=31)))
    (kept,) = planner.planner.clouds[31 * 10**9][1]
    assert len(kept) <= 2048


@pytest.mark.parametrize(
    "case", ["zero_quaternion", "far_pose", "unknown_stamp", "wrong_frame", "nan_pose"]
)
def test_bad_outcomes_are_rejected_without_touching_the_buffer(rig, case):
    planner, probe, ex = rig
    assert send_cloud(probe, ex, xyz_to_cloud(box_cloud(), header(sec=40)))
    before, rejected = planner.planner.store.count(), planner.rejected
    T = grasp_on_box()
    msg = success_at(T, sec=40)
    if case == "zero_quaternion":
        msg.pose.orientation.x = msg.pose.orientation.y = msg.pose.orientation.z = (
            msg.pose.orientation.w
        ) = 0.0
    elif case == "far_pose":
        msg.pose.position.x = 3.0
    elif case == "unknown_stamp":
        msg.header.stamp.sec = 12345
    elif case == "wrong_frame":
        msg.header.frame_id = "camera"
    else:
        msg.pose.position.y = float("nan")
    for _ in range(40):
        probe.success.publish(msg)
        if spin_until(ex, lambda: planner.rejected > rejected, timeout=0.25):
            break
    assert planner.rejected > rejected and planner.planner.store.count() == before
    assert send_cloud(probe, ex, xyz_to_cloud(box_cloud(), header(sec=41)))


def test_non_unit_quaternion_is_normalised_and_stored(rig):
    planner, probe, ex = rig
    assert send_cloud(probe, ex, xyz_to_cloud(box_cloud(), header(sec=50)))
    msg = success_at(grasp_on_box(), sec=0)  # zero stamp: the latest cloud
    o = msg.pose.orientation
    o.x, o.y, o.z, o.w = 2 * o.x, 2 * o.y, 2 * o.z, 2 * o.w
    for _ in range(40):
        probe.success.publish(msg)
        if spin_until(ex, lambda: planner.planner.store.count() >= 1, timeout=0.25):
            break
    (entry,) = planner.planner.store.entries()
    np.testing.assert_allclose(entry.pose[:3, :3], grasp_on_box()[:3, :3], atol=1e-6)


def test_parameters_out_of_range_are_refused(rig):
    planner, _, _ = rig
    for name, value in (
        ("num_grasps", 0),
        ("flow_steps", 1000),
        ("context_size", 65),
        ("checkpoint", "/nope.pt"),
        ("support_plane", [0.0, 1.0]),
        ("plane_topup", 17),
        ("explore_factor", 0),
    ):
        (res,) = planner.set_parameters([Parameter(name, value=value)])
        assert not res.successful and res.reason, name
    (res,) = planner.set_parameters([Parameter("num_grasps", value=3)])
    assert res.successful
    for topup in (0, 3):  # reaches the planner
        assert planner.set_parameters([Parameter("plane_topup", value=topup)])[0].successful
        assert planner.planner.topup == topup
    assert planner.set_parameters([Parameter("explore_factor", value=2)])[0].successful
    assert planner.planner.explore_factor == 2


def test_services_plan_on_request_and_clear_context(rig):
    planner, probe, ex = rig
    planner.set_parameters([Parameter("plan_on_cloud", value=False)])
    assert not send_cloud(probe, ex, xyz_to_cloud(box_cloud(), header(sec=60)), expect_plan=False)
    spin_until(ex, lambda: planner.latest_cloud is not None, timeout=5)
    client = probe.node.create_client(Trigger, "/icgrasp_planner/plan")
    assert client.wait_for_service(timeout_sec=10)
    before = len(probe.got["grasps"])
    fut = client.call_async(Trigger.Request())
    assert spin_until(ex, fut.done) and fut.result().success
    assert spin_until(ex, lambda: len(probe.got["grasps"]) > before)
    planner.planner.outcome(0, "world", grasp_on_box(), 0.05, True)
    clear = probe.node.create_client(Trigger, "/icgrasp_planner/clear_context")
    assert clear.wait_for_service(timeout_sec=10)
    fut = clear.call_async(Trigger.Request())
    assert spin_until(ex, fut.done) and fut.result().success and planner.planner.store.count() == 0


def test_sim_executes_grasps_and_outcomes_reach_the_buffer(context, checkpoint, tmp_path):
    planner = make_planner(context, checkpoint, tmp_path / "loop.sqlite", num_grasps=4)
    sim = SimNode(
        context=context,
        parameter_overrides=[
            Parameter("object", value="proc/box_000"),
            Parameter("execute_top_k", value=4),
        ],
    )
    ex = SingleThreadedExecutor(context=context)
    for n in (planner, sim):
        ex.add_node(n)
    for _ in range(40):
        sim.publish_cloud()
        if spin_until(ex, lambda: len(sim.episode.executed) >= 4, timeout=0.5):
            break
    assert len(sim.episode.executed) >= 4
    successes = sum(r.success for r in sim.episode.executed)
    failures = len(sim.episode.executed) - successes
    assert spin_until(
        ex,
        lambda: (
            planner.planner.store.count() + planner.planner.store.count(False) + planner.rejected
            >= len(sim.episode.executed)
        ),
        timeout=10,
    )
    assert (
        planner.planner.store.count() <= successes
        and planner.planner.store.count(False) <= failures
    )
    ex.shutdown()
    sim.destroy_node()
    planner.destroy_node()


def test_sim_drops_grasps_planned_for_a_cloud_of_an_earlier_episode(context):
    """A slow plan that lands after a reset was made for a pose that is gone: not executed."""
    sim = SimNode(context=context, parameter_overrides=[Parameter("object", value="proc/box_000")])
    user = rclpy.create_node("late_plans", context=context)
    pub_grasps = user.create_publisher(PoseArray, "grasps", 10)
    pub_widths = user.create_publisher(Float32MultiArray, "grasps/widths", 10)
    ex = SingleThreadedExecutor(context=context)
    for n in (sim, user):
        ex.add_node(n)

    def send(stamp_ns: int) -> None:
        h = header(FRAME, *divmod(stamp_ns, 1_000_000_000))
        pub_grasps.publish(PoseArray(header=h, poses=[matrix_to_pose(np.eye(4))]))
        pub_widths.publish(Float32MultiArray(data=[0.05]))

    try:
        matched = lambda: (
            pub_grasps.get_subscription_count() and pub_widths.get_subscription_count()
        )
        assert spin_until(ex, matched, timeout=10)  # discovery takes a moment
        (old,) = sim.episode.cloud_stamps
        sim.reset()
        (new,) = sim.episode.cloud_stamps
        send(old)
        assert spin_until(ex, lambda: sim.stale_batches == 1, timeout=5)
        assert sim.batches == 0 and not sim.episode.executed
        send(new)
        assert spin_until(ex, lambda: sim.batches == 1, timeout=5)
        assert len(sim.episode.executed) == 1 and sim.stale_batches == 1
        sim.set_parameters([Parameter("match_cloud_stamp", value=False)])
        send(old)
        assert spin_until(ex, lambda: sim.batches == 2, timeout=5)
    finally:
        ex.shutdown()
        user.destroy_node()
        sim.destroy_node()
