"""The on-policy outcome bank: the flow's own samples on scenes it will see, each executed.

A round draws ``num_grasps`` samples of the current flow on each of its scenes, at the policy's
own step count and with nothing after the flow (no clearance, no ranking), executes every one
in the twin and keeps its pose, width and how it ended (``evaluation.table.RAW_REASONS``). It is
one store for every learner that needs executed outcomes of the policy's own samples: the flow's
fine-tuning reads the successes as targets (``training.onpolicy``), and a scorer or a steering
locator may read successes and failures alike.

A scene (``BankScene``) is an object, a cloud kind and a seed, and ``scene_view`` makes its
executor and its cloud again bit for bit, so the bank stores no cloud. Poses are world-frame
4x4 of the gripper base (as the executor takes them), widths in metres.
"""

from __future__ import annotations

import json
import zlib
from dataclasses import asdict, dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from icgrasp_ros.evaluation.base import EvalScene, floating_scene
from icgrasp_ros.evaluation.table import (
    RAW_REASONS,
    policy_cloud,
    raw_reasons,
    table_cloud,
    table_scene,
)
from icgrasp_ros.geometry import make_pose
from icgrasp_ros.sim.executor import GraspExecutor
from icgrasp_ros.sim.objects import BrokenMeshError, GraspObject, load_object

KINDS = ("table", "partial", "full")  # one robot-camera view on the table; floating objects
SUCCESS = RAW_REASONS.index("ok")
ARRAYS = ("scene", "round", "R", "p", "width", "reason")  # an OutcomeBank's per-sample arrays


@dataclass(frozen=True)
class BankScene:
    """One scene of a round: ``name`` at rest on the table (``table``) or floating (``partial``:
    one camera view, ``full``: surface samples), posed and seen as the seed draws it."""

    name: str
    kind: str
    seed: int

    def eval_scene(self) -> EvalScene:
        """The scene as the evaluation builds its scenes (``evaluation.table``/``base``)."""
        obj = _object(self.name)
        if self.kind == "table":
            return table_scene(obj, self.seed)
        return floating_scene(obj, self.seed)[0]


@lru_cache(maxsize=256)
def _object(name: str) -> GraspObject:
    return load_object(name)


@dataclass(frozen=True)
class SceneView:
    """A scene made ready to sample and execute: its executor, the cloud (N, 3, world frame) as
    the planner gets it, and the cloud the policy takes (on the table: with the support patch
    if the policy was trained so)."""

    scene: BankScene
    executor: GraspExecutor
    cloud: np.ndarray
    seen: np.ndarray


def draw_scenes(names: list[str], count: int, kind: str, seed: int) -> list[BankScene]:
    """``count`` scenes of ``kind`` over ``names`` in a seeded order (so that a few scenes span
    the selection's families), each with a seed of its own."""
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
    if not names:
        raise ValueError("no objects to draw scenes from")
    order = np.random.default_rng(zlib.crc32(f"{seed}:{kind}:order".encode())).permutation(names)
    return [
        BankScene(str(order[k % len(order)]), kind, zlib.crc32(f"{seed}:{kind}:{k}".encode()))
        for k in range(count)
    ]


def scene_view(policy, scene: BankScene) -> SceneView | None:
    """The scene's executor and clouds; None where its mesh cannot be used."""
    try:
        ev = scene.eval_scene()
    except BrokenMeshError:
        return None
    ex = ev.executor()
    if scene.kind == "table":
        cloud = table_cloud(ev, ex)
        return SceneView(scene, ex, cloud, policy_cloud(policy, cloud, ev.seed))
    cloud = ev.cloud(scene.kind, ex)
    return SceneView(scene, ex, cloud, cloud)


def endings(view: SceneView, poses: np.ndarray, widths: np.ndarray) -> np.ndarray:
    """(G,) index into RAW_REASONS of how each grasp ended when executed on the scene."""
    if view.scene.kind == "table":
        reasons = raw_reasons(view.executor, poses, widths)
    else:
        reasons = [r.reason for r in view.executor.execute_many(poses, widths)]
    return np.array([RAW_REASONS.index(r) for r in reasons], np.int8)


@dataclass
class OutcomeBank:
    """Executed samples, one row each: ``scene`` (index into ``scenes``), ``round``, the pose
    as rotation ``R`` (M, 3, 3) and position ``p`` (M, 3, m, world frame), ``width`` (M,) m and
    ``reason`` (M,) (index into RAW_REASONS)."""

    scenes: list[BankScene]
    scene: np.ndarray
    round: np.ndarray
    R: np.ndarray
    p: np.ndarray
    width: np.ndarray
    reason: np.ndarray

    @classmethod
    def empty(cls) -> "OutcomeBank":
        return cls(
            [],
            np.zeros(0, np.int32),
            np.zeros(0, np.int16),
            np.zeros((0, 3, 3), np.float32),
            np.zeros((0, 3), np.float32),
            np.zeros(0, np.float32),
            np.zeros(0, np.int8),
        )

    def __len__(self) -> int:
        return len(self.reason)

    @property
    def success(self) -> np.ndarray:
        return self.reason == SUCCESS

    def poses(self, rows: np.ndarray) -> np.ndarray:
        """(K, 4, 4) world poses of ``rows``."""
        return make_pose(self.R[rows].astype(np.float64), self.p[rows].astype(np.float64))

    def add(
        self,
        scene: BankScene,
        round_index: int,
        poses: np.ndarray,
        widths: np.ndarray,
        reasons: np.ndarray,
    ) -> None:
        """Append one scene's executed samples (poses (G, 4, 4), widths (G,), reasons (G,))."""
        if not (len(poses) == len(widths) == len(reasons)):
            raise ValueError("poses, widths and reasons must have one row per sample")
        self.scenes.append(scene)
        n = len(widths)
        self.scene = np.append(self.scene, np.full(n, len(self.scenes) - 1, np.int32))
        self.round = np.append(self.round, np.full(n, round_index, np.int16))
        self.R = np.concatenate([self.R, poses[:, :3, :3].astype(np.float32)])
        self.p = np.concatenate([self.p, poses[:, :3, 3].astype(np.float32)])
        self.width = np.append(self.width, widths.astype(np.float32))
        self.reason = np.append(self.reason, np.asarray(reasons, np.int8))

    def select(self, rounds: range) -> np.ndarray:
        """Rows of the rounds in ``rounds``."""
        return np.flatnonzero((self.round >= rounds.start) & (self.round < rounds.stop))

    def summary(self) -> list[dict]:
        """Per round and kind: scenes, samples, success and the share of each way they ended."""
        kinds = np.array([s.kind for s in self.scenes])[self.scene] if len(self) else []
        rows = []
        for r in np.unique(self.round):
            for kind in KINDS:
                m = (self.round == r) & (kinds == kind)
                if not m.any():
                    continue
                rows.append(
                    {
                        "round": int(r),
                        "kind": kind,
                        "scenes": int(len(np.unique(self.scene[m]))),
                        "samples": int(m.sum()),
                        "success": float(self.success[m].mean()),
                        "reasons": {
                            k: float((self.reason[m] == i).mean())
                            for i, k in enumerate(RAW_REASONS)
                        },
                    }
                )
        return rows

    def save(self, path: str | Path) -> None:
        """Write the bank (npz, atomically: a run stopped while writing keeps the last one)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp.npz")
        np.savez_compressed(
            tmp,
            scenes=json.dumps([asdict(s) for s in self.scenes]),
            **{k: getattr(self, k) for k in ARRAYS},
        )
        tmp.replace(path)

    @classmethod
    def load(cls, path: str | Path) -> "OutcomeBank":
        """The bank written by ``save``; ValueError naming the file if it is not one."""
        try:
            with np.load(path) as z:
                scenes = [BankScene(**s) for s in json.loads(str(z["scenes"]))]
                arrays = {k: z[k] for k in ARRAYS}
        except Exception as err:  # numpy raises many types for truncated or foreign files
            raise ValueError(f"{path}: not an outcome bank ({type(err).__name__}: {err})") from err
        return cls(scenes, **arrays)


def collect(
    policy,
    views: list[SceneView],
    bank: OutcomeBank,
    round_index: int,
    num_grasps: int,
    seed: int,
    bar=None,
) -> float:
    """Sample ``num_grasps`` grasps of the flow on each view (seeded by ``seed`` and the scene),
    execute them all and add them to ``bank`` as ``round_index``; returns their success rate.
    A view the policy cannot use is skipped (``bar.write`` says so)."""
    policy.eval()
    ok = []
    for view in views:
        try:
            poses, widths = policy.plan(view.seen, num_grasps, seed=seed + view.scene.seed)
        except ValueError as err:
            if bar is not None:
                bar.write(f"scene {view.scene} skipped: {err}")
            continue
        reasons = endings(view, poses, widths)
        bank.add(view.scene, round_index, poses, widths, reasons)
        ok.append(reasons == SUCCESS)
        if bar is not None:
            bar.update()
    return float(np.concatenate(ok).mean()) if ok else 0.0


def views_of(policy, scenes: list[BankScene]) -> list[SceneView]:
    return [v for v in (scene_view(policy, s) for s in scenes) if v is not None]
