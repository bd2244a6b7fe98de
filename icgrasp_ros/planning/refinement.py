"""Clearance against the observed cloud: the last step between the flow and the robot.

The flow lands within millimetres of a grasp, but a parallel jaw has no slack: a pad a few
millimetres too narrow or a palm a few millimetres too deep collides. For each planned grasp
this tries, in order of the smallest change, a wider opening and a short retreat along the
approach axis, and keeps the first variant whose palm and fingers (opened as the executor
opens them) contain no cloud point and whose pads still enclose some. Only the input cloud
is used; what the camera did not see can still collide.

With a support plane (the table), a grasp through it is turned about its jaw axis, through
the fingertip centre, so the pads close on the same contacts from another side
(``turn_above_plane``): the flow was trained on floating objects and sends most grasps of an
object lying on a table through the table.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from icgrasp_ros.geometry import gripper
from icgrasp_ros.geometry.point_cloud import downsample

OPEN_MARGIN = 0.01  # the executor opens to width + this
EXTRA_WIDTHS = (0.0, 0.01, 0.02, 0.03)  # m added to the opening, tried in order
RETREATS = (0.0, 0.005, 0.01, 0.015)  # m backed off along -approach
CLEARANCE = 0.002  # m the boxes are grown by in the check
# about the jaw axis, in order
TURNS = np.radians([30, -30, 60, -60, 90, -90, 120, -120, 150, -150, 180])
# cloud points the turned grasps are checked against
TURN_CHECK_POINTS = 512
FAR = 1e3  # m: a point this far from the hand is outside every box


@dataclass
class Refined:
    poses: np.ndarray
    widths: np.ndarray
    clear: np.ndarray  # (N,) a collision-free variant was found
    # (N,) cloud points between the pads of the kept variant (0 if not clear)
    enclosed: np.ndarray


def _check(local: np.ndarray, widths: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per grasp (local points (G, P, 3)): collision-free, and how many points lie between the
    pads."""
    opening = np.minimum(widths + OPEN_MARGIN, gripper.MAX_WIDTH)
    free = ~gripper.points_in_gripper(local, opening, CLEARANCE).any(-1)
    enclosed = gripper.points_between_fingers(local, opening).sum(-1)
    return free, enclosed


def _within_reach(local: np.ndarray) -> np.ndarray:
    """Mask (G, P) of points (G, P, 3, gripper frames) that the palm, a finger or the closing
    volume of some variant tried here can hold: every variant's boxes, grown by CLEARANCE and
    moved back by up to the largest retreat, lie in the palm's slab or the fingers' one."""
    x, y, z = np.abs(local[..., 0]), np.abs(local[..., 1]), local[..., 2]
    m, back = CLEARANCE, max(RETREATS)
    ph, pz = gripper.PALM_HALF, gripper.PALM_CENTER[2]
    palm = (
        (x <= ph[0] + m) & (y <= ph[1] + m) & (z >= pz - ph[2] - m - back) & (z <= pz + ph[2] + m)
    )
    reach = gripper.MAX_WIDTH / 2 + gripper.FINGER_THICK + m
    fingers = (x <= reach) & (y <= gripper.FINGER_HALF[1] + m)
    fingers &= (z >= gripper.FINGER_BASE_Z - m - back) & (z <= gripper.FINGER_TIP_Z + m)
    return palm | fingers


def _points_within_reach(cloud: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """The cloud in each grasp's frame (G, K, 3), only the points ``_within_reach`` (K the most
    any grasp has, the rest of a row far outside the hand): no variant's check can change by
    the points left out, and each check costs K instead of the cloud's size."""
    local = gripper.in_gripper_frames(cloud, poses)
    near = _within_reach(local)
    k = max(int(near.sum(1).max(initial=0)), 1)
    order = np.argsort(~near, axis=1, kind="stable")[:, :k]
    out = np.take_along_axis(local, order[..., None], axis=1)
    out[~np.take_along_axis(near, order, axis=1)] = FAR
    return out


def refine_against_cloud(
    cloud: np.ndarray, poses: np.ndarray, widths: np.ndarray, plane: np.ndarray | None = None
) -> Refined:
    """Smallest opening/retreat change per grasp that clears the cloud (see module docstring)
    and, with a ``plane``, stays above it; grasps with no clear variant are returned unchanged
    with ``clear`` False."""
    local = _points_within_reach(cloud, poses)
    out_poses, out_widths = poses.copy(), widths.copy()
    done = np.zeros(len(poses), dtype=bool)
    enclosed = np.zeros(len(poses), dtype=int)
    for retreat in RETREATS:
        for extra in EXTRA_WIDTHS:
            # only grasps without a clear variant yet: most clear at once
            todo = np.flatnonzero(~done)
            if not len(todo):
                break
            backed = gripper.retreated(poses[todo], retreat)
            w = np.minimum(widths[todo] + extra, gripper.MAX_WIDTH - OPEN_MARGIN)
            # the hand moved back
            free, inside = _check(local[todo] + np.array([0.0, 0.0, retreat]), w)
            new = free & (inside > 0)
            if plane is not None and new.any():
                new &= above_plane(backed, w, plane)
            idx = todo[new]
            out_widths[idx], out_poses[idx], enclosed[idx] = w[new], backed[new], inside[new]
            done[idx] = True
    return Refined(out_poses, out_widths, done, enclosed)


def above_plane(
    poses: np.ndarray, widths: np.ndarray, plane: np.ndarray, clearance: float = 0.0
) -> np.ndarray:
    """Mask of grasps whose palm and fingers, opened as the executor opens them, stay on the
    positive side of ``plane`` (a, b, c, d with a·x + b·y + c·z + d ≥ 0, (a, b, c) of any
    length), e.g. a table under the object, by at least ``clearance`` (m)."""
    opening = np.minimum(np.asarray(widths, float) + OPEN_MARGIN, gripper.MAX_WIDTH)
    return corners_above_plane(poses, gripper.box_corners(opening), plane, clearance)


def corners_above_plane(
    poses: np.ndarray, corners: np.ndarray, plane: np.ndarray, clearance: float = 0.0
) -> np.ndarray:
    """Mask (G,) of poses (G, 4, 4) whose ``corners`` (G, C, 3 or C, 3, in the pose's frame)
    all lie on the positive side of ``plane`` (a, b, c, d, (a, b, c) of any length) by at least
    ``clearance`` (m); a zero normal is no plane: all true."""
    n, d = np.asarray(plane[:3], float), float(plane[3])
    norm = np.linalg.norm(n)
    if norm == 0 or not len(poses):
        return np.ones(len(poses), dtype=bool)
    local = np.broadcast_to(corners, (len(poses), *np.shape(corners)[-2:]))
    world = np.einsum("gij,gcj->gci", poses[:, :3, :3], local) + poses[:, None, :3, 3]
    return np.all((world @ n + d) / norm >= clearance, axis=1)


def turnable_above_plane(poses: np.ndarray, widths: np.ndarray, plane: np.ndarray) -> np.ndarray:
    """Mask of grasps above ``plane`` as they are or after one of TURNS about their jaw axis (the
    cloud is not checked: ``turn_above_plane`` does that)."""
    ok = above_plane(poses, widths, plane)
    for angle in TURNS:
        ok |= above_plane(_turned(poses, angle), widths, plane)
    return ok


def _turned(poses: np.ndarray, angle: float) -> np.ndarray:
    """Poses turned by ``angle`` about their jaw (x) axis through the fingertip centre."""
    c, s = np.cos(angle), np.sin(angle)
    out = poses.copy()
    out[:, :3, :3] = poses[:, :3, :3] @ np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])
    out[:, :3, 3] = gripper.tcp_positions(poses) - gripper.TCP_Z * out[:, :3, 2]
    return out


def turn_above_plane(
    cloud: np.ndarray,
    poses: np.ndarray,
    widths: np.ndarray,
    plane: np.ndarray,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray]:
    """Each grasp through ``plane`` turned by the first of TURNS that puts its palm and fingers
    above the plane and clear of (a seeded subset of) ``cloud`` at its width (the clearance step
    may still widen or retreat it, above the plane); grasps above it stay as they are. Returns
    the poses and the mask of grasps that are above the plane now."""
    out, ok = poses.copy(), above_plane(poses, widths, plane)
    check = downsample(cloud, TURN_CHECK_POINTS, rng)
    for angle in TURNS:
        todo = np.flatnonzero(~ok)
        if not len(todo):
            break
        turned = _turned(poses[todo], angle)
        good = above_plane(turned, widths[todo], plane)
        if good.any():
            sub = todo[good]
            free, _ = _check(gripper.in_gripper_frames(check, turned[good]), widths[sub])
            out[sub[free]] = turned[good][free]
            ok[sub[free]] = True
    return out, ok


def clearance_cues(
    planned: np.ndarray, planned_widths: np.ndarray, refined: Refined, consensus: np.ndarray
) -> np.ndarray:
    """(N, 6) cues of the clearance step, in the order of ``model.success_scorer.CUES``, for N
    planned grasps and their cleared variants."""
    enclosed = refined.enclosed.astype(float)
    retreat = np.einsum("gi,gi->g", planned[:, :3, 3] - refined.poses[:, :3, 3], planned[:, :3, 2])
    return np.stack(
        [
            enclosed / max(enclosed.max(initial=0.0), 1.0),
            enclosed,
            consensus,
            refined.widths,
            refined.widths - planned_widths,
            retreat,
        ],
        axis=1,
    )
