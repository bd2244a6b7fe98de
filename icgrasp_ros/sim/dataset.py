"""The grasp dataset: antipodal candidates verified in the executor, one compact file per object.

On-disk format (one ``.npz`` per object in the dataset folder, named after the object with
``/`` as ``__``):
- ``name`` (str): the catalogue name (``proc/mug_017``, ``rand/0421``, a mesh path);
- ``positions`` (N, 3) float32, ``quats_xyzw`` (N, 4) float32: gripper-base poses of the
  verified successful grasps in the object frame; ``widths`` (N,) float32 (m);
  ``contacts`` (N, 2, 3) float32: the two antipodal contact points;
- ``fail_positions``, ``fail_quats_xyzw``, ``fail_widths``, ``fail_reasons`` (uint8 index
  into ``executor.REASONS``): a sample of failed candidates;
- ``candidates`` (int): candidates executed, ``successes`` (int): how many held;
- ``error`` (str): empty, or why the object was rejected (then the arrays are empty).
The object is floating (no table) at the identity pose while its grasps are verified.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import zlib
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from icgrasp_ros.geometry import make_pose, matrix_to_quat_xyzw, quat_xyzw_to_matrix
from icgrasp_ros.sim.antipodal import AntipodalConfig, Grasps, sample_antipodal
from icgrasp_ros.sim.executor import REASONS, GraspExecutor, Scene
from icgrasp_ros.sim.objects import BrokenMeshError, load_object, object_family


@dataclass(frozen=True)
class BuildConfig:
    max_grasps: int = 256  # verified successes kept per object
    max_candidates: int = 1500  # executions per object at most
    pairs_per_round: int = 150  # contact pairs sampled per round
    max_failures: int = 128  # failed candidates kept per object
    seed: int = 0


@dataclass
class ObjectGrasps:
    name: str
    grasps: Grasps  # successes, object frame
    fail_grasps: Grasps
    fail_reasons: np.ndarray
    candidates: int
    successes: int
    error: str = ""


def file_for(out_dir: Path, name: str) -> Path:
    safe = name.replace("/", "__").replace("\\", "__").replace(":", "_")
    return Path(out_dir) / f"{safe}.npz"


def object_seed(name: str, seed: int) -> int:
    return zlib.crc32(name.encode()) ^ seed


def verify_object(name: str, cfg: BuildConfig) -> ObjectGrasps:
    """Sample antipodal candidates round by round and keep those the executor says hold."""
    empty = Grasps(np.zeros((0, 4, 4)), np.zeros(0), np.zeros((0, 2, 3)))
    try:
        obj = load_object(name)
    except BrokenMeshError as err:
        return ObjectGrasps(name, empty, empty, np.zeros(0, np.uint8), 0, 0, str(err))
    rng = np.random.default_rng(object_seed(name, cfg.seed))
    executor = GraspExecutor(Scene(obj, np.eye(4), table=False))
    good, bad, reasons, executed = [], [], [], 0
    rounds_without_candidates = 0
    while (
        executed < cfg.max_candidates
        and sum(map(len, good)) < cfg.max_grasps
        and rounds_without_candidates < 3
    ):
        cand = sample_antipodal(obj, cfg.pairs_per_round, rng, AntipodalConfig())
        cand = cand.subset(np.arange(min(len(cand), cfg.max_candidates - executed)))
        rounds_without_candidates = rounds_without_candidates + 1 if len(cand) == 0 else 0
        results = executor.execute_many(cand.poses, cand.widths)
        executed += len(cand)
        ok = np.array([r.success for r in results], dtype=bool)
        good.append(cand.subset(np.flatnonzero(ok)))
        bad.append(cand.subset(np.flatnonzero(~ok)))
        reasons.append(
            np.array([REASONS.index(r.reason) for r in results if not r.success], dtype=np.uint8)
        )
    succ = _concat(good, empty)
    fail = _concat(bad, empty)
    fail_reasons = np.concatenate(reasons) if reasons else np.zeros(0, np.uint8)
    keep_fail = rng.permutation(len(fail))[: cfg.max_failures]
    return ObjectGrasps(
        name,
        succ.subset(np.arange(min(len(succ), cfg.max_grasps))),
        fail.subset(keep_fail),
        fail_reasons[keep_fail],
        executed,
        len(succ),
    )


def _concat(parts: list[Grasps], empty: Grasps) -> Grasps:
    parts = [p for p in parts if len(p)]
    if not parts:
        return empty
    return Grasps(
        *(np.concatenate([getattr(p, f) for p in parts]) for f in ("poses", "widths", "contacts"))
    )


def save_object(path: Path, og: ObjectGrasps) -> None:
    """Write atomically (temporary file, then rename) so an interrupted build never leaves a
    half-written file that resume would skip."""

    def pose_arrays(g: Grasps) -> tuple[np.ndarray, np.ndarray]:
        quats = matrix_to_quat_xyzw(g.poses[:, :3, :3]) if len(g) else np.zeros((0, 4))
        return g.poses[:, :3, 3].astype(np.float32), np.asarray(quats, np.float32)

    pos, quat = pose_arrays(og.grasps)
    fpos, fquat = pose_arrays(og.fail_grasps)
    tmp = path.with_suffix(".tmp.npz")
    np.savez_compressed(
        tmp,
        name=og.name,
        positions=pos,
        quats_xyzw=quat,
        widths=og.grasps.widths.astype(np.float32),
        contacts=og.grasps.contacts.astype(np.float32),
        fail_positions=fpos,
        fail_quats_xyzw=fquat,
        fail_widths=og.fail_grasps.widths.astype(np.float32),
        fail_reasons=og.fail_reasons,
        candidates=og.candidates,
        successes=og.successes,
        error=og.error,
    )
    tmp.replace(path)


def load_object_grasps(path: Path) -> ObjectGrasps:
    """Read one object's file; ValueError naming the file if it is unreadable."""
    try:
        with np.load(path, allow_pickle=False) as z:

            def grasps(prefix: str, contacts: np.ndarray) -> Grasps:
                R = (
                    quat_xyzw_to_matrix(z[f"{prefix}quats_xyzw"].astype(np.float64))
                    if len(z[f"{prefix}widths"])
                    else np.zeros((0, 3, 3))
                )
                poses = (
                    make_pose(R, z[f"{prefix}positions"].astype(np.float64))
                    if len(R)
                    else np.zeros((0, 4, 4))
                )
                return Grasps(poses, z[f"{prefix}widths"].astype(np.float64), contacts)

            ok = grasps("", z["contacts"].astype(np.float64))
            fail = grasps("fail_", np.zeros((len(z["fail_widths"]), 2, 3)))
            return ObjectGrasps(
                str(z["name"]),
                ok,
                fail,
                z["fail_reasons"],
                int(z["candidates"]),
                int(z["successes"]),
                str(z["error"]),
            )
    except (OSError, KeyError, ValueError, EOFError, zlib.error) as err:
        raise ValueError(f"{path}: unreadable dataset file ({err})") from err


def _build_one(args: tuple[str, Path, BuildConfig]) -> dict:
    name, out_dir, cfg = args
    og = verify_object(name, cfg)
    save_object(file_for(out_dir, name), og)
    return summary_row(og)


def summary_row(og: ObjectGrasps) -> dict:
    return {
        "name": og.name,
        "family": object_family(og.name),
        "grasps": len(og.grasps),
        "candidates": og.candidates,
        "successes": og.successes,
        "error": og.error,
    }


def shard(names: list[str], spec: str | None) -> list[str]:
    """Objects of shard ``i/n`` (0-based i): every n-th name starting at i."""
    if not spec:
        return names
    i, n = (int(x) for x in spec.split("/"))
    if not 0 <= i < n:
        raise ValueError(f"shard {spec}: need 0 <= i < n")
    return names[i::n]


def build(
    names: list[str], out_dir: Path, cfg: BuildConfig, workers: int = 1, progress: bool = True
) -> list[dict]:
    """Build (or resume) the dataset for ``names``; objects with a file already are skipped."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    todo = [n for n in names if not file_for(out_dir, n).exists()]
    jobs = [(n, out_dir, cfg) for n in todo]
    rows: list[dict] = []
    bar = tqdm(total=len(jobs), desc="dataset", unit="obj", disable=not progress)
    if workers > 1 and len(jobs) > 1:
        with mp.get_context("spawn").Pool(workers) as pool:
            for row in pool.imap_unordered(_build_one, jobs):
                rows.append(row)
                bar.update()
    else:
        for job in jobs:
            rows.append(_build_one(job))
            bar.update()
    bar.close()
    return rows


def dataset_rows(out_dir: Path, names: list[str] | None = None) -> list[dict]:
    """Summary rows of every object file in ``out_dir`` (or of ``names`` only)."""
    paths = [file_for(out_dir, n) for n in names] if names else sorted(Path(out_dir).glob("*.npz"))
    return [
        summary_row(load_object_grasps(p))
        for p in paths
        if p.exists() and not p.name.endswith(".tmp.npz")
    ]


def family_stats(rows: list[dict]) -> dict[str, dict]:
    """Per family: objects, rejected, graspable (≥1 grasp), mean grasps per graspable object,
    candidate success rate (successes / executed candidates: the antipodal baseline)."""
    acc: dict[str, dict] = defaultdict(
        lambda: {
            "objects": 0,
            "rejected": 0,
            "graspable": 0,
            "grasps": 0,
            "candidates": 0,
            "successes": 0,
        }
    )
    for r in rows:
        fam = acc[r["family"]]
        fam["objects"] += 1
        fam["rejected"] += bool(r["error"])
        fam["graspable"] += r["grasps"] > 0
        for k in ("grasps", "candidates", "successes"):
            fam[k] += r[k]
    out = {}
    for name, a in sorted(acc.items()):
        out[name] = {
            **a,
            "grasps_per_object": a["grasps"] / max(a["graspable"], 1),
            "candidate_success": a["successes"] / max(a["candidates"], 1),
        }
    return out


def stats_table(stats: dict[str, dict]) -> str:
    """Markdown table of ``family_stats``."""
    lines = [
        "| family | objects | rejected | graspable | grasps/object | candidate success |",
        "|---|---|---|---|---|---|",
    ]
    for name, s in stats.items():
        lines.append(
            f"| {name} | {s['objects']} | {s['rejected']} | {s['graspable']} | "
            f"{s['grasps_per_object']:.0f} | {s['candidate_success']:.3f} |"
        )
    return "\n".join(lines)


def write_summary(out_dir: Path) -> dict:
    stats = family_stats(dataset_rows(out_dir))
    (Path(out_dir) / "summary.json").write_text(json.dumps(stats, indent=1))
    return stats
