"""Rotational self-similarity of a sampled surface: the turns that land a shape on itself.

A rigid motion estimated between two clouds of one shape (registration) cannot tell apart the
motions that differ by such a turn, so a region on a shape with one is only known up to its
image under the turn. The candidate turns are the half, third and quarter turns about the
surface's principal axes through its centroid (the turns of boxes, cylinders, prisms and
bottles); a turn counts when it moves the surface no farther from itself than another sampling
of the same surface lies from it, times ``slack``. Points are (P, 3) in one frame, in metres.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

TURNS = (1 / 2, 1 / 3, 2 / 3, 1 / 4, 3 / 4)  # of a full turn, about each principal axis
SYMMETRY_SLACK = 1.5  # a turn's mean nearest distance, over that of another sampling
SAME_REGION_IOU = 0.5  # an image overlapping its region this much is the same region


def candidate_turns(points: np.ndarray) -> list[np.ndarray]:
    """(3, 3) rotations about ``points``' principal axes (through their centroid) by TURNS."""
    centred = points - points.mean(0)
    _, axes = np.linalg.eigh(centred.T @ centred)
    return [
        Rotation.from_rotvec(2 * np.pi * f * axes[:, i]).as_matrix()
        for i in range(3)
        for f in TURNS
    ]


def self_turns(
    points: np.ndarray, resampled: np.ndarray, slack: float = SYMMETRY_SLACK
) -> list[np.ndarray]:
    """The candidate turns (about the centroid of ``points``) under which ``points`` lie on
    themselves as closely as ``resampled`` (another sampling of the same surface) lies on
    them, times ``slack``."""
    tree, c = cKDTree(points), points.mean(0)
    noise = tree.query(resampled)[0].mean()
    turned = lambda R: (points - c) @ R.T + c
    return [R for R in candidate_turns(points) if tree.query(turned(R))[0].mean() <= slack * noise]


def turned_regions(points: np.ndarray, region: np.ndarray, turns: list[np.ndarray]) -> np.ndarray:
    """(S, P) masks: the images of ``region`` (P,) under those of ``turns`` that move it off
    itself (IoU < SAME_REGION_IOU), each carried to its nearest points; (0, P) if none does."""
    tree, c = cKDTree(points), points.mean(0)
    images = []
    for R in turns:
        # a point lies in the image when the inverse turn takes it into the region
        image = region[tree.query((points - c) @ R + c)[1]]
        union = (image | region).sum()
        if union and (image & region).sum() / union < SAME_REGION_IOU:
            images.append(image)
    return np.array(images, bool).reshape(-1, len(points))
