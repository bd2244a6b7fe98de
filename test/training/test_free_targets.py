"""Targets that tolerate the flow's error: the widest opening the fingers sweep without
collision, and the largest retreat along the approach at which the grasp still holds."""

import numpy as np
import pytest
import yaml
from tiny_policy import TINY

from icgrasp_ros.geometry import gripper
from icgrasp_ros.planning.refinement import above_plane
from icgrasp_ros.sim import dataset
from icgrasp_ros.sim.executor import TABLE_PLANE, GraspExecutor, Scene
from icgrasp_ros.sim.objects import load_object
from icgrasp_ros.training import free_targets
from icgrasp_ros.training.data import load_samples
from icgrasp_ros.training.free_targets import FREE_STEP, free_widths
from icgrasp_ros.training.train import TrainConfig

OBJECT = "proc/mug_001"  # the mug's wall and handle limit some openings, not all


@pytest.fixture(scope="module")
def mug(tmp_path_factory):
    out = tmp_path_factory.mktemp("ds")
    dataset.build(
        [OBJECT], out, dataset.BuildConfig(max_grasps=24, max_candidates=300), progress=False
    )
    grasps = dataset.load_object_grasps(dataset.file_for(out, OBJECT)).grasps
    ex = GraspExecutor(Scene(load_object(OBJECT), np.eye(4), table=False))
    return out, ex, grasps


def test_free_widths_open_as_far_as_the_sweep_stays_clear(mug):
    _, ex, grasps = mug
    free = free_widths(ex, grasps.poses, grasps.widths)
    top = gripper.MAX_WIDTH - ex.protocol.open_margin
    assert np.all(free >= grasps.widths) and np.all(free <= top + 1e-9)
    assert np.mean(free > grasps.widths + 0.02) > 0.5  # most grasps gain room
    for T, w, f in zip(grasps.poses, grasps.widths, free):
        sweep = np.arange(w, f + 1e-9, FREE_STEP)
        assert not any(ex.collides(T, o) for o in sweep)  # every opening on the way is clear
        assert f + FREE_STEP > top + 1e-9 or ex.collides(T, f + FREE_STEP)  # and one more is not
    pushed = grasps.poses.copy()
    pushed[:, :3, 3] += 0.04 * pushed[:, :3, 2]  # 4 cm further along the approach: into the mug
    inside = [k for k in range(len(pushed)) if ex.collides(pushed[k], grasps.widths[k])]
    assert inside  # a grasp in collision keeps its width
    np.testing.assert_array_equal(
        free_widths(ex, pushed[inside], grasps.widths[inside]), grasps.widths[inside]
    )


def test_free_widths_are_cached_by_file(mug, tmp_path, monkeypatch):
    out, ex, grasps = mug
    monkeypatch.setattr(free_targets, "FREE_CACHE", tmp_path / "cache")
    path = dataset.file_for(out, OBJECT)
    first = free_targets.cached_free_widths(path, ex, grasps.poses, grasps.widths)
    assert len(list((tmp_path / "cache").iterdir())) == 1
    # zero widths in: the cached widths come out
    again = free_targets.cached_free_widths(path, ex, grasps.poses, grasps.widths * 0)
    np.testing.assert_array_equal(first, again)


def test_training_samples_take_the_free_widths_only_when_asked(mug, tmp_path, monkeypatch):
    out, ex, grasps = mug
    monkeypatch.setattr(free_targets, "FREE_CACHE", tmp_path / "cache")
    contact = load_samples(out, [OBJECT], seed=0, progress=False, table=1)[0]
    free = load_samples(out, [OBJECT], seed=0, progress=False, table=1, free_width=True)[0]
    np.testing.assert_allclose(contact.widths, grasps.widths)
    np.testing.assert_allclose(free.widths, free_widths(ex, grasps.poses, grasps.widths))
    assert all(np.array_equal(a, b) for a, b in zip(contact.enclosed, free.enclosed))
    # a wider opening can only reach lower, so the table allows no grasp it did not allow before
    assert np.all(free.table[0].allowed <= contact.table[0].allowed)


def test_an_unknown_width_target_is_refused(tmp_path):
    path = tmp_path / "c.yaml"
    path.write_text(yaml.safe_dump(dict(policy=TINY, width_target="wide")))
    with pytest.raises(ValueError, match="width_target"):
        TrainConfig.from_file(path)


def test_without_a_cache_folder_the_widths_are_kept_beside_the_dataset(mug, monkeypatch):
    out, ex, grasps = mug
    monkeypatch.setattr(free_targets, "FREE_CACHE", None)
    path = dataset.file_for(out, OBJECT)
    first = free_targets.cached_free_widths(path, ex, grasps.poses, grasps.widths)
    (kept,) = (path.parent / free_targets.FREE_FOLDER).iterdir()
    assert kept.name.startswith(path.stem)
    np.testing.assert_array_equal(np.load(kept), first)


def test_free_depths_back_off_only_as_far_as_every_retreat_holds(mug):
    _, ex, grasps = mug
    depths = free_targets.free_depths(ex, grasps.poses, grasps.widths)
    steps = np.arange(1, round(free_targets.MAX_RETREAT / free_targets.DEPTH_STEP) + 1)
    assert set(np.round(depths / free_targets.DEPTH_STEP)) <= {0, *steps}
    assert depths.any() and not depths.all()  # some grasps gain depth room, not every one
    for k, d in enumerate(depths):
        n = round(d / free_targets.DEPTH_STEP)
        for j in steps[: n + 1]:  # each retreat up to d holds, the next one (if any) does not
            back = gripper.retreated(grasps.poses[k : k + 1], [j * free_targets.DEPTH_STEP])
            held = ex.execute(back[0], grasps.widths[k]).success
            assert held == (j <= n), (k, j, n)


def test_training_samples_take_the_free_depths_only_when_asked(mug, tmp_path, monkeypatch):
    out, ex, grasps = mug
    monkeypatch.setattr(free_targets, "FREE_CACHE", tmp_path / "cache")
    plain = load_samples(out, [OBJECT], seed=0, progress=False, table=1, free_width=True)[0]
    deep = load_samples(
        out, [OBJECT], seed=0, progress=False, table=1, free_width=True, free_depth=True
    )[0]
    depths = free_targets.free_depths(ex, grasps.poses, grasps.widths)
    back = gripper.retreated(grasps.poses, depths)
    np.testing.assert_allclose(deep.positions, back[:, :3, 3])
    np.testing.assert_allclose(deep.widths, free_widths(ex, back, grasps.widths))
    assert not np.allclose(deep.positions, plain.positions)
    assert not np.array_equal(deep.widths, plain.widths)  # a cache entry of their own
    view = deep.table[0]  # the table allows the retreated grasps with their widths
    allowed = above_plane(view.pose @ back, deep.widths, np.asarray(TABLE_PLANE))
    np.testing.assert_array_equal(view.allowed, allowed)
    assert all(np.array_equal(a, b) for a, b in zip(plain.enclosed, deep.enclosed))


def test_an_unknown_depth_target_is_refused(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(dict(policy=TINY, depth_target="deep")))
    with pytest.raises(ValueError, match="depth_target"):
        TrainConfig.from_file(path)
