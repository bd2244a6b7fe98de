"""The feature bank the context scorer trains on: frozen ϕ features of verified grasps.

Per object: up to ``grasps`` verified dataset grasps, their ϕ features at t = 1 in each grasp's
own frame (``GraspPolicy.grasp_queries``) as stored and half-turned, on three clouds of the
object (A, B: independent full-surface samplings; V: one simulated camera view, or none), and
the hit labels (``regions.grasp_hits``, on cloud A) of ``regions`` random target regions
(``regions.sample_region``). With ``flow`` > 0 it also holds that many of the flow's own samples
on cloud A (without context or table, so close to what the planner's scorer ranks): half from
the prior, half restarted at the resampling rounds' ``steer_restart_t`` on the paths to
FLOW_ANCHORS verified grasps, with their features and hit labels alike. The bank depends only
on the ϕ weights, the object names and the settings, so it is cached (never in the repository)
under a key of all of them.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from icgrasp_ros.model.context_encoder import raw_descriptors
from icgrasp_ros.model.context_scorer import phi_fingerprint
from icgrasp_ros.planning.config import DEFAULTS
from icgrasp_ros.planning.context_affinity import HALF_TURN
from icgrasp_ros.sim.camera import DepthCamera, capture_cloud
from icgrasp_ros.sim.dataset import file_for, load_object_grasps
from icgrasp_ros.sim.executor import GraspExecutor, Scene
from icgrasp_ros.sim.objects import load_object
from icgrasp_ros.sim.regions import HIT_MAJORITY, enclosed_points, sample_region

SURFACE_POINTS = 2048
MIN_VIEW_POINTS = 128
FLOW_ANCHORS = 8  # verified grasps the restarted half of the flow samples is drawn near
CACHE_DIR = Path(os.environ.get("ICGRASP_STEERING_CACHE", "/tmp/icgrasp_steering"))


KEYS = ("fA", "fB", "fV", "has_view", "hits")
FLOW_KEYS = ("fF", "hitsF")


@dataclass
class Bank:
    """O objects of G grasps: features (O, 2, G, D) per cloud (float16; twin 0 as stored,
    twin 1 half-turned), whether a view exists (O,), hits (O, R, G); with flow samples, their
    features on cloud A (O, 2, F, D) and hits (O, R, F), else None."""

    names: list[str]
    fA: np.ndarray
    fB: np.ndarray
    fV: np.ndarray
    has_view: np.ndarray
    hits: np.ndarray
    fF: np.ndarray | None = None
    hitsF: np.ndarray | None = None


def hit_matrix(enclosed: list[np.ndarray], regions: np.ndarray) -> np.ndarray:
    """(R, G) hits (the ``grasp_hits`` definition) of G grasps, given the surface points each
    encloses, for R region masks (R, P)."""
    E = np.zeros((len(enclosed), regions.shape[1]), np.float32)
    for g, e in enumerate(enclosed):
        E[g, e] = 1.0
    n = E.sum(1)
    frac = (regions.astype(np.float32) @ E.T) / np.maximum(n, 1)
    return (frac > HIT_MAJORITY) & (n > 0)[None]


def cloud_features(
    policy, cloud: np.ndarray, poses: np.ndarray, widths: np.ndarray, seed: int
) -> np.ndarray:
    """(2, G, D) float16 ϕ features of grasps (G, 4, 4) in the frame of ``cloud``, as given and
    half-turned, each in its own grasp frame."""
    return encoded_features(policy, policy.encode_cloud(cloud, seed), poses, widths)


def encoded_features(policy, encoded, poses: np.ndarray, widths: np.ndarray) -> np.ndarray:
    """``cloud_features`` on a cloud already through ``policy.encode_cloud``."""
    both = np.concatenate([poses, poses @ HALF_TURN])
    q = policy.grasp_queries(encoded, both, np.concatenate([widths, widths]))
    return raw_descriptors(q).astype(np.float16).reshape(2, len(widths), -1)


def _view(obj, rng: np.random.Generator) -> np.ndarray | None:
    ex = GraspExecutor(Scene(obj, np.eye(4), table=False))
    for _ in range(3):
        v = capture_cloud(ex, 1, rng, DepthCamera(noise_std=0.001))
        if len(v) >= MIN_VIEW_POINTS:
            return v
    return None


def flow_entry(
    policy, cloud: np.ndarray, encoded, anchors: tuple, masks: np.ndarray, count: int, rng
) -> dict:
    """Features (2, count, D) and hits (R, count) of ``count`` flow samples on ``cloud`` (module
    docstring), ``encoded`` by ``policy.encode_cloud``; ``anchors``: (poses, widths) of verified
    grasps to draw FLOW_ANCHORS from."""
    pick = rng.choice(len(anchors[1]), FLOW_ANCHORS, replace=len(anchors[1]) < FLOW_ANCHORS)
    s = rng.integers(1 << 30, size=2)
    plain = policy.plan(cloud, count - count // 2, seed=int(s[0]), encoded=encoded)
    near = policy.plan(
        cloud,
        count // 2,
        seed=int(s[1]),
        encoded=encoded,
        start=(anchors[0][pick], anchors[1][pick]),
        start_t=DEFAULTS.steer_restart_t,
    )
    poses, widths = np.concatenate([plain[0], near[0]]), np.concatenate([plain[1], near[1]])
    enclosed = [np.flatnonzero(enclosed_points(cloud, T, float(w))) for T, w in zip(poses, widths)]
    return {
        "fF": encoded_features(policy, encoded, poses, widths),
        "hitsF": hit_matrix(enclosed, masks),
    }


def verified_entry(
    policy, dataset: Path, name: str, grasps: int, regions: int, rng
) -> tuple[dict, np.ndarray, np.ndarray, object, np.ndarray] | None:
    """One object's verified rows (module docstring) with what further rows share: cloud A
    (object frame), the region masks on it (R, P), A encoded and three seeds; None without
    enough dataset grasps."""
    path = file_for(dataset, name)
    if not path.exists():
        return None
    og = load_object_grasps(path)
    if og.error or len(og.grasps) < grasps // 2:
        return None
    idx = rng.choice(len(og.grasps), grasps, replace=len(og.grasps) < grasps)
    poses, widths = og.grasps.poses[idx], og.grasps.widths[idx]
    obj = load_object(name)
    A, _ = obj.sample_surface(SURFACE_POINTS, rng)
    B, _ = obj.sample_surface(SURFACE_POINTS, rng)
    view = _view(obj, rng)
    seeds = rng.integers(1 << 30, size=3)
    encoded_A = policy.encode_cloud(A, int(seeds[0]))  # the verified and the flow rows share it
    fA = encoded_features(policy, encoded_A, poses, widths)
    fV = np.zeros_like(fA) if view is None else cloud_features(policy, view, poses, widths, 2)
    enclosed = [np.flatnonzero(enclosed_points(A, T, float(w))) for T, w in zip(poses, widths)]
    masks = np.stack([sample_region(A, rng) for _ in range(regions)])
    row = {
        "fA": fA,
        "fB": cloud_features(policy, B, poses, widths, int(seeds[1])),
        "fV": fV,
        "has_view": view is not None,
        "hits": hit_matrix(enclosed, masks),
        "anchors": (poses, widths),
    }
    return row, A, masks, encoded_A, seeds


def object_entry(
    policy, dataset: Path, name: str, grasps: int, regions: int, rng, flow: int = 0
) -> dict | None:
    """One object's bank rows (module docstring), None without enough dataset grasps."""
    verified = verified_entry(policy, dataset, name, grasps, regions, rng)
    if verified is None:
        return None
    row, A, masks, encoded_A, seeds = verified
    anchors = row.pop("anchors")
    if flow:
        # a generator of its own, so every object's verified rows are those of a bank without
        # flow samples
        flow_rng = np.random.default_rng([int(seeds[2]), 1])
        row |= flow_entry(policy, A, encoded_A, anchors, masks, flow, flow_rng)
    return row


def cache_path(settings: list) -> Path:
    """Where the bank made with ``settings`` (JSON-able) is cached."""
    key = json.dumps(settings)
    return CACHE_DIR / f"bank_{hashlib.sha1(key.encode()).hexdigest()[:16]}.npz"


def cached_bank(path: Path, keys: tuple[str, ...], make) -> Bank:
    """The bank cached at ``path``, else ``make()`` (object names, rows: dicts of ``keys``)
    stacked, cached and returned."""
    if path.exists():
        with np.load(path) as z:
            return Bank(list(z["names"]), *(z[k] for k in keys))
    kept, rows = make()
    if not rows:
        raise ValueError("no object of the selection made a bank row")
    stack = {k: np.stack([r[k] for r in rows]) for k in keys}
    CACHE_DIR.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez(tmp, names=np.array(kept), **stack)
    tmp.replace(path)
    return Bank(kept, *(stack[k] for k in keys))


def build_bank(
    policy,
    dataset: str | Path,
    names: list[str],
    seed: int,
    grasps: int = 128,
    regions: int = 32,
    progress: bool = True,
    flow: int = 0,
) -> Bank:
    """The bank of ``names`` (those with dataset grasps), with ``flow`` flow samples per object
    (0: none), cached under CACHE_DIR."""
    from tqdm import tqdm

    if flow == 1 or flow < 0:
        raise ValueError(f"flow samples per object must be 0 or at least 2, got {flow}")
    settings = [phi_fingerprint(policy), names, seed, grasps, regions, SURFACE_POINTS]
    if flow:  # the flow settings enter the key only when there are flow samples
        settings += [flow, FLOW_ANCHORS, DEFAULTS.steer_restart_t]

    def make():
        rng = np.random.default_rng(seed)
        rows, kept = [], []
        with torch.inference_mode():
            for name in tqdm(names, desc="steering bank", unit="obj", disable=not progress):
                row = object_entry(policy, Path(dataset), name, grasps, regions, rng, flow)
                if row is not None:
                    rows.append(row)
                    kept.append(name)
        return kept, rows

    return cached_bank(cache_path(settings), KEYS + (FLOW_KEYS if flow else ()), make)
