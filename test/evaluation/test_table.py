"""The table evaluation: objects at rest, one robot-camera view, the table in the way."""

import numpy as np
import pytest
import torch
from tiny_policy import tiny_config

from icgrasp_ros.evaluation.base import reason_shares
from icgrasp_ros.evaluation.table import (
    PLANE,
    RAW_REASONS,
    antipodal_on_table,
    evaluate_table,
    make_table_scenes,
    policy_cloud,
    raw_reasons,
    table_cloud,
    too_deep,
)
from icgrasp_ros.geometry import transform_points
from icgrasp_ros.model.policy import GraspPolicy
from icgrasp_ros.planning.refinement import above_plane

OBJECTS = ["proc/box_000", "proc/mug_000", "proc/bottle_000"]


@pytest.fixture(scope="module")
def scenes():
    return make_table_scenes(OBJECTS, 3, seed=0)


def test_scenes_rest_on_the_table_and_span_the_selection(scenes):
    assert sorted(s.obj.name for s in scenes) == sorted(OBJECTS)
    for s in scenes:
        assert s.table and s.executor().scene.table
        lowest = transform_points(s.pose, np.vstack(s.obj.parts))[:, 2].min()
        assert abs(lowest) < 0.005  # resting on the top, not floating or sunk
    again = make_table_scenes(OBJECTS, 3, seed=0)
    assert all(np.array_equal(a.pose, b.pose) for a, b in zip(scenes, again))
    assert not np.array_equal(scenes[0].pose, make_table_scenes(OBJECTS, 1, seed=1)[0].pose)


def test_the_view_sees_the_object_from_above_without_the_table(scenes):
    s = scenes[1]
    cloud = table_cloud(s, s.executor())
    assert len(cloud) >= 64 and cloud[:, 2].min() > -0.005
    assert np.array_equal(cloud, table_cloud(s, s.executor()))  # seeded by the scene


def test_the_policy_sees_the_table_only_if_trained_so(scenes):
    s = scenes[0]
    cloud = table_cloud(s, s.executor())
    plain = GraspPolicy(tiny_config()).eval()
    assert policy_cloud(plain, cloud, 0) is cloud
    table = GraspPolicy(tiny_config(support_margin=0.03)).eval()
    seen = policy_cloud(table, cloud, 0)
    assert len(seen) > len(cloud) and np.allclose(seen[len(cloud) :, 2], 0.0)


def test_antipodal_reference_stays_above_the_table(scenes):
    poses, widths = antipodal_on_table(scenes[0], 8)
    assert 0 < len(poses) <= 8 and above_plane(poses, widths, PLANE).all()


def test_raw_reasons_tell_the_table_from_the_object(scenes):
    s = scenes[0]
    ex = s.executor()
    poses, widths = antipodal_on_table(s, 4)
    sunk = poses.copy()
    sunk[:, 2, 3] = 0.1  # the fingertips (10.3 cm ahead of the base) 2 cm into the table top
    sunk[:, :3, :3] = np.diag([1.0, -1.0, -1.0])  # approaching straight down
    sunk[:, :2, 3] = 0.3  # beside the object
    reasons = raw_reasons(ex, np.concatenate([poses, sunk]), np.concatenate([widths, widths]))
    held = ex.execute_many(poses, widths)
    assert reasons[:4] == [r.reason for r in held] and "table" not in reasons[:4]
    assert [r.reason for r in ex.execute_many(sunk, widths)] == ["collision"] * 4
    assert reasons[4:] == ["table"] * 4
    shares = reason_shares(reasons, RAW_REASONS)
    assert set(shares) == set(RAW_REASONS) and shares["table"] == 0.5
    assert shares["ok"] == sum(r.success for r in held) / 8
    assert abs(sum(shares.values()) - 1) < 1e-9


def test_too_deep_tells_a_grasp_that_a_short_retreat_clears(scenes):
    s = scenes[0]
    ex = s.executor()
    poses, widths = antipodal_on_table(s, 4)
    sunk = poses.copy()
    sunk[:, :3, :3] = np.diag([1.0, -1.0, -1.0])  # straight down beside the object
    sunk[:, :2, 3] = 0.3
    sunk[:, 2, 3] = 0.1  # fingertips 2 cm into the table top: 2 cm back clears it
    deeper = sunk.copy()
    deeper[:, 2, 3] = 0.07  # 5 cm in: no probe clears it
    mask = too_deep(ex, np.concatenate([poses, sunk, deeper]), np.tile(widths, 3))
    held = np.array([not ex.collides(T, w) for T, w in zip(poses, widths)])
    assert held.all()  # antipodal candidates above the table start clear
    assert not mask[:4].any() and mask[4:8].all() and not mask[8:].any()


def test_evaluate_table_reports_raw_first_and_published():
    torch.manual_seed(0)
    policy = GraspPolicy(tiny_config(flow_steps=4)).eval()
    out = evaluate_table(policy, ["proc/box_005", "proc/mug_003"], 2, 8, seed=0, progress=False)
    assert out["scenes"] == 2 and out["grasps_per_scene"] == 8 and out["skipped"] == 0
    # one scene of each family, each with its own row; first grasps weigh alike either way
    families = out["families"]
    assert sorted(families) == ["box", "mug"] and all(f["scenes"] == 1 for f in families.values())
    assert np.mean([f["first"] for f in families.values()]) == pytest.approx(out["first_success"])
    for key in ("raw_success", "first_success", "top4_success", "published_success"):
        assert 0.0 <= out[key] <= 1.0
    assert out["antipodal_success"] > 0.5  # the executor lifts this box off the table
    assert 0 < out["published_per_scene"] <= 8
    reasons = out["raw_reasons"]
    assert abs(sum(reasons.values()) - 1) < 1e-9 and reasons["ok"] == out["raw_success"]
    assert 0.0 <= out["raw_too_deep"] <= reasons["table"] + reasons["collision"]


def test_the_family_table_has_a_row_per_family():
    from icgrasp_ros.evaluation.table import families_markdown

    result = {
        "families": {"mug": dict(scenes=3, raw=0.2, first=1 / 3, published=0.5, antipodal=1)}
    }
    assert families_markdown(result).splitlines()[2] == "| mug | 3 | 0.20 | 0.33 | 0.50 | 1.00 |"
