"""The persistent context buffer: grasps that worked (and those that failed), in SQLite.

Each entry is what the context encoder needs (paper §II): the scene cloud the grasp was
planned on, the grasp pose in that cloud's frame and its width. Successes and failures each
form a rolling buffer of ``capacity`` entries (oldest out first): the successes are the
candidates for the context, the failures inform its selection (``context_selection``). Every
``add`` is committed before it returns (synchronous=FULL), so an acknowledged entry survives a
crash or kill -9. A database that cannot be read is moved aside (``<name>.corrupt-<time>``)
with a warning and a fresh one is started. A database that cannot be written any more (a full
disk, an I/O error) is copied into memory, with one error logged, and the store goes on there
(``path`` becomes None): nothing stored before is lost and the write that failed is retried.
"""

from __future__ import annotations

import logging
import sqlite3
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

SCHEMA_VERSION = 1
log = logging.getLogger(__name__)


@dataclass
class ContextEntry:
    cloud: np.ndarray  # (N, 3) float32, the scene the grasp was planned on
    pose: np.ndarray  # 4x4 gripper-base pose in the cloud's frame
    width: float  # m
    frame_id: str = ""
    success: bool = True
    id: int | None = None
    created: float = 0.0


def default_db_path() -> Path:
    """A file under the user's state directory (XDG_STATE_HOME or ~/.local/state)."""
    import os

    base = Path(os.environ.get("XDG_STATE_HOME", Path.home() / ".local" / "state"))
    return base / "icgrasp_ros" / "context.sqlite"


class ContextStore:
    """Rolling buffer of successes plus a log of failures; ``path=None`` keeps it in memory."""

    def __init__(self, path: str | Path | None, capacity: int = 16):
        self.path = Path(path) if path else None
        self.capacity = capacity
        self.conn = self._open()

    # -- opening and recovery ---------------------------------------------------------
    def _open(self) -> sqlite3.Connection:
        if self.path is None:
            return self._init(sqlite3.connect(":memory:"))
        self.path.parent.mkdir(parents=True, exist_ok=True)
        try:
            conn = self._init(sqlite3.connect(self.path))
            if conn.execute("PRAGMA quick_check").fetchone()[0] != "ok":
                raise sqlite3.DatabaseError("integrity check failed")
            return conn
        except sqlite3.DatabaseError as err:
            aside = self.path.with_name(f"{self.path.name}.corrupt-{int(time.time())}")
            for suffix in ("", "-wal", "-shm"):  # the write-ahead log belongs to the broken file
                part = Path(f"{self.path}{suffix}")
                if part.exists():
                    part.replace(Path(f"{aside}{suffix}"))
            log.warning(
                "context database %s unreadable (%s): moved to %s, starting a fresh one",
                self.path,
                err,
                aside,
            )
            return self._init(sqlite3.connect(self.path))

    @staticmethod
    def _init(conn: sqlite3.Connection) -> sqlite3.Connection:
        conn.execute("PRAGMA journal_mode=WAL")
        conn.execute("PRAGMA synchronous=FULL")
        conn.execute(
            """CREATE TABLE IF NOT EXISTS entries (
            id INTEGER PRIMARY KEY AUTOINCREMENT, created REAL NOT NULL, success INTEGER NOT NULL,
            frame_id TEXT NOT NULL, pose BLOB NOT NULL, width REAL NOT NULL, """
            "cloud BLOB NOT NULL)"
        )
        conn.execute("CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT)")
        conn.execute("INSERT OR IGNORE INTO meta VALUES ('schema', ?)", (str(SCHEMA_VERSION),))
        conn.commit()
        return conn

    # -- writing ----------------------------------------------------------------------
    def add(self, entry: ContextEntry) -> int:
        """Store one entry durably; beyond ``capacity`` of its kind the oldest of that kind
        goes."""
        pose = np.asarray(entry.pose, np.float64)
        cloud = np.ascontiguousarray(entry.cloud, np.float32)
        if pose.shape != (4, 4) or not np.all(np.isfinite(pose)):
            raise ValueError("context pose must be a finite 4x4 matrix")
        if cloud.ndim != 2 or cloud.shape[1] != 3 or not len(cloud):
            raise ValueError("context cloud must be a non-empty (N, 3) array")
        row = (
            time.time(),
            int(entry.success),
            entry.frame_id,
            pose.tobytes(),
            float(entry.width),
            cloud.tobytes(),
        )

        def insert() -> int:
            cur = self.conn.execute(
                "INSERT INTO entries (created, success, frame_id, pose, width, cloud) "
                "VALUES (?, ?, ?, ?, ?, ?)",
                row,
            )
            self._trim()
            return int(cur.lastrowid)

        return self._write(insert)

    def _write(self, change):
        """``change()`` in one committed transaction; where the file fails to take it
        (sqlite3.OperationalError: disk full, I/O error, locked too long) the store moves into
        memory (``_to_memory``) and the change is made there."""
        try:
            with self.conn:
                return change()
        except sqlite3.OperationalError as err:
            if self.path is None:
                raise
            self._to_memory(err)
            with self.conn:
                return change()

    def _to_memory(self, err: sqlite3.OperationalError) -> None:
        """Copy everything the file holds into an in-memory database and go on there."""
        log.error(
            "context database %s cannot be written (%s): keeping the context in memory from now "
            "on (its %d entries copied; new ones are lost when the node stops)",
            self.path,
            err,
            self._count_all(),
        )
        if self.conn.in_transaction:
            self.conn.rollback()
        memory = sqlite3.connect(":memory:")
        self.conn.backup(memory)
        self.conn.close()
        self.conn, self.path = memory, None

    def _count_all(self) -> int:
        try:
            return self.conn.execute("SELECT COUNT(*) FROM entries").fetchone()[0]
        except sqlite3.Error:
            return -1

    def _trim(self) -> None:
        for kind in (0, 1):
            self.conn.execute(
                """DELETE FROM entries WHERE success = ? AND id NOT IN
                (SELECT id FROM entries WHERE success = ? ORDER BY id DESC LIMIT ?)""",
                (kind, kind, self.capacity),
            )

    def set_capacity(self, capacity: int) -> None:
        self.capacity = capacity
        self._write(self._trim)

    def clear(self) -> int:
        """Forget every entry, successes and failures (e.g. for a new object). Returns how many."""
        return self._write(lambda: self.conn.execute("DELETE FROM entries").rowcount)

    # -- reading ----------------------------------------------------------------------
    def entries(self, success: bool = True) -> list[ContextEntry]:
        rows = self.conn.execute(
            "SELECT id, created, success, frame_id, pose, width, cloud FROM entries "
            "WHERE success = ? ORDER BY id",
            (int(success),),
        ).fetchall()
        return [
            ContextEntry(
                np.frombuffer(c, np.float32).reshape(-1, 3),
                np.frombuffer(p, np.float64).reshape(4, 4),
                w,
                f,
                bool(s),
                i,
                t,
            )
            for i, t, s, f, p, w, c in rows
        ]

    def count(self, success: bool = True) -> int:
        return self.conn.execute(
            "SELECT COUNT(*) FROM entries WHERE success = ?", (int(success),)
        ).fetchone()[0]

    def close(self) -> None:
        self.conn.close()
