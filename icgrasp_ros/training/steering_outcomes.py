"""Steering episodes on executed outcomes: the policy's own samples, labelled "in the region and
held".

The on-policy outcome bank (``outcome_bank``) holds the flow's samples on training scenes, each
executed in the twin. Each of its scenes becomes one row of a steering ``Bank``: the object's
verified rows as ``steering_bank.verified_entry`` makes them (the context side: verified grasps
on clouds B and V, and R random regions on the object-frame cloud A), and as the query side the
scene's executed samples, their ϕ features on the scene's own cloud (a full cloud or one camera
view, as the planner sees it) and their labels: the sample encloses the region in majority on A
(``regions.grasp_hits``, the pose taken into the object frame) **and** it held. The scorer thus
learns to rank what the flow proposes by what the planner needs, a grasp there that holds.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch

from icgrasp_ros.model.context_scorer import phi_fingerprint
from icgrasp_ros.sim.regions import enclosed_points
from icgrasp_ros.training.outcome_bank import (
    ARRAYS,
    OutcomeBank,
    collect,
    draw_scenes,
    scene_view,
    views_of,
)
from icgrasp_ros.training.steering_bank import (
    FLOW_KEYS,
    KEYS,
    SURFACE_POINTS,
    Bank,
    cache_path,
    cached_bank,
    encoded_features,
    hit_matrix,
    verified_entry,
)


def collect_outcomes(
    policy, names: list[str], kinds: list[str], scenes: int, grasps: int, seed: int, progress
) -> OutcomeBank:
    """A new outcome bank: ``grasps`` executed flow samples on each of ``scenes`` seeded scenes
    per kind of ``kinds`` over ``names`` (``outcome_bank.collect``, round 0)."""
    from tqdm import tqdm

    bank = OutcomeBank.empty()
    for kind in kinds:
        views = views_of(policy, draw_scenes(names, scenes, kind, seed))
        with tqdm(total=len(views), desc=f"outcomes {kind}", disable=not progress) as bar:
            collect(policy, views, bank, 0, grasps, seed, bar)
    return bank


def outcome_row(policy, dataset: Path, outcomes: OutcomeBank, scene: int, grasps, regions, rng):
    """The steering bank row of ``outcomes``' scene index ``scene`` (module docstring), None
    where its object has too few dataset grasps or its mesh cannot be used."""
    s = outcomes.scenes[scene]
    verified = verified_entry(policy, dataset, s.name, grasps, regions, rng)
    view = scene_view(policy, s)
    if verified is None or view is None:
        return None
    row, A, masks, _, seeds = verified
    row.pop("anchors")
    rows = np.flatnonzero(outcomes.scene == scene)
    poses, widths = outcomes.poses(rows), outcomes.width[rows].astype(np.float64)
    local = np.linalg.inv(s.eval_scene().pose) @ poses
    enclosed = [np.flatnonzero(enclosed_points(A, T, float(w))) for T, w in zip(local, widths)]
    held = outcomes.success[rows]
    encoded = policy.encode_cloud(view.seen, int(seeds[2]))
    row["fF"] = encoded_features(policy, encoded, poses, widths)
    row["hitsF"] = hit_matrix(enclosed, masks) & held[None]
    return row


def _content_key(outcomes: OutcomeBank) -> str:
    """SHA-1 of everything the bank holds: its scenes and every sample's row."""
    h = hashlib.sha1(json.dumps([asdict(s) for s in outcomes.scenes]).encode())
    for key in ARRAYS:
        h.update(np.ascontiguousarray(getattr(outcomes, key)).tobytes())
    return h.hexdigest()


def outcome_steering_bank(
    policy,
    dataset: str | Path,
    outcomes: OutcomeBank,
    seed: int,
    grasps: int = 128,
    regions: int = 32,
    progress: bool = True,
) -> Bank:
    """One steering bank row per scene of ``outcomes`` (``outcome_row``; every scene must have
    as many samples), cached under the bank's content and the settings."""
    from tqdm import tqdm

    counts = np.bincount(outcomes.scene, minlength=len(outcomes.scenes))
    if len(set(counts.tolist())) > 1:
        raise ValueError("every scene of the outcome bank needs as many samples")
    content = _content_key(outcomes)
    settings = [phi_fingerprint(policy), "outcomes", content, seed, grasps, regions]
    settings.append(SURFACE_POINTS)

    def make():
        rng = np.random.default_rng(seed)
        kept, rows = [], []
        with torch.inference_mode():
            for i in tqdm(range(len(outcomes.scenes)), desc="outcome rows", disable=not progress):
                row = outcome_row(policy, Path(dataset), outcomes, i, grasps, regions, rng)
                if row is not None:
                    rows.append(row)
                    kept.append(outcomes.scenes[i].name)
        return kept, rows

    return cached_bank(cache_path(settings), KEYS + FLOW_KEYS, make)
