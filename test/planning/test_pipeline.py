"""The plan as a pipeline of stages: the list follows the settings, the trace adds up, and the
cloud is validated once."""

import numpy as np
import pytest
import torch
from tiny_policy import tiny_config

from icgrasp_ros.geometry import gripper, make_pose
from icgrasp_ros.model import policy as policy_module
from icgrasp_ros.model.policy import GraspPolicy
from icgrasp_ros.planning import pipeline, prepared
from icgrasp_ros.planning import planner as planner_module
from icgrasp_ros.planning.context_store import ContextEntry, ContextStore
from icgrasp_ros.planning.planner import GraspPlanner
from icgrasp_ros.sim.objects import load_object

PLANE = np.array([0.0, 0.0, 1.0, 0.0])


@pytest.fixture(scope="module")
def policy():
    torch.manual_seed(0)
    return GraspPolicy(tiny_config(flow_steps=2, context=True)).eval()


@pytest.fixture(scope="module")
def cloud():
    pts, _ = load_object("proc/mug_002").sample_surface(700, np.random.default_rng(0))
    return pts - [0.0, 0.0, pts[:, 2].min()]  # resting on PLANE


def planner_with(policy, cloud, successes=0, failures=0, **settings) -> GraspPlanner:
    store = ContextStore(None, capacity=64)
    for i in range(successes + failures):
        pose = make_pose(np.eye(3), cloud[11 * i] - [0.0, 0.0, gripper.TCP_Z])
        # entries hold another sampling of the object (fewer points)
        entry = ContextEntry(cloud[:600].astype(np.float32), pose, 0.05, "world", i < successes)
        store.add(entry)
    return GraspPlanner(policy, store, learned_steering=False, **settings)


def test_a_stage_a_setting_turns_off_is_absent_from_the_trace(policy, cloud):
    plain = planner_with(policy, cloud, context_size=0, transfer_t=0.0).plan(cloud, 4, 2, 0)
    assert plain.trace.names() == ["scene", "encode", "flow", "clear", "score", "rank", "select"]
    full = planner_with(policy, cloud, 2, transfer_t=0.9, max_width=0.08).plan(cloud, 4, 2, 0)
    assert {"context", "transfer", "hold", "spread", "stroke"} <= set(full.trace.names())
    assert "steer" not in full.trace.names()
    avoiding = planner_with(policy, cloud, 1, 1, avoid_failures=8).plan(cloud, 4, 2, 0)
    assert {"recall", "avoid"} <= set(avoiding.trace.names())
    assert not {"recall", "avoid"} & set(full.trace.names())


def test_each_stage_runs_once_and_the_counts_add_up_over_50_seeded_plans(policy, cloud):
    settings = [
        dict(context_size=0, transfer_t=0.0),
        dict(sample_factor=2, max_width=0.03),
        dict(transfer_t=0.9, max_width=0.08),
        dict(transfer_t=0.0, topup=2),
        dict(turn=False, refine=False),
    ]
    stored = [(0, 0), (0, 3), (2, 1), (3, 0), (1, 2)]
    dropped = 0
    for k in range(50):
        (s, f), options = stored[k % 5], settings[(k // 5) % 5]
        planner = planner_with(policy, cloud, s, f, **options)
        result = planner.plan(cloud, 6, 2, seed=k, support_plane=PLANE if k % 2 else None)
        names = result.trace.names()
        assert len(names) == len(set(names))
        for r in result.trace.stages:
            assert r.grasps_in == r.grasps_out + sum(r.dropped.values()), (k, r)
            assert all(reason and count > 0 for reason, count in r.dropped.items())
            dropped += sum(r.dropped.values())
        assert result.trace.stages[-1].grasps_out == len(result.widths)
    assert dropped > 0  # the plans did drop grasps: the check above had work to do


def test_a_grasp_too_wide_for_the_stroke_is_dropped_with_its_reason(policy, cloud):
    wide = planner_with(policy, cloud, max_width=0.0).plan(cloud, 5, 2, 0)
    assert len(wide.widths) == 0
    assert wide.trace["stroke"].dropped == {"wider than max_width": 5}


def test_the_cloud_is_validated_once_per_plan(policy, cloud, monkeypatch):
    calls = []

    def counting(original):
        return lambda points, *a, **kw: calls.append(len(points)) or original(points, *a, **kw)

    for module in (planner_module, policy_module, prepared):
        monkeypatch.setattr(module, "validate_cloud", counting(module.validate_cloud))
    planner = planner_with(policy, cloud, 2, 1, transfer_t=0.9)
    result = planner.plan(cloud, 4, 2, 0, PLANE)
    assert "transfer" in result.trace.names()
    # the plan's cloud (700 points) once; stored entries' clouds are other clouds
    assert calls.count(len(cloud)) == 1 and len(calls) > 1


def test_the_readme_table_and_the_walkthrough_follow_the_pipeline():
    assert pipeline.readme_table(pipeline.README.read_text()) == pipeline.markdown_table()
    doc = (pipeline.README.parent / "docs" / "how_it_works.md").read_text()
    section = doc.split("## 6. The planner, stage by stage", 1)[1].split("\n## 7.", 1)[0]
    headings = [line[5:-1] for line in section.splitlines() if line.startswith("### `")]
    assert headings == [spec.name for spec in pipeline.PIPELINE]
    for spec in pipeline.PIPELINE:
        body = section.split(f"### `{spec.name}`", 1)[1]
        assert f"(../icgrasp_ros/planning/{spec.module})" in body.split("\n###", 1)[0]


def test_the_stages_a_planner_runs_follow_the_pipeline_order(policy, cloud):
    result = planner_with(policy, cloud, 2, 1, transfer_t=0.9, max_width=0.08).plan(cloud, 4, 2, 0)
    order = [spec.name for spec in pipeline.PIPELINE]
    assert [order.index(n) for n in result.trace.names()] == sorted(
        order.index(n) for n in result.trace.names()
    )
