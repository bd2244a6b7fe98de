"""Grasps against the rest of the scene: each hand volume, the margin, the plane, the stage."""

import numpy as np
import pytest
import torch
from tiny_policy import tiny_config

from icgrasp_ros.geometry import gripper, make_pose
from icgrasp_ros.model.policy import GraspPolicy
from icgrasp_ros.planning.context_store import ContextStore
from icgrasp_ros.planning.planner import GraspPlanner
from icgrasp_ros.planning.refinement import OPEN_MARGIN
from icgrasp_ros.planning.scene_collision import (
    CLEAR,
    DROPPED,
    REASONS,
    VOXEL,
    scene_collisions,
    voxel_centres,
)

WIDTH = 0.04
OPENING = WIDTH + OPEN_MARGIN
POSE = np.eye(4)[None]
CORRIDOR, CLEARANCE = 0.05, 0.003


def patch(centre, half=0.004, n=6) -> np.ndarray:
    """A dense cube of points (a neighbour's corner) about ``centre`` (gripper frame)."""
    g = np.linspace(-half, half, n)
    return np.stack(np.meshgrid(g, g, g), -1).reshape(-1, 3) + np.asarray(centre)


def reason(points: np.ndarray, plane=None, corridor=CORRIDOR) -> str:
    code = scene_collisions(
        voxel_centres(points), POSE, np.array([WIDTH]), corridor, CLEARANCE, plane
    )[0]
    return "clear" if code == CLEAR else REASONS[code]


def test_a_neighbour_in_the_closing_volume_is_found_and_one_a_centimetre_clear_is_not():
    between = patch([0.0, 0.0, gripper.TCP_Z], half=0.003)
    assert reason(between) == "closing"
    # the same block moved out along the jaw axis: its inner face 1 cm beyond the finger
    outside = OPENING / 2 + gripper.FINGER_THICK + 0.01 + 0.003
    assert reason(between + [outside, 0, 0]) == "clear"
    # and 2 mm from the finger's outer face it strikes the finger
    assert reason(between + [outside - 0.008, 0, 0]) == "fingers"


def test_palm_and_corridor_each_have_their_reason():
    assert reason(patch([0.08, 0.0, gripper.PALM_CENTER[2]])) == "palm"
    behind = patch([0.0, 0.0, -0.03])
    assert reason(behind) == "corridor"
    assert reason(behind, corridor=0.0) == "clear"


def test_the_corridor_must_stay_above_the_support_plane():
    # approach along +z from below a plane at z = -0.02: the corridor runs down through it
    plane = np.array([0.0, 0.0, 1.0, 0.02])
    assert reason(np.zeros((0, 3)), plane) == "corridor"
    assert reason(np.zeros((0, 3)), plane, corridor=0.01) == "clear"


def test_every_grasp_is_judged_on_its_own_pose():
    poses = np.stack([np.eye(4), make_pose(np.eye(3), np.array([1.0, 0.0, 0.0]))])
    points = patch([1.0, 0.0, gripper.TCP_Z], half=0.003)
    codes = scene_collisions(voxel_centres(points), poses, np.full(2, WIDTH), 0.05, 0.003)
    assert codes.tolist() == [CLEAR, REASONS.index("closing")]


@pytest.fixture(scope="module")
def planner():
    torch.manual_seed(0)
    policy = GraspPolicy(tiny_config(flow_steps=2)).eval()
    return GraspPlanner(policy, ContextStore(None), context_size=0, scene_collision=True)


def test_the_collide_stage_drops_grasps_that_strike_the_rest_by_reason(planner):
    rng = np.random.default_rng(0)
    target = rng.normal(0, 0.02, (512, 3))
    free = planner.plan(target, 16, 2, 0)
    assert "collide" in free.trace.names() and not free.trace["collide"].dropped
    # a neighbour's corner between the pads of each of the three best grasps
    tcp = gripper.tcp_positions(free.poses[:3])
    struck = planner.plan(target, 16, 2, 0, obstacles=np.concatenate([patch(c) for c in tcp]))
    record = struck.trace["collide"]
    assert record.dropped.get(DROPPED["closing"], 0) >= 3
    assert record.grasps_in == record.grasps_out + sum(record.dropped.values())
    kept = gripper.tcp_positions(struck.poses)
    assert np.linalg.norm(kept[:, None] - tcp[None], axis=-1).min() > 0.003


def test_every_point_lies_within_half_a_voxel_diagonal_of_a_voxel_centre():
    points = np.random.default_rng(1).uniform(-0.02, 0.02, (800, 3))
    centres = voxel_centres(points)
    assert len(centres) <= len(points) and len(np.unique(centres, axis=0)) == len(centres)
    gap = np.linalg.norm(points[:, None] - centres[None], axis=-1).min(1)
    assert gap.max() <= VOXEL * np.sqrt(3) / 2 + 1e-12
    # each centre is the centre of a cell of the grid on the points' corner
    cells = (centres - points.min(0)) / VOXEL - 0.5
    np.testing.assert_allclose(cells, np.round(cells), atol=1e-9)
