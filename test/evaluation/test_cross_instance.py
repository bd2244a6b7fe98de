"""Cross-instance region tasks: the context is made on another object, the region is carried."""

from pathlib import Path

import numpy as np
import pytest

from icgrasp_ros.evaluation.cross_instance import (
    SOURCE_INSTANCES,
    TARGET_INSTANCES,
    make_instance_tasks,
    make_stretch_tasks,
)
from icgrasp_ros.sim.objects import load_object, stretched
from icgrasp_ros.sim.procedural import parse_procedural_name
from icgrasp_ros.sim.regions import grasp_hits, named_region_mask

DATASET = Path(__file__).resolve().parents[2] / "data" / "grasps"


def test_a_stretch_scales_the_parts_and_keeps_the_named_regions():
    mug = load_object("proc/mug_003")
    scale = np.array([1.15, 0.9, 1.05])
    twin = stretched(mug, scale)
    assert twin.regions == mug.regions and twin.name.startswith("proc/mug_003*")
    np.testing.assert_allclose(twin.extents, mug.extents * scale)
    assert twin.mass == pytest.approx(mug.mass * np.prod(scale))
    # the handle of the twin is the stretched handle: the region travels with the stretch
    surface, _ = mug.sample_surface(1024, np.random.default_rng(0))
    for name in mug.regions:
        carried = named_region_mask(mug, surface, name)
        np.testing.assert_array_equal(named_region_mask(twin, surface * scale, name), carried)
    with pytest.raises(ValueError, match="positive"):
        stretched(mug, np.array([1.0, -1.0, 1.0]))


def test_stretch_tasks_show_the_twin_and_draw_the_context_on_the_original():
    tasks = make_stretch_tasks(["rand/0800", "rand/0801"], 3, seed=0, dataset_dir=DATASET)
    assert len(tasks) == 3
    for task in tasks:
        source, twin = task.source, task.scene.obj
        assert twin.name.startswith(source.name + "*")
        scale = twin.extents / source.extents
        assert np.all((scale > 0.849) & (scale < 1.151)) and not np.allclose(scale, 1.0)
        # the context grasps hit the region on the original's surface
        assert grasp_hits(
            task.surface / scale, task.region, task.grasp_poses, task.grasp_widths
        ).all()
        # the context clouds are the original's surface in other poses, not the twin's
        spread = lambda pts: np.linalg.eigvalsh(np.cov((pts - pts.mean(0)).T))
        clouds, _, _ = task.context(2)
        for cloud in clouds:
            to_source = np.abs(spread(cloud) - spread(task.surface / scale)).sum()
            assert to_source < np.abs(spread(cloud) - spread(task.surface)).sum()


def test_instance_tasks_pair_an_unseen_instance_with_a_training_one():
    tasks = make_instance_tasks(6, seed=0, dataset_dir=DATASET)
    assert len(tasks) == 6
    for task in tasks:
        (family, target), (other, source) = (
            parse_procedural_name(o.name) for o in (task.scene.obj, task.source)
        )
        assert family == other and target in TARGET_INSTANCES and source in SOURCE_INSTANCES
        assert task.region.any() and len(task.grasp_widths) >= 2
    # seeded
    again = make_instance_tasks(6, seed=0, dataset_dir=DATASET)
    assert [t.scene.seed for t in again] == [t.scene.seed for t in tasks]


def test_single_view_context_is_one_view_of_the_source_in_the_same_entry_poses():
    task = make_stretch_tasks(["rand/0800"], 1, seed=0, dataset_dir=DATASET)[0]
    full_clouds, full_poses, widths = task.context(3)
    clouds, poses, view_widths = task.context(3, view=True)
    np.testing.assert_array_equal(poses, full_poses)
    np.testing.assert_array_equal(widths, view_widths)
    for k, cloud in enumerate(clouds):
        Q = task._entry_pose(k)[0]
        local = (cloud - Q[:3, 3]) @ Q[:3, :3]
        # on the original's surface (1 mm depth noise), a view rather than the whole surface
        gap = np.min([np.max(local @ eq[:, :3].T + eq[:, 3], 1) for eq in task.source.planes], 0)
        assert np.abs(gap).max() < 0.006 and 64 < len(cloud) != len(full_clouds[k])
    # the scene's view lies on the twin in the scene pose (the original is 6 mm off somewhere)
    P = task.scene.pose
    local = (task.world_cloud(view=True) - P[:3, 3]) @ P[:3, :3]
    gap = lambda obj: np.min([np.max(local @ e[:, :3].T + e[:, 3], 1) for e in obj.planes], 0)
    assert np.abs(gap(task.scene.obj)).max() < 0.004 < np.abs(gap(task.source)).max()
