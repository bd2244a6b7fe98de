"""Context transfer (context_transfer.py): registration recovers the motion between two views
of an object, the transfer moves with the scene, and plans start on the way to the transferred
grasps."""

from pathlib import Path

import numpy as np
import pytest
from motions import moved_points as moved
from motions import random_motion as motion

from icgrasp_ros.geometry import gripper, make_pose
from icgrasp_ros.model.policy import GraspPolicy
from icgrasp_ros.planning.context_store import ContextEntry, ContextStore
from icgrasp_ros.planning.context_transfer import FALLBACK_T, transfer_grasps, transfer_start
from icgrasp_ros.planning.planner import GraspPlanner
from icgrasp_ros.planning.ranking import held_in_place
from icgrasp_ros.planning.refinement import above_plane
from icgrasp_ros.sim.dataset import file_for, load_object_grasps

DATASET = Path(__file__).resolve().parents[2] / "data" / "grasps"


def test_transfer_moves_with_the_current_scene(views):
    a, b = views
    grasp = make_pose(np.eye(3), a[5] - np.array([0.0, 0.0, gripper.TCP_Z]))
    cloud = moved(b, motion(4))
    g = motion(5)
    poses, widths = transfer_grasps(
        cloud, [a, a], np.stack([grasp, grasp]), np.array([0.04, 0.05]), seed=0
    )
    poses_g, widths_g = transfer_grasps(
        moved(cloud, g), [a, a], np.stack([grasp, grasp]), np.array([0.04, 0.05]), seed=0
    )
    assert len(poses) >= 1
    # float32 ICP ends within a fraction of a degree and millimetre of the moved result; an
    # implementation tied to world axes would land on other candidates (cm, tens of degrees)
    np.testing.assert_allclose(g @ poses, poses_g, atol=5e-3)
    np.testing.assert_array_equal(widths, widths_g)


@pytest.fixture(scope="module")
def shipped():
    return GraspPolicy.load("incontext")


@pytest.fixture(scope="module")
def verified():
    """A verified grasp of rand/0810 from the dataset (object frame) and its width."""
    grasps = load_object_grasps(file_for(DATASET, "rand/0810")).grasps
    return grasps.poses[0], float(grasps.widths[0])


def test_plan_starts_on_the_way_to_the_given_grasps(shipped, views, verified):
    a, _ = views
    target, width = verified
    start = (target[None], np.array([width]))
    plain, _ = shipped.plan(a, 8, seed=3)
    np.testing.assert_array_equal(shipped.plan(a, 8, seed=3, start=start, start_t=0.0)[0], plain)
    late, _ = shipped.plan(a, 8, seed=3, start=start, start_t=0.9)
    near = lambda P: np.linalg.norm(
        gripper.tcp_positions(P) - gripper.tcp_positions(target[None]), axis=1
    )
    assert np.median(near(late)) < 0.02 < np.median(near(plain))


def test_plan_from_time_one_returns_the_given_grasps(shipped, views, verified):
    a, _ = views
    target, width = verified
    poses, widths = shipped.plan(
        a, 3, seed=3, start=(target[None], np.array([width])), start_t=1.0
    )
    # the same grasp, as given or as its jaw-swapped twin (the flow's rotation targets are the
    # nearer one)
    np.testing.assert_allclose(
        gripper.tcp_positions(poses),
        np.repeat(gripper.tcp_positions(target[None]), 3, 0),
        atol=1e-5,
    )
    np.testing.assert_allclose(poses[:, :3, 2], np.repeat(target[None, :3, 2], 3, 0), atol=1e-5)
    np.testing.assert_allclose(np.abs(poses[:, :3, 0] @ target[:3, 0]), 1.0, atol=1e-5)
    np.testing.assert_allclose(widths, width, atol=1e-6)


def test_planner_transfers_a_stored_success_onto_the_object_in_a_new_pose(
    shipped, views, verified
):
    a, b = views
    grasp, width = verified
    store = ContextStore(None, capacity=8)
    store.add(ContextEntry(a.astype(np.float32), grasp, width, "world", True))
    Q = motion(6)
    expected = gripper.tcp_positions((Q @ grasp)[None])
    dist = lambda planner: np.linalg.norm(
        gripper.tcp_positions(planner.plan(moved(b, Q), 16, 10, 0).poses) - expected, axis=1
    )
    assert np.median(dist(GraspPlanner(shipped, store, transfer_t=0.9))) < 0.02
    unsteered = GraspPlanner(shipped, store, transfer_t=0.0, learned_steering=False)
    assert np.median(dist(unsteered)) > 0.02


def test_transferred_grasps_no_turn_gets_off_the_support_plane_start_the_flow_earlier(
    shipped, views, verified, monkeypatch
):
    a, b = views
    grasp, width = verified
    store = ContextStore(None, capacity=8)
    store.add(ContextEntry(a.astype(np.float32), grasp, width, "world", True))
    cloud = moved(b, motion(6))
    tcp = gripper.tcp_positions((motion(6) @ grasp)[None])[0]
    jaw = (motion(6) @ grasp)[:3, 0]
    # a plane through the transferred fingertip centre across the jaw axis: one finger is always
    # behind it, whatever the turn about that axis
    plane = np.append(jaw, -jaw @ tcp)
    planner = GraspPlanner(shipped, store, transfer_t=0.9)
    start, start_t, _ = transfer_start(cloud, store.entries(), 0, 0.9, plane)
    assert start_t == FALLBACK_T
    np.testing.assert_allclose(gripper.tcp_positions(start[0])[0], tcp, atol=0.02)
    # far below
    below = np.append(-jaw, jaw @ tcp + 0.5)
    kept, kept_t, _ = transfer_start(cloud, store.entries(), 0, 0.9, below)
    assert kept_t == 0.9 and len(kept[0]) == 1
    used = []
    plan = shipped.plan
    monkeypatch.setattr(
        shipped, "plan", lambda *a, **kw: used.append(kw["start_t"]) or plan(*a, **kw)
    )
    result = planner.plan(cloud, 8, 10, 0, support_plane=plane)
    assert used[0] == FALLBACK_T
    assert above_plane(result.poses, result.widths, plane).all()


def test_a_stored_success_on_the_object_as_it_lies_is_planned_again_first(
    shipped, views, verified
):
    """On a support, the entry's own cloud again: the registration leaves the object where it
    lay, and the grasp that held there comes first, as it was (the flow would move it)."""
    a, _ = views
    grasp, width = verified
    store = ContextStore(None, capacity=8)
    store.add(ContextEntry(a.astype(np.float32), grasp, width, "world", True))
    # a table a metre down: every grasp clears it
    below = np.array([0.0, 0.0, 1.0, 1.0])
    planner = GraspPlanner(shipped, store, transfer_t=0.99)
    result = planner.plan(a, 8, 10, 0, support_plane=below)
    np.testing.assert_allclose(result.poses[0], grasp, atol=1e-5)
    assert result.scores[0] >= 1.0 > result.scores[1] and np.all(np.diff(result.scores) <= 0)
    moved_away = planner.plan(moved(a, motion(6)), 8, 10, 0, support_plane=below)
    assert moved_away.scores[0] < 1.0  # moved: nothing is held in place


def test_held_in_place_needs_the_stored_pose_within_a_tenth_of_a_millimetre():
    stored = make_pose(np.eye(3), np.array([0.1, 0.0, 0.2]))[None]
    shifted = stored.copy()
    shifted[0, 0, 3] += 5e-4
    c, s = np.cos(0.01), np.sin(0.01)  # turned by 0.6 degrees about z
    turned = stored @ make_pose(
        np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]), np.zeros(3)
    )
    carried = np.concatenate([stored, shifted, turned])
    np.testing.assert_array_equal(held_in_place(carried, stored), [True, False, False])
    assert held_in_place(stored, np.zeros((0, 4, 4))).shape == (1,)


def test_a_transferred_grasp_that_lands_alone_is_outvoted(views, verified):
    a, b = views
    grasp, width = verified
    near = grasp.copy()
    near[:3, 3] += [0.01, 0.0, 0.0]
    far = grasp.copy()
    far[:3, 3] += [0.0, 0.08, 0.0]
    cloud = moved(b, motion(7))
    poses, _ = transfer_grasps(
        cloud, [a, a, a], np.stack([grasp, near, far]), np.full(3, width), seed=0
    )
    tcp = gripper.tcp_positions(poses)
    assert len(poses) == 2
    expected = gripper.tcp_positions(motion(7)[None] @ np.stack([grasp, near]))
    assert np.linalg.norm(tcp - expected, axis=1).max() < 0.01


def test_bench_transfer_measures_registrations_against_the_true_motions():
    from icgrasp_ros.bench.transfer import bench_transfer

    result = bench_transfer(["rand/0810", "rand/0811"], 2, (2,), 0, DATASET, progress=False)
    row = result["sizes"]["2"]
    assert result["scenes"] == 2 and row["entries"] == 4
    # the context grasps hit the region in the object frame, so carried by the true motions
    # they all hit
    assert row["transferred_hit_true_motion"] == 1.0
    assert row["median_error_mm"] < 10 and 0.0 <= row["off_share"] <= 1.0


def test_distinct_grasps_merges_near_copies_only():
    from icgrasp_ros.bench.transfer import distinct_grasps

    def at_tcp(R, tcp):
        return make_pose(R, np.asarray(tcp) - R @ np.array([0.0, 0.0, gripper.TCP_Z]))

    c, s = np.cos(np.radians(30)), np.sin(np.radians(30))
    a = at_tcp(np.eye(3), [0.0, 0.0, 0.0])
    # turned about its approach, 2 mm off
    copy = at_tcp(np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]]), [0.002, 0.0, 0.0])
    # same centre, approach 30° off
    tilted = at_tcp(np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]]), [0.0, 0.0, 0.0])
    far = at_tcp(np.eye(3), [0.0, 0.03, 0.0])
    assert distinct_grasps(np.stack([a, copy])) == 1
    assert distinct_grasps(np.stack([a, copy, far])) == 2
    assert distinct_grasps(np.stack([a, tilted])) == 2


def test_bench_view_pairs_carries_a_handle_grasp_onto_a_fresh_view_of_the_unmoved_mug():
    from icgrasp_ros.bench.view_pairs import bench_view_pairs

    result = bench_view_pairs(["proc/mug_001"], poses=2, dataset_dir=DATASET, progress=False)
    pairs = result["pairs"]
    assert set(pairs) == {"mug unmoved", "mug moved"} and result["visibility"]
    assert pairs["mug unmoved"]["count"] == pairs["mug moved"]["count"] >= 1
    assert pairs["mug unmoved"]["on_region"] == 1.0  # the grasp stays on the handle
    # the shown grasp was above the table
    assert pairs["mug unmoved"]["allowed"] == 1.0
    for r in pairs.values():
        assert 0.0 <= r["on_region_off_table"] <= r["on_region"] <= 1.0
        allowed = r["on_region_off_table_allowed"]
        assert (allowed is None) == (r["allowed"] == 0.0)


def test_view_pair_figures_judge_the_allowed_pairs_apart():
    from icgrasp_ros.bench.view_pairs import _figures

    fig = _figures([(1.0, 1.0, True), (1.0, 0.0, False), (1.0, 0.0, True), (0.0, 0.0, True)])
    assert fig["count"] == 4 and fig["on_region"] == 0.75 and fig["on_region_off_table"] == 0.25
    assert fig["allowed"] == 0.75 and abs(fig["on_region_off_table_allowed"] - 1 / 3) < 1e-12
    assert _figures([(0.0, 0.0, False)])["on_region_off_table_allowed"] is None
