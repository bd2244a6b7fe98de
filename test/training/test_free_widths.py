"""The free-width training target: the widest opening the fingers sweep without collision."""

import numpy as np
import pytest
import yaml
from tiny_policy import TINY

from icgrasp_ros.geometry import gripper
from icgrasp_ros.sim import dataset
from icgrasp_ros.sim.executor import GraspExecutor, Scene
from icgrasp_ros.sim.objects import load_object
from icgrasp_ros.training import data
from icgrasp_ros.training.data import FREE_STEP, free_widths, load_samples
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
    monkeypatch.setattr(data, "FREE_CACHE", tmp_path / "cache")
    path = dataset.file_for(out, OBJECT)
    first = data.cached_free_widths(path, ex, grasps.poses, grasps.widths)
    assert len(list((tmp_path / "cache").iterdir())) == 1
    again = data.cached_free_widths(path, ex, grasps.poses, grasps.widths * 0)  # from the cache
    np.testing.assert_array_equal(first, again)


def test_training_samples_take_the_free_widths_only_when_asked(mug, tmp_path, monkeypatch):
    out, ex, grasps = mug
    monkeypatch.setattr(data, "FREE_CACHE", tmp_path / "cache")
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
