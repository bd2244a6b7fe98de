"""Context in the planner: cached queries, selection, affinity ranking, and the paper's
evaluation protocol."""

from pathlib import Path

import numpy as np
import pytest
import torch
from tiny_policy import tiny_config

from icgrasp_ros.evaluation.context import make_region_tasks, run_task, tables_markdown
from icgrasp_ros.geometry import gripper, make_pose, random_rotations
from icgrasp_ros.model.policy import GraspPolicy
from icgrasp_ros.planning.context_affinity import (
    HALF_TURN,
    affinity,
    planned_descriptors,
    raw_descriptors,
    shape_descriptors,
    unit,
)
from icgrasp_ros.planning.context_selection import select, sits_among_failures
from icgrasp_ros.planning.context_store import ContextEntry, ContextStore
from icgrasp_ros.planning.planner import GraspPlanner
from icgrasp_ros.planning.ranking import sample_above_plane, spread_out
from icgrasp_ros.sim.objects import load_object

DATASET = Path(__file__).resolve().parents[2] / "data" / "grasps"
TINY = tiny_config(flow_steps=4, context=True)


@pytest.fixture(scope="module")
def policy():
    torch.manual_seed(0)
    return GraspPolicy(TINY).eval()


@pytest.fixture(scope="module")
def cloud():
    pts, _ = load_object("proc/mug_002").sample_surface(400, np.random.default_rng(0))
    return pts


def grasp_near(cloud, i):
    """A top-down grasp whose fingertip centre sits on cloud point i."""
    p = cloud[i] - np.array([0, 0, 0.1034])
    return make_pose(np.eye(3), p)


def motion(seed):
    rng = np.random.default_rng(seed)
    return make_pose(random_rotations(1, rng)[0], rng.uniform(-0.3, 0.3, 3))


def stored_planner(policy, cloud, successes, failures=0, **kw) -> GraspPlanner:
    store = ContextStore(None, capacity=64)
    for i in range(successes + failures):
        store.add(
            ContextEntry(
                cloud.astype(np.float32), grasp_near(cloud, 7 * i), 0.05, "world", i < successes
            )
        )
    return GraspPlanner(policy, store, **kw)


def test_context_queries_are_encoded_once_per_entry_and_per_policy(policy, cloud):
    planner = stored_planner(policy, cloud, 3)
    calls = []
    original = policy.encode_context
    policy.encode_context = lambda *a: calls.append(len(a[0])) or original(*a)
    try:
        planner.plan(cloud, 4, steps=2, seed=0)
        planner.plan(cloud, 4, steps=2, seed=1)
        assert calls == [3]
        planner.store.add(
            ContextEntry(cloud.astype(np.float32), grasp_near(cloud, 100), 0.05, "world", True)
        )
        result = planner.plan(cloud, 4, steps=2, seed=2)
        assert calls == [3, 1] and result.context_size == 4 and len(planner.cache) == 4
    finally:
        del policy.encode_context
    other = GraspPolicy(TINY).eval()
    planner.policy = other
    planner.plan(cloud, 4, steps=2, seed=0)
    assert planner.cache.policy is other and len(planner.cache) == 4


def test_context_changes_the_plan_and_size_zero_turns_it_off(policy, cloud):
    with_ctx = stored_planner(policy, cloud, 4, rank_by_context=False).plan(
        cloud, 6, steps=3, seed=0
    )
    none = stored_planner(policy, cloud, 0).plan(cloud, 6, steps=3, seed=0)
    off = stored_planner(policy, cloud, 4, context_size=0).plan(cloud, 6, steps=3, seed=0)
    assert with_ctx.context_size == 4 and off.context_size == 0
    np.testing.assert_allclose(off.poses, none.poses)
    assert not np.allclose(with_ctx.poses, none.poses)


def test_too_few_grasps_above_the_support_plane_are_topped_up_with_new_seeds():
    """Upright grasps (identity rotation) whose hand is far under the plane z = 0 are dropped,
    whatever the turn; the first batch keeps 2 of 8, every later one 3."""

    def sample(seed):
        above = 2 if seed == 5 else 3
        z = np.where(np.arange(8) < above, 0.5, -1.0) + np.random.default_rng(seed).uniform(
            0, 0.01, 8
        )
        return make_pose(np.tile(np.eye(3), (8, 1, 1)), np.c_[np.zeros((8, 2)), z]), np.full(
            8, 0.05
        )

    far = np.full((4, 3), 10.0)
    plane = np.array([0.0, 0.0, 1.0, 0.0])
    poses, widths, dropped = sample_above_plane(far, sample, 8, 5, plane)
    assert len(poses) == 5 and dropped == 11  # 2 + 3 ≥ 8 / 2 after one more batch
    # each batch its own seed
    assert np.all(poses[:, 2, 3] > 0.4) and len(np.unique(poses[:, 2, 3])) == 5
    poses, _, dropped = sample_above_plane(far, sample, 4, 5, plane)
    assert len(poses) == 2 and dropped == 6  # 2 of 4 is enough
    assert len(sample_above_plane(far, sample, 8, 5, None)[0]) == 8  # no plane: as sampled
    seeds = []
    through = lambda seed: (
        seeds.append(seed)
        or (sample(seed)[0] @ make_pose(np.eye(3), [0.0, 0.0, -2.0]), np.full(8, 0.05))
    )
    poses, _, dropped = sample_above_plane(far, through, 8, 5, plane, topup=2)
    # never clear: 1 + topup batches, no more
    assert len(poses) == 0 and dropped == 24 and len(set(seeds)) == 3


def test_spread_out_halves_a_grasp_next_to_a_better_one():
    tcp = np.array([[0.0, 0, 0], [0.01, 0, 0], [0.10, 0, 0], [0.005, 0, 0]])
    poses = make_pose(np.tile(np.eye(3), (4, 1, 1)), tcp - [0.0, 0.0, gripper.TCP_Z])
    scores, order = spread_out(poses, np.array([0.9, 0.8, 0.5, -0.2]))
    # the near copy behind the distinct grasp; not clear stays last
    assert list(order) == [0, 2, 1, 3]
    np.testing.assert_allclose(scores[order], [0.9, 0.5, 0.4, -0.2])


def test_the_planner_explores_away_from_failures_until_a_success_is_stored(policy, cloud):
    explore = stored_planner(policy, cloud, 0, failures=3, explore_factor=1)
    assert explore.exploring() and not stored_planner(policy, cloud, 0).exploring()
    assert not stored_planner(policy, cloud, 0, failures=3, context_size=0).exploring()
    assert not stored_planner(policy, cloud, 1, failures=3).exploring()
    away = explore.plan(cloud, 16, steps=3, seed=0)
    none = stored_planner(policy, cloud, 0).plan(cloud, 16, steps=3, seed=0)
    np.testing.assert_allclose(np.sort(none.widths), np.sort(away.widths))  # the same grasps,
    # ranked away from the failures
    assert not np.allclose(none.poses, away.poses)
    assert np.all(np.diff(away.scores) <= 0)


def test_an_exploring_planner_samples_more_and_publishes_as_many_as_asked(
    policy, cloud, monkeypatch
):
    asked = []
    original = policy.plan
    monkeypatch.setattr(
        policy, "plan", lambda pts, n, **kw: asked.append(n) or original(pts, n, **kw)
    )
    explore = stored_planner(policy, cloud, 0, failures=3, explore_factor=3)
    assert len(explore.plan(cloud, 8, steps=2, seed=0).poses) == 8 and asked == [24]
    with_success = stored_planner(policy, cloud, 1, failures=3, explore_factor=3)
    assert len(with_success.plan(cloud, 8, steps=2, seed=0).poses) == 8 and asked == [24, 8]


def test_sample_factor_samples_more_and_publishes_as_many_as_asked(policy, cloud, monkeypatch):
    asked = []
    original = policy.plan
    monkeypatch.setattr(
        policy, "plan", lambda pts, n, **kw: asked.append(n) or original(pts, n, **kw)
    )
    one = stored_planner(policy, cloud, 0).plan(cloud, 8, steps=2, seed=0)
    wide = stored_planner(policy, cloud, 0, sample_factor=3).plan(cloud, 8, steps=2, seed=0)
    assert asked == [8, 24] and len(one.poses) == len(wide.poses) == 8
    assert np.all(np.diff(wide.scores) <= 0)
    assert not np.allclose(one.poses, wide.poses)  # chosen among others
    exploring = stored_planner(policy, cloud, 0, failures=3, explore_factor=2, sample_factor=3)
    exploring.plan(cloud, 8, steps=2, seed=0)
    assert asked[-1] == 24  # the larger of the two factors


def test_descriptors_are_invariant_and_know_the_jaw_symmetry(policy, cloud):
    poses = np.stack([grasp_near(cloud, i) for i in (3, 50, 90)])
    widths = np.full(3, 0.05)
    g = motion(4)
    a = planned_descriptors(policy, policy.encode_cloud(cloud, 0), poses, widths)
    b = planned_descriptors(
        policy, policy.encode_cloud(cloud @ g[:3, :3].T + g[:3, 3], 0), g @ poses, widths
    )
    np.testing.assert_allclose(a, b, atol=1e-4)
    turned = planned_descriptors(policy, policy.encode_cloud(cloud, 0), poses @ HALF_TURN, widths)
    np.testing.assert_allclose(turned[::-1], a, atol=1e-4)
    centre = a.reshape(-1, a.shape[-1]).mean(0)
    np.testing.assert_allclose(affinity(unit(a, centre), unit(a[0], centre)), 1.0, atol=1e-6)
    ctx = policy.encode_context([cloud], poses[:1], widths[:1])
    np.testing.assert_allclose(raw_descriptors(ctx)[0], a[0, 0], atol=1e-4)
    sa = shape_descriptors(cloud, poses)
    sb = shape_descriptors(cloud @ g[:3, :3].T + g[:3, 3], g @ poses)
    # hard bins: a point on a bin edge may move over
    assert np.all(np.sum(sa * sb, axis=-1) > 0.99)
    assert np.all(np.sum(shape_descriptors(cloud, poses @ HALF_TURN)[::-1] * sa, axis=-1) > 0.99)


def test_clean_selection_drops_a_success_among_failures():
    rng = np.random.default_rng(0)
    base = rng.normal(size=(4, 16))
    unit = lambda x: x / np.linalg.norm(x, axis=-1, keepdims=True)
    # success 0 sits among failures
    successes = unit(np.stack([base[0], base[1], base[2]]))
    failures = unit(base[0] + 0.05 * rng.normal(size=(3, 16)))
    assert sits_among_failures(successes, failures).tolist() == [True, False, False]
    assert sorted(select("clean", successes, failures, 8)) == [1, 2]
    assert select("fifo", successes, failures, 2).tolist() == [2, 1]
    with pytest.raises(ValueError):
        select("best", successes, failures, 2)


def test_diverse_selection_spreads_over_feature_space():
    unit = lambda x: x / np.linalg.norm(x, axis=-1, keepdims=True)
    a, b = np.eye(8)[0], np.eye(8)[1]
    successes = unit(np.stack([a, b, a + 0.01 * b, a + 0.02 * b]))  # newest (3) ~ a
    assert sorted(select("diverse", successes, np.zeros((0, 8)), 2)) == [1, 3]
    assert sorted(select("fifo", successes, np.zeros((0, 8)), 2)) == [2, 3]


def test_clean_selection_in_the_planner_leaves_out_a_success_among_failures():
    """With the shipped policy's features: three mug-handle grasps failed, then one more handle
    grasp and one body grasp succeeded; clean keeps the body grasp only, fifo both."""
    from icgrasp_ros.sim.objects import load_object
    from icgrasp_ros.sim.regions import named_region_mask
    from icgrasp_ros.training.data import load_samples

    s = load_samples(DATASET, ["proc/mug_001"], seed=0, progress=False)[0]
    handle = np.flatnonzero(
        s.hits(named_region_mask(load_object("proc/mug_001"), s.surface, "handle"))
    )
    poses = make_pose(s.rotations, s.positions)
    body = int(np.setdiff1d(np.arange(len(poses)), handle)[0])
    store = ContextStore(None, capacity=64)
    for i, ok in [
        (handle[0], False),
        (handle[1], False),
        (handle[2], False),
        (handle[3], True),
        (body, True),
    ]:
        store.add(
            ContextEntry(s.surface.astype(np.float32), poses[i], float(s.widths[i]), "world", ok)
        )
    base = GraspPolicy.load("base")
    fifo, clean = (
        GraspPlanner(base, store, selection="fifo"),
        GraspPlanner(base, store, selection="clean"),
    )
    # the first plan with context sets the descriptor centre
    clean.plan(s.surface, 16, steps=4, seed=0)
    assert len(fifo.context()[1]) == 2
    entries, kept = clean.context()
    assert [e.success for e in entries] == [True] and np.allclose(entries[0].pose, poses[body])
    # the plan's 16 grasps, each as it is and swapped
    assert clean.centre.count == 32 and len(kept) == 1
    body_q = base.encode_context([s.surface], poses[body : body + 1], s.widths[body : body + 1])
    torch.testing.assert_close(kept.feat, body_q.feat, atol=1e-4, rtol=0)


def test_region_tasks_draw_nested_invariant_context():
    tasks = make_region_tasks(
        ["proc/mug_001", "proc/box_000"], 2, seed=0, dataset_dir=DATASET, min_hits=10
    )
    assert len(tasks) == 2
    t = tasks[0]
    small, large = t.context(2), t.context(10)
    np.testing.assert_array_equal(small[1], large[1][:2])
    np.testing.assert_array_equal(small[0][1], large[0][1])
    world = t.scene.pose @ t.grasp_poses
    # the context grasps hit their region, wherever the object is
    assert t.hits(world, t.grasp_widths).all()
    assert 0 < t.region.mean() < 1


def test_run_task_and_tables(policy):
    task = make_region_tasks(["proc/mug_001"], 1, seed=0, dataset_dir=DATASET, min_hits=4)[0]
    poses, widths, hits, ok = run_task(policy, task, 4, 6)
    assert poses.shape == (6, 4, 4) and hits.shape == ok.shape == (6,)
    result = {
        "seed": 0,
        "sets": {
            "id": {
                "scenes": 1,
                "wo_success": 0.5,
                "context_sizes": {
                    "0": {"hit_mean": 0.25, "hit_std": 0.1, "success": 0.5},
                    "4": {"hit_mean": 0.75, "hit_std": 0.2, "success": 0.6},
                },
            }
        },
    }
    md = tables_markdown(result)
    assert (
        "| id | 1 | 0.25 (0.10) | 0.75 (0.20) |" in md and "| id | 1 | 0.50 | 0.60 | 0.50 |" in md
    )


def test_evaluate_context_reports_each_scene(policy):
    from icgrasp_ros.evaluation.context import evaluate_context

    out = evaluate_context(
        policy,
        None,
        ["proc/mug_001", "proc/box_000"],
        (0, 2),
        2,
        4,
        seed=0,
        dataset_dir=DATASET,
        progress=False,
    )
    rows = out["per_scene"]
    assert len(rows) == out["scenes"] == 2 and {r["object"] for r in rows} <= {
        "proc/mug_001",
        "proc/box_000",
    }
    for b in ("0", "2"):
        assert np.isclose(
            np.mean([r["hit"][b] for r in rows]), out["context_sizes"][b]["hit_mean"], atol=1e-4
        )
