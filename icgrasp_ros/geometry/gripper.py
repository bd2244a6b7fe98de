"""The parallel-jaw gripper (Franka-hand-like): the one place its numbers live.

Gripper frame: origin at the gripper base, +z is the approach direction, the fingers close
along ±x, the fingertip centre (TCP) lies at z = TCP_Z. Width is the finger opening.
"""

from __future__ import annotations

import numpy as np

TCP_Z = 0.1034  # fingertip centre along the approach axis (m)
MAX_WIDTH = 0.08  # maximum finger opening (m)
# Palm: a box spanning the base up to where the fingers start.
PALM_HALF = np.array([0.1025, 0.0300, 0.0292])
PALM_CENTER = np.array([0.0, 0.0, 0.0292])
FINGER_BASE_Z = 0.0584  # fingers start at the palm's face
FINGER_TIP_Z = 0.1122  # and end just past the TCP
FINGER_THICK = 0.010  # along x (closing direction)
FINGER_DEPTH = 0.020  # along y
FINGER_HALF = np.array([FINGER_THICK / 2, FINGER_DEPTH / 2, (FINGER_TIP_Z - FINGER_BASE_Z) / 2])
FINGER_CENTER_Z = (FINGER_BASE_Z + FINGER_TIP_Z) / 2
# Gripper joints modelled by the policy (paper §II): left and right pad, so D_g = 2.
NUM_JOINTS = 2
NUM_QUERIES = NUM_JOINTS + 2


def tcp_positions(poses: np.ndarray) -> np.ndarray:
    """Fingertip-centre positions (..., 3) of gripper-base poses (..., 4, 4)."""
    return poses[..., :3, 3] + TCP_Z * poses[..., :3, 2]


def retreated(poses: np.ndarray, depths: np.ndarray | float) -> np.ndarray:
    """Gripper-base poses (G, 4, 4) moved back against their approach (+z) by ``depths`` (m,
    one or (G,)), a copy."""
    out = np.array(poses, dtype=float)
    out[:, :3, 3] -= np.asarray(depths, dtype=float)[..., None] * out[:, :3, 2]
    return out


def in_gripper_frames(points: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """Points (P, 3) in each gripper-base pose's frame (G, 4, 4) -> (G, P, 3)."""
    # x_local = Rᵀ (x − t), as rows: (x − t) R; matmul runs BLAS, einsum here does not
    return (points[None] - poses[:, None, :3, 3]) @ poses[:, :3, :3]


def pad_positions(width: np.ndarray | float) -> np.ndarray:
    """Centres of the left (+x) and right (-x) finger pads in the gripper frame, (..., 2, 3).

    These are the joint-query positions of the policy (paper §II)."""
    half = 0.5 * np.clip(np.asarray(width, dtype=np.float64), 0.0, MAX_WIDTH)
    out = np.zeros(half.shape + (2, 3))
    out[..., 0, 0] = half
    out[..., 1, 0] = -half
    out[..., :, 2] = TCP_Z
    return out


def query_positions(width: np.ndarray | float) -> np.ndarray:
    """All joint-query positions (..., 4, 3): two pads, then the two origin-anchored queries."""
    pads = pad_positions(width)
    origin = np.zeros(pads.shape[:-2] + (2, 3))
    return np.concatenate([pads, origin], axis=-2)


def points_in_gripper(
    points_gripper: np.ndarray, width: np.ndarray | float, margin: float = 0.0
) -> np.ndarray:
    """Mask (..., N) of points (..., N, 3, gripper frame) inside the palm or a finger opened to
    ``width`` (a scalar or one per leading index), boxes grown by ``margin``."""
    p = np.asarray(points_gripper)
    half_w = 0.5 * np.clip(np.asarray(width, dtype=np.float64), 0.0, MAX_WIDTH)[..., None]
    palm = np.all(np.abs(p - PALM_CENTER) <= PALM_HALF + margin, axis=-1)
    along = (np.abs(p[..., 1]) <= FINGER_HALF[1] + margin) & (
        np.abs(p[..., 2] - FINGER_CENTER_Z) <= FINGER_HALF[2] + margin
    )
    x_finger = half_w + FINGER_THICK / 2
    fingers = (np.abs(np.abs(p[..., 0]) - x_finger) <= FINGER_HALF[0] + margin) & along
    return palm | fingers


def points_between_fingers(points_gripper: np.ndarray, width: np.ndarray | float) -> np.ndarray:
    """Mask (..., N) of points (..., N, 3, gripper frame) in the closing volume between the pads.

    This is the volume swept by the finger pads as they close: |x| < width/2, |y| within the
    pad depth, z along the finger length. The hit definition (``regions.grasp_hits``) builds on
    it."""
    half_w = 0.5 * np.clip(np.asarray(width, dtype=np.float64), 0.0, MAX_WIDTH)[..., None]
    p = np.asarray(points_gripper)
    return (
        (np.abs(p[..., 0]) < half_w)
        & (np.abs(p[..., 1]) < FINGER_HALF[1])
        & (p[..., 2] > FINGER_BASE_Z)
        & (p[..., 2] < FINGER_TIP_Z)
    )


def gripper_mjcf(name: str = "gripper") -> str:
    """MJCF for the hand: a gravity-compensated body on three world slide joints (lift/shake) and
    two finger slide joints closing along ±x. Its pose is set per grasp through ``body_pos`` and
    ``body_quat`` of the ``{name}_hand`` body, its opening through the finger joints."""
    ph, fh = PALM_HALF, FINGER_HALF
    fz = FINGER_CENTER_Z
    ft = FINGER_THICK / 2
    palm_pos = f"{PALM_CENTER[0]} {PALM_CENTER[1]} {PALM_CENTER[2]}"
    finger_size = f"{fh[0]} {fh[1]} {fh[2]}"
    slide = f'range="0 {MAX_WIDTH / 2}" damping="60" armature="0.01"'
    return f"""
    <body name="{name}_base" gravcomp="1">
      <joint name="{name}_x" type="slide" axis="1 0 0" damping="50"/>
      <joint name="{name}_y" type="slide" axis="0 1 0" damping="50"/>
      <joint name="{name}_z" type="slide" axis="0 0 1" damping="50"/>
      <inertial pos="0 0 0" mass="1.0" diaginertia="0.01 0.01 0.01"/>
      <body name="{name}_hand" gravcomp="1">
        <geom name="{name}_palm" type="box" pos="{palm_pos}"
              size="{ph[0]} {ph[1]} {ph[2]}" class="gripper"/>
        <body name="{name}_finger_left" gravcomp="1">
          <joint name="{name}_left" type="slide" axis="1 0 0" {slide}/>
          <geom name="{name}_finger_left" type="box" pos="{ft} 0 {fz}" size="{finger_size}"
                class="finger"/>
        </body>
        <body name="{name}_finger_right" gravcomp="1">
          <joint name="{name}_right" type="slide" axis="-1 0 0" {slide}/>
          <geom name="{name}_finger_right" type="box" pos="{-ft} 0 {fz}" size="{finger_size}"
                class="finger"/>
        </body>
      </body>
    </body>"""


def skeleton_segments(width: float) -> np.ndarray:
    """Line segments (4, 2, 3) of the gripper in its frame: approach stem, palm, two fingers."""
    h, zb, zt = 0.5 * float(width), FINGER_BASE_Z, FINGER_TIP_Z
    return np.array(
        [
            ((0, 0, 0), (0, 0, zb)),
            ((-h, 0, zb), (h, 0, zb)),
            ((h, 0, zb), (h, 0, zt)),
            ((-h, 0, zb), (-h, 0, zt)),
        ],
        dtype=float,
    )


def posed_segments(poses: np.ndarray, widths: np.ndarray) -> np.ndarray:
    """Line segments (K, 4, 2, 3) of grippers at base poses (K, 4, 4) opened to ``widths``
    (K,) in metres, in the poses' frame (``skeleton_segments`` moved by each pose)."""
    # the skeleton's x is ±width/2 and nothing else depends on the width
    local = np.repeat(skeleton_segments(1.0)[None], len(poses), axis=0)
    local[..., 0] *= np.asarray(widths, dtype=float)[:, None, None]
    return np.einsum("kij,ksej->ksei", poses[:, :3, :3], local) + poses[:, None, None, :3, 3]


def box_corners(width: np.ndarray | float) -> np.ndarray:
    """Corners (..., 24, 3) of the palm and both fingers opened to ``width`` (a scalar or one per
    leading index), gripper frame."""
    signs = np.array(
        [[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float
    )
    half_w = 0.5 * np.clip(np.asarray(width, dtype=np.float64), 0.0, MAX_WIDTH)
    # (8, 3) at x = 0
    finger = np.array([0.0, 0.0, FINGER_CENTER_Z]) + signs * FINGER_HALF
    shift = np.zeros(half_w.shape + (1, 3))
    shift[..., 0, 0] = half_w + FINGER_THICK / 2
    palm = np.broadcast_to(PALM_CENTER + signs * PALM_HALF, half_w.shape + (8, 3))
    return np.concatenate([palm, finger + shift, finger - shift], axis=-2)
