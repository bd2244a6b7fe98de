"""Evaluation of planned grasps in the executor: success, coverage, and the antipodal baseline.

A scene is an object from the catalogue in a random pose (floating, the dataset's setting),
seen as a full-surface cloud or a single-view partial cloud from the simulated camera. The
policy plans on the cloud; the executor runs every planned grasp. The antipodal baseline
draws the same number of candidates from the mesh (after its geometric pre-filter) on the
same scene.
"""

from __future__ import annotations

import zlib
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from icgrasp_ros.geometry import make_pose, random_rotations
from icgrasp_ros.geometry.gripper import tcp_positions
from icgrasp_ros.model.policy import EncodedCloud
from icgrasp_ros.sim.antipodal import sample_antipodal
from icgrasp_ros.sim.camera import DepthCamera, capture_cloud
from icgrasp_ros.sim.executor import REASONS, GraspExecutor, GraspResult, Protocol, Scene
from icgrasp_ros.sim.objects import BrokenMeshError, GraspObject, load_object

COVERAGE_RADIUS = 0.02  # m between fingertip centres for a reference grasp to count as covered
CLOUD_KINDS = ("full", "partial")


@dataclass
class EvalScene:
    obj: GraspObject
    pose: np.ndarray  # 4x4 object-to-world
    seed: int
    protocol: Protocol | None = None  # the executor's; None = the documented default
    table: bool = False  # resting on the sim's table (z = 0) instead of floating

    def executor(self) -> GraspExecutor:
        return GraspExecutor(Scene(self.obj, self.pose, table=self.table), self.protocol)

    def cloud(self, kind: str, executor: GraspExecutor, num_points: int = 2048) -> np.ndarray:
        """World-frame cloud: ``full`` surface samples or a ``partial`` single camera view."""
        rng = np.random.default_rng(self.seed + 1)
        if kind == "full":
            pts, _ = self.obj.sample_surface(num_points, rng)
            return pts @ self.pose[:3, :3].T + self.pose[:3, 3]
        if kind == "partial":
            return capture_cloud(executor, 1, rng, DepthCamera(noise_std=0.001))
        raise ValueError(f"cloud kind must be one of {CLOUD_KINDS}, got {kind!r}")


def encode_or_skip(
    policy, cloud: np.ndarray, scene: EvalScene, kind: str, warn: Callable[[str], object]
) -> EncodedCloud | None:
    """``policy.encode_cloud`` of a scene's cloud, or None after ``warn(message)`` if the policy
    cannot use it (e.g. a view that sees the object edge-on, too few points)."""
    try:
        return policy.encode_cloud(cloud, scene.seed)
    except ValueError as err:
        warn(f"scene {scene.obj.name} ({kind}) skipped: {err}")
        return None


def make_scenes(
    names: list[str], num_scenes: int, seed: int, protocol: Protocol | None = None
) -> list[EvalScene]:
    """``num_scenes`` scenes cycling over the loadable objects, each in a seeded random pose,
    executed with ``protocol`` (None: the executor's default)."""
    objs = load_objects(names)
    return [
        floating_scene(objs[k % len(objs)], zlib.crc32(f"{seed}:{k}".encode()), protocol)[0]
        for k in range(num_scenes)
    ]


def floating_scene(
    obj: GraspObject, seed: int, protocol: Protocol | None = None
) -> tuple[EvalScene, np.random.Generator]:
    """``obj`` floating in a random pose drawn from ``seed`` (within 0.1 m of the origin), and
    the generator after the draw."""
    rng = np.random.default_rng(seed)
    pose = make_pose(random_rotations(1, rng)[0], rng.uniform(-0.1, 0.1, 3))
    return EvalScene(obj, pose, seed, protocol), rng


def load_objects(names: list[str]) -> list[GraspObject]:
    """The loadable objects of ``names`` (broken meshes left out); ValueError if none is."""
    objs = []
    for name in names:
        try:
            objs.append(load_object(name))
        except BrokenMeshError:
            continue
    if not objs:
        raise ValueError("no loadable objects in the selection")
    return objs


def coverage(
    planned_tcp: np.ndarray, reference_tcp: np.ndarray, radius: float = COVERAGE_RADIUS
) -> float:
    """Fraction of reference grasps (the object's verified dataset grasps, same frame) with a
    planned grasp whose fingertip centre lies within ``radius``: low values show mode collapse."""
    if not len(reference_tcp):
        return float("nan")
    if not len(planned_tcp):
        return 0.0
    d = np.linalg.norm(reference_tcp[:, None] - planned_tcp[None], axis=-1)
    return float((d.min(1) < radius).mean())


def antipodal_baseline(scene: EvalScene, num_grasps: int) -> tuple[np.ndarray, np.ndarray]:
    """``num_grasps`` antipodal candidates (mesh-based, pre-filtered), world frame."""
    rng = np.random.default_rng(scene.seed + 2)
    cand = sample_antipodal(scene.obj, max(num_grasps, 64), rng)
    idx = rng.permutation(len(cand))[:num_grasps]
    return scene.pose @ cand.poses[idx], cand.widths[idx]


def reason_shares(reasons: list[str], kinds: tuple[str, ...]) -> dict[str, float]:
    """Share of each of ``kinds`` among ``reasons`` (all zero where there are none)."""
    n = max(1, len(reasons))
    return {k: reasons.count(k) / n for k in kinds}


def success_rate(results: list[GraspResult]) -> float:
    return float(np.mean([r.success for r in results])) if results else 0.0


def reference_tcp(dataset_dir: str | None, scene: EvalScene) -> np.ndarray:
    """Fingertip centres of the object's verified dataset grasps in the scene's world frame
    (empty if the object has no dataset file)."""
    from pathlib import Path

    from icgrasp_ros.sim.dataset import file_for, load_object_grasps

    path = file_for(Path(dataset_dir), scene.obj.name) if dataset_dir else None
    if path is None or not path.exists():
        return np.zeros((0, 3))
    return tcp_positions(scene.pose @ load_object_grasps(path).grasps.poses)


def evaluate_base(
    policy,
    names: list[str],
    num_scenes: int,
    num_grasps: int,
    seed: int,
    cloud_kinds: tuple[str, ...] = CLOUD_KINDS,
    dataset_dir: str | None = "data/grasps",
    progress: bool = True,
    top_k: int = 4,
    protocol: Protocol | None = None,
) -> dict:
    """The base evaluation on the same scenes and grasp counts, per cloud kind: the policy's raw
    grasps; the same after clearance against the cloud (``grasp_refinement``, what the planner
    node publishes) with the share found clear and the success among the top ``top_k`` by the
    planner's score, beside the best ``top_k`` by outcome (``oracle``: what a perfect
    ranking would reach) and ``score_auroc``; coverage of the refined successes; the antipodal
    baseline beside them. A cloud the policy cannot use (too few points) skips that scene's
    kind with a warning (``skipped`` counts them). ``protocol``: the executor's (None: default)."""
    from tqdm import tqdm

    from icgrasp_ros.planning.ranking import rank_against_cloud, scorer_of

    scenes = make_scenes(names, num_scenes, seed, protocol)
    keys = (
        "raw",
        "raw_reason",
        "refined",
        "clear",
        "clear_success",
        "top_k",
        "oracle",
        "scored",
        "antipodal",
        "cov",
        "cov_antipodal",
        "skipped",
    )
    acc = {k: {key: [] for key in keys} for k in cloud_kinds}
    for scene in tqdm(scenes, desc="eval", unit="scene", disable=not progress):
        ex = scene.executor()
        ref_tcp = reference_tcp(dataset_dir, scene)
        base_poses, base_widths = antipodal_baseline(scene, num_grasps)
        base_ok = np.array([r.success for r in ex.execute_many(base_poses, base_widths)], bool)
        for kind in cloud_kinds:
            cloud = scene.cloud(kind, ex)
            encoded = encode_or_skip(policy, cloud, scene, kind, tqdm.write)
            if encoded is None:
                acc[kind]["skipped"].append(1)
                continue
            poses, widths = policy.plan(cloud, num_grasps, seed=scene.seed, encoded=encoded)
            raw = ex.execute_many(poses, widths)
            raw_ok = np.array([r.success for r in raw], bool)
            ranked, ranked_widths, scores, clear = rank_against_cloud(
                cloud, poses, widths, scene.seed, success_of=scorer_of(policy, encoded)
            )
            ok = np.array([r.success for r in ex.execute_many(ranked, ranked_widths)], bool)
            a = acc[kind]
            a["raw"] += list(raw_ok)
            a["raw_reason"] += [r.reason for r in raw]
            a["refined"] += list(ok)
            a["clear"] += list(clear)
            a["clear_success"] += list(ok[clear])
            a["top_k"] += list(ok[:top_k])
            a["oracle"].append(min(top_k, int(ok.sum())) / top_k)
            a["scored"].append((scores[clear], ok[clear]))
            a["antipodal"] += list(base_ok)
            a["cov"].append(coverage(tcp_positions(ranked[ok]), ref_tcp))
            a["cov_antipodal"].append(coverage(tcp_positions(base_poses[base_ok]), ref_tcp))
    out = {}
    for kind, a in acc.items():
        mean = lambda xs: float(np.mean(xs)) if len(xs) else None
        out[kind] = {
            "success": mean(a["refined"]),
            "raw_success": mean(a["raw"]),
            "raw_reasons": reason_shares(a["raw_reason"], REASONS),
            "clear_fraction": mean(a["clear"]),
            "clear_success": mean(a["clear_success"]),
            f"top{top_k}_success": mean(a["top_k"]),
            f"top{top_k}_oracle": mean(a["oracle"]),
            "score_auroc": score_auroc(a["scored"]),
            "antipodal_success": mean(a["antipodal"]),
            "coverage": _nanmean(a["cov"]),
            "antipodal_coverage": _nanmean(a["cov_antipodal"]),
            "skipped": len(a["skipped"]),
        }
    return {
        "scenes": len(scenes),
        "grasps_per_scene": num_grasps,
        "clouds": out,
        "context_sizes": {"0": {"success": out[cloud_kinds[0]]["success"]}},
    }


def score_auroc(scored: list[tuple[np.ndarray, np.ndarray]]) -> float | None:
    """How well the planner's score tells holding from failing clear grasps of the same plan: the
    share of (success, failure) pairs within a plan that it orders right (ties count half); None
    without such a pair. Within plans, because the score is only ever compared there."""
    right = pairs = 0.0
    for scores, ok in scored:
        diff = scores[ok][:, None] - scores[~ok][None]
        right += (diff > 0).sum() + 0.5 * (diff == 0).sum()
        pairs += diff.size
    return float(right / pairs) if pairs else None


def _nanmean(x: list[float]) -> float | None:
    x = [v for v in x if not np.isnan(v)]
    return float(np.mean(x)) if x else None
