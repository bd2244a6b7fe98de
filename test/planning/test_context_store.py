"""The persistent context buffer: rolling, durable, recovers from corruption."""

import multiprocessing as mp
import os
import signal
import time

import numpy as np
import pytest

from icgrasp_ros.planning.context_store import ContextEntry, ContextStore


def entry(i: float, success: bool = True) -> ContextEntry:
    pose = np.eye(4)
    pose[0, 3] = i
    return ContextEntry(np.full((5, 3), i, np.float32), pose, 0.04, "world", success)


def test_rolling_buffer_keeps_newest_successes(tmp_path):
    store = ContextStore(tmp_path / "c.sqlite", capacity=3)
    for i in range(5):
        store.add(entry(i))
    store.add(entry(99, success=False))
    assert [e.pose[0, 3] for e in store.entries()] == [2, 3, 4]
    assert store.count(success=False) == 1
    store.set_capacity(2)
    assert [e.pose[0, 3] for e in store.entries()] == [3, 4]
    assert store.clear() == 3 and store.count() == 0 and store.count(success=False) == 0


def test_failures_roll_too(tmp_path):
    store = ContextStore(tmp_path / "c.sqlite", capacity=2)
    for i in range(4):
        store.add(entry(i, success=False))
    store.add(entry(9))
    assert [e.pose[0, 3] for e in store.entries(success=False)] == [2, 3] and store.count() == 1


def test_entries_survive_reopening(tmp_path):
    path = tmp_path / "c.sqlite"
    store = ContextStore(path, capacity=8)
    store.add(entry(1))
    store.close()
    again = ContextStore(path, capacity=8)
    (e,) = again.entries()
    np.testing.assert_array_equal(e.cloud, np.full((5, 3), 1, np.float32))
    assert e.width == 0.04 and e.frame_id == "world"


def test_invalid_entries_are_refused_and_nothing_is_lost(tmp_path):
    store = ContextStore(tmp_path / "c.sqlite")
    store.add(entry(1))
    bad = entry(2)
    bad.pose[0, 0] = np.nan
    with pytest.raises(ValueError):
        store.add(bad)
    with pytest.raises(ValueError):
        store.add(ContextEntry(np.zeros((0, 3)), np.eye(4), 0.04))
    assert store.count() == 1


def test_corrupted_database_is_moved_aside(tmp_path, caplog):
    path = tmp_path / "c.sqlite"
    path.write_bytes(b"this is not a database" * 100)
    store = ContextStore(path)
    assert store.count() == 0
    store.add(entry(1))
    aside = list(tmp_path.glob("c.sqlite.corrupt-*"))
    assert len(aside) == 1 and aside[0].read_bytes().startswith(b"this is not")
    assert "moved to" in caplog.text


def _writer(path: str, ready, acked) -> None:
    store = ContextStore(path, capacity=10_000)
    ready.set()
    for i in range(100_000):
        store.add(entry(i))
        acked.value = i + 1


def test_kill_9_loses_no_acknowledged_entry(tmp_path):
    path = str(tmp_path / "c.sqlite")
    ctx = mp.get_context("spawn")
    ready, acked = ctx.Event(), ctx.Value("i", 0)
    proc = ctx.Process(target=_writer, args=(path, ready, acked))
    proc.start()
    assert ready.wait(30)
    deadline = time.time() + 30
    while acked.value < 50 and time.time() < deadline:
        time.sleep(0.01)
    os.kill(proc.pid, signal.SIGKILL)
    proc.join(10)
    acknowledged = acked.value
    assert acknowledged >= 50
    stored = ContextStore(path, capacity=10_000).count()
    # every acknowledged add is on disk (one more may be in flight)
    assert stored >= acknowledged
