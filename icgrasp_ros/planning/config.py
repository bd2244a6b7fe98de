"""The planner's settings, one source for every default.

``PlannerConfig`` is a frozen dataclass with one field per parameter of the planner node. Each
field's metadata carries its description, range or choices, unit and whether it is read-only;
the node declares its ROS parameters from it, ``config/planner.yaml`` and the parameter table in
``docs/configuration.md`` are generated from it (``planning.config_files``), and
a test checks that they agree. ``DEFAULTS`` is the instance every other module takes its
defaults from.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from icgrasp_ros.geometry.end_effector import EE_FRAMES
from icgrasp_ros.geometry.segmentation import SEGMENTATIONS
from icgrasp_ros.geometry.targets import MAX_OBJECT_SIZE, TARGETS
from icgrasp_ros.model.flow_matching import SAMPLERS
from icgrasp_ros.planning.context_selection import SELECTIONS
from icgrasp_ros.planning.context_store import default_db_path

DEVICES = ("auto", "cpu", "cuda")
REPO = Path(__file__).resolve().parents[2]


def param(
    default: Any,
    description: str,
    *,
    lo: float | None = None,
    hi: float | None = None,
    choices: tuple[str, ...] = (),
    unit: str = "",
    read_only: bool = False,
    length: int | None = None,
) -> Any:
    """A dataclass field with the metadata a ROS parameter declaration needs."""
    meta = dict(description=description, lo=lo, hi=hi, choices=choices, unit=unit)
    meta.update(read_only=read_only, length=length)
    return field(default=default, metadata=meta)


@dataclass(frozen=True)
class PlannerConfig:
    """Settings of one planner (node parameters of the same names)."""

    num_grasps: int = param(32, "grasps planned per cloud", lo=1, hi=512)
    flow_steps: int = param(
        0,
        "steps of the flow's sampler (more: slower, finer); 0: the checkpoint's own count, the "
        "one it was trained or distilled for",
        lo=0,
        hi=200,
    )
    flow_sampler: str = param(
        "euler",
        "the flow's integrator: euler (one network evaluation a step) or heun (second order, "
        "two a step: as fine in fewer steps)",
        choices=SAMPLERS,
    )
    context_size: int = param(
        16, "stored successes chosen as context for each plan (0: no context)", lo=0, hi=64
    )
    avoid_failures: int = param(
        0,
        "newest stored failures carried onto each cloud by registration; grasps near one rank "
        "lower and no flow starts on a success next to one (0: off, as measured best in "
        "icgrasp demo, where one camera view of a moved object carries them to the wrong place)",
        lo=0,
        hi=64,
    )
    failure_radius: float = param(
        0.01, "how far from a stored failure a grasp counts as near it", lo=0.001, hi=0.1, unit="m"
    )
    failure_angle: float = param(
        15.0,
        "how far a grasp turned from a stored failure counts as near it",
        lo=1.0,
        hi=90.0,
        unit="deg",
    )
    context_pool: int = param(
        64,
        "successes and failures kept in the context store (each a rolling buffer)",
        lo=1,
        hi=4096,
    )
    context_selection: str = param(
        "diverse",
        "how the context is chosen from the stored successes: fifo (newest), clean (leave out "
        "successes among failures) or diverse (spread over feature space)",
        choices=SELECTIONS,
    )
    context_ranking: bool = param(
        True,
        "rank grasps by their feature similarity to the context as well as by the success "
        "scorer (or consensus, for a checkpoint without one); while only failures are stored, "
        "rank away from them and spread the best grasps apart",
    )
    context_transfer: float = param(
        0.99,
        "flow time (0..1) at which planning starts on the paths to the context's grasps "
        "carried onto the cloud by registration; 0: from pure noise (the learned context "
        "encoder alone), 1: the carried grasps as they are (no flow step fits them to the cloud)",
        lo=0.0,
        hi=1.0,
    )
    context_db: str = param(
        str(default_db_path()),
        "SQLite file of the context buffer; empty string keeps it in memory only",
        read_only=True,
    )
    checkpoint: str = param(
        "",
        "policy checkpoint path or shipped name (incontext, base, fast: incontext distilled to 5 "
        "flow steps, table: for one camera over a table with segmentation plane); empty = "
        "shipped default (incontext)",
    )
    device: str = param("auto", "torch device: auto, cpu or cuda", choices=DEVICES, read_only=True)
    max_points: int = param(
        200000,
        "larger clouds are randomly downsampled to this size (with a warning)",
        lo=100,
        hi=10_000_000,
        unit="points",
    )
    seed: int = param(
        0, "seed of the flow's initial noise (each plan adds the plan count)", lo=0, hi=2**31 - 1
    )
    plan_on_cloud: bool = param(True, "plan on every cloud; false: only when ~/plan is called")
    plane_topup: int = param(
        3,
        "more flow batches (new seeds) sampled while the support plane leaves fewer than half "
        "of a batch (num_grasps times sample_factor, or explore_factor if larger while "
        "exploring); 0: none (faster on a table, fewer grasps to rank)",
        lo=0,
        hi=16,
    )
    explore_factor: int = param(
        4,
        "while only failures are stored (exploring), the flow samples this many times "
        "num_grasps, so that a small part (a mug's handle) is among them; 1: as many as asked "
        "(faster)",
        lo=1,
        hi=16,
    )
    sample_factor: int = param(
        1,
        "the flow samples this many times num_grasps and the ranking publishes the best "
        "num_grasps of them, so the success scorer picks among more (while exploring, the "
        "larger of this and explore_factor; with learned steering, times steer_factor too); "
        "1: as many as asked (fastest)",
        lo=1,
        hi=16,
    )
    learned_steering: bool = param(
        True,
        "steer by the learned locator (the shipped checkpoints/steering*.pt on the policy's ϕ, "
        "if any) where registration's fit is poor or ambiguous, and always with "
        "context_transfer 0: of steer_factor times num_grasps flow samples, the learned "
        "comparison with the context keeps the best",
    )
    steer_max_residual: float = param(
        0.0,
        "a registration fit with a residual (two-way mean cloud distance) above this hands the "
        "plan to the learned locator; 0: never (measured best: icgrasp bench steering-rule)",
        lo=0.0,
        hi=1.0,
        unit="m",
    )
    steer_min_rival: float = param(
        1.0,
        "a registration fit is ambiguous, and hands the plan to the learned locator, when another "
        "motion carrying the grasps 2 cm or more elsewhere fits within this factor; 1: never",
        lo=1.0,
        hi=10.0,
    )
    steer_factor: int = param(
        4,
        "with learned steering, how many times num_grasps the flow samples to keep num_grasps "
        "of; 1: no selection (faster)",
        lo=1,
        hi=16,
    )
    steer_rounds: int = param(
        5,
        "with learned steering, resampling rounds: each round after the first restarts the "
        "flow at steer_restart_t on the paths to the steer_seeds best grasps so far and keeps "
        "the num_grasps best of old and new; 1: selection only (faster)",
        lo=1,
        hi=16,
    )
    steer_restart_t: float = param(
        0.7,
        "with learned steering, the flow time (0..1) each resampling round restarts at: lower "
        "draws new grasps farther from the best so far",
        lo=0.0,
        hi=0.99,
    )
    steer_seeds: int = param(
        2,
        "with learned steering, how many of the best grasps so far each resampling round "
        "restarts the flow near",
        lo=1,
        hi=256,
    )
    support_plane: tuple[float, ...] = param(
        (0.0, 0.0, 0.0, 0.0),
        "a,b,c,d of a plane in planning_frame the gripper must stay above "
        "(a·x+b·y+c·z+d ≥ 0); a grasp crossing it is turned about its jaw axis until it "
        "clears, or dropped; all zero = no plane",
        length=4,
    )

    # -- the robot cell: frames, the scene cloud, the user's gripper ----------------------
    planning_frame: str = param(
        "",
        "frame the clouds are planned in and the grasps published in; empty = each cloud's "
        "own frame. Clouds and outcomes in other frames are transformed through tf where "
        "tf2 is available, else with camera_pose",
    )
    camera_pose: tuple[float, ...] = param(
        (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0),
        "x, y, z, qx, qy, qz, qw: the pose of the clouds' frame in planning_frame, used "
        "without tf2",
        length=7,
        unit="m",
    )
    crop_box: tuple[float, ...] = param(
        (0.0,) * 6,
        "xmin, xmax, ymin, ymax, zmin, zmax in planning_frame: only points inside are "
        "planned on; all zero = off",
        length=6,
        unit="m",
    )
    segmentation: str = param(
        "none",
        "none: plan on the cloud as it comes; plane: remove the dominant support plane and "
        "use it as the support plane of that plan; plane_cluster: also split the rest into "
        "Euclidean clusters and plan on the one nearest target_point",
        choices=SEGMENTATIONS,
    )
    target_point: tuple[float, ...] = param(
        (float("nan"),) * 3,
        "x, y, z in planning_frame: plane_cluster plans on the cluster nearest it; all NaN = "
        "the largest cluster",
        length=3,
        unit="m",
    )
    target: str = param(
        "point",
        "which object is planned on: point (with plane_cluster the cluster nearest "
        "target_point; else all that segmentation leaves), label (the points whose 'label' "
        "field is target_label), box (the points inside target_box) or any (every cluster, "
        "the best grasps over all of them, each with its cluster)",
        choices=TARGETS,
    )
    target_label: int = param(
        -1,
        "with target label: the value of the cloud's integer 'label' field that marks the "
        "target's points",
        lo=-(2**31),
        hi=2**31 - 1,
    )
    target_box: tuple[float, ...] = param(
        (0.0,) * 6,
        "with target box: xmin, xmax, ymin, ymax, zmin, zmax in planning_frame of the target; "
        "the rest of the scene is kept clear of",
        length=6,
        unit="m",
    )
    max_object_size: float = param(
        MAX_OBJECT_SIZE,
        "a cluster wider than this (x-y diagonal) is split at half the link distance, and one "
        "that stays wider is reported as merged objects",
        lo=0.01,
        hi=5.0,
        unit="m",
    )
    ee_frame: str = param(
        "design",
        "the link the published poses are poses of (and outcomes are read in): design (the "
        "planner's gripper frame), franka_hand, robotiq_2f85 or custom (ee_offset)",
        choices=EE_FRAMES,
    )
    ee_offset: tuple[float, ...] = param(
        (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0),
        "x, y, z, qx, qy, qz, qw: the custom link's pose in the planner's gripper frame",
        length=7,
        unit="m",
    )
    max_width: float = param(
        0.08,
        "grasps wider than this opening (the gripper's stroke) are dropped",
        lo=0.005,
        hi=0.3,
        unit="m",
    )
    scene_collision: bool = param(
        False,
        "drop grasps whose palm, fingers (opened as the executor opens them: width + 1 cm), "
        "closing volume or approach corridor hold a point of the scene that is not the "
        "target's (the neighbours segmentation left out), or whose corridor crosses the "
        "support plane",
    )
    approach_corridor: float = param(
        0.05,
        "with scene_collision, how far behind the palm the way in must be free",
        lo=0.0,
        hi=0.5,
        unit="m",
    )
    scene_clearance: float = param(
        0.003,
        "with scene_collision, the margin kept between the hand and the rest of the scene",
        lo=0.0,
        hi=0.05,
        unit="m",
    )
    cloud_timeout: float = param(
        5.0,
        "diagnostics warn when no cloud arrived for this long",
        lo=0.1,
        hi=3600.0,
        unit="s",
    )

    def replace(self, **changes: Any) -> PlannerConfig:
        """A copy with ``changes`` applied, each checked (``check``); raises ValueError."""
        for name, value in changes.items():
            check(name, value)
        return dataclasses.replace(self, **changes)


DEFAULTS = PlannerConfig()
FIELDS = {f.name: f for f in fields(PlannerConfig)}
POSES = ("camera_pose", "ee_offset")  # x, y, z, qx, qy, qz, qw
# parameter -> GraspPlanner attribute (of the same name where not renamed): the planner is
# built with these and, in the node, changed in place when the parameter is set
_RENAMED = {
    "context_selection": "selection",
    "context_ranking": "rank_by_context",
    "context_transfer": "transfer_t",
    "plane_topup": "topup",
    "flow_sampler": "sampler",
}
PLANNER_ATTRIBUTES = {
    name: _RENAMED.get(name, name)
    for name in (
        *("context_size", "context_selection", "context_ranking", "context_transfer"),
        *("plane_topup", "explore_factor", "sample_factor", "flow_sampler", "max_width"),
        *("steer_factor", "steer_rounds", "steer_restart_t", "steer_seeds"),
        *("steer_max_residual", "steer_min_rival"),
        *("avoid_failures", "failure_radius", "failure_angle"),
        *("scene_collision", "approach_corridor", "scene_clearance"),
    )
}


def check(name: str, value: Any) -> None:
    """Raise ValueError unless ``value`` is allowed for parameter ``name``: its range, choices and
    length, finite numbers in a tuple (``target_point`` may be all NaN), an ordered
    ``crop_box`` and a non-zero quaternion in a pose."""
    if name not in FIELDS:
        raise ValueError(f"unknown planner parameter {name!r}")
    meta = FIELDS[name].metadata
    if meta["choices"] and value not in meta["choices"]:
        raise ValueError(f"{name} must be one of {meta['choices']}, got {value!r}")
    if meta["length"] is not None:
        _check_tuple(name, tuple(value), meta["length"])
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        lo, hi = meta["lo"], meta["hi"]
        if (
            not math.isfinite(value)
            or (lo is not None and value < lo)
            or (hi is not None and value > hi)
        ):
            raise ValueError(f"{name} must lie in [{lo}, {hi}], got {value}")


def _check_tuple(name: str, value: tuple, length: int) -> None:
    if len(value) != length:
        raise ValueError(f"{name} needs {length} numbers, got {len(value)}")
    finite = [math.isfinite(v) for v in value]
    if name == "target_point" and not any(finite):
        return
    if not all(finite):
        raise ValueError(f"{name} needs finite numbers (target_point: all NaN for none)")
    if (
        name in ("crop_box", "target_box")
        and any(value)
        and any(lo > hi for lo, hi in zip(value[::2], value[1::2]))
    ):
        raise ValueError(f"{name} needs min <= max on each axis, got {list(value)}")
    if name in POSES and not any(value[3:]):
        raise ValueError(f"{name}'s quaternion (the last four numbers) is zero")
