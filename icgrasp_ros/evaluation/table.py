"""Evaluation where a robot's user is: an object at rest on the table, one camera view.

Each scene settles an object from the catalogue in a seeded random stable pose on the sim's
table (top at z = 0) and looks at it once from where a robot's camera would be
(``sim.camera.RobotView``); the cloud holds the object's points only (the table cropped, as the
planner's ``segmentation: plane`` leaves it). Every grasp is executed on the table, so a grasp
through it fails. Three things are measured on the same scenes: the flow's raw samples (no
post-processing), what the planner publishes with the table as its support plane (the first
grasp, the best ``top_k``, all of them), and the antipodal sampler with the mesh, its candidates
above the table, as a reference.
"""

from __future__ import annotations

import zlib

import numpy as np

from icgrasp_ros.geometry import gripper, random_rotations
from icgrasp_ros.geometry.support import with_support
from icgrasp_ros.planning.config import DEFAULTS
from icgrasp_ros.planning.context_store import ContextStore
from icgrasp_ros.planning.planner import GraspPlanner
from icgrasp_ros.planning.refinement import above_plane
from icgrasp_ros.sim.antipodal import sample_antipodal
from icgrasp_ros.sim.camera import RobotView
from icgrasp_ros.sim.executor import REASONS, TABLE_PLANE, GraspExecutor, settle_on_table
from icgrasp_ros.sim.objects import GraspObject, object_family

from .base import EvalScene, encode_or_skip, load_objects, reason_shares

PLANE = np.asarray(TABLE_PLANE)
TABLE = "table"  # the cloud kind of these scenes (``icgrasp eval --clouds table``)
# how a raw sample ends: through the table top, or the executor's reasons (sim.executor.REASONS)
RAW_REASONS = ("table", *REASONS)
# per family of objects (``families``): per-scene means of the raw samples, the first
# published grasp, all published and the antipodal reference
FAMILY_FIGURES = ("raw", "first", "published", "antipodal")
# m: retreats along the approach that tell a colliding sample that went too deep
DEPTH_PROBES = (0.01, 0.02)


def make_table_scenes(names: list[str], num_scenes: int, seed: int) -> list[EvalScene]:
    """``num_scenes`` scenes cycling over the loadable objects in a seeded order (so that a few
    scenes already span the catalogue's families), each settled on the table from a seeded
    random orientation (at the table centre)."""
    if num_scenes <= 0:
        return []
    objs = load_objects(names)
    order = np.random.default_rng(zlib.crc32(f"{seed}:table".encode())).permutation(len(objs))
    return [
        table_scene(objs[order[k % len(objs)]], zlib.crc32(f"{seed}:table:{k}".encode()))
        for k in range(num_scenes)
    ]


def table_scene(obj: GraspObject, seed: int) -> EvalScene:
    """``obj`` settled on the table from a random orientation drawn from ``seed``."""
    pose = settle_on_table(obj, random_rotations(1, np.random.default_rng(seed))[0])
    return EvalScene(obj, pose, seed, table=True)


def table_cloud(
    scene: EvalScene, executor: GraspExecutor, view: RobotView = RobotView()
) -> np.ndarray:
    """The scene's one robot-camera view (N, 3, world frame), seeded by the scene."""
    return view.capture(executor, np.random.default_rng(scene.seed + 1))


def policy_cloud(policy, cloud: np.ndarray, seed: int) -> np.ndarray:
    """The cloud as the policy takes it on the table: with the table under the object if the
    policy was trained so (``support_margin``), as the planner gives it."""
    return with_support(cloud, PLANE, policy.config.support_margin, seed)


def raw_success(policy, scenes: list[EvalScene], num_grasps: int, seed: int) -> float:
    """Success of the flow's raw samples on the table ``scenes`` (training validation)."""
    ok = []
    for scene in scenes:
        ex = scene.executor()
        cloud = policy_cloud(policy, table_cloud(scene, ex), scene.seed)
        ok += _executed(ex, *policy.plan(cloud, num_grasps, seed=seed + scene.seed))
    return float(np.mean(ok)) if ok else 0.0


def antipodal_on_table(scene: EvalScene, num_grasps: int) -> tuple[np.ndarray, np.ndarray]:
    """Up to ``num_grasps`` mesh-based antipodal candidates that stay above the table."""
    rng = np.random.default_rng(scene.seed + 2)
    cand = sample_antipodal(scene.obj, max(4 * num_grasps, 128), rng)
    poses = scene.pose @ cand.poses
    keep = np.flatnonzero(above_plane(poses, cand.widths, PLANE))
    idx = rng.permutation(keep)[:num_grasps]
    return poses[idx], cand.widths[idx]


def evaluate_table(
    policy,
    names: list[str],
    num_scenes: int,
    num_grasps: int,
    seed: int,
    top_k: int = 4,
    progress: bool = True,
    planner_options: dict | None = None,
    steps: int = DEFAULTS.flow_steps,
    view: RobotView = RobotView(),
    traces: list | None = None,
) -> dict:
    """Raw, planner and antipodal success on ``num_scenes`` table scenes (module docstring);
    ``raw_first_success``: the first raw sample that stays above the table, what the flow gives
    with no stage but the table check.
    ``planner_options``: keyword arguments of ``GraspPlanner`` (e.g. ``topup=0`` to ablate a
    stage); ``steps``: the planner's flow steps (the raw samples take the policy's own);
    ``view``: the camera (e.g. with edge artefacts, ``RobotView.edge_mix``);
    ``raw_reasons``: how the raw samples end (``RAW_REASONS``, shares summing to 1);
    ``raw_too_deep``: the share of raw samples that went too deep (``too_deep``). A plan
    that publishes nothing counts as a failed first grasp (``empty`` counts them); a view the
    policy cannot use skips the scene with a warning (``skipped``). ``traces``: a list the
    planner's trace of every plan is appended to (``planning.trace``). ``families``: per
    object family (``sim.objects.object_family``), the scenes and the per-scene means of
    FAMILY_FIGURES (the whole set's figures weigh grasps, these weigh scenes; a scene where the
    planner publishes nothing or the antipodal sampler finds no candidate above the table counts
    0 there)."""
    from tqdm import tqdm

    planner = GraspPlanner(policy, ContextStore(None), **(planner_options or {}))
    acc = {
        k: []
        for k in (
            "raw",
            "raw_reason",
            "raw_deep",
            "raw_first",
            "first",
            "top",
            "published",
            "antipodal",
        )
    }
    families: dict[str, dict[str, list]] = {}
    empty = skipped = 0
    for scene in tqdm(
        make_table_scenes(names, num_scenes, seed),
        desc="table",
        unit="scene",
        disable=not progress,
    ):
        ex = scene.executor()
        cloud = table_cloud(scene, ex, view)
        seen = policy_cloud(policy, cloud, scene.seed)
        encoded = encode_or_skip(policy, seen, scene, TABLE, tqdm.write)
        if encoded is None:
            skipped += 1
            continue
        raw = policy.plan(seen, num_grasps, seed=scene.seed, encoded=encoded)
        reasons = raw_reasons(ex, *raw)
        raw_ok = [r == "ok" for r in reasons]
        acc["raw"] += raw_ok
        acc["raw_reason"] += reasons
        acc["raw_deep"] += list(too_deep(ex, *raw))
        clear = np.flatnonzero(above_plane(*raw, PLANE))
        acc["raw_first"].append(bool(len(clear)) and raw_ok[clear[0]])
        plan = planner.plan(cloud, num_grasps, steps, scene.seed, PLANE)
        if traces is not None:
            traces.append(plan.trace)
        ok = _executed(ex, plan.poses, plan.widths)
        empty += not ok
        acc["first"].append(ok[0] if ok else False)
        acc["top"].append(float(np.mean(ok[:top_k])) if ok else 0.0)
        acc["published"] += ok
        antipodal = _executed(ex, *antipodal_on_table(scene, num_grasps))
        acc["antipodal"] += antipodal
        fam = families.setdefault(object_family(scene.obj.name), {k: [] for k in FAMILY_FIGURES})
        for key, values in zip(FAMILY_FIGURES, (raw_ok, ok[:1] or [False], ok, antipodal)):
            fam[key].append(float(np.mean(values)) if len(values) else 0.0)
    mean = lambda xs: float(np.mean(xs)) if len(xs) else None
    return {
        "scenes": num_scenes,
        "grasps_per_scene": num_grasps,
        "raw_success": mean(acc["raw"]),
        "raw_reasons": reason_shares(acc["raw_reason"], RAW_REASONS),
        "raw_too_deep": mean(acc["raw_deep"]),
        "raw_first_success": mean(acc["raw_first"]),
        "first_success": mean(acc["first"]),
        f"top{top_k}_success": mean(acc["top"]),
        "published_success": mean(acc["published"]),
        "published_per_scene": len(acc["published"]) / max(1, len(acc["first"])),
        "antipodal_success": mean(acc["antipodal"]),
        "empty": empty,
        "skipped": skipped,
        "families": {
            name: {"scenes": len(f["first"]), **{k: mean(v) for k, v in f.items()}}
            for name, f in sorted(families.items())
        },
    }


def families_markdown(result: dict) -> str:
    """The per-family rows of an ``evaluate_table`` result as a Markdown table."""
    lines = [
        "| family | scenes | raw | first | published | antipodal |",
        "|---|---|---|---|---|---|",
    ]
    for name, f in result["families"].items():
        cells = " | ".join(f"{f[k]:.2f}" for k in FAMILY_FIGURES)
        lines.append(f"| {name} | {f['scenes']} | {cells} |")
    return "\n".join(lines) + "\n"


def raw_reasons(ex: GraspExecutor, poses: np.ndarray, widths: np.ndarray) -> list[str]:
    """How each grasp ends on the table scene: ``"ok"`` where it holds, ``"table"`` where it
    fails with its palm or a finger below the table top at the grasp pose, else the executor's
    reason (a ``"collision"`` is then one with the object). Every grasp is executed, so the
    successes are those of ``_executed``."""
    through = ~above_plane(poses, widths, PLANE)
    results = ex.execute_many(poses, widths)
    return ["table" if t and not r.success else r.reason for r, t in zip(results, through)]


def too_deep(ex: GraspExecutor, poses: np.ndarray, widths: np.ndarray) -> np.ndarray:
    """Mask of grasps (world poses (G, 4, 4), widths (G,) m) that collide at their pose, with
    the object or the table, and are clear of both backed off along their approach by one of
    DEPTH_PROBES: they went too deep, and no wider opening was tried."""
    out = np.zeros(len(poses), dtype=bool)
    for k, (T, w) in enumerate(zip(poses, widths)):
        if ex.collides(T, w):
            backs = (gripper.retreated(T[None], d)[0] for d in DEPTH_PROBES)
            out[k] = any(not ex.collides(B, w) for B in backs)
    return out


def _executed(ex: GraspExecutor, poses: np.ndarray, widths: np.ndarray) -> list[bool]:
    return [r.success for r in ex.execute_many(poses, widths)]
