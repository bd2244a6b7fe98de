"""Antipodal candidates: geometry of contacts, widths, frames and the pre-filter."""

import numpy as np
from conftest import BOX_SIZE

from icgrasp_ros.geometry import gripper
from icgrasp_ros.sim.antipodal import collision_free, grasp_frames, ray_exit, sample_antipodal
from icgrasp_ros.sim.objects import load_object


def test_ray_exit_through_a_box(box):
    origins = np.array([[-BOX_SIZE[0] / 2, 0.0, 0.0], [0.0, BOX_SIZE[1] / 2, 0.01]])
    dirs = np.array([[1.0, 0, 0], [0, -1.0, 0]])
    t, n = ray_exit(box, origins, dirs)
    np.testing.assert_allclose(t, [BOX_SIZE[0], BOX_SIZE[1]], atol=1e-9)
    np.testing.assert_allclose(n, [[1, 0, 0], [0, -1, 0]], atol=1e-9)


def test_ray_exit_chains_overlapping_parts():
    obj = load_object("proc/l_shape_001")
    rng = np.random.default_rng(0)
    p, nrm = obj.sample_surface(300, rng)
    t, _ = ray_exit(obj, p, -nrm)
    ok = np.isfinite(t)
    exit_pts = p[ok] - t[ok, None] * nrm[ok]
    # just before the exit we are inside the union, just after we are not
    assert obj.inside(exit_pts + 1e-4 * nrm[ok], tol=0).mean() > 0.95
    assert not obj.inside(exit_pts - 1e-4 * nrm[ok], tol=1e-7).any()


def test_candidates_are_antipodal_and_fit(box):
    g = sample_antipodal(box, 200, np.random.default_rng(1))
    assert len(g) > 50
    assert np.all(g.widths < gripper.MAX_WIDTH) and np.all(g.widths > 0)
    np.testing.assert_allclose(
        np.linalg.norm(g.contacts[:, 1] - g.contacts[:, 0], axis=1), g.widths, atol=1e-9
    )
    # both contacts between the pads: in the gripper frame they sit on ±x with y = 0
    for T, c, w in zip(g.poses, g.contacts, g.widths):
        local = (c - T[:3, 3]) @ T[:3, :3]
        np.testing.assert_allclose(local[:, 0], [-w / 2, w / 2], atol=1e-9)
        np.testing.assert_allclose(local[:, 1], 0, atol=1e-9)
        assert np.all((local[:, 2] > gripper.FINGER_BASE_Z) & (local[:, 2] < gripper.FINGER_TIP_Z))
    R = g.poses[:, :3, :3]
    np.testing.assert_allclose(np.linalg.det(R), 1, atol=1e-9)


def test_prefilter_rejects_palm_through_object(box):
    c1, c2 = np.array([[-0.025, 0, 0.0]]), np.array([[0.025, 0, 0.0]])
    deep = grasp_frames(c1, c2, np.zeros(1), np.array([0.06]))  # palm pushed into the box
    shallow = grasp_frames(c1, c2, np.zeros(1), np.array([0.0]))
    pts, _ = box.sample_surface(3000, np.random.default_rng(0))
    keep = collision_free(pts, np.concatenate([deep, shallow]), np.array([0.05, 0.05]), 0.01)
    assert keep.tolist() == [False, True]
