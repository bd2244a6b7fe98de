"""Cluttered tables in the twin: neighbours at their gaps, seen by the camera, struck by hand."""

import mujoco
import numpy as np
import pytest
from conftest import BOX_SIZE, box_object
from scipy.spatial import cKDTree

from icgrasp_ros.geometry import gripper, make_pose
from icgrasp_ros.sim.camera import OBJECT, TABLE, RobotView
from icgrasp_ros.sim.clutter import ClutterSettings, cluttered, place_neighbours
from icgrasp_ros.sim.executor import NEIGHBOUR, GraspExecutor, Scene

TOP_DOWN = np.array([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]])  # approach -z, close along x
BOX_POSE = make_pose(np.eye(3), np.array([0, 0, BOX_SIZE[2] / 2]))


def top_down(center) -> np.ndarray:
    return make_pose(TOP_DOWN, np.asarray(center, float) - TOP_DOWN[:, 2] * gripper.TCP_Z)


def beside(gap_x: float) -> tuple:
    """A second box standing ``gap_x`` (m) beyond the target's +x face."""
    neighbour = box_object()
    x = BOX_SIZE[0] + gap_x
    return ((neighbour, make_pose(np.eye(3), np.array([x, 0, BOX_SIZE[2] / 2]))),)


def test_neighbours_stand_at_their_drawn_gaps_and_apart():
    target, others = box_object(), [box_object((0.04, 0.04, 0.1)), box_object((0.07, 0.05, 0.05))]
    settings = ClutterSettings(neighbours=(3, 3), gap=(0.01, 0.03))
    placed = place_neighbours(target, BOX_POSE, others, settings, np.random.default_rng(0))
    assert len(placed) == 3
    rng = np.random.default_rng(5)
    surface = lambda obj, pose: obj.sample_surface(4000, rng)[0] @ pose[:3, :3].T + pose[:3, 3]
    near = cKDTree(surface(target, BOX_POSE))
    for p in placed:
        assert 0.01 <= p.gap <= 0.03
        gap = near.query(surface(p.obj, p.pose))[0].min()
        assert abs(gap - p.gap) < 0.004  # sampled surfaces: a few mm apart
        assert abs(p.pose[2, 3] - np.vstack(p.obj.parts)[:, 2].max()) < 0.05  # on the table


def test_the_scene_camera_labels_table_target_and_neighbours():
    ex = GraspExecutor(Scene(box_object(), BOX_POSE, True, beside(0.03)))
    points, labels = RobotView().capture_scene(ex, np.random.default_rng(0))
    assert {OBJECT, TABLE} <= set(labels.tolist())
    assert 1 in labels  # the neighbour, labelled k + 1
    half = np.array(BOX_SIZE) / 2 + 0.01  # the boxes grown by the depth noise
    on_target = np.abs(points[labels == OBJECT] - BOX_POSE[:3, 3]) <= half
    on_neighbour = np.abs(points[labels == 1] - beside(0.03)[0][1][:3, 3]) <= half
    assert on_target.all() and on_neighbour.all()
    assert np.abs(points[labels == TABLE][:, 2]).max() < 0.01


def test_a_grasp_that_strikes_a_neighbour_fails_as_neighbour():
    grasp = top_down([0, 0, BOX_SIZE[2] - 0.02])
    alone = GraspExecutor(Scene(box_object(), BOX_POSE, True))
    assert alone.execute(grasp, 0.05).success
    # 5 mm beyond the target's face the finger (1 cm thick, opened 3 cm past it) lands in it
    crowded = GraspExecutor(Scene(box_object(), BOX_POSE, True, beside(0.005)))
    result = crowded.execute(grasp, 0.05)
    assert not result.success and result.reason == NEIGHBOUR
    # 5 cm away it is no obstacle
    assert (
        GraspExecutor(Scene(box_object(), BOX_POSE, True, beside(0.05)))
        .execute(grasp, 0.05)
        .success
    )


def test_a_neighbour_is_a_free_body_the_hand_can_push():
    ex = GraspExecutor(cluttered(Scene(box_object(), BOX_POSE, True), []))
    assert not ex.neighbour_geoms
    ex = GraspExecutor(Scene(box_object(), BOX_POSE, True, beside(0.05)))
    q = ex.q_neighbours[0]
    ex.park()
    start = ex.data.qpos[q : q + 3].copy()
    np.testing.assert_allclose(start, beside(0.05)[0][1][:3, 3], atol=1e-9)
    ex.data.qvel[ex.model.jnt_dofadr[ex.model.joint("neighbour0").id]] = 0.5  # a push along x
    mujoco.mj_step(ex.model, ex.data, nstep=100)
    assert ex.data.qpos[q] > start[0] + 0.01


@pytest.mark.parametrize("settings", [dict(neighbours=(3, 2)), dict(gap=(0.0, 0.02))])
def test_bad_clutter_settings_are_refused(settings):
    with pytest.raises(ValueError):
        ClutterSettings(**settings)
