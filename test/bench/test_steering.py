"""``bench.steering``: the planner settings it is given reach every mode's planner."""

from pathlib import Path

from icgrasp_ros.bench import steering
from icgrasp_ros.model.policy import GraspPolicy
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
