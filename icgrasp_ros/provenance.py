"""Where a result came from: the command, the commit, the date, the versions and the machine.

Every JSON the command line writes carries ``provenance()`` under the key ``"provenance"``, so
a figure can be traced to what made it. ``MEASURED_WITH`` names the physics version the shipped
figures were measured under (``constraints.txt`` pins the same).
"""

from __future__ import annotations

import datetime
import os
import platform
import subprocess
import sys
from importlib import metadata
from pathlib import Path

MEASURED_WITH = {"mujoco": "4.1.0"}
PACKAGES = ("icgrasp_ros", "torch", "mujoco", "numpy")
REPO = Path(__file__).resolve().parents[1]


def _version(package: str) -> str | None:
    try:
        return metadata.version(package)
    except metadata.PackageNotFoundError:
        return None


def _commit() -> str | None:
    """The checkout's commit, with ``-dirty`` if it has uncommitted changes; None outside git."""
    try:
        run = lambda *a: subprocess.run(
            ["git", "-C", str(REPO), *a], capture_output=True, text=True, timeout=5, check=True
        ).stdout.strip()
        return run("rev-parse", "HEAD") + (
            "-dirty" if run("status", "--porcelain", "-uno") else ""
        )
    except (OSError, subprocess.SubprocessError):
        return None


# the checkout as the command started: a long run's result is the code it imported then, not
# what the tree holds when it ends
_AT_START: dict = {}


def record_start() -> None:
    """Remember the commit and time now, as the command's start (the command line calls it)."""
    _AT_START.setdefault("commit", _commit())
    _AT_START.setdefault("started", _now())


def _now() -> str:
    return datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")


def provenance(argv: list[str] | None = None) -> dict:
    """The provenance block of a result made by the command ``argv`` (default: this process's):
    the commit it started on (``record_start``; else the current one), its start and end."""
    args = sys.argv if argv is None else argv
    started = {"started": _AT_START["started"]} if "started" in _AT_START else {}
    return {
        "command": " ".join(["icgrasp", *args[1:]] if argv is None else args),
        "commit": _AT_START["commit"] if "commit" in _AT_START else _commit(),
        **started,
        "date": _now(),
        "versions": {p: _version(p) for p in PACKAGES} | {"python": platform.python_version()},
        "machine": {
            "cpus": os.cpu_count(),
            "cpu": _cpu_model(),
            "platform": platform.platform(),
            "torch_threads": _torch_threads(),
        },
    }


def _cpu_model() -> str:
    """The processor's model name: float kernels differ between CPU families, and a closed loop
    (the demo) can amplify a last-bit difference into another grasp."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _torch_threads() -> int | None:
    torch = sys.modules.get("torch")
    return torch.get_num_threads() if torch is not None else None
