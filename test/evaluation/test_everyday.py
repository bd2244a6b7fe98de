"""The everyday-shape protocol: half-object regions, executed context grasps, symmetric shapes."""

import numpy as np
import pytest

from icgrasp_ros.evaluation.everyday import (
    STRETCH,
    everyday_task,
    half_region,
    make_everyday_tasks,
    region_pair,
)
from icgrasp_ros.geometry.symmetry import self_turns, turned_regions
from icgrasp_ros.sim.objects import load_object
from icgrasp_ros.sim.procedural import parse_procedural_name
from icgrasp_ros.sim.regions import grasp_hits
from icgrasp_ros.sim.shapes import box_at


def _surface(parts, n=2048, seed=0):
    from icgrasp_ros.sim.objects import GraspObject

    obj = GraspObject("fixture", [np.asarray(p.vertices) for p in parts], 0.1, {})
    return obj.sample_surface(n, np.random.default_rng(seed))[0], obj


def test_a_half_region_is_one_side_of_a_plane_through_the_centroid():
    points = np.random.default_rng(0).normal(size=(4000, 3))
    mask, plane = half_region(points, np.random.default_rng(1))
    n, d = plane[:3], plane[3]
    assert np.linalg.norm(n) == pytest.approx(1.0) and d == pytest.approx(points.mean(0) @ n)
    np.testing.assert_array_equal(mask, points @ n >= d)
    assert 0.45 < mask.mean() < 0.55


def test_a_box_has_turns_and_an_asymmetric_shape_has_none():
    box, obj = _surface([box_at(np.array([0.08, 0.05, 0.03]), np.zeros(3))])
    again = obj.sample_surface(2048, np.random.default_rng(1))[0]
    assert len(self_turns(box, again)) == 3  # the half turns about its three axes
    # an L of two boxes lands on itself under no turn
    ell, obj = _surface(
        [
            box_at(np.array([0.10, 0.02, 0.02]), np.zeros(3)),
            box_at(np.array([0.02, 0.06, 0.02]), np.array([0.04, 0.04, 0.0])),
        ]
    )
    assert self_turns(ell, obj.sample_surface(2048, np.random.default_rng(1))[0]) == []


def test_the_half_of_a_box_has_the_other_half_as_its_turned_image():
    box, obj = _surface([box_at(np.array([0.08, 0.05, 0.03]), np.zeros(3))])
    turns = self_turns(box, obj.sample_surface(2048, np.random.default_rng(1))[0])
    region = box[:, 0] >= 0  # the +x half: the half turns about y and z move it to -x
    images = turned_regions(box, region, turns)
    assert len(images) == 2
    for image in images:
        assert (image == (box[:, 0] < 0)).mean() > 0.95


def test_everyday_tasks_hold_executed_context_grasps_that_hit_the_source_region():
    # rand/0824 has a zero-volume mesh: skipped
    names = ["proc/jar_002", "rand/0805", "rand/0824"]
    tasks = make_everyday_tasks(names, 3, seed=0, context_from="mixed")
    assert len(tasks) == 3
    for task in tasks:
        source, shown = task.source, task.scene.obj
        assert source.name != "rand/0824"
        assert len(task.grasp_widths) >= 2 and task.region.any() and not task.region.all()
        if shown.name.startswith(source.name + "*"):  # a stretched twin of the source
            scale = np.array([float(v) for v in shown.name.split("*")[1].split(",")])
            assert np.all((scale >= STRETCH[0]) & (scale <= STRETCH[1]))
            base = task.surface / scale
            assert grasp_hits(base, task.region, task.grasp_poses, task.grasp_widths).all()
        else:  # another instance of the family
            assert parse_procedural_name(shown.name)[0] == parse_procedural_name(source.name)[0]
            assert shown.name != source.name


def test_a_task_is_seeded_and_named_regions_need_a_named_part():
    a = everyday_task("proc/pan_001", 7, "half", "instance")
    b = everyday_task("proc/pan_001", 7, "half", "instance")
    np.testing.assert_array_equal(a.region, b.region)
    np.testing.assert_array_equal(a.grasp_poses, b.grasp_poses)
    can = load_object("proc/can_001")  # no named parts
    pts = can.sample_surface(512, np.random.default_rng(0))[0]
    assert region_pair("named", can, can, pts, pts, np.random.default_rng(0)) is None
    with pytest.raises(ValueError, match="region kind"):
        region_pair("corner", can, can, pts, pts, np.random.default_rng(0))


def test_a_half_region_on_an_asymmetric_fixture_is_carried_across_a_stretch():
    """Three arms of unequal length (no turn lands them on themselves), the half of one random
    plane as the region, four grasps executed on the original in other poses: over four seeded
    tasks the planner's defaults put most of 16 grasps on that half of a twin stretched by up to
    12 %, far more than without the context."""
    from icgrasp_ros.bench.plan import successes_store
    from icgrasp_ros.evaluation.everyday import cross_shape_task
    from icgrasp_ros.model.policy import GraspPolicy
    from icgrasp_ros.planning.planner import GraspPlanner

    arms = [
        box_at(np.array([0.12, 0.025, 0.025]), np.array([0.06, 0.0, 0.0])),
        box_at(np.array([0.025, 0.08, 0.025]), np.array([0.0, 0.04, 0.0])),
        box_at(np.array([0.025, 0.025, 0.05]), np.array([0.0, 0.0, 0.025])),
    ]
    _, fixture = _surface(arms)
    policy = GraspPolicy.load("incontext")
    steered, plain = [], []
    for seed in range(4):
        rng = np.random.default_rng(seed)
        task = cross_shape_task(fixture, None, np.array([1.12, 0.9, 1.08]), "half", seed, rng)
        assert task is not None and not task.symmetric

        def hit(size):
            planner = GraspPlanner(policy, successes_store(*task.context(size), capacity=64))
            plan = planner.plan(task.world_cloud(), 16, 20, task.scene.seed)
            return task.hits(plan.poses, plan.widths).mean()

        steered.append(hit(4))
        plain.append(hit(0))
    assert np.mean(steered) >= 0.8 and np.mean(steered) > np.mean(plain) + 0.3
