"""Planning latency, cloud in to grasps out (``icgrasp bench plan``)."""

from __future__ import annotations

import time

import numpy as np
import torch

from icgrasp_ros.geometry import make_pose, random_rotations
from icgrasp_ros.geometry.segmentation import remove_support
from icgrasp_ros.planning.config import DEFAULTS
from icgrasp_ros.planning.context_store import ContextEntry, ContextStore
from icgrasp_ros.planning.context_transfer import transfer_grasps
from icgrasp_ros.planning.planner import GraspPlanner
from icgrasp_ros.sim.objects import load_object

PROFILE_OBJECT = "proc/mug_000"


def profile_cloud(points: int, obj: str = PROFILE_OBJECT, seed: int = 0) -> np.ndarray:
    """The cloud every plan benchmark times: ``points`` seeded surface samples of ``obj``
    (N, 3), in metres."""
    cloud, _ = load_object(obj).sample_surface(points, np.random.default_rng(seed))
    return cloud


def scene_obstacles(points: int, obj: str = PROFILE_OBJECT, seed: int = 0) -> np.ndarray:
    """The obstacles of a scene cloud of ``points`` points: a cluttered table around ``obj``
    (four neighbours, ``sim.clutter``) seen from robot camera views, the table removed by
    segmentation, and what is left that is not ``obj``'s own (K, 3), in the frame of
    ``profile_cloud`` (``obj`` at the origin): what the ``collide`` stage checks against."""
    from icgrasp_ros.geometry import pose_inverse
    from icgrasp_ros.geometry.transforms import transform_points
    from icgrasp_ros.sim.camera import OBJECT, RobotView
    from icgrasp_ros.sim.clutter import ClutterSettings, cluttered, place_neighbours
    from icgrasp_ros.sim.executor import GraspExecutor, Scene, settle_on_table
    from icgrasp_ros.sim.objects import resolve_objects

    target = load_object(obj)
    pose = settle_on_table(target, np.eye(3))
    rng = np.random.default_rng(seed)
    others = [load_object(n) for n in resolve_objects("proc:1") if n != obj]
    placed = place_neighbours(target, pose, others, ClutterSettings(neighbours=(4, 4)), rng)
    executor = GraspExecutor(cluttered(Scene(target, pose), placed))
    clouds, labels = [], []
    while sum(map(len, clouds)) < points:
        cloud, label = RobotView().capture_scene(executor, rng)
        clouds.append(cloud), labels.append(label)
    keep = rng.choice(sum(map(len, clouds)), points, replace=False)
    cloud, label = np.concatenate(clouds)[keep], np.concatenate(labels)[keep]
    above = remove_support(cloud, "plane", seed=seed)
    rest = above.rest[label[above.index] != OBJECT]
    return transform_points(pose_inverse(pose), rest)


def bench_context(policy, obj, size: int, seed: int):
    """``size`` context entries on ``obj`` (each in its own random pose, a grasp the policy
    plans there): their clouds, poses and widths, and their queries encoded once as the
    planner's cache does; None for size 0."""
    if not size or policy.context_encoder is None:
        return None
    rng = np.random.default_rng(seed + 1)
    clouds, poses, widths = [], [], []
    for k in range(size):
        Q = make_pose(random_rotations(1, rng)[0], rng.uniform(-0.2, 0.2, 3))
        pts, _ = obj.sample_surface(1024, rng)
        cloud = pts @ Q[:3, :3].T + Q[:3, 3]
        pose, width = policy.plan(cloud, 1, seed=seed + k)
        clouds.append(cloud), poses.append(pose[0]), widths.append(width[0])
    poses, widths = np.stack(poses), np.array(widths)
    return policy.encode_context(clouds, poses, widths), (clouds, poses, widths)


def successes_store(clouds, poses, widths, capacity: int) -> ContextStore:
    """An in-memory store holding the successes (world-frame clouds, 4x4 poses, widths in m)."""
    store = ContextStore(None, capacity=capacity)
    for cloud, pose, width in zip(clouds, poses, widths):
        store.add(ContextEntry(cloud.astype(np.float32), pose, float(width), "world", True))
    return store


def _planner(policy, entries, size: int, transfer_t: float) -> GraspPlanner:
    """A planner whose store holds the ``size`` context ``entries`` (clouds, poses, widths)."""
    store = successes_store(*(entries or ((), (), ())), capacity=max(size, 1))
    return GraspPlanner(policy, store, context_size=size, transfer_t=transfer_t)


def bench_plan(
    policy,
    num_grasps: tuple[int, ...] = (8, 32, 128),
    points: tuple[int, ...] = (512, 1024, 4096),
    steps: int = DEFAULTS.flow_steps,
    repeats: int = 10,
    obj: str = PROFILE_OBJECT,
    seed: int = 0,
    context_sizes: tuple[int, ...] = (0,),
    transfer_t: float = 0.0,
    ranked: bool = False,
) -> dict:
    """p50/p95 wall time of ``policy.plan`` per (context size, grasps, cloud size), after one
    warm-up call each. The cloud is a seeded surface sample of ``obj``; each repeat uses another
    flow seed. Context sizes > 0 need a policy with a context encoder (others are skipped);
    with ``transfer_t`` > 0 the time includes the context transfer onto the cloud, as the
    planner runs it. ``ranked`` times the planner's whole ``plan`` instead (flow, clearance,
    ranking; with a context, its store holding the entries, ``transfer_t`` its
    ``context_transfer``, so 0 times the learned steering where it applies); with a success
    scorer, plans with it and without it (the scorer detached) are compared
    (``p50_ms_without_scorer``). For each cloud and grasp count
    the compared plans alternate repeat by repeat, so their ratio sees the same machine (this
    machine's speed moves by tens of percent between runs minutes apart)."""
    o = load_object(obj)
    contexts = {}
    for size in context_sizes:
        context = bench_context(policy, o, size, seed)
        if not size or context is not None:
            contexts[size] = context or (None, None)
    planners = {
        size: _planner(policy, entries, size, transfer_t)
        for size, (_, entries) in contexts.items()
        if ranked
    }
    scorers = [policy.success_scorer] + (
        [None] if ranked and policy.success_scorer is not None else []
    )
    configs = []
    for n_pts in points:
        cloud = profile_cloud(n_pts, obj, seed)
        for n in num_grasps:

            def plan(size: int, s: int, n: int = n) -> None:
                if planners:
                    planners[size].plan(cloud, n, steps, s)
                    return
                queries, entries = contexts[size]
                start = transfer_grasps(cloud, *entries, s) if entries and transfer_t else None
                policy.plan(
                    cloud, n, seed=s, steps=steps, context=queries, start=start, start_t=transfer_t
                )

            variants = [(size, sc) for size in contexts for sc in range(len(scorers))]
            times = {v: [] for v in variants}
            for size, _ in variants:
                plan(size, seed)
            for r in range(repeats):
                for size, sc in variants:
                    policy.success_scorer = scorers[sc]
                    start = time.perf_counter()
                    plan(size, seed + r)
                    times[(size, sc)].append(1000 * (time.perf_counter() - start))
            policy.success_scorer = scorers[0]
            for size in contexts:
                row = {
                    "num_grasps": n,
                    "points": n_pts,
                    "context": size,
                    "steps": steps,
                    "transfer_t": transfer_t if size else 0.0,
                    "ranked": ranked,
                    "p50_ms": float(np.percentile(times[(size, 0)], 50)),
                    "p95_ms": float(np.percentile(times[(size, 0)], 95)),
                }
                if len(scorers) > 1:
                    row["p50_ms_without_scorer"] = float(np.percentile(times[(size, 1)], 50))
                configs.append(row)
    configs.sort(key=lambda c: list(contexts).index(c["context"]))  # stable: by size, then as run
    return {"threads": torch.get_num_threads(), "device": "cpu", "configs": configs}
