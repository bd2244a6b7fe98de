"""Registration (planning.registration, planning.alignment): the motion between two views
of an object, on a support, batched as alone."""

from pathlib import Path

import numpy as np
import pytest
from motions import moved_points as moved
from motions import random_motion as motion

from icgrasp_ros.geometry import gripper, make_pose, random_rotations, rotation_angle_between
from icgrasp_ros.planning.alignment import SETTINGS
from icgrasp_ros.planning.context_transfer import carry_grasps
from icgrasp_ros.planning.refinement import above_plane, turnable_above_plane
from icgrasp_ros.planning.registration import (
    Registration,
    feasible_choice,
    register,
    register_entries,
)
from icgrasp_ros.sim.dataset import file_for, load_object_grasps
from icgrasp_ros.sim.objects import load_object

DATASET = Path(__file__).resolve().parents[2] / "data" / "grasps"


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_registration_recovers_the_motion_between_two_samplings(views, seed):
    a, b = views
    Q = motion(seed)
    reg = register(a, moved(b, Q), seed)
    assert rotation_angle_between(reg.T[None, :3, :3], Q[None, :3, :3])[0] < np.radians(12)
    # where the object's points land, not just the matrices
    assert np.linalg.norm(moved(a, reg.T) - moved(a, Q), axis=1).mean() < 0.01
    assert reg.residual < 0.01


def test_registration_picks_the_right_side_of_a_near_symmetric_object():
    """rand/0885's other side fits within a fraction of a millimetre: the exact two-way decision
    lands a grasp's fingertip centre within 1 cm for all 12 of these motions, where the 4 mm voxel
    score alone chose right for 7 (on harder shapes it gains less: rand/0816 7 against 6)."""
    name = "rand/0885"
    obj = load_object(name)
    rng = np.random.default_rng(0)
    a, b = obj.sample_surface(2048, rng)[0], obj.sample_surface(2048, rng)[0]
    grasps = load_object_grasps(file_for(DATASET, name)).grasps
    right = 0
    for seed in range(12):
        Q = motion(seed)
        focus = gripper.tcp_positions(grasps.poses[seed * 7 % len(grasps.poses)][None])[0]
        T = register(a, moved(b, Q), seed, focus).T
        right += np.linalg.norm(moved(focus[None], T) - moved(focus[None], Q)) < 0.01
    assert right >= 10


def test_a_near_equal_alternative_that_keeps_the_grasp_off_the_table_replaces_the_best():
    """A symmetric shape about the grasp: the best motion sends the grasp through the table
    (z < 0), an alternative fits the grasp's surroundings about as well and keeps it above."""
    grasp = make_pose(np.diag([1.0, -1.0, -1.0]), [0.0, 0.0, 0.2])  # top-down, above z = 0
    # upside down: through it
    flip = make_pose(np.diag([1.0, -1.0, -1.0]), [0.0, 0.0, 0.0])
    table = np.array([0.0, 0.0, 1.0, 0.0])
    feasible = lambda P, W: turnable_above_plane(P, W, table)
    assert (
        not feasible((flip @ grasp)[None], np.array([0.05]))[0]
        and feasible(grasp[None], np.array([0.05]))[0]
    )
    bound = SETTINGS.symmetry_slack * 0.002 + SETTINGS.focus_tolerance
    best = Registration(flip, 0.001, 0.002, (Registration(np.eye(4), 0.003, bound - 1e-4),))
    assert np.array_equal(feasible_choice(best, grasp, 0.05, feasible).T, np.eye(4))
    far = Registration(flip, 0.001, 0.002, (Registration(np.eye(4), 0.003, bound + 1e-4),))
    # the grasp's surroundings fit worse
    assert feasible_choice(far, grasp, 0.05, feasible) is far
    none = Registration(flip, 0.001, 0.002, (Registration(flip, 0.001, 0.002),))
    # nothing better: as registered
    assert feasible_choice(none, grasp, 0.05, feasible) is none
    poses, _ = carry_grasps([best], grasp[None], np.array([0.05]), feasible)
    np.testing.assert_allclose(poses[0], grasp)


def mug_on_table(rotation):
    """proc/mug_001 settled on the sim's table from ``rotation``: its scene, and the first
    verified handle grasp above the table (world frame) with its width (1,)."""
    from icgrasp_ros.sim.executor import GraspExecutor, Scene, settle_on_table
    from icgrasp_ros.sim.regions import grasp_hits, task_region_mask

    obj = load_object("proc/mug_001")
    pose = settle_on_table(obj, rotation)
    surface, _ = obj.sample_surface(2000, np.random.default_rng(0))
    grasps = load_object_grasps(file_for(DATASET, "proc/mug_001")).grasps
    on_handle = grasp_hits(
        surface, task_region_mask(obj, surface, "handle"), grasps.poses, grasps.widths
    )
    world = pose @ grasps.poses[on_handle]
    i = np.flatnonzero(above_plane(world, grasps.widths[on_handle], [0.0, 0.0, 1.0, 0.0]))[0]
    return (
        GraspExecutor(Scene(obj, pose, table=True)),
        world[i],
        grasps.widths[on_handle][i : i + 1],
    )


def test_on_a_support_an_unmoved_object_is_registered_where_it_lies():
    """Two camera views of a mug that did not move: plain registration lays the first view's
    visible side on the second's (the handle grasp lands 4.6 cm off); on a support the motion
    that leaves the mug where it lies is decided on too, and wins."""
    from icgrasp_ros.geometry.point_cloud import downsample
    from icgrasp_ros.sim.camera import DepthCamera, capture_cloud

    rng = np.random.default_rng([1, 0])
    scene, grasp, width = mug_on_table(random_rotations(1, rng)[0])
    first = downsample(capture_cloud(scene, 1, rng, DepthCamera(noise_std=0.001)), 2048, rng)
    second = capture_cloud(scene, 1, rng, DepthCamera(noise_std=0.001))
    tcp = gripper.tcp_positions(grasp[None])
    off = lambda reg: np.linalg.norm(gripper.tcp_positions((reg.T @ grasp)[None]) - tcp)
    (plain,) = register_entries(second, [first], grasp[None], seed=0)
    table = lambda P, W: turnable_above_plane(P, W, np.array([0.0, 0.0, 1.0, 0.0]))
    (supported,) = register_entries(
        second, [first], grasp[None], seed=0, widths=width, feasible=table
    )
    assert off(plain) > 0.03 and off(supported) < 0.01
    # it keeps the grasp off the table: no twins
    assert len(supported.alternatives) < len(SETTINGS.symmetry_turns)
    never = lambda P, W: np.zeros(len(P), dtype=bool)
    (twinned,) = register_entries(
        second, [first], grasp[None], seed=0, widths=width, feasible=never
    )
    # twins never win the registration
    np.testing.assert_allclose(twinned.T, supported.T)
    # but join its alternatives
    assert len(twinned.alternatives) >= 3 * len(SETTINGS.symmetry_turns)


def test_on_a_support_opposite_single_views_of_an_unmoved_mug_register_where_it_lies():
    """An upright mug seen from opposite sides: the two views share little surface, and a plain
    two-way fit lays one shell on the other (the handle grasp lands 10 cm off). With the
    support's normal each view's camera side is known, the points one view could not see
    are no evidence, and the mug stays where it is."""
    from icgrasp_ros.sim.camera import DepthCamera

    scene, grasp, width = mug_on_table(np.eye(3))
    centre, camera = scene.scene.pose[:3, 3], DepthCamera(noise_std=0.001)
    eye = lambda azimuth: (
        centre
        + 0.5
        * np.array([np.cos(0.7) * np.cos(azimuth), np.cos(0.7) * np.sin(azimuth), np.sin(0.7)])
    )
    first = camera.capture(scene, eye(0.0), centre, np.random.default_rng(1))
    second = camera.capture(scene, eye(np.pi), centre, np.random.default_rng(2))
    table = lambda P, W: turnable_above_plane(P, W, np.array([0.0, 0.0, 1.0, 0.0]))
    off = lambda up: np.linalg.norm(
        gripper.tcp_positions(
            (
                register_entries(
                    second, [first], grasp[None], seed=0, widths=width, feasible=table, up=up
                )[0].T
                @ grasp
            )[None]
        )
        - gripper.tcp_positions(grasp[None])
    )
    assert off(None) > 0.05
    assert off(np.array([0.0, 0.0, 1.0])) < 0.005


def test_distance_field_pairs_are_the_nearest_points_to_the_voxel(views):
    import torch

    from icgrasp_ros.planning.alignment import DistanceField, exact_pairs

    a, _ = views
    field = DistanceField(a)
    queries = torch.as_tensor(
        a[::7] + np.random.default_rng(0).normal(0, 0.01, (len(a[::7]), 3)), dtype=torch.float32
    )[None]
    d_field, p_field = field.pairs(queries)
    d_exact, p_exact = exact_pairs(torch.as_tensor(a, dtype=torch.float32))(queries)
    # the query rounds to its voxel, the pair is one point of the nearest voxel
    slack = np.sqrt(3) * SETTINGS.voxel
    assert torch.all((d_field - d_exact).abs() <= slack)
    assert torch.all(torch.linalg.norm(queries - p_field, dim=-1) <= d_exact + 2 * slack)


def test_exact_pairs_are_the_brute_force_nearest_points():
    import torch

    from icgrasp_ros.planning.alignment import exact_pairs

    rng = np.random.default_rng(4)
    target = torch.as_tensor(rng.normal(0, 0.05, (500, 3)), dtype=torch.float32)
    queries = torch.as_tensor(rng.normal(0, 0.06, (3, 40, 3)), dtype=torch.float32)
    d, p = exact_pairs(target)(queries)
    brute_d, brute_i = torch.cdist(queries, target.expand(3, -1, -1)).min(-1)
    assert d.shape == (3, 40) and p.shape == (3, 40, 3)
    assert torch.allclose(d, brute_d, atol=1e-6) and torch.equal(p, target[brute_i])


def test_entries_register_the_same_batched_as_alone(views):
    """register_entries runs all entries' stages in one batch (grouped by subset sizes): each
    entry must land as it does registered on its own, a small cloud (smaller subsets, its own
    group) included; a batch that mixed entries' points or candidates would move them."""
    from icgrasp_ros.planning.registration import (
        _register,
        prepare_source,
        prepare_target,
        register_entries,
    )

    a, b = views
    target = moved(b, motion(8))
    entries = [moved(a, motion(9)), moved(a[:200], motion(10)), moved(a, motion(11))]
    grasp = make_pose(np.eye(3), a[5] - np.array([0.0, 0.0, gripper.TCP_Z]))
    poses = np.stack([motion(9) @ grasp, motion(10) @ grasp, motion(11) @ grasp])
    batched = register_entries(target, entries, poses, seed=3)
    for i, (cloud, pose) in enumerate(zip(entries, poses)):
        source = prepare_source(
            cloud, np.random.default_rng([3, i]), gripper.tcp_positions(pose[None])[0]
        )
        alone = _register(prepare_target(target, np.random.default_rng(3)), [source])[0]
        assert (
            np.allclose(batched[i].T, alone.T, atol=1e-6)
            and abs(batched[i].residual - alone.residual) < 1e-7
        )


def test_distance_field_voxels_are_the_nearest_grid_voxels_clamped(views):
    """The field's flat voxel index (float arithmetic, one matmul) equals the integer rounding
    and clamping it replaced, for points inside and far outside the grid."""
    import torch

    from icgrasp_ros.planning.alignment import DistanceField

    a, _ = views
    field = DistanceField(a)
    pts = torch.as_tensor(
        np.random.default_rng(5).uniform(a.min(0) - 0.2, a.max(0) + 0.2, (4000, 3)),
        dtype=torch.float32,
    )
    top = field.top.long()
    i = torch.minimum(((pts - field.lo) / SETTINGS.voxel).round().long().clamp(min=0), top)
    expected = (i * torch.tensor([(top[1] + 1) * (top[2] + 1), top[2] + 1, 1])).sum(-1)
    assert torch.equal(field._voxel(pts), expected)
    # both clamps exercised
    assert (expected == 0).any() and (expected == field.field.numel() - 1).any()
