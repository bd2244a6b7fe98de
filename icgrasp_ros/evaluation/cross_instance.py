"""Cross-instance in-context protocol: the context grasps were made on one object, the plan is on
another, so registering the context cloud onto the scene cannot carry them over exactly.

Each task is a ``context.RegionTask`` whose context entries come from its ``source`` object:

- ``instance``: a procedural family's named region (a mug's handle, a hammer's head, ...). The
  scene shows an instance that training never saw (indices 10–19) in a random pose; the context
  is the dataset's verified grasps on that region of a training instance (0–9) of the same
  family; a planned grasp hits when it encloses the region on the scene's instance.
- ``stretch``: an object of a set and its stretched twin (each axis scaled independently in
  [0.85, 1.15], ``sim.objects.stretched``). A random target region on the object, drawn as
  Table I draws them, is carried onto the twin by the stretch (the same surface points,
  scaled); the context is the object's grasps that hit it; the scene shows the twin.
"""

from __future__ import annotations

import zlib
from pathlib import Path

import numpy as np

from icgrasp_ros.evaluation.base import floating_scene
from icgrasp_ros.evaluation.context import (
    SURFACE_POINTS,
    RegionTask,
    dataset_grasps,
    pick_region,
)
from icgrasp_ros.sim.objects import load_object, stretched
from icgrasp_ros.sim.procedural import FAMILIES, named_region_parts, procedural_name
from icgrasp_ros.sim.regions import grasp_hits, named_region_mask

SOURCE_INSTANCES = range(0, 10)  # procedural instances in the training set
TARGET_INSTANCES = range(10, 20)  # instances training never saw
STRETCH = (0.85, 1.15)  # per-axis scale of a stretched twin


def make_instance_tasks(
    num_scenes: int, seed: int, dataset_dir: str | Path, families: tuple[str, ...] = FAMILIES
) -> list[RegionTask]:
    """``num_scenes`` seeded (family, named region, target instance, source instance) draws
    over the ``families`` with named regions; a draw whose source has fewer than two verified
    grasps on the region, or whose target shows no point of it, is skipped and another drawn."""
    regions = {f: sorted(named_region_parts(f)) for f in families if named_region_parts(f)}
    if not regions:
        raise ValueError(f"no family with named regions among {families}")
    tasks, objects, grasps = [], {}, {}
    for k in range(20 * num_scenes):
        if len(tasks) == num_scenes:
            break
        s = zlib.crc32(f"{seed}:instance:{k}".encode())
        pick = np.random.default_rng(s + 1)
        family = sorted(regions)[pick.integers(len(regions))]
        region = regions[family][pick.integers(len(regions[family]))]
        names = [
            procedural_name(family, int(pick.choice(r)))
            for r in (TARGET_INSTANCES, SOURCE_INSTANCES)
        ]
        for name in names:
            if name not in objects:
                objects[name] = load_object(name)
        target, source = (objects[n] for n in names)
        if names[1] not in grasps:
            grasps[names[1]] = dataset_grasps(dataset_dir, names[1])
        task = _instance_task(target, source, grasps[names[1]], region, s)
        if task is not None:
            tasks.append(task)
    return tasks


def _instance_task(target, source, grasps, region: str, seed: int) -> RegionTask | None:
    if grasps is None:
        return None
    scene, rng = floating_scene(target, seed)
    surface, _ = target.sample_surface(SURFACE_POINTS, rng)
    mask = named_region_mask(target, surface, region)
    src_surface, _ = source.sample_surface(SURFACE_POINTS, rng)
    src_mask = named_region_mask(source, src_surface, region)
    hit = np.flatnonzero(grasp_hits(src_surface, src_mask, grasps.poses, grasps.widths))
    if len(hit) < 2 or not mask.any():
        return None
    return RegionTask(scene, surface, mask, grasps.poses[hit], grasps.widths[hit], source)


def make_stretch_tasks(
    names: list[str], num_scenes: int, seed: int, dataset_dir: str | Path, min_hits: int = 40
) -> list[RegionTask]:
    """``num_scenes`` stretched-twin tasks over a seeded permutation of ``names``; the region is
    picked on the original as ``context.make_region_tasks`` does (``min_hits``); objects
    without dataset grasps or a region with two hitting grasps are skipped."""
    tasks, cache = [], {}
    order = list(np.random.default_rng(seed).permutation(names))
    for k in range(2 * num_scenes):
        if len(tasks) == num_scenes or not order:
            break
        name = order[k % len(order)]
        if name not in cache:
            cache[name] = dataset_grasps(dataset_dir, name)
        if cache[name] is None:
            continue
        s = zlib.crc32(f"{seed}:stretch:{k}".encode())
        source = load_object(name)
        rng = np.random.default_rng(s + 1)
        scale = rng.uniform(*STRETCH, 3)
        twin = stretched(source, scale)
        surface, _ = source.sample_surface(SURFACE_POINTS, rng)
        region, hit = pick_region(surface, cache[name], rng, min_hits)
        if len(hit) < 2:
            continue
        scene, _ = floating_scene(twin, s)
        grasps = cache[name]
        tasks.append(
            RegionTask(
                scene, surface * scale, region, grasps.poses[hit], grasps.widths[hit], source
            )
        )
    return tasks
