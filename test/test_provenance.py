"""Results carry their provenance, and the physics is the version the figures were made with."""

import json
import re
from pathlib import Path

import mujoco

from icgrasp_ros.cli.common import emit_json
from icgrasp_ros.provenance import MEASURED_WITH, provenance

REPO = Path(__file__).resolve().parents[1]
RESULTS = REPO / "docs" / "results"


def test_emitted_json_records_command_commit_date_and_versions(tmp_path, capsys):
    out = tmp_path / "r.json"
    emit_json({"x": 1}, str(out))
    written = json.loads(out.read_text())
    assert written == json.loads(capsys.readouterr().out.splitlines()[-1])
    block = written["provenance"]
    assert written["x"] == 1 and block["command"].startswith("icgrasp")
    assert set(block["versions"]) >= {"torch", "mujoco", "numpy", "icgrasp_ros"}
    assert re.match(r"\d{4}-\d\d-\d\dT", block["date"])
    assert "commit" in block
    assert block["machine"]["cpu"]  # the processor: closed-loop figures can differ between CPUs


def test_provenance_names_the_given_command():
    assert provenance(["icgrasp", "demo"])["command"] == "icgrasp demo"


def test_installed_mujoco_is_the_one_the_figures_were_measured_with():
    pins = dict(
        line.split("==")
        for line in (REPO / "constraints.txt").read_text().splitlines()
        if "==" in line and not line.startswith("#")
    )
    assert pins["mujoco"] == MEASURED_WITH["mujoco"]
    assert mujoco.__version__ == MEASURED_WITH["mujoco"], (
        f"mujoco {mujoco.__version__} installed, figures measured with {MEASURED_WITH['mujoco']}:"
        " install with -c constraints.txt or re-measure"
    )


def test_every_result_json_has_a_provenance_block():
    files = sorted(RESULTS.glob("*.json"))
    assert files
    for path in files:
        block = json.loads(path.read_text()).get("provenance")
        assert block and {"command", "commit", "date", "versions"} <= set(block), path.name


def test_the_commit_is_the_one_the_command_started_on(monkeypatch):
    from icgrasp_ros import provenance as prov

    monkeypatch.setattr(prov, "_AT_START", {})
    monkeypatch.setattr(prov, "_commit", lambda: "aaaa")
    prov.record_start()
    monkeypatch.setattr(prov, "_commit", lambda: "bbbb-dirty")  # edited while it ran
    block = prov.provenance(["icgrasp", "eval"])
    assert block["commit"] == "aaaa" and block["started"] <= block["date"]
