"""The code follows the project's format and lint rules (ruff.toml: 99 columns, sorted imports)."""

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
RUFF = shutil.which("ruff", path=str(Path(sys.executable).parent)) or shutil.which("ruff")
TARGETS = ["icgrasp_ros", "test", "launch", "setup.py"]


@pytest.mark.parametrize("args", [["check"], ["format", "--check"]], ids=["lint", "format"])
def test_ruff(args):
    assert RUFF, "ruff comes with the test extra"
    run = subprocess.run([RUFF, *args, *TARGETS], cwd=REPO, capture_output=True, text=True)
    assert run.returncode == 0, run.stdout + run.stderr
