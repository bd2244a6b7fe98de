"""Clearance and the support plane (grasp_refinement.py): the plane check, and turning a grasp
through the table about its jaw axis so it closes on the same contacts from above."""

import numpy as np
import pytest

from icgrasp_ros.geometry import gripper, make_pose, random_rotations
from icgrasp_ros.planning.refinement import (
    OPEN_MARGIN,
    TURNS,
    _turned,
    above_plane,
    refine_against_cloud,
    turn_above_plane,
)

TABLE = np.array([0.0, 0.0, 1.0, 0.0])
FROM_BELOW = np.eye(3)  # approach +z: the palm under the table


def grasp_at(tcp: np.ndarray, R: np.ndarray) -> np.ndarray:
    return make_pose(R, tcp - gripper.TCP_Z * R[:, 2])


def contact_cloud(tcp: np.ndarray) -> np.ndarray:
    """A few points at the fingertip centre: enclosed by the pads, touching no box."""
    return tcp + np.random.default_rng(0).normal(0, 0.002, (20, 3))


def test_above_plane_checks_every_box_corner_at_the_executors_opening():
    rng = np.random.default_rng(0)
    poses = np.stack(
        [make_pose(R, rng.uniform(-0.1, 0.2, 3)) for R in random_rotations(2000, rng)]
    )
    widths = rng.uniform(0, gripper.MAX_WIDTH, 2000)
    corners_above = lambda T, w: np.all(
        (gripper.box_corners(w) @ T[:3, :3].T + T[:3, 3])[:, 2] >= 0
    )
    expected = [
        corners_above(T, min(w + OPEN_MARGIN, gripper.MAX_WIDTH)) for T, w in zip(poses, widths)
    ]
    at_width = [corners_above(T, w) for T, w in zip(poses, widths)]
    np.testing.assert_array_equal(above_plane(poses, widths, TABLE), expected)
    # any normal length
    np.testing.assert_array_equal(above_plane(poses, widths, 3 * TABLE), expected)
    # both kinds, and the opening matters
    assert 0 < np.sum(expected) < 2000 and expected != at_width


def test_a_grasp_from_under_the_table_is_turned_to_close_on_the_same_contacts():
    tcp = np.array([0.0, 0.0, 0.04])
    up = grasp_at(tcp, FROM_BELOW)
    assert not above_plane(up[None], np.array([0.04]), TABLE)[0]
    poses, ok = turn_above_plane(
        contact_cloud(tcp), up[None], np.array([0.04]), TABLE, np.random.default_rng(0)
    )
    assert ok[0] and above_plane(poses, np.array([0.04]), TABLE)[0]
    np.testing.assert_allclose(gripper.tcp_positions(poses)[0], tcp, atol=1e-9)  # same contacts:
    assert abs(poses[0, :3, 0] @ up[:3, 0]) > 1 - 1e-9  # same jaw axis
    # not from below
    assert poses[0, 2, 2] < 1e-9


def test_the_smallest_turn_that_clears_the_plane_is_taken():
    tcp = np.array([0.0, 0.0, 0.06])
    # approaching sideways and 30° upward: palm below; a turn of some TURNS brings it up
    c, s = np.cos(np.radians(30)), np.sin(np.radians(30))
    R = np.column_stack([[0, 1.0, 0], np.cross([c, 0, s], [0, 1.0, 0]), [c, 0, s]])
    T = grasp_at(tcp, R)
    w = np.array([0.03])
    assert not above_plane(T[None], w, TABLE)[0]
    poses, ok = turn_above_plane(contact_cloud(tcp), T[None], w, TABLE, np.random.default_rng(0))
    first = next(a for a in TURNS if above_plane(_turned(T[None], a), w, TABLE)[0])
    assert ok[0]
    np.testing.assert_allclose(poses[0], _turned(T[None], first)[0], atol=1e-12)


def test_a_grasp_no_turn_can_save_is_flagged_and_left_as_it_was():
    tcp = np.array([0.0, 0.0, -0.01])  # fingertip centre under the table
    T = grasp_at(tcp, np.diag([1.0, -1.0, -1.0]))
    poses, ok = turn_above_plane(
        contact_cloud(tcp), T[None], np.array([0.04]), TABLE, np.random.default_rng(0)
    )
    assert not ok[0]
    np.testing.assert_array_equal(poses[0], T)


def test_a_turn_into_the_cloud_is_not_taken():
    tcp = np.array([0.0, 0.0, 0.04])
    up = grasp_at(tcp, FROM_BELOW)
    # a tube about the jaw axis through the palm of every turn
    ring = [
        [x, 0.07 * np.cos(a), tcp[2] + 0.07 * np.sin(a)]
        for x in np.linspace(-0.1, 0.1, 21)
        for a in np.linspace(0, 2 * np.pi, 72, endpoint=False)
    ]
    cloud = np.vstack([contact_cloud(tcp), ring])
    _, ok = turn_above_plane(cloud, up[None], np.array([0.04]), TABLE, np.random.default_rng(0))
    assert not ok[0]
    _, ok = turn_above_plane(
        contact_cloud(tcp), up[None], np.array([0.04]), TABLE, np.random.default_rng(0)
    )
    assert ok[0]


@pytest.mark.parametrize("width", [0.0, 0.05, gripper.MAX_WIDTH])
def test_box_corners_span_the_palm_and_fingers(width):
    c = gripper.box_corners(width)
    assert c.shape == (24, 3)
    assert np.isclose(c[:, 0].max(), gripper.PALM_HALF[0])  # the palm is the widest part
    # fingers just outside the opening
    assert np.isclose(c[8:, 0].max(), width / 2 + gripper.FINGER_THICK)
    np.testing.assert_allclose(gripper.box_corners(np.array([width, width])), np.stack([c, c]))


def _grasps_near_a_box(rng: np.random.Generator, count: int, width_range: tuple[float, float]):
    """A box's cloud resting on the table (400 points) and ``count`` random grasps whose TCPs lie
    near it: (cloud, poses, widths)."""
    box = rng.uniform([-0.02, -0.03, 0.0], [0.02, 0.03, 0.05], (400, 3))
    tcps = box[rng.integers(len(box), size=count)] + rng.normal(0, 0.005, (count, 3))
    poses = np.stack([grasp_at(p, R) for p, R in zip(tcps, random_rotations(count, rng))])
    return box, poses, rng.uniform(*width_range, count)


def test_refinement_with_a_plane_keeps_only_variants_above_it():
    box, poses, widths = _grasps_near_a_box(np.random.default_rng(1), 600, (0.02, 0.06))
    free = refine_against_cloud(box, poses, widths)
    held = refine_against_cloud(box, poses, widths, TABLE)
    assert np.all(above_plane(held.poses[held.clear], held.widths[held.clear], TABLE))
    # it mattered
    assert not np.all(above_plane(free.poses[free.clear], free.widths[free.clear], TABLE))
    assert held.clear.sum() > 0


def test_clearance_counts_the_points_between_the_pads_of_the_kept_variant():
    tcp = np.array([0.0, 0.0, 0.3])
    down = np.diag([1.0, -1.0, -1.0])  # approach -z, from above
    # the second holds air
    poses = np.stack([grasp_at(tcp, down), grasp_at(tcp + [0.5, 0.0, 0.0], down)])
    refined = refine_against_cloud(contact_cloud(tcp), poses, np.full(2, 0.04))
    assert list(refined.clear) == [True, False]
    assert list(refined.enclosed) == [20, 0]


@pytest.mark.parametrize("bigger", [0, 1])
def test_ranking_puts_the_grasp_with_more_surface_between_the_pads_first(bigger):
    """Two grasps far apart (no consensus between them) on blobs of 60 and 15 points: the one on
    the larger blob ranks first, whichever it is."""
    from icgrasp_ros.planning.ranking import rank_against_cloud

    down = np.diag([1.0, -1.0, -1.0])
    tcps = [np.array([0.0, 0.0, 0.3]), np.array([0.3, 0.0, 0.3])]
    rng = np.random.default_rng(1)
    sizes = [60, 15] if bigger == 0 else [15, 60]
    cloud = np.concatenate([t + rng.normal(0, 0.002, (n, 3)) for t, n in zip(tcps, sizes)])
    poses = np.stack([grasp_at(t, down) for t in tcps])
    ranked, _, scores, clear = rank_against_cloud(cloud, poses, np.full(2, 0.04), seed=0)
    assert clear.all() and scores[0] > scores[1]
    np.testing.assert_allclose(gripper.tcp_positions(ranked[0]), tcps[bigger], atol=0.02)
    # with a context the affinity takes contact's place: equal affinity, equal scores
    _, _, scores, _ = rank_against_cloud(
        cloud, poses, np.full(2, 0.04), seed=0, affinity_of=lambda P, W: np.zeros(len(P))
    )
    assert scores[0] == scores[1]


def test_without_the_turn_grasps_through_the_plane_are_dropped_not_turned():
    from icgrasp_ros.planning.ranking import sample_above_plane

    tcp = np.array([0.0, 0.0, 0.04])
    from_above = grasp_at(tcp, np.diag([1.0, -1.0, -1.0]))  # approach -z, palm up
    poses, widths = np.stack([grasp_at(tcp, FROM_BELOW), from_above]), np.array([0.04, 0.04])
    sample = lambda seed: (poses, widths)
    cloud = contact_cloud(tcp)
    turned, _, dropped = sample_above_plane(cloud, sample, 2, 0, TABLE, topup=0)
    assert len(turned) == 2 and dropped == 0  # the grasp from below turned
    kept, _, dropped = sample_above_plane(cloud, sample, 2, 0, TABLE, topup=0, turn=False)
    assert dropped == 1 and len(kept) == 1
    np.testing.assert_allclose(kept[0], from_above)


def test_without_refinement_the_ranking_publishes_the_grasps_unmoved_in_the_same_order():
    from icgrasp_ros.planning.ranking import rank_against_cloud

    box, poses, widths = _grasps_near_a_box(np.random.default_rng(2), 40, (0.01, 0.04))
    moved, moved_w, scores, clear = rank_against_cloud(box, poses, widths, seed=0)
    kept, kept_w, same_scores, same_clear = rank_against_cloud(
        box, poses, widths, seed=0, refine=False
    )
    np.testing.assert_array_equal(scores, same_scores)
    np.testing.assert_array_equal(clear, same_clear)
    order = [int(np.flatnonzero((poses == P).all((1, 2)))[0]) for P in kept]  # each an input
    np.testing.assert_array_equal(kept_w, widths[order])
    assert not np.allclose(moved_w, kept_w)  # the clearance did move some of them


def _cluttered_grasps(seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A mug's cloud and grasps about it: some clear, some through it, some far off."""
    from icgrasp_ros.sim.objects import load_object

    rng = np.random.default_rng(seed)
    cloud, _ = load_object("proc/mug_000").sample_surface(600, rng)
    rotations = random_rotations(60, rng)
    tcps = cloud[rng.integers(0, len(cloud), 60)] + rng.normal(0, 0.02, (60, 3))
    poses = np.stack([grasp_at(t, R) for t, R in zip(tcps, rotations)])
    return cloud, poses, rng.uniform(0.0, 0.08, 60)


@pytest.mark.parametrize("seed", [0, 1])
def test_clearance_on_the_points_within_reach_equals_clearance_on_the_whole_cloud(
    seed, monkeypatch
):
    """The check keeps only the points some variant's boxes can hold; planning on every point
    of the cloud must give the same poses, widths, clear flags and enclosed counts."""
    from icgrasp_ros.planning import refinement

    cloud, poses, widths = _cluttered_grasps(seed)
    plane = np.array([0.0, 0.0, 1.0, -cloud[:, 2].min() + 0.01])
    fast = [refine_against_cloud(cloud, poses, widths, p) for p in (None, plane)]
    monkeypatch.setattr(refinement, "_points_within_reach", gripper.in_gripper_frames)
    whole = [refine_against_cloud(cloud, poses, widths, p) for p in (None, plane)]
    assert 0 < fast[0].clear.sum() < len(poses)  # both kinds of grasp are in the set
    for a, b in zip(fast, whole):
        for field in ("poses", "widths", "clear", "enclosed"):
            np.testing.assert_array_equal(getattr(a, field), getattr(b, field))


def test_points_out_of_reach_touch_no_variant_of_the_hand():
    """Every point that a palm, finger or closing volume of any tried variant holds is within
    reach; points just outside every box are not."""
    from icgrasp_ros.planning.refinement import (
        CLEARANCE,
        EXTRA_WIDTHS,
        RETREATS,
        _within_reach,
    )

    rng = np.random.default_rng(0)
    local = rng.uniform([-0.15, -0.06, -0.05], [0.15, 0.06, 0.15], (1, 200_000, 3))
    touched = np.zeros(local.shape[1], dtype=bool)
    for retreat in RETREATS:
        moved = local[0] + [0.0, 0.0, retreat]
        for extra in EXTRA_WIDTHS:
            opening = min(gripper.MAX_WIDTH, extra + OPEN_MARGIN + gripper.MAX_WIDTH)
            touched |= gripper.points_in_gripper(moved, opening, CLEARANCE)
            touched |= gripper.points_between_fingers(moved, opening)
    reach = _within_reach(local)[0]
    assert touched.any() and not (touched & ~reach).any()
    assert reach.mean() < 0.5  # the crop leaves most of this box out
