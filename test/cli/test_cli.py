"""Every ``icgrasp`` subcommand answers ``--help`` and finishes a tiny run; those with ``--json``
end on one JSON line with its provenance."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from tiny_policy import TINY as TINY_POLICY

REPO = Path(__file__).resolve().parents[2]
DATASET = str(REPO / "data" / "grasps")
COMMANDS = [
    "dataset build",
    "dataset stats",
    "train",
    "train-scorer",
    "eval",
    "demo",
    "experiment self-improve",
    "plan",
    "train-steering",
    "bench sim",
    "bench layers",
    "bench plan",
    "bench transfer",
    "bench view-pairs",
    "bench context-loss",
    "bench steering",
    "bench steering-rule",
    "bench raw-steering",
    "bench sampler",
    "bench stages",
    "bench ros",
]


def icgrasp(*args: str, timeout: float = 300, check: bool = True) -> subprocess.CompletedProcess:
    env = dict(os.environ, OMP_NUM_THREADS="1")
    run = subprocess.run(
        [sys.executable, "-m", "icgrasp_ros.cli.main", *args],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=timeout,
        env=env,
    )
    assert run.returncode == 0 or not check, run.stdout[-2000:] + run.stderr[-3000:]
    return run


def last_json(run: subprocess.CompletedProcess) -> dict:
    result = json.loads(run.stdout.strip().splitlines()[-1])
    assert result["provenance"]["command"].startswith("icgrasp")
    return result


@pytest.mark.parametrize("command", COMMANDS)
def test_help(command):
    assert "usage: icgrasp" in icgrasp(*command.split(), "--help").stdout


def test_dataset_build_and_stats(tmp_path):
    icgrasp(
        "dataset",
        "build",
        "--objects",
        "proc/box_000",
        "--out",
        str(tmp_path),
        "--max-grasps",
        "8",
        "--max-candidates",
        "60",
        "--workers",
        "1",
        "--no-progress",
    )
    assert list(tmp_path.glob("**/*.npz"))
    assert last_json(icgrasp("dataset", "stats", "--out", str(tmp_path), "--json"))


def test_train_tiny(tmp_path):
    cfg = dict(
        dataset=DATASET,
        objects="proc/box_000",
        val_objects="proc/box_000",
        policy=TINY_POLICY,
        steps=2,
        scenes_per_batch=1,
        grasps_per_scene=2,
        checkpoint_every=2,
        val_every=2,
        val_scenes=1,
        val_grasps=1,
        threads=1,
    )
    (tmp_path / "c.yaml").write_text(yaml.safe_dump(cfg))
    icgrasp(
        "train",
        "--config",
        str(tmp_path / "c.yaml"),
        "--out",
        str(tmp_path / "run"),
        "--no-progress",
    )
    assert (tmp_path / "run" / "last.pt").exists()


def test_train_scorer_tiny(tmp_path):
    icgrasp(
        "train-scorer",
        "--checkpoint",
        "base",
        "--objects",
        "rand/0000-0003",
        "--scenes",
        "2",
        "--grasps",
        "4",
        "--data",
        str(tmp_path / "o.npz"),
        "--out",
        str(tmp_path / "s.pt"),
        "--no-progress",
    )
    assert (tmp_path / "s.pt").exists()


def _leaves(tree) -> dict:
    """The numbers of a nested report, keyed by their path."""
    if not isinstance(tree, dict):
        return {(): tree}
    return {(k, *p): v for k, sub in tree.items() for p, v in _leaves(sub).items()}


def test_train_steering_tiny(tmp_path, monkeypatch):
    cfg = yaml.safe_load((REPO / "config" / "train_steering.yaml").read_text())
    cfg |= dict(
        max_objects=2,
        held_out_objects=2,
        grasps=32,
        regions=4,
        steps=2,
        episodes=2,
        queries=16,
        max_context=2,
    )
    (tmp_path / "s.yaml").write_text(yaml.safe_dump(cfg))
    monkeypatch.setenv("ICGRASP_STEERING_CACHE", str(tmp_path / "cache"))
    result = last_json(
        icgrasp(
            "train-steering",
            "--config",
            str(tmp_path / "s.yaml"),
            "--out",
            str(tmp_path / "steer.pt"),
            "--flow-queries",
            "8",
            "--no-progress",
            "--json",
        )
    )
    assert (tmp_path / "steer.pt").exists() and result["out"].endswith("steer.pt")
    assert result["flow_queries"] == 8
    held = [v for k, v in result.items() if k.startswith("rand/")]
    assert held and all(set(h["flow"]) == {"K2", "K8"} for h in held)
    again = last_json(
        icgrasp(
            "train-steering",
            "--config",
            str(tmp_path / "s.yaml"),
            "--evaluate",
            str(tmp_path / "steer.pt"),
            "--no-progress",
            "--json",
        )
    )
    # the same held-out report without training (up to float rounding: the scorer and the
    # banks come from their files there, from memory here)
    for k in (k for k in result if k.startswith("rand/")):
        assert _leaves(again[k]) == pytest.approx(_leaves(result[k]), abs=2e-4)


def test_eval_tiny():
    result = last_json(
        icgrasp(
            "eval",
            "--checkpoint",
            "base",
            "--objects",
            "rand/0000",
            "--scenes",
            "1",
            "--grasps",
            "2",
            "--clouds",
            "full,table",
            "--no-progress",
            "--json",
            "-",
        )
    )
    assert result["sets"] and set(result["sets"]["rand/0000"]["clouds"]) == {"full"}
    assert 0.0 <= result["table"]["rand/0000"]["first_success"] <= 1.0
    for r in (result["sets"]["rand/0000"]["clouds"]["full"], result["table"]["rand/0000"]):
        assert abs(sum(r["raw_reasons"].values()) - 1) < 1e-9


def test_demo_tiny():
    args = [
        "--episodes",
        "1",
        "--num-grasps",
        "4",
        "--execute-top-k",
        "1",
        "-p",
        "checkpoint=base",
    ]
    run = icgrasp("demo", *args)
    assert "1 episodes, 1 grasps executed" in run.stdout
    assert "ready: checkpoint base" in run.stdout + run.stderr  # -p reached the planner node


def test_experiment_tiny():
    result = last_json(
        icgrasp(
            "experiment",
            "self-improve",
            "--objects",
            "rand/0800",
            "--num-objects",
            "1",
            "--rounds",
            "1",
            "--num-grasps",
            "4",
            "--execute-top-k",
            "1",
            "--quiet",
            "--json",
        )
    )
    assert len(result["rounds"]) == 1


@pytest.mark.parametrize(
    "args",
    [
        ["sim", "--objects", "rand/0000", "--grasps", "2"],
        ["layers", "--edges", "64", "--channels", "4", "--repeats", "1"],
        [
            "plan",
            "--checkpoint",
            "base",
            "--grasps",
            "2",
            "--points",
            "128",
            "--steps",
            "2",
            "--repeats",
            "1",
            "--context",
            "0",
        ],
        ["transfer", "--objects", "rand/0800", "--scenes", "1", "--context", "2", "--no-progress"],
        ["view-pairs", "--objects", "proc/mug_000", "--poses", "1", "--no-progress"],
        ["context-loss", "--objects", "rand/0000-0001", "--batches", "1", "--threads", "1"],
        [
            "steering",
            "--objects",
            "rand/0800",
            "--scenes",
            "1",
            "--context",
            "0,2",
            "--grasps",
            "4",
            "--steer-rounds",
            "2",
            "--no-progress",
        ],
        ["raw-steering", "--scenes", "2", "--context", "0,2", "--grasps", "4", "--no-progress"],
        [
            "steering",
            "--context-from",
            "instance",
            "--modes",
            "off,registration",
            "--scenes",
            "1",
            "--context",
            "0,2",
            "--grasps",
            "4",
            "--no-progress",
        ],
        [
            "sampler",
            "--objects",
            "proc/box_005",
            "--scenes",
            "1",
            "--grasps",
            "4",
            "--settings",
            "euler:4,heun:2:2",
            "--threads",
            "1",
            "--no-progress",
        ],
        [
            "stages",
            "--objects",
            "proc/box_005",
            "--scenes",
            "1",
            "--grasps",
            "4",
            "--threads",
            "1",
            "--no-progress",
        ],
        ["ros", "--grasps", "4", "--points", "256", "--repeats", "2", "--duration", "1"],
    ],
    ids=lambda a: a[0],
)
def test_bench_tiny(args):
    assert last_json(icgrasp("bench", *args, "--json"))


def test_bench_plan_times_the_whole_planner_with_a_context():
    args = ["--checkpoint", "incontext", "--ranked", "--grasps", "2", "--points", "128"]
    args += ["--steps", "2", "--repeats", "1", "--context", "0,2", "--transfer-t", "0"]
    result = last_json(icgrasp("bench", "plan", *args, "--json"))
    assert [c["context"] for c in result["configs"]] == [0, 2]
    assert all(c["ranked"] and c["p50_ms"] > 0 for c in result["configs"])


def test_bench_steering_everyday_and_its_rule(tmp_path):
    out = tmp_path / "everyday.json"
    args = ["--context-from", "everyday", "--objects", "rand/0805", "--scenes", "1"]
    args += ["--context", "0,2", "--grasps", "4", "--modes", "registration,learned"]
    args += ["--steer-rounds", "2", "--no-progress", "--json", str(out)]
    result = last_json(icgrasp("bench", "steering", *args))
    s = result["sets"]["rand/0805"]
    assert result["regions"] == "half" and s["tasks"] == 1 and "zero_hit" in s
    assert "residual_mm" in s["per_task"][0]["notes"]["registration_2"]
    rule = last_json(icgrasp("bench", "steering-rule", str(out), "--context", "2", "--json"))
    assert rule["tasks"] == 1 and rule["best"]["hit"] >= min(rule["registration"], rule["learned"])
    missing = icgrasp("bench", "steering-rule", str(out), "--context", "9", check=False)
    assert missing.returncode != 0 and "no task planned" in missing.stderr


def test_bench_stages_runs_the_chosen_variants_only():
    args = ["--objects", "proc/box_005", "--scenes", "1", "--grasps", "4", "--threads", "1"]
    result = last_json(
        icgrasp("bench", "stages", *args, "--variants", "refine", "--sample-factor", "2", "--json")
    )
    assert list(result["sets"]["proc/box_005"]["rows"]) == ["without clearance moves"]
    assert result["sets"]["proc/box_005"]["sample_factor"] == 2
    from icgrasp_ros.bench.stages import bench_stages

    with pytest.raises(ValueError, match="variants"):
        bench_stages(None, ["proc/box_005"], 1, 4, 0, variants=("clearance",))
