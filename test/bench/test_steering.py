"""``bench.steering``: the planner settings and the scorer file it is given reach every mode's
planner."""

from pathlib import Path

import numpy as np
import pytest

from icgrasp_ros.bench import steering
from icgrasp_ros.model.context_scorer import ContextScorer
from icgrasp_ros.model.policy import CHECKPOINT_DIR, GraspPolicy
from icgrasp_ros.planning.planner import GraspPlanner

DATASET = Path(__file__).resolve().parents[2] / "data" / "grasps"


def test_planner_settings_reach_every_mode(monkeypatch):
    made = []

    class Recording(GraspPlanner):
        def __init__(self, *args, **kwargs):
            made.append(kwargs)
            super().__init__(*args, **kwargs)

    monkeypatch.setattr(steering, "GraspPlanner", Recording)
    result = steering.bench_steering(
        GraspPolicy.load("incontext"),
        {"ood": ["rand/0800"]},
        1,
        (0, 2),
        0,
        DATASET,
        grasps=4,
        progress=False,
        modes=("off", "learned"),
        settings={"steer_rounds": 2, "steer_seeds": 3},
    )
    assert len(made) == 3  # context 0 once, context 2 in both modes
    assert all(kw["steer_rounds"] == 2 and kw["steer_seeds"] == 3 for kw in made)
    assert result["settings"] == {"steer_rounds": 2, "steer_seeds": 3}


def test_a_scorer_file_replaces_the_shipped_one_in_learned_mode(monkeypatch, tmp_path):
    candidate = ContextScorer.load(CHECKPOINT_DIR / "steering.pt")
    candidate.save(tmp_path / "candidate.pt", {"name": "candidate"})
    used = []

    class Recording(GraspPlanner):
        def plan(self, *args, **kwargs):
            used.append(None if self.steering is None else self.steering.meta.get("name"))
            return super().plan(*args, **kwargs)

    monkeypatch.setattr(steering, "GraspPlanner", Recording)
    policy = GraspPolicy.load("incontext")
    run = lambda path: steering.bench_steering(
        policy,
        {"ood": ["rand/0800"]},
        1,
        (2,),
        0,
        DATASET,
        grasps=4,
        progress=False,
        modes=("off", "learned"),
        steering=path,
    )
    result = run(tmp_path / "candidate.pt")
    assert used == [None, "candidate"] and result["steering"].endswith("candidate.pt")
    ContextScorer(candidate.dim, fingerprint="other weights").save(tmp_path / "other.pt")
    with pytest.raises(ValueError, match="trained on ϕ weights"):
        run(tmp_path / "other.pt")


def test_symmetric_tasks_are_reported_apart_with_their_turned_hits():
    row = lambda sym, hit, turned: {
        "object": "x",
        "symmetric": sym,
        "hit": {"registration_4": hit},
        "turned": {"registration_4": turned},
        "ok": {"registration_4": [True, False]},
        "notes": {},
    }
    rows = [row(False, 1.0, 0.0), row(False, 0.0, 0.0), row(True, 0.0, 1.0), row(True, 0.5, 0.5)]
    out = steering._summary(rows, ["registration_4"])
    assert out["hit"]["registration_4"] == pytest.approx(0.375)
    assert out["zero_hit"]["registration_4"] == pytest.approx(0.5)
    assert out["success"]["registration_4"] == pytest.approx(0.5)
    assert out["asymmetric"]["tasks"] == 2 and out["symmetric"]["tasks"] == 2
    assert out["asymmetric"]["hit"]["registration_4"] == pytest.approx(0.5)
    assert out["symmetric"]["zero_hit"]["registration_4"] == pytest.approx(0.5)
    assert out["symmetric"]["turned_hit"]["registration_4"] == pytest.approx(0.75)
    # without a symmetric task there is no split
    assert "symmetric" not in steering._summary(rows[:2], ["registration_4"])


def test_the_rule_hands_over_only_where_the_locator_wins_beyond_noise():
    from icgrasp_ros.bench.steering_rule import NEVER, rule_grid

    rng = np.random.default_rng(0)
    residual = rng.uniform(2.0, 20.0, 400)
    # registration holds below 9 mm and fails above it, where the locator holds
    reg = (residual < 9.0).astype(float)
    loc = np.full(400, 0.8)
    rows = np.stack([reg, loc, residual, np.full(400, 99.0)], 1)
    best = rule_grid(rows)["best"]
    assert best["residual_mm"] == 8.0 and best["rival"] == 1.0
    assert best["hit"] > reg.mean() + 0.2 and best["gain"] > 2 * best["gain_sem"]
    # a locator no better than registration gets no task
    same = np.stack([reg, reg, residual, np.full(400, 1.01)], 1)
    out = rule_grid(same)["best"]
    assert (out["residual_mm"], out["rival"]) == (NEVER["residual_mm"], NEVER["rival"])
