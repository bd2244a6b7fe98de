"""Fitting the success scorer (``success_scorer``) on outcomes the executor reports.

``collect_outcomes`` plans on scenes as the base evaluation does (an object in a random
pose, a full-surface cloud and a single camera view) and, if asked, as the table evaluation
does (at rest on the table, one robot-camera view), clears every grasp against its cloud
as the planner does, executes it, and stores the scorer features and the outcome of each
clear grasp. With ``shifts`` every sample also has a copy moved along its approach axis,
advanced or retracted by 1–3 cm (``SHIFT``), cleared and executed like the others: the hard
cases of the flow's own error, which is a spread along the approach (GraspGen trains its
discriminator on such shifted grasps; here their labels come from the executor, not assumed).
The file is written every ``SAVE_EVERY`` scenes and resumed from where it stopped; it records
which policy weights, settings and executor protocol made it, and refuses to mix others.
``fit_outcomes`` fits the scorer and reports how it orders the grasps it was fitted on, and the
held-out scenes' grasps by a fit without them.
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
from icgrasp_ros.geometry import gripper
from icgrasp_ros.model.success_scorer import SuccessScorer, feature_dim, fit_scorer, grasp_features
from icgrasp_ros.planning.ranking import clear_against_cloud, sample_above_plane
from icgrasp_ros.sim.executor import Protocol

SAVE_EVERY = 25  # scenes between writes of the outcome file
SHIFT = (0.01, 0.03)  # m: how far a shifted copy moves along its approach, either way
HOLDOUT = 0.2  # share of the scenes (the last ones) the held-out report leaves out of its fit
# training objects, none of them in the base evaluation's scenes
DEFAULT_OBJECTS = "rand/0000-0799,proc:10-19"
ALL_KINDS = (*CLOUD_KINDS, TABLE)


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
            "shifted": [np.zeros(0, bool)],
            "scenes_done": 0,
        }
    try:
        with np.load(path) as z:
            stored = json.loads(str(z["settings"]))
            data = {
                "features": [z["features"]],
                "success": [z["success"]],
                "plan": [z["plan"]],
                "shifted": [z["shifted"]],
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
        shifted=np.concatenate(data["shifted"]),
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
    shifts: bool = False,
) -> dict:
    """Features and outcomes of the clear grasps of ``num_scenes`` scenes (objects drawn from
    ``names`` in a seeded order) for each cloud kind of ``kinds``: ``full`` and ``partial`` of
    a floating object, ``table`` an object at rest seen once by a robot camera
    (``evaluation.table``: the grasps turned off the table, topped up and cleared above it, as
    the planner does), with ``shifts`` each sample's shifted copy too (module docstring);
    resumed from ``path`` and saved there. Returns the arrays: ``features`` (M, D), ``success``
    (M,), ``plan`` (M,) (scene * len(kinds) + kind), ``shifted`` (M,)."""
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
        "shifts": shifts,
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
            _collect_scene(policy, scene, kind, plan, num_grasps, data, bar, shifts)
        data["scenes_done"] = index + 1
        bar.update()
        if data["scenes_done"] % SAVE_EVERY == 0 or data["scenes_done"] == num_scenes:
            _save_outcomes(path, data, settings)
    bar.close()
    return {k: np.concatenate(data[k]) for k in ("features", "success", "plan", "shifted")}


def shifted_copies(poses: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """(G, 4, 4) each pose moved along its approach axis by 1–3 cm (SHIFT), in or out at
    random."""
    depth = rng.uniform(*SHIFT, len(poses)) * rng.choice([-1.0, 1.0], len(poses))
    return gripper.retreated(poses, depth)


def _collect_scene(
    policy, scene, kind: str, plan: int, num_grasps: int, data: dict, bar, shifts: bool
) -> None:
    ex = scene.executor()
    plane = PLANE if kind == TABLE else None
    cloud = table_cloud(scene, ex) if kind == TABLE else scene.cloud(kind, ex)
    seen = policy_cloud(policy, cloud, scene.seed) if kind == TABLE else cloud
    encoded = encode_or_skip(policy, seen, scene, kind, bar.write)
    if encoded is None:
        return
    sample = lambda s: policy.plan(seen, num_grasps, seed=s, encoded=encoded)
    poses, widths, _ = sample_above_plane(cloud, sample, num_grasps, scene.seed, plane)
    shifted = np.zeros(len(poses), bool)
    if shifts:
        moved = shifted_copies(poses, np.random.default_rng([scene.seed, kind_seed(kind)]))
        poses, widths = np.concatenate([poses, moved]), np.concatenate([widths, widths])
        shifted = np.arange(len(poses)) >= len(moved)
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
    data["shifted"].append(shifted[clear])


def kind_seed(kind: str) -> int:
    return ALL_KINDS.index(kind)


def ordering(scorer: SuccessScorer, outcomes: dict, rows: np.ndarray) -> dict:
    """How ``scorer`` orders the grasps ``rows`` within their plans: within-plan AUROC and the
    success of each plan's best 4 by it."""
    prob = scorer.probability(outcomes["features"][rows])
    plans, ok = outcomes["plan"][rows], outcomes["success"][rows]
    scored = [(prob[plans == p], ok[plans == p]) for p in np.unique(plans)]
    top4 = [o[np.argsort(-s, kind="stable")[:4]].mean() for s, o in scored]
    return {"auroc": score_auroc(scored), "top4_success": float(np.mean(top4)) if top4 else None}


def fit_outcomes(
    outcomes: dict, l2: float, kinds: tuple[str, ...] = CLOUD_KINDS
) -> tuple[SuccessScorer, dict]:
    """The scorer fitted on all collected outcomes, how it orders them (within-plan AUROC, the
    success of each plan's best 4 by it, and the base rate), and, per cloud kind of ``kinds``
    and for the original samples alone, how a fit without the last HOLDOUT of the scenes
    orders theirs (``heldout``)."""
    everything = np.arange(len(outcomes["success"]))
    scorer = fit_scorer(outcomes["features"], outcomes["success"], l2)
    fit = ordering(scorer, outcomes, everything)
    scene = outcomes["plan"] // len(kinds)
    cut = max(1, int((scene.max() + 1) * (1 - HOLDOUT))) if len(scene) else 0
    train, held = everything[scene < cut], everything[scene >= cut]
    heldout = {}
    if len(held) and len(np.unique(outcomes["success"][train])) == 2:
        partial = fit_scorer(outcomes["features"][train], outcomes["success"][train], l2)
        kind = outcomes["plan"] % len(kinds)
        for k, name in enumerate(kinds):
            heldout[name] = ordering(partial, outcomes, held[kind[held] == k])
        heldout["original_samples"] = ordering(partial, outcomes, held[~outcomes["shifted"][held]])
    return scorer, {
        "grasps": int(len(everything)),
        "plans": int(len(np.unique(outcomes["plan"]))),
        "shifted": int(outcomes["shifted"].sum()),
        "success_rate": float(outcomes["success"].mean()),
        "fit_auroc": fit["auroc"],
        "fit_top4_success": fit["top4_success"],
        "heldout_scenes": int(scene.max() + 1 - cut) if len(scene) else 0,
        "heldout": heldout,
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
        shifts=args.shifts,
    )
    scorer, report = fit_outcomes(outcomes, args.l2, tuple(args.kinds.split(",")))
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
    p.add_argument(
        "--shifts",
        action="store_true",
        help="also a copy of every sample advanced or retracted 1-3 cm along its approach, "
        "cleared and executed (hard cases of the flow's error)",
    )
    p.add_argument("--l2", type=float, default=1e-3, help="L2 penalty on the standardised weights")
    p.add_argument("--threads", type=int, default=1, help="torch threads")
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--json", default=None, help="write the fit report to this file too")
