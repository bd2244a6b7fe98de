"""Dataset build of two objects end to end: files, format, resume, shards."""

import numpy as np
import pytest

from icgrasp_ros.sim import dataset
from icgrasp_ros.sim.executor import GraspExecutor, Scene

SMALL = dataset.BuildConfig(max_grasps=20, max_candidates=150, pairs_per_round=40)


def test_build_two_objects_end_to_end(tmp_path):
    names = ["proc/box_000", "rand/0168"]
    rows = dataset.build(names, tmp_path, SMALL, workers=1, progress=False)
    assert {r["name"] for r in rows} == set(names)
    good = dataset.load_object_grasps(dataset.file_for(tmp_path, "proc/box_000"))
    assert good.error == "" and 0 < len(good.grasps) <= SMALL.max_grasps
    assert good.candidates <= SMALL.max_candidates and good.successes >= len(good.grasps)
    assert np.allclose(np.linalg.det(good.grasps.poses[:, :3, :3]), 1, atol=1e-5)
    broken = dataset.load_object_grasps(dataset.file_for(tmp_path, "rand/0168"))
    assert "rand/0168" in broken.error and len(broken.grasps) == 0
    # stored grasps really hold when executed again from the file
    from icgrasp_ros.sim.objects import load_object

    ex = GraspExecutor(Scene(load_object("proc/box_000"), np.eye(4), table=False))
    results = ex.execute_many(good.grasps.poses[:5], good.grasps.widths[:5])
    assert sum(r.success for r in results) >= 4
    # resume: nothing left to do
    assert dataset.build(names, tmp_path, SMALL, progress=False) == []
    stats = dataset.family_stats(dataset.dataset_rows(tmp_path))
    assert stats["box"]["graspable"] == 1 and stats["random_urdfs"]["rejected"] == 1
    assert "| box |" in dataset.stats_table(stats)


def test_corrupted_file_is_a_clear_error(tmp_path):
    path = tmp_path / "x.npz"
    path.write_bytes(b"not a zip")
    with pytest.raises(ValueError, match="x.npz"):
        dataset.load_object_grasps(path)


def test_shards_partition_the_objects():
    names = [f"rand/{i:04d}" for i in range(10)]
    parts = [dataset.shard(names, f"{i}/3") for i in range(3)]
    assert sorted(sum(parts, [])) == names
    with pytest.raises(ValueError):
        dataset.shard(names, "3/3")
