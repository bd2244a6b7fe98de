"""Fitting the success scorer (``success_scorer``) on outcomes the executor reports.

``collect_outcomes`` plans on scenes as the base evaluation does (an object in a random
pose, a full-surface cloud and a single camera view) and, if asked, as the table evaluation
does (at rest on the table, one robot-camera view), clears every grasp against its cloud
as the planner does, executes it, and stores the scorer features and the outcome of each
clear grasp. The file is written every ``SAVE_EVERY`` scenes and resumed from where it
stopped; it records which policy weights, settings and executor protocol made it, and refuses
to mix others.
``fit_outcomes`` fits the scorer and reports how it orders the grasps it was fitted on.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch

from icgrasp_ros.evaluation.base import CLOUD_KINDS, encode_or_skip, make_scenes, score_auroc
from icgrasp_ros.evaluation.table import PLANE, TABLE, make_table_scenes, policy_cloud, table_cloud
from icgrasp_ros.model.success_scorer import SuccessScorer, feature_dim, fit_scorer, grasp_features
from icgrasp_ros.planning.ranking import clear_against_cloud, sample_above_plane
from icgrasp_ros.sim.executor import Protocol

SAVE_EVERY = 25  # scenes between writes of the outcome file
# training objects, none of them in the base evaluation's scenes
DEFAULT_OBJECTS = "rand/0000-0799,proc:10-19"


def weights_fingerprint(policy) -> str:
    """Hash of the weights the scorer features depend on (everything but the scorer)."""
    h = hashlib.sha1()
    for name, t in sorted(policy.state_dict().items()):
        if not name.startswith("success_scorer."):
            h.update(name.encode())
            h.update(t.detach().contiguous().numpy().tobytes())
    return h.hexdigest()


def _load_outcomes(path: Path, settings: dict, dim: int) -> dict:
    """The outcome file's arrays if its settings match, an empty start (``dim`` features) if there
    is none."""
    if not path.exists():
        return {
            "features": [np.zeros((0, dim), np.float32)],
            "success": [np.zeros(0, bool)],
            "plan": [np.zeros(0, int)],
            "scenes_done": 0,
        }
    try:
        with np.load(path) as z:
            stored = json.loads(str(z["settings"]))
            data = {
                "features": [z["features"]],
                "success": [z["success"]],
                "plan": [z["plan"]],
                "scenes_done": int(z["scenes_done"]),
            }
    except Exception as err:  # numpy raises many types for truncated or foreign files
        raise ValueError(
            f"{path}: not a readable outcome file ({err.__class__.__name__}: {err})"
        ) from err
    if stored != settings:
        raise ValueError(
            f"{path} was collected with other settings or weights: {stored} (now {settings}); "
            "use another file"
        )
    return data


def _save_outcomes(path: Path, data: dict, settings: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez_compressed(
        tmp,
        features=np.concatenate(data["features"]).astype(np.float32),
        success=np.concatenate(data["success"]),
        plan=np.concatenate(data["plan"]),
        scenes_done=data["scenes_done"],
        settings=json.dumps(settings),
    )
    tmp.replace(path)


def collect_outcomes(
    policy,
    names: list[str],
    num_scenes: int,
    seed: int,
    path: str | Path,
    num_grasps: int = 32,
    progress: bool = True,
    kinds: tuple[str, ...] = CLOUD_KINDS,
) -> dict:
    """Features and outcomes of the clear grasps of ``num_scenes`` scenes (objects drawn from
    ``names`` in a seeded order) for each cloud kind of ``kinds``: ``full`` and ``partial`` of
    a floating object, ``table`` an object at rest seen once by a robot camera
    (``evaluation.table``: the grasps turned off the table, topped up and cleared above it, as
    the planner does); resumed from ``path`` and saved there. Returns the arrays: ``features``
    (M, D), ``success`` (M,), ``plan`` (M,) (scene * len(kinds) + kind)."""
    from tqdm import tqdm

    path = Path(path)
    order = [str(n) for n in np.random.default_rng(seed).permutation(names)]
    settings = {
        "weights": weights_fingerprint(policy),
        "objects": hashlib.sha1("\n".join(order).encode()).hexdigest(),
        "seed": seed,
        "grasps": num_grasps,
        "executor": asdict(Protocol()),
        "kinds": list(kinds),
    }
    data = _load_outcomes(path, settings, feature_dim(policy.config.channels, policy.config.l_max))
    scenes = make_scenes(order, num_scenes, seed)
    table = make_table_scenes(order, num_scenes if TABLE in kinds else 0, seed)
    bar = tqdm(
        total=num_scenes,
        initial=min(data["scenes_done"], num_scenes),
        desc="outcomes",
        unit="scene",
        disable=not progress,
    )
    for index in range(data["scenes_done"], num_scenes):
        for kind_index, kind in enumerate(kinds):
            scene = table[index] if kind == TABLE else scenes[index]
            plan = index * len(kinds) + kind_index
            _collect_scene(policy, scene, kind, plan, num_grasps, data, bar)
        data["scenes_done"] = index + 1
        bar.update()
        if data["scenes_done"] % SAVE_EVERY == 0 or data["scenes_done"] == num_scenes:
            _save_outcomes(path, data, settings)
    bar.close()
    return {k: np.concatenate(data[k]) for k in ("features", "success", "plan")}


def _collect_scene(policy, scene, kind: str, plan: int, num_grasps: int, data: dict, bar) -> None:
    ex = scene.executor()
    plane = PLANE if kind == TABLE else None
    cloud = table_cloud(scene, ex) if kind == TABLE else scene.cloud(kind, ex)
    seen = policy_cloud(policy, cloud, scene.seed) if kind == TABLE else cloud
    encoded = encode_or_skip(policy, seen, scene, kind, bar.write)
    if encoded is None:
        return
    sample = lambda s: policy.plan(seen, num_grasps, seed=s, encoded=encoded)
    poses, widths, _ = sample_above_plane(cloud, sample, num_grasps, scene.seed, plane)
    refined, cues = clear_against_cloud(cloud, poses, widths, scene.seed, plane)
    clear = refined.clear
    if not clear.any():
        return
    kept_poses, kept_widths = refined.poses[clear], refined.widths[clear]
    feats = grasp_features(policy, encoded, kept_poses, kept_widths, cues[clear])
    ok = np.array([r.success for r in ex.execute_many(kept_poses, kept_widths)], bool)
    data["features"].append(feats.astype(np.float32))
    data["success"].append(ok)
    data["plan"].append(np.full(len(ok), plan))


def fit_outcomes(outcomes: dict, l2: float) -> tuple[SuccessScorer, dict]:
    """The scorer fitted on collected outcomes, and how it orders them (within-plan AUROC, the
    success of each plan's best 4 by it, and the base rate)."""
    scorer = fit_scorer(outcomes["features"], outcomes["success"], l2)
    prob = scorer.probability(outcomes["features"])
    plans = outcomes["plan"]
    scored = [(prob[plans == p], outcomes["success"][plans == p]) for p in np.unique(plans)]
    top4 = [ok[np.argsort(-s, kind="stable")[:4]].mean() for s, ok in scored]
    return scorer, {
        "grasps": int(len(prob)),
        "plans": len(scored),
        "success_rate": float(outcomes["success"].mean()),
        "fit_auroc": score_auroc(scored),
        "fit_top4_success": float(np.mean(top4)),
        "l2": l2,
    }


def run(args) -> dict:
    """``icgrasp train-scorer``: collect (or resume) outcomes, fit, save the checkpoint with the
    scorer."""
    from icgrasp_ros.model.policy import GraspPolicy
    from icgrasp_ros.sim.objects import resolve_objects

    torch.set_num_threads(args.threads)
    policy = GraspPolicy.load(args.checkpoint)
    outcomes = collect_outcomes(
        policy,
        resolve_objects(args.objects),
        args.scenes,
        args.seed,
        args.data,
        args.grasps,
        progress=not args.no_progress,
        kinds=tuple(args.kinds.split(",")),
    )
    scorer, report = fit_outcomes(outcomes, args.l2)
    policy.attach_scorer(scorer)
    meta = dict(getattr(policy, "meta", {}))
    meta["success_scorer"] = {
        **report,
        "objects": args.objects,
        "scenes": args.scenes,
        "seed": args.seed,
        "kinds": args.kinds,
    }
    policy.save(args.out, meta)
    return {"checkpoint": args.checkpoint, "out": str(args.out), **meta["success_scorer"]}


def add_arguments(p) -> None:
    p.add_argument(
        "--checkpoint",
        default="base",
        help="policy whose ϕ the scorer reads (shipped name or path)",
    )
    p.add_argument(
        "--objects",
        default=DEFAULT_OBJECTS,
        help="object selection (see dataset build); the default leaves out every object of the "
        "evaluation scenes (the first procedural ones and random_urdfs 800-899)",
    )
    p.add_argument(
        "--scenes", type=int, default=600, help="scenes (each: a full cloud and a camera view)"
    )
    p.add_argument("--grasps", type=int, default=32, help="grasps planned per cloud")
    p.add_argument(
        "--kinds",
        default=",".join(CLOUD_KINDS),
        help="cloud kinds to collect on: full, partial (floating), table (at rest, one robot "
        "camera view)",
    )
    p.add_argument("--seed", type=int, default=7, help="object order and scene poses")
    p.add_argument(
        "--data",
        required=True,
        help="outcome file (.npz): resumed if it exists, written as it grows",
    )
    p.add_argument(
        "--out", required=True, help="checkpoint to write: the policy with its fitted scorer"
    )
    p.add_argument("--l2", type=float, default=1e-3, help="L2 penalty on the standardised weights")
    p.add_argument("--threads", type=int, default=1, help="torch threads")
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--json", default=None, help="write the fit report to this file too")
