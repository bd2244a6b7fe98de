"""Fault tolerance of the planner node: malformed clouds, an outcome flood, a context database
that cannot be created, a disk that fills up while running, two planners on one database."""

from __future__ import annotations

import logging
import re
import sqlite3
import threading
import time
import tracemalloc

import numpy as np
import pytest
import rclpy
from geometry_msgs.msg import PoseStamped
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import qos_profile_sensor_data
from ros_helpers import box_cloud, header, spin_until
from sensor_msgs.msg import PointCloud2, PointField

from icgrasp_ros.planning.context_store import ContextEntry, ContextStore
from icgrasp_ros.ros.conversions import cloud_to_xyz, matrix_to_pose, xyz_to_cloud
from icgrasp_ros.ros.planner_node import PlannerNode

U32 = 2**32 - 1
FIELD_SIZES = {1: 1, 2: 1, 3: 2, 4: 2, 5: 4, 6: 4, 7: 4, 8: 8}  # PointField datatypes
MAX_DATA = 1 << 16  # bytes of data a fuzzed cloud carries at most (its header may claim more)
STORE_LOG = "icgrasp_ros.planning.context_store"


class Nodes:
    """The nodes and executors a test made: whatever it has not destroyed is destroyed after it,
    passed or failed, before the module's context shuts down."""

    def __init__(self, context, checkpoint):
        self.context, self.checkpoint = context, checkpoint
        self.alive: list = []
        self.executors: list[SingleThreadedExecutor] = []

    def planner(self, db, namespace: str = "", **params) -> PlannerNode:
        return self.add(make_planner(self.context, self.checkpoint, db, namespace, **params))

    def add(self, node):
        self.alive.append(node)
        return node

    def executor(self, *nodes) -> SingleThreadedExecutor:
        ex = SingleThreadedExecutor(context=self.context)
        for node in nodes:
            ex.add_node(node)
        self.executors.append(ex)
        return ex

    def destroy(self, *nodes) -> None:
        for ex in self.executors:
            ex.shutdown()
        self.executors = []
        for node in nodes:
            self.alive.remove(node)
            node.destroy_node()


@pytest.fixture
def nodes(context, checkpoint):
    made = Nodes(context, checkpoint)
    yield made
    made.destroy(*reversed(made.alive))


def make_planner(context, checkpoint, db, namespace: str = "", **params) -> PlannerNode:
    overrides = [
        Parameter("checkpoint", value=checkpoint),
        Parameter("context_db", value=str(db)),
        Parameter("num_grasps", value=4),
        Parameter("flow_steps", value=2),
        *(Parameter(k, value=v) for k, v in params.items()),
    ]
    where = {"namespace": namespace} if namespace else {}
    return PlannerNode(context=context, parameter_overrides=overrides, **where)


def grasp_on_box() -> np.ndarray:
    """A top grasp on ``box_cloud``'s box (as in test_ros_nodes)."""
    T = np.eye(4)
    T[:3, :3] = [[1, 0, 0], [0, -1, 0], [0, 0, -1]]
    T[:3, 3] = [0, 0, 0.08 + 0.1034]
    return T


def success_msg(sec: int = 0) -> PoseStamped:
    """A success on the box; stamp 0: on the latest cloud."""
    return PoseStamped(header=header(sec=sec), pose=matrix_to_pose(grasp_on_box()))


def subscription(node, topic: str):
    """The node's subscription on ``topic``: its callback is what the executor calls."""
    (sub,) = [s for s in node.subscriptions if s.topic_name.rsplit("/", 1)[-1] == topic]
    return sub


def deliver_success(node: PlannerNode, msg: PoseStamped) -> None:
    subscription(node, "grasp_success").callback(msg)


def stored_ids(text: str) -> list[int]:
    return [int(n) for n in re.findall(r"success stored \(entry (\d+)\)", text)]


# -- 1. malformed clouds --------------------------------------------------------------------
def random_cloud(rng: np.random.Generator) -> PointCloud2:
    """A PointCloud2 that is valid, odd or broken in any of its header fields or its data."""
    names = list("xyz") if rng.random() < 0.75 else []
    extras = ["intensity", "rgb", "ring", "", "x", "y", "z", "t", "normal_x"]  # x, y, z twice
    names += [extras[i] for i in rng.integers(0, len(extras), rng.integers(0, 4))]
    rng.shuffle(names)
    fields, end = [], 0
    for name in names:
        if name in ("x", "y", "z") and rng.random() < 0.9:
            datatype = int(rng.choice([PointField.FLOAT32] * 3 + [PointField.FLOAT64]))
        else:  # every PointField type, and some that are none
            datatype = int(rng.choice([*range(0, 11), 255]))
        r = rng.random()
        if r < 0.6:  # packed after the previous field
            offset = end
        elif r < 0.9:  # anywhere: overlapping, or beyond point_step
            offset = int(rng.integers(0, 64))
        else:
            offset = int(rng.choice([U32, 2**31, U32 - 3]))
        count = int(rng.choice([1, 1, 1, 0, 3, U32]))
        fields.append(PointField(name=name, offset=offset, datatype=datatype, count=count))
        end = max(end, min(offset + FIELD_SIZES.get(datatype, 4), 4096))
    r = rng.random()
    if r < 0.5:
        point_step = end
    elif r < 0.7:  # padded points
        point_step = end + int(rng.integers(0, 16))
    else:  # zero, too small, huge
        point_step = int(rng.choice([0, 1, max(end - 1, 0), 4, 2**31, U32, rng.integers(0, 128)]))
    r = rng.random()
    if r < 0.5:
        height, width = 1, int(rng.integers(0, 300))
    elif r < 0.75:
        height, width = int(rng.integers(0, 20)), int(rng.integers(0, 40))
    else:  # zero or large: the data is short then
        height = int(rng.choice([0, 1, 2, 2**16, U32]))
        width = int(rng.choice([0, 1, 7, 2**16, 2**31, U32]))
    tight = (width * point_step) % 2**32
    r = rng.random()
    if r < 0.5:
        row_step = tight
    elif r < 0.7:  # padded rows
        row_step = (tight + int(rng.integers(0, 32))) % 2**32
    else:
        row_step = int(rng.choice([0, 1, max(tight - 1, 0), U32, 2**31, rng.integers(0, 4096)]))
    need = (height - 1) * row_step + width * point_step if height and width else 0
    r = rng.random()
    if r < 0.55 and need <= MAX_DATA:  # what the header says (or with the last row's padding)
        padded = height * row_step
        size = padded if rng.random() < 0.3 and padded <= MAX_DATA else need
    elif r < 0.7:  # truncated
        size = int(rng.integers(0, max(min(need, MAX_DATA), 1)))
    elif r < 0.85:  # oversized
        size = min(need, MAX_DATA) + int(rng.integers(1, 4096))
    else:
        size = int(rng.choice([0, 1, 11, 12, 13, 4095]))
    if rng.random() < 0.4:  # noise
        data = rng.integers(0, 256, size, dtype=np.uint8).tobytes()
    else:  # box coordinates, some of them NaN, inf or huge, maybe byte-swapped
        values = box_cloud(max(size // 4, 1), seed=int(rng.integers(2**30))).reshape(-1)
        values = values.astype(np.float32)
        odd = rng.random(len(values)) < rng.choice([0.0, 0.05, 0.5, 1.0])
        specials = np.array([np.nan, np.inf, -np.inf, 1e30, -0.0], np.float32)
        values[odd] = rng.choice(specials, odd.sum())
        if rng.random() < 0.5:
            values = values.byteswap()
        data = values.tobytes()[:size].ljust(size, b"\0")
    msg = PointCloud2(
        header=header(sec=int(rng.integers(1, 1000))),
        height=height,
        width=width,
        is_bigendian=bool(rng.random() < 0.3),
        point_step=point_step,
        row_step=row_step,
        is_dense=bool(rng.random() < 0.5),
    )
    msg.fields = fields
    msg.data = data
    return msg


def test_fuzzed_clouds_are_rejected_or_planned_and_never_crash(nodes, tmp_path, capfd):
    node = nodes.planner(tmp_path / "fuzz.sqlite")
    rng = np.random.default_rng(20240611)
    capfd.readouterr()
    escaped, unreadable, unaccounted, greedy = [], 0, [], []
    for i in range(1000):
        msg = random_cloud(rng)
        tracemalloc.start()  # numpy reports its buffers to tracemalloc
        try:
            cloud_to_xyz(msg)
            readable = True
        except ValueError:
            readable = False
        except Exception as err:  # the decoder must say ValueError, with its reason
            escaped.append((i, "cloud_to_xyz", repr(err)))
            readable = False
        finally:
            peak = tracemalloc.get_traced_memory()[1]
            tracemalloc.stop()
        if peak > 16 * len(msg.data) + (1 << 20):  # what the header claims is not allocated
            greedy.append((i, peak, len(msg.data)))
        unreadable += not readable
        plans, rejected = node.plans, node.rejected
        try:
            node._on_cloud(msg)  # what the executor calls for a message on /points
        except Exception as err:
            escaped.append((i, "_on_cloud", repr(err)))
            continue
        # each cloud is either planned or rejected, once; an unreadable one is rejected
        if (node.plans - plans, node.rejected - rejected) not in ((1, 0), (0, 1)) or (
            not readable and node.rejected == rejected
        ):
            unaccounted.append(i)
    log = capfd.readouterr()
    print(f"\nfuzz: {node.plans} planned, {node.rejected} rejected ({unreadable} unreadable)")
    assert not escaped, escaped[:10]
    assert not greedy, greedy[:10]
    assert not unaccounted, unaccounted[:10]
    assert "Traceback" not in log.err + log.out
    assert unreadable > 300 and node.rejected >= unreadable
    plans = node.plans
    node._on_cloud(xyz_to_cloud(box_cloud(), header(sec=2000)))
    assert node.plans == plans + 1


@pytest.mark.parametrize(
    "height, width, point_step, row_step, size",
    [
        (1, 1, 12, U32, 12),  # one point, a 4 GB row
        (2, 1, 12, 2**31, 12),  # two rows 2 GB apart, 12 bytes
        (U32, U32, 12, 12 * 100, 1200),  # 1.8e19 points declared
        (1, 2**30, 12, 12 * 2**30 % 2**32, 12),  # row_step wrapped around
    ],
)
def test_absurd_declared_sizes_allocate_nothing_large(height, width, point_step, row_step, size):
    msg = PointCloud2(
        header=header(), height=height, width=width, point_step=point_step, row_step=row_step
    )
    msg.fields = [
        PointField(name=n, offset=4 * i, datatype=PointField.FLOAT32, count=1)
        for i, n in enumerate("xyz")
    ]
    msg.data = box_cloud(size // 12 or 1).astype(np.float32).tobytes()[:size]
    tracemalloc.start()  # numpy reports its buffers to tracemalloc
    try:
        try:
            points = cloud_to_xyz(msg)
        except ValueError:
            points = None
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 1 << 20, f"decoding {size} bytes allocated {peak} bytes"
    assert points is None or len(points) <= size // point_step


# -- 2. outcome flood ------------------------------------------------------------------------
def test_outcome_flood_loses_no_acknowledged_entry(context, nodes, tmp_path, capfd):
    db = tmp_path / "flood.sqlite"
    node = nodes.planner(db, context_pool=4096)
    probe = nodes.add(rclpy.create_node("flood_probe", context=context))
    points = probe.create_publisher(PointCloud2, "points", qos_profile_sensor_data)
    flooder = nodes.add(rclpy.create_node("flooder", context=context))
    success = flooder.create_publisher(PoseStamped, "grasp_success", 10)
    ex = nodes.executor(node, probe)
    capfd.readouterr()
    stamp = [100]

    def plan_once(timeout: float = 2.0) -> tuple[float, float] | None:
        """Publish a cloud, spin until it is planned: (plan ms, publish-to-plan ms)."""
        stamp[0] += 1
        before, start = node.plans, time.monotonic()
        points.publish(xyz_to_cloud(box_cloud(), header(sec=stamp[0])))
        if not spin_until(ex, lambda: node.plans > before, timeout=timeout):
            return None
        return node.last_latency_ms, 1000 * (time.monotonic() - start)

    def planning(seconds: float, until=lambda: False) -> list[tuple[float, float]]:
        """Plan at about 5 Hz for ``seconds`` or until ``until()``."""
        latencies, end = [], time.monotonic() + seconds
        while time.monotonic() < end and not until():
            tick = time.monotonic()
            if (lat := plan_once()) is not None:
                latencies.append(lat)
            spin_until(ex, lambda: time.monotonic() - tick >= 0.2, timeout=0.25)
        return latencies

    assert spin_until(ex, lambda: plan_once(0.5) is not None, timeout=20)  # discovery
    quiet = planning(1.5)
    assert spin_until(ex, lambda: success.get_subscription_count() >= 1, timeout=10)
    sent, flood_s = [0], [0.0]

    def flood(count: int = 2000, rate_hz: float = 1000.0, limit_s: float = 10.0) -> None:
        msg, start = success_msg(sec=0), time.monotonic()
        while sent[0] < count and time.monotonic() - start < limit_s:
            success.publish(msg)
            sent[0] += 1
            time.sleep(max(0.0, start + sent[0] / rate_hz - time.monotonic()))  # pacing
        flood_s[0] = time.monotonic() - start

    thread = threading.Thread(target=flood, daemon=True)
    thread.start()
    during = planning(15.0, until=lambda: not thread.is_alive())
    thread.join(timeout=15)
    assert not thread.is_alive()
    # the last outcomes still queued are handled: wait until no more come
    seen = [node.outcomes, time.monotonic()]

    def settled() -> bool:
        if node.outcomes != seen[0]:
            seen[:] = [node.outcomes, time.monotonic()]
        return time.monotonic() - seen[1] > 0.5

    spin_until(ex, settled, timeout=10)
    after = planning(1.5)
    acknowledged = stored_ids(capfd.readouterr().err)
    count = node.planner.store.count()
    nodes.destroy(flooder, probe, node)  # the store closes its file
    with sqlite3.connect(db) as conn:
        on_disk = {i for (i,) in conn.execute("SELECT id FROM entries WHERE success = 1")}
    conn.close()

    def summary(name, lat):
        plan = np.median([a for a, _ in lat]) if lat else float("nan")
        total = np.median([b for _, b in lat]) if lat else float("nan")
        return f"{name}: {len(lat)} plans, median {plan:.1f} ms, publish-to-plan {total:.1f} ms"

    print(
        f"\nflood: {sent[0]} successes sent in {flood_s[0]:.2f} s, {node.outcomes} handled, "
        f"{len(acknowledged)} acknowledged, {node.rejected} rejected inputs, "
        f"{len(on_disk)} rows on disk"
    )
    for name, lat in (("quiet before", quiet), ("during flood", during), ("quiet after", after)):
        print(summary(name, lat))
    assert sent[0] >= 200 and len(acknowledged) >= 20 and during  # a flood did happen
    assert len(set(acknowledged)) == len(acknowledged) == count
    assert node.outcomes - node.rejected == count
    assert set(acknowledged) <= on_disk and len(on_disk) == count


# -- 3. a context database that cannot be created ------------------------------------------------
def test_uncreatable_context_db_keeps_context_in_memory(nodes, tmp_path, capfd):
    (tmp_path / "afile").write_text("a regular file, not a directory")
    db = tmp_path / "afile" / "ctx.sqlite"  # cannot be created, even by root
    capfd.readouterr()
    node = nodes.planner(db)
    log = capfd.readouterr().err
    errors = [line for line in log.splitlines() if "[ERROR]" in line]
    assert any(str(db) in line for line in errors), log
    assert node.planner.store.path is None
    node._on_cloud(xyz_to_cloud(box_cloud(), header(sec=3)))
    deliver_success(node, success_msg(sec=3))
    assert node.plans == 1 and node.planner.store.count() == 1
    assert stored_ids(capfd.readouterr().err) == [node.planner.store.entries()[0].id]
    assert not db.exists()


# -- 4. a disk that fills up while running ---------------------------------------------------
def fill_disk(store: ContextStore) -> None:
    """Cap the store's file at the pages it has now: the next entry finds the disk full."""
    pages = store.conn.execute("PRAGMA page_count").fetchone()[0]
    store.conn.execute(f"PRAGMA max_page_count = {pages}")


def entry(i: int, points: int = 5) -> ContextEntry:
    pose = np.eye(4)
    pose[0, 3] = i
    return ContextEntry(np.full((points, 3), i, np.float32), pose, 0.04, "world")


def test_full_disk_moves_the_store_into_memory_losing_nothing(tmp_path, caplog):
    path = tmp_path / "full.sqlite"
    store = ContextStore(path, capacity=64)
    ids = [store.add(entry(i)) for i in range(3)]
    fill_disk(store)
    with pytest.raises(sqlite3.OperationalError, match="full"):  # the real error, on this file
        with store.conn:
            store.conn.execute("INSERT INTO meta VALUES ('big', ?)", ("x" * 100_000,))
    with caplog.at_level(logging.ERROR, logger=STORE_LOG):
        ids.append(store.add(entry(3, points=2048)))  # 24 kB: needs pages
        ids += [store.add(entry(i, points=2048)) for i in range(4, 8)]
        store.set_capacity(64)
        errors = [r for r in caplog.records if r.name == STORE_LOG]
    assert len(errors) == 1 and str(path) in errors[0].getMessage()
    assert "full" in errors[0].getMessage()
    assert store.path is None
    assert [e.id for e in store.entries()] == ids == sorted(set(ids))
    assert [e.pose[0, 3] for e in store.entries()] == list(range(8))
    assert len(store.entries()[3].cloud) == 2048
    store.close()
    assert ContextStore(path).count() == 3  # the file keeps what it had


def test_full_disk_while_running_the_node_stores_on(nodes, tmp_path, capfd, caplog):
    db = tmp_path / "ctx.sqlite"
    node = nodes.planner(db)
    node._on_cloud(xyz_to_cloud(box_cloud(), header(sec=4)))
    for _ in range(2):
        deliver_success(node, success_msg(sec=4))
    before = [e.id for e in node.planner.store.entries()]
    assert len(before) == 2
    fill_disk(node.planner.store)
    capfd.readouterr()
    with caplog.at_level(logging.ERROR, logger=STORE_LOG):
        deliver_success(node, success_msg(sec=4))
        node._on_cloud(xyz_to_cloud(box_cloud(seed=1), header(sec=5)))
        deliver_success(node, success_msg(sec=0))
    log = capfd.readouterr()
    assert "Traceback" not in log.err + log.out
    assert len([r for r in caplog.records if r.name == STORE_LOG]) == 1
    store = node.planner.store
    assert store.path is None and store.count() == 4
    assert [e.id for e in store.entries()][:2] == before
    assert stored_ids(log.err) == [e.id for e in store.entries()][2:]
    assert node.plans == 2


# -- 5. two planners on one database -----------------------------------------------------------
def test_two_planners_share_one_database(nodes, tmp_path, capfd):
    db = tmp_path / "shared.sqlite"
    a = nodes.planner(db, namespace="/a")
    b = nodes.planner(db, namespace="/b")
    assert a.planner.store.path == b.planner.store.path == db
    capfd.readouterr()
    stamp, stored = 10, {a: [], b: []}
    for _ in range(3):
        for node, other in ((a, b), (b, a)):
            stamp += 1
            node._on_cloud(xyz_to_cloud(box_cloud(seed=stamp), header(sec=stamp)))
            # the plan was steered by every success stored so far, the other's included
            assert node.last_context_size == min(len(stored[a]) + len(stored[b]), 16)
            deliver_success(node, success_msg(sec=stamp))
            stored[node] += stored_ids(capfd.readouterr().err)
            total = len(stored[a]) + len(stored[b])
            assert other.planner.store.count() == node.planner.store.count() == total
            assert {e.id for e in other.planner.store.entries()} == set(stored[a] + stored[b])
    assert len(stored[a]) == len(stored[b]) == 3 and not set(stored[a]) & set(stored[b])
    assert a.plans == b.plans == 3 and a.rejected == b.rejected == 0
    nodes.destroy(a, b)
    assert ContextStore(db).count() == 6
