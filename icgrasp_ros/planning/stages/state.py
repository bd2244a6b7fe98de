"""What the stages of one plan share: the validated scene and the grasps as they pass through.

``Scene`` is made once, at the entry of a plan, from the caller's cloud; no stage validates it
again. ``PlanState`` is the one mutable record the stages read and write in pipeline order.
Poses are (N, 4, 4) gripper-base poses in the cloud's frame, widths (N,) in metres.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from icgrasp_ros.model.context_encoder import ContextQueries
from icgrasp_ros.model.context_scorer import ContextScorer
from icgrasp_ros.model.policy import EncodedCloud
from icgrasp_ros.planning.context_store import ContextEntry
from icgrasp_ros.planning.refinement import Refined


@dataclass(frozen=True)
class Scene:
    """One plan's input: ``points`` (M, 3) finite, at least ``MIN_POINTS``, in the planning
    frame; the support ``plane`` (a, b, c, d; a·x + b·y + c·z + d ≥ 0 above it) or None;
    ``seen`` (M', 3), what the policy encodes (the points, and the support patch under them if
    the policy was trained with one); the plan's ``seed``, grasp count and flow steps;
    ``obstacles`` (K, 3) the rest of the scene (not the target), finite, empty when none was
    given."""

    points: np.ndarray
    plane: np.ndarray | None
    seen: np.ndarray
    seed: int
    num_grasps: int
    steps: int
    obstacles: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))


def _no_poses() -> np.ndarray:
    return np.zeros((0, 4, 4))


@dataclass
class PlanState:
    """The scene, what the context and encoding stages found, and the current grasps.

    ``poses``/``widths`` are the grasps as they stand after the last stage; ``held`` (N,) marks
    stored successes planned again where they held (None: the ``hold`` stage added none);
    ``refined`` and ``cues`` are the clearance step's view of the grasps, ``scores`` (N,) their
    scores once scored."""

    scene: Scene
    chosen: list[ContextEntry] = field(default_factory=list)
    context: ContextQueries | None = None
    exploring: bool = False
    steering: ContextScorer | None = None
    encoded: EncodedCloud | None = None
    start: tuple[np.ndarray, np.ndarray] | None = None
    start_t: float = 0.0
    batch: int = 0  # flow samples per batch
    poses: np.ndarray = field(default_factory=_no_poses)
    widths: np.ndarray = field(default_factory=lambda: np.zeros(0))
    held: np.ndarray | None = None
    refined: Refined | None = None
    cues: np.ndarray | None = None
    scores: np.ndarray = field(default_factory=lambda: np.zeros(0))
    # (F, 4, 4) stored failures carried onto the cloud (``recall``)
    failures: np.ndarray = field(default_factory=_no_poses)
    clear: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))

    def keep(self, index: np.ndarray) -> None:
        """Keep (and order) the grasps at ``index`` in every per-grasp array."""
        self.poses, self.widths = self.poses[index], self.widths[index]
        self.scores, self.clear = self.scores[index], self.clear[index]
