"""Clearance against the observed cloud: the last step between the flow and the robot.

The flow lands within millimetres of a grasp, but a parallel jaw has no slack: a pad a few
millimetres too narrow or a palm a few millimetres too deep collides. For each planned grasp
this tries, in order of the smallest change, a wider opening and a short retreat along the
approach axis, and keeps the first variant whose palm and fingers (opened as the executor
opens them) contain no cloud point and whose pads still enclose some. Only the input cloud
is used; what the camera did not see can still collide.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from icgrasp_ros import gripper

OPEN_MARGIN = 0.01                                  # the executor opens to width + this
EXTRA_WIDTHS = (0.0, 0.01, 0.02, 0.03)              # m added to the opening, tried in order
RETREATS = (0.0, 0.005, 0.01, 0.015)                # m backed off along -approach
CLEARANCE = 0.002                                   # m the boxes are grown by in the check


@dataclass
class Refined:
    poses: np.ndarray
    widths: np.ndarray
    clear: np.ndarray       # (N,) a collision-free variant was found


def _check(local: np.ndarray, widths: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per grasp (local points (G, P, 3)): collision-free and something enclosed."""
    opening = np.minimum(widths + OPEN_MARGIN, gripper.MAX_WIDTH)
    free = ~gripper.points_in_gripper(local, opening, CLEARANCE).any(-1)
    grips = gripper.points_between_fingers(local, opening).any(-1)
    return free, grips


def refine_against_cloud(cloud: np.ndarray, poses: np.ndarray, widths: np.ndarray) -> Refined:
    """Smallest opening/retreat change per grasp that clears the cloud (see module docstring);
    grasps with no clear variant are returned unchanged with ``clear`` False."""
    local = np.einsum("gji,gpj->gpi", poses[:, :3, :3], cloud[None] - poses[:, None, :3, 3])   # (G, P, 3)
    out_poses, out_widths = poses.copy(), widths.copy()
    done = np.zeros(len(poses), dtype=bool)
    for retreat in RETREATS:
        shifted = local + np.array([0.0, 0.0, retreat])   # the hand moved back by ``retreat``
        for extra in EXTRA_WIDTHS:
            w = np.minimum(widths + extra, gripper.MAX_WIDTH - OPEN_MARGIN)
            free, grips = _check(shifted, w)
            new = free & grips & ~done
            out_widths[new] = w[new]
            out_poses[new, :3, 3] = poses[new, :3, 3] - retreat * poses[new, :3, 2]
            done |= new
    return Refined(out_poses, out_widths, done)
