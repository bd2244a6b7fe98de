"""Training scenes on a table: what the camera sees of a resting object, and no target grasp
through the table."""

from dataclasses import replace

import numpy as np
import pytest

from icgrasp_ros.geometry import transform_points
from icgrasp_ros.planning.refinement import above_plane
from icgrasp_ros.sim.executor import TABLE_PLANE
from icgrasp_ros.training.data import draw_batch, load_samples

DATASET = "data/grasps"
OBJECT = "proc/mug_000"
POS_SCALE = 0.1


@pytest.fixture(scope="module")
def samples():
    return load_samples(DATASET, [OBJECT], seed=0, progress=False, table=4)


def test_views_are_the_resting_object_seen_from_above(samples):
    (s,) = samples
    assert s.table
    for view in s.table:
        world = transform_points(view.pose, view.cloud)
        assert world[:, 2].min() > -0.005  # the object's points, the table cropped
        eye_side = world[:, 2].max() - world[:, 2].min()
        assert eye_side > 0.01 and len(view.cloud) >= 64
        assert 0 < view.allowed.sum() < len(view.allowed)  # the table rules some grasps out


def test_no_target_grasp_goes_through_the_table(samples):
    s = samples[0]
    one = [replace(s, table=[v]) for v in s.table]  # one view each: its cloud is known
    poses = np.tile(np.eye(4), (len(s.widths), 1, 1))
    poses[:, :3, :3], poses[:, :3, 3] = s.rotations, s.positions
    rng = np.random.default_rng(0)
    for sample in one:
        view = sample.table[0]
        through = ~above_plane(view.pose @ poses, s.widths, np.asarray(TABLE_PLANE))
        assert through.any()  # the test means something only where the table rules grasps out
        batch = draw_batch([sample], 4, 16, 10**6, POS_SCALE, 0.5, rng, table_fraction=1.0)
        centre = view.cloud.mean(0)
        for cloud in batch.clouds:  # every scene is the table view, whole
            np.testing.assert_allclose(cloud * POS_SCALE + centre, view.cloud, atol=1e-6)
        targets = batch.x1.p.numpy() * POS_SCALE + centre
        index = [np.argmin(np.linalg.norm(s.positions - q, axis=1)) for q in targets]
        np.testing.assert_allclose(s.positions[index], targets, atol=1e-5)
        assert not through[index].any()


def test_context_scenes_on_the_table_target_only_grasps_above_it(samples):
    s = samples[0]
    poses = np.tile(np.eye(4), (len(s.widths), 1, 1))
    poses[:, :3, :3], poses[:, :3, 3] = s.rotations, s.positions
    rng = np.random.default_rng(0)
    for view in s.table:
        through = ~above_plane(view.pose @ poses, s.widths, np.asarray(TABLE_PLANE))
        batch = draw_batch(
            [replace(s, table=[view])], 6, 8, 10**6, POS_SCALE, 0.5, rng, 16, table_fraction=1.0
        )
        assert batch.context_mask.any()  # context was drawn: the scenes are region scenes
        centre = view.cloud.mean(0)
        targets = batch.x1.p.numpy() * POS_SCALE + centre
        index = [np.argmin(np.linalg.norm(s.positions - q, axis=1)) for q in targets]
        np.testing.assert_allclose(s.positions[index], targets, atol=1e-5)
        assert not through[index].any()


def test_without_table_scenes_the_batches_are_unchanged():
    plain = load_samples(DATASET, [OBJECT], seed=0, progress=False)
    with_table = load_samples(DATASET, [OBJECT], seed=0, progress=False, table=2)
    for max_context in (0, 16):  # plain and region-steering batches
        a, b = (
            draw_batch(s, 3, 4, 256, POS_SCALE, 0.5, np.random.default_rng(1), max_context)
            for s in (plain, with_table)
        )
        for x, y in zip(a.clouds, b.clouds):
            np.testing.assert_array_equal(x, y)
        np.testing.assert_array_equal(a.x1.p.numpy(), b.x1.p.numpy())
        if max_context:
            np.testing.assert_array_equal(a.context_x.p.numpy(), b.context_x.p.numpy())


def test_view_plane_is_the_table_top_in_the_object_frame(samples):
    for view in samples[0].table:
        on_table = transform_points(view.pose, view.cloud)
        below = view.cloud @ view.plane[:3] + view.plane[3]
        np.testing.assert_allclose(below, on_table[:, 2], atol=1e-9)


def test_with_a_support_margin_table_scenes_show_the_table(samples):
    rng = np.random.default_rng(0)
    view = samples[0].table[0]
    one = [replace(samples[0], table=[view])]
    for margin, share in ((0.0, 0.0), (0.03, 1 / 3)):
        batch = draw_batch(
            one, 2, 4, 10**6, POS_SCALE, 0.5, rng, table_fraction=1.0, support_margin=margin
        )
        for cloud in batch.clouds:
            seen = cloud * POS_SCALE  # centred: the plane's offset moves with the centre
            height = seen @ view.plane[:3] + view.plane[3] - view.cloud.mean(0) @ view.plane[:3]
            flat = np.abs(height - height.min()) < 1e-9
            assert abs(flat.mean() - share) < 0.02


def test_edge_artefacts_reach_the_training_views(samples):
    mixed = load_samples(DATASET, [OBJECT], seed=0, progress=False, table=4, edge_mix=1.0)[0]
    first, other = samples[0].table[0], mixed.table[0]
    np.testing.assert_array_equal(first.pose, other.pose)  # the same resting pose
    assert first.cloud.shape != other.cloud.shape or not np.allclose(first.cloud, other.cloud)
    world = transform_points(other.pose, other.cloud)
    assert world[:, 2].min() > -0.005  # never under the table (2 mm depth noise aside)


def test_a_table_clearance_keeps_only_grasps_that_far_above_the_table(samples):
    clearance = 0.01
    (s,) = samples
    (kept,) = load_samples(
        DATASET, [OBJECT], seed=0, progress=False, table=4, table_clearance=clearance
    )
    poses = np.tile(np.eye(4), (len(s.widths), 1, 1))
    poses[:, :3, :3], poses[:, :3, 3] = s.rotations, s.positions
    grazing = 0
    for view, near in zip(s.table, kept.table):
        np.testing.assert_array_equal(view.pose, near.pose)  # the same resting pose
        assert not (near.allowed & ~view.allowed).any()  # a subset of the grasps above it
        grazing += (view.allowed & ~near.allowed).sum()
        lowered = view.pose.copy()
        lowered[2, 3] -= clearance  # the object lowered: the table raised by the clearance
        np.testing.assert_array_equal(
            near.allowed, above_plane(lowered @ poses, s.widths, np.asarray(TABLE_PLANE))
        )
    assert grazing  # the clearance rules out grasps the table alone allows
