"""Training samples for the policy: object clouds (full surface or single view) and their
verified grasps from the dataset, centred and scaled like ``GraspPolicy.prepare`` does."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from icgrasp_ros.camera import DepthCamera, capture_cloud
from icgrasp_ros.dataset import file_for, load_object_grasps
from icgrasp_ros.executor import GraspExecutor, Scene
from icgrasp_ros.flow_matching import FlowState
from icgrasp_ros.objects import load_object

SURFACE_POINTS = 2048
VIEWS_PER_OBJECT = 4
MIN_GRASPS = 8


@dataclass
class ObjectSamples:
    name: str
    surface: np.ndarray          # (SURFACE_POINTS, 3) object frame
    views: list[np.ndarray]      # single-view partial clouds, object frame
    positions: np.ndarray        # (N, 3) grasp base positions, object frame
    rotations: np.ndarray        # (N, 3, 3)
    widths: np.ndarray           # (N,)


def load_samples(dataset_dir: Path, names: list[str], seed: int, progress: bool = True) -> list[ObjectSamples]:
    """Objects of ``names`` with at least MIN_GRASPS verified grasps, with their clouds.

    Partial views come from the simulated camera around the floating object (any direction,
    as the object may rest in any pose in front of a real camera)."""
    rng = np.random.default_rng(seed)
    out = []
    for name in tqdm(names, desc="clouds", unit="obj", disable=not progress):
        path = file_for(dataset_dir, name)
        if not path.exists():
            continue
        og = load_object_grasps(path)
        if og.error or len(og.grasps) < MIN_GRASPS:
            continue
        obj = load_object(name)
        surface, _ = obj.sample_surface(SURFACE_POINTS, rng)
        ex = GraspExecutor(Scene(obj, np.eye(4), table=False))
        cam = DepthCamera(noise_std=0.001)
        views = [capture_cloud(ex, 1, rng, cam) for _ in range(VIEWS_PER_OBJECT)]
        views = [v for v in views if len(v) >= 64]
        out.append(ObjectSamples(name, surface, views, og.grasps.poses[:, :3, 3], og.grasps.poses[:, :3, :3],
                                 og.grasps.widths))
    return out


def draw_batch(samples: list[ObjectSamples], num_scenes: int, grasps_per_scene: int, num_points: int,
               pos_scale: float, partial_fraction: float, rng: np.random.Generator
               ) -> tuple[list[np.ndarray], FlowState]:
    """Clouds (centred, scaled, ≤ num_points each) and target grasps x1, grouped by scene."""
    clouds, R, p, w = [], [], [], []
    for i in rng.choice(len(samples), num_scenes):
        s = samples[i]
        cloud = s.views[rng.integers(len(s.views))] if s.views and rng.random() < partial_fraction else s.surface
        if len(cloud) > num_points:
            cloud = cloud[rng.choice(len(cloud), num_points, replace=False)]
        c = cloud.mean(0)
        clouds.append((cloud - c) / pos_scale)
        g = rng.choice(len(s.widths), grasps_per_scene)
        R.append(s.rotations[g])
        p.append((s.positions[g] - c) / pos_scale)
        w.append(s.widths[g])
    as_t = lambda xs: torch.as_tensor(np.concatenate(xs), dtype=torch.float32)
    return clouds, FlowState(as_t(R), as_t(p), as_t(w))
