"""The MuJoCo executor tells success from its failure modes (``executor.REASONS``)."""

import numpy as np
import pytest
from conftest import BOX_SIZE

from icgrasp_ros.bench.sim import PROTOCOL_VARIANTS
from icgrasp_ros.geometry import gripper, make_pose, random_rotations
from icgrasp_ros.sim.camera import DepthCamera, capture_cloud
from icgrasp_ros.sim.executor import GraspExecutor, Scene, settle_on_table

# approach -z world, close along world x
TOP_DOWN = np.array([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]])
BOX_TOP = BOX_SIZE[2]


def top_down(center, R=TOP_DOWN):
    """Gripper-base pose whose TCP sits at ``center``."""
    return make_pose(R, np.asarray(center, float) - R[:, 2] * gripper.TCP_Z)


@pytest.fixture
def on_table(box):
    return GraspExecutor(
        Scene(box, make_pose(np.eye(3), np.array([0, 0, BOX_SIZE[2] / 2])), table=True)
    )


def test_grasp_across_short_side_holds(on_table):
    r = on_table.execute(top_down([0, 0, BOX_TOP - 0.02]), 0.05)
    assert r.success and r.reason == "ok"
    assert r.lift_height > 0.05 and r.drift < 0.02


def test_grasp_beside_the_box_is_no_contact(on_table):
    r = on_table.execute(top_down([0, BOX_SIZE[1] / 2 + 0.05, BOX_TOP - 0.02]), 0.05)
    assert not r.success and r.reason == "no_contact"


def test_palm_inside_box_is_collision(on_table):
    r = on_table.execute(top_down([0, 0, BOX_TOP - 0.07]), 0.05)
    assert r.reason == "collision"


def test_side_wider_than_opening_fails(on_table):
    # close along world y (12 cm)
    across_long_side = np.array([[0, 1.0, 0], [1.0, 0, 0], [0, 0, -1.0]])
    r = on_table.execute(top_down([0, 0, BOX_TOP - 0.02], across_long_side), gripper.MAX_WIDTH)
    assert not r.success


def test_gripper_table_collision(on_table):
    r = on_table.execute(top_down([0.2, 0, 0.0]), 0.05)  # fingertips below the table surface
    assert r.reason == "collision"


def test_floating_grasp_holds(box):
    ex = GraspExecutor(Scene(box, np.eye(4), table=False))
    assert ex.execute(top_down([0, 0, 0.02]), 0.05).success


def test_approach_is_plus_z_and_closing_is_plus_minus_x_in_sim(box):
    """Read the finger geoms back from MuJoCo for a random hand pose and opening."""
    rng = np.random.default_rng(3)
    ex = GraspExecutor(Scene(box, make_pose(np.eye(3), np.array([1.0, 1.0, 0.04])), table=True))
    R = random_rotations(1, rng)[0]
    T = make_pose(R, np.array([0.1, -0.2, 0.5]))
    width = 0.06
    ex._reset(T, width)
    d, m = ex.data, ex.model
    local = [(d.geom_xpos[g] - T[:3, 3]) @ R for g in ex.finger_geoms]
    half = width / 2 + gripper.FINGER_THICK / 2
    np.testing.assert_allclose(local[0], [half, 0, gripper.FINGER_CENTER_Z], atol=1e-9)
    np.testing.assert_allclose(local[1], [-half, 0, gripper.FINGER_CENTER_Z], atol=1e-9)
    # closing moves the fingers towards each other along the hand's x axis
    d.ctrl[3:5] = -10.0
    import mujoco

    mujoco.mj_step(m, d, nstep=50)
    after = [(d.geom_xpos[g] - T[:3, 3]) @ R for g in ex.finger_geoms]
    assert after[0][0] < local[0][0] - 0.005 and after[1][0] > local[1][0] + 0.005
    np.testing.assert_allclose([a[1:] for a in after], [l[1:] for l in local], atol=1e-6)


def test_pad_positions_match_tcp():
    pads = gripper.pad_positions(0.04)
    np.testing.assert_allclose(pads, [[0.02, 0, gripper.TCP_Z], [-0.02, 0, gripper.TCP_Z]])
    assert gripper.query_positions(np.array([0.02, 0.03])).shape == (2, 4, 3)


def test_executor_is_deterministic(box):
    ex = GraspExecutor(Scene(box, np.eye(4), table=False))
    rng = np.random.default_rng(0)
    poses = [top_down(np.array([0, 0, 0.02]) + rng.normal(0, 0.01, 3)) for _ in range(4)]
    first = [ex.execute(T, 0.05) for T in poses]
    again = [ex.execute(T, 0.05) for T in poses]
    fresh = GraspExecutor(Scene(box, np.eye(4), table=False)).execute_many(
        np.array(poses), np.full(4, 0.05)
    )
    assert first == again == fresh


def test_nonfinite_grasp_is_rejected_not_crashing(box):
    ex = GraspExecutor(Scene(box, np.eye(4), table=False))
    T = top_down([0, 0, 0.02])
    T[0, 3] = np.nan
    assert ex.execute(T, 0.05).reason == "collision"


def test_camera_cloud_lies_on_the_surface(box):
    rng = np.random.default_rng(1)
    R = random_rotations(1, rng)[0]
    pose = settle_on_table(box, R)
    ex = GraspExecutor(Scene(box, pose, table=True))
    cloud = capture_cloud(ex, 1, rng, DepthCamera(width=80, height=60))
    assert len(cloud) > 100
    local = (cloud - pose[:3, 3]) @ pose[:3, :3]
    half = np.array(BOX_SIZE) / 2
    # on the boundary of the box: the largest normalised coordinate is exactly on a face
    outside = np.max(np.abs(local) - half, axis=1)
    assert np.abs(outside).max() < 1e-4
    # a single view sees at most three faces of a box (points on edges aside)
    on_face = np.abs(np.abs(local) - half) < 1e-4
    counts = [
        np.sum(on_face[:, i] & (np.sign(local[:, i]) == s)) for i in range(3) for s in (-1, 1)
    ]
    assert 1 <= sum(c > 0.05 * len(local) for c in counts) <= 3


def test_camera_noise_is_seeded(box):
    ex = GraspExecutor(Scene(box, make_pose(np.eye(3), np.array([0, 0, 0.04])), table=True))
    cam = DepthCamera(width=40, height=30, noise_std=0.002)
    a = capture_cloud(ex, 2, np.random.default_rng(5), cam)
    b = capture_cloud(ex, 2, np.random.default_rng(5), cam)
    np.testing.assert_array_equal(a, b)


def test_edge_pixels_fly_towards_the_table_behind_them_and_nowhere_else(box):
    """With edge mixing, only points on the object's silhouette move, each along its ray to a
    depth between the object and the table; without it the view is unchanged."""
    pose = make_pose(np.eye(3), np.array([0, 0, BOX_SIZE[2] / 2]))
    ex = GraspExecutor(Scene(box, pose, table=True))
    eye, centre = np.array([0.3, 0.1, 0.25]), pose[:3, 3]
    plain = DepthCamera(width=80, height=60).capture(ex, eye, centre, np.random.default_rng(0))
    again = DepthCamera(width=80, height=60, edge_mix=0.0).capture(ex, eye, centre)
    np.testing.assert_array_equal(plain, again)
    mixed = DepthCamera(width=80, height=60, edge_mix=1.0).capture(
        ex, eye, centre, np.random.default_rng(0)
    )
    assert mixed.shape == plain.shape  # the same rays hit the object
    moved = np.linalg.norm(mixed - plain, axis=1) > 1e-9
    assert 0 < moved.sum() < 0.3 * len(plain)  # the silhouette only
    farther = np.linalg.norm(mixed - eye, axis=1) - np.linalg.norm(plain - eye, axis=1)
    assert np.all(farther[moved] > 0)  # towards the table behind
    local = np.abs(mixed[moved] - centre) - np.array(BOX_SIZE) / 2
    assert np.mean(local.max(axis=1) > 1e-3) > 0.5  # most leave the box's surface
    assert mixed[:, 2].min() > -1e-6  # never under the table


def test_settled_pose_rests_on_table(box):
    pose = settle_on_table(box, random_rotations(1, np.random.default_rng(2))[0])
    corners = (box.parts[0] @ pose[:3, :3].T) + pose[:3, 3]
    assert abs(corners[:, 2].min()) < 0.003
    # a box at rest lies on a face: one of its axes is vertical
    assert np.abs(pose[:3, :3][2]).max() > 0.99


def test_pads_chatter_on_a_held_object_and_the_window_sees_through_it():
    """A centred top-down pinch of a procedural box: the box rises with the hand and stays in it,
    while single control steps of the final phase show a pad off it (the chatter a one-step
    check mistook for drops); the executor calls it held."""
    from icgrasp_ros.sim.objects import load_object

    obj = load_object("proc/box_004")
    ex = GraspExecutor(Scene(obj, np.eye(4), table=False))
    steps = []
    touching = ex._fingers_touching
    ex._fingers_touching = lambda: steps.append(touching()) or steps[-1]
    top = np.vstack(obj.parts)[:, 2].max()
    r = ex.execute(top_down([0, 0, top - 0.015]), gripper.MAX_WIDTH)
    final = steps[-ex.protocol.window_steps() :]
    assert r.success and r.drift < 0.005 and r.lift_height > 0.09
    assert not all(left and right for left, right in final), (
        "no chatter: the window is not exercised"
    )
    one_step = GraspExecutor(
        Scene(obj, np.eye(4), table=False), PROTOCOL_VARIANTS["one_step_touch"]
    )
    assert one_step.execute(top_down([0, 0, top - 0.015]), gripper.MAX_WIDTH).success == all(
        final[-1]
    )


def test_touch_window_counts_a_pad_that_touched_at_any_step(box):
    ex = GraspExecutor(Scene(box, np.eye(4), table=False))
    ex._touches = [(False, True), (True, False), (False, True)]
    assert ex._fingers_touched() == (True, True)
    ex._touches = [(False, True)] * ex.protocol.window_steps()
    assert ex._fingers_touched() == (False, True)
