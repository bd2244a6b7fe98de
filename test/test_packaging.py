"""The package installs as an ament_python package: colcon build, ament index, ros2-run layout."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def test_colcon_build_gives_the_ros2_run_layout(tmp_path):
    src = tmp_path / "ws" / "src" / "icgrasp_ros"
    files = subprocess.run(
        ["git", "ls-files"], cwd=REPO, capture_output=True, text=True, check=True
    ).stdout.split()
    for f in files:
        if (REPO / f).is_file() and not f.startswith("data/"):
            (src / f).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(REPO / f, src / f)
    colcon = Path(sys.executable).with_name("colcon")
    proc = subprocess.run(
        [str(colcon), "build", "--base-paths", "src"],
        cwd=tmp_path / "ws",
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    prefix = tmp_path / "ws" / "install" / "icgrasp_ros"
    for exe in ("planner", "sim", "icgrasp"):
        assert os.access(prefix / "lib" / "icgrasp_ros" / exe, os.X_OK), exe
    assert (
        prefix / "share" / "ament_index" / "resource_index" / "packages" / "icgrasp_ros"
    ).exists()
    for f in ("package.xml", "config/planner.yaml", "config/sim.yaml"):
        assert (prefix / "share" / "icgrasp_ros" / f).exists(), f
    # ros2 run PKG EXE is $(ament get_package_prefix PKG)/lib/PKG/EXE: resolve it the same way
    resolve = (
        "from ament_index_python.packages import get_package_prefix, get_package_share_directory;"
        "print(get_package_prefix('icgrasp_ros')); "
        "print(get_package_share_directory('icgrasp_ros'))"
    )
    env = {**os.environ, "AMENT_PREFIX_PATH": str(prefix)}
    out = subprocess.run(
        [sys.executable, "-c", resolve], env=env, capture_output=True, text=True, check=True
    )
    found_prefix, share = out.stdout.split()
    assert Path(found_prefix) == prefix and Path(share, "package.xml").exists()
    run = subprocess.run(
        [str(Path(found_prefix) / "lib" / "icgrasp_ros" / "icgrasp"), "--help"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert run.returncode == 0 and "demo" in run.stdout
