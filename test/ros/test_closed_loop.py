"""The closed loop through the real nodes in-process: the buffer grows only with successes,
task mode turns a grasp that holds outside the region into a failure, demonstrations reach the
context, and the experiment reports per round."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pytest

from icgrasp_ros.geometry import make_pose
from icgrasp_ros.geometry.gripper import TCP_Z
from icgrasp_ros.ros.closed_loop import ClosedLoop
from icgrasp_ros.ros.experiment import add_arguments, self_improve

OBJECT = "proc/mug_000"
DATASET = str(Path(__file__).resolve().parents[2] / "data" / "grasps")
PLANNER = {"checkpoint": "base", "num_grasps": 8, "seed": 3}


@pytest.fixture(scope="module", autouse=True)
def domain():
    import os
    import random

    os.environ["ROS_DOMAIN_ID"] = str(random.Random(os.getpid()).randint(101, 200))


def test_buffer_grows_only_with_successes():
    with ClosedLoop(PLANNER, {"object": OBJECT, "seed": 1, "execute_top_k": 4}) as loop:
        rows = [loop.episode(r, new_pose=r > 0) for r in range(2)]
        store = loop.planner.planner.store
        results = [res for ep in loop.sim.history + [loop.sim.episode] for res in ep.executed]
        assert all(0 < r.executed <= 4 for r in rows) and len(results) == sum(
            r.executed for r in rows
        )
        assert store.count(success=True) == sum(res.success for res in results)
        assert store.count(success=False) == sum(not res.success for res in results)
        first = results[: rows[0].executed]
        assert rows[0].context == 0 and rows[1].context == min(
            16, sum(res.success for res in first)
        )


def test_plans_slower_than_the_republish_are_executed_once_in_their_own_episode(monkeypatch):
    """A plan slower than the loop's republish interval must not make the loop publish the
    cloud again while its grasps are in flight (a second plan would execute too, in this
    episode or, after the reset, on the next pose)."""
    import time

    import icgrasp_ros.ros.closed_loop as closed_loop

    monkeypatch.setattr(closed_loop, "REPUBLISH_AFTER", 0.1)
    monkeypatch.setattr(closed_loop, "SPIN_SLICE", 0.2)
    with ClosedLoop(PLANNER, {"object": OBJECT, "seed": 1, "execute_top_k": 2}) as loop:
        plan = loop.planner.planner.plan

        def slow_plan(*args, **kwargs):
            time.sleep(0.4)
            return plan(*args, **kwargs)

        monkeypatch.setattr(loop.planner.planner, "plan", slow_plan)
        rows = [loop.episode(r) for r in range(3)]
        loop._spin_until(lambda: False, time.monotonic() + 1.0)  # let any late plan land
        episodes = loop.sim.history[-2:] + [loop.sim.episode]
        assert [len(ep.executed) for ep in episodes] == [r.executed for r in rows] == [2, 2, 2]
        assert loop.sim.stale_batches == 0 and sum(r.late_plans for r in rows) == 0


def test_task_mode_rejects_a_grasp_that_holds_outside_the_region():
    far_away = "sphere:0.5,0.5,0.5,0.01"  # object frame: no surface point lies in it
    with ClosedLoop(
        PLANNER, {"object": OBJECT, "seed": 1, "execute_top_k": 4, "task_region": far_away}
    ) as loop:
        row = loop.episode(0, new_pose=False)
        assert row.lift_success > 0, "the check needs a grasp that holds"
        assert row.task_hit == 0 and row.task_success == 0
        assert loop.planner.planner.store.count(success=True) == 0
        assert loop.planner.planner.store.count(success=False) == row.executed
        from icgrasp_ros.ros.experiment import _reachable

        assert _reachable(loop, DATASET, seed=0) is False  # no verified grasp reaches that region


def test_sim_rejects_a_malformed_task_region():
    from rclpy.parameter import Parameter

    with ClosedLoop(PLANNER, {"object": OBJECT}) as loop:
        result = loop.sim.set_parameters([Parameter("task_region", value="sphere:1,2")])[0]
        assert not result.successful and "sphere" in result.reason
        assert loop.sim.set_parameters([Parameter("task_region", value="handle")])[0].successful


def test_demonstrations_reach_the_context():
    with ClosedLoop(
        PLANNER, {"object": OBJECT, "seed": 1, "execute_top_k": 2, "task_region": "handle"}
    ) as loop:
        loop.episode(0, new_pose=False)
        loop.clear_context()
        from icgrasp_ros.ros.experiment import _demonstration_poses

        poses = _demonstration_poses(loop, DATASET, 3, seed=0)
        assert len(poses) == 3
        from icgrasp_ros.ros.experiment import _reachable

        assert _reachable(loop, DATASET, seed=0) is True
        assert loop.demonstrate(poses) == 3
        assert loop.sim.batches == 1  # the demonstration's cloud was not planned on
        pose, cloud, number = (
            loop.sim.object_pose.copy(),
            loop.sim.cloud.copy(),
            loop.sim.episode.number,
        )
        loop.sim.reset(keep_pose=True)  # the next grasps, on the object as it was demonstrated on
        assert np.array_equal(loop.sim.object_pose, pose) and loop.sim.episode.number == number + 1
        # a fresh view
        assert not np.array_equal(loop.sim.cloud, cloud) and not loop.sim.episode.executed
        row = loop.episode(1, new_pose=False)
        assert row.context == 3 and row.executed > 0


def test_demonstrations_put_the_object_down_anew_until_the_pose_allows_them(monkeypatch):
    from icgrasp_ros.ros import experiment

    with ClosedLoop(
        PLANNER, {"object": OBJECT, "seed": 1, "execute_top_k": 2, "task_region": "handle"}
    ) as loop:
        calls = []

        def fewer_at_first(loop_, dataset, count, seed):
            """None in the first two poses, then ``count`` top-down grasps on the cloud."""
            calls.append(loop_.sim.object_pose.copy())
            if len(calls) < 3:
                return np.zeros((0, 4, 4))
            tops = loop_.sim.cloud[np.argsort(-loop_.sim.cloud[:, 2])[:count]]
            return np.stack(
                [make_pose(np.diag([1.0, -1.0, -1.0]), p + [0.0, 0.0, TCP_Z]) for p in tops]
            )

        monkeypatch.setattr(experiment, "_demonstration_poses", fewer_at_first)
        assert experiment._demonstrate(loop, DATASET, 2, seed=0) == 2
        assert len(calls) == 3 and not np.allclose(calls[0], calls[1])  # put down anew each time
        assert loop.planner.planner.store.count(success=True) == 2
        from rclpy.parameter import Parameter

        loop.sim.set_parameters([Parameter("task_region", value="")])
        loop.sim.reset()  # plain mode: no region, so nothing to demonstrate and no pose is tried
        assert experiment._demonstrate(loop, DATASET, 2, seed=0) == 0 and len(calls) == 3


def test_a_broken_object_is_left_out_of_the_draw_and_replaced(capsys):
    from icgrasp_ros.ros.experiment import draw_objects

    # nothing to replace it
    assert draw_objects("rand/0168,proc/box_000", 2, seed=0) == ["proc/box_000"]
    for seed in range(4):
        drawn = draw_objects("rand/0168,proc/box_000,proc/mug_000", 2, seed)
        assert drawn == ["proc/box_000", "proc/mug_000"]
    assert "rand/0168" in capsys.readouterr().err


def test_self_improve_reports_each_round():
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    args = parser.parse_args(
        [
            "--objects",
            "proc/box_000,proc/mug_000",
            "--num-objects",
            "2",
            "--rounds",
            "2",
            "--execute-top-k",
            "2",
            "--num-grasps",
            "8",
            "--checkpoint",
            "base",
            "--quiet",
            "-p",
            "avoid_failures=8",
        ]
    )
    result = self_improve(args)
    assert result["objects"] == ["proc/box_000", "proc/mug_000"]
    assert [r["round"] for r in result["rounds"]] == [0, 1]
    assert result["rounds"][0]["context_size"] == 0
    per = result["per_object"]
    lift0 = np.mean([obj[0]["lift_success"] for obj in per])
    assert result["rounds"][0]["lift_success"] == pytest.approx(lift0)
    assert len(result["worst"]["objects"]) == 1
    assert result["late_plans"] == sum(r["late_plans"] for obj in per for r in obj) == 0
    # the -p parameter reached the planner, and the repeats add up
    assert result["planner_parameters"] == {"avoid_failures": 8}
    assert sum(r["repeats"] for r in result["rounds"]) == sum(x["repeats"] for o in per for x in o)
    assert 0 <= result["longest_repeat_run"] <= sum(r["repeats"] for r in result["rounds"])


def test_round_means_over_reachable_poses_leave_the_others_out():
    """The reachable figures average only the objects whose pose allows the task (weighted by
    grasps executed, as the plain means), and plain mode has none."""
    from icgrasp_ros.ros.closed_loop import EpisodeRow
    from icgrasp_ros.ros.experiment import _round_means

    rows = [
        [EpisodeRow(0, "a", 0, 4, 1.0, 1.0, 1.0, 10.0, True)],
        [EpisodeRow(0, "b", 0, 2, 0.5, 0.0, 0.0, 10.0, False)],
        [EpisodeRow(0, "c", 0, 4, 0.5, 0.5, 0.25, 10.0, True)],
    ]
    r = _round_means(rows, 1)[0]
    assert r["task_hit"] == pytest.approx((4 * 1.0 + 0 + 4 * 0.5) / 10)
    assert r["reachable_share"] == pytest.approx(2 / 3)
    assert r["task_hit_reachable"] == pytest.approx(0.75) and r[
        "task_success_reachable"
    ] == pytest.approx(0.625)
    plain = [[EpisodeRow(0, "a", 0, 4, 1.0, 1.0, 1.0, 10.0)]]
    assert "task_hit_reachable" not in _round_means(plain, 1)[0]


def test_demonstration_object_is_another_instance_of_the_family():
    from icgrasp_ros.ros.experiment import demonstration_object
    from icgrasp_ros.sim.procedural import parse_procedural_name

    assert demonstration_object("proc/mug_013", "same", seed=0) == "proc/mug_013"
    assert demonstration_object("proc/mug_013", "proc/mug_002", seed=0) == "proc/mug_002"
    drawn = {demonstration_object("proc/mug_003", "instance", seed) for seed in range(20)}
    assert all(parse_procedural_name(n)[0] == "mug" for n in drawn)
    assert "proc/mug_003" not in drawn and len(drawn) > 3
    assert all(parse_procedural_name(n)[1] < 10 for n in drawn)  # they have dataset grasps
    with pytest.raises(ValueError):
        demonstration_object("rand/0800", "instance", seed=0)


def test_demonstrations_on_another_instance_steer_the_next_rounds(monkeypatch):
    from icgrasp_ros.ros import experiment

    shown_on, demonstrate = [], experiment._demonstrate

    def recorded(loop, dataset, count, seed):
        shown_on.append(loop.sim.obj.name)
        return demonstrate(loop, dataset, count, seed)

    monkeypatch.setattr(experiment, "_demonstrate", recorded)
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    args = parser.parse_args(
        "--objects proc/mug_012 --num-objects 1 --rounds 2 --execute-top-k 2 --num-grasps 8 "
        "--checkpoint base --task handle --demonstrations 2 --demonstrate-on instance "
        f"--dataset {DATASET} --quiet".split()
    )
    result = self_improve(args)
    assert len(shown_on) == 1 and shown_on[0].startswith("proc/mug_0")
    assert shown_on[0] != "proc/mug_012"
    rows = result["per_object"][0]
    assert [r["object"] for r in rows] == ["proc/mug_012"] * 2  # rounds on the new mug
    assert rows[1]["context"] == 2 and result["demonstrate_on"] == "instance"


def test_an_object_without_dataset_grasps_is_demonstrated_on_by_mesh_candidates():
    from icgrasp_ros.ros.experiment import _demonstration_poses, _reachable
    from icgrasp_ros.sim.regions import grasp_hits

    unseen = "proc/mug_012"  # indices 10-19 have no dataset file
    assert not (Path(DATASET) / "proc__mug_012.npz").exists()
    with ClosedLoop(PLANNER, {"object": unseen, "seed": 1, "task_region": "handle"}) as loop:
        poses = _demonstration_poses(loop, DATASET, 2, seed=0)
        assert len(poses) == 2 and _reachable(loop, DATASET, seed=0) is True
        sim = loop.sim
        local = np.linalg.inv(sim.object_pose) @ poses
        assert grasp_hits(sim.surface, sim.region, local, np.full(2, 0.08)).all()


def test_repeats_count_grasps_near_an_earlier_failure_on_the_same_object():
    from icgrasp_ros.ros.sim_node import Episode
    from icgrasp_ros.sim.executor import GraspResult

    fail, hold = GraspResult(False, "no_contact", 0.0, 0.0), GraspResult(True, "ok", 0.1, 0.0)
    at = lambda x: make_pose(np.eye(3), [x, 0.0, 0.0])
    loop = ClosedLoop({}, {})
    # a failure, then the same grasp 5 mm off, then one 5 cm away
    first = Episode(0, OBJECT, [fail, fail, hold], local=[at(0.0), at(0.005), at(0.05)])
    assert loop._count_repeats(first) == 1
    # on another object the failures of the first do not count
    other = Episode(1, "proc/box_000", [fail], local=[at(0.0)])
    assert loop._count_repeats(other) == 0
    again = Episode(2, OBJECT, [fail, fail, hold], local=[at(0.002), at(0.05), at(0.004)])
    assert loop._count_repeats(again) == 2
    assert loop.repeated == [False, True, False, False, True, False, True]
    assert loop.longest_repeat_run == 1
    loop.failures.clear()
    assert loop._count_repeats(Episode(3, OBJECT, [fail], local=[at(0.0)])) == 0
