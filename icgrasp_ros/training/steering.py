"""Training the learned context steering (``model.context_scorer``) on a frozen policy's ϕ.

An episode (the in-context setting of paper §III-B, with ϕ frozen): a training object of the
bank (``steering_bank``), one of its random target regions with at least MIN_HITS hitting
grasps, K ~ U{1..max_context} of those grasps as context, both jaw twins, on cloud B (or the
single view V, with probability VIEW_FRACTION), and ``queries`` other grasps on cloud A
(A and B swapped at random, each query in a random twin), labelled hit or not; with the bank's
flow samples (``flow_queries`` > 0) the queries are those instead, nearer what the planner ranks;
on executed outcomes (``outcomes`` or ``outcome_scenes``, ``steering_outcomes``) they are the
policy's own executed samples, labelled in the region and held.
The loss is the binary cross-entropy of the scorer's logits; Adam on a cosine schedule, every
draw seeded. The report has the mean loss of the last steps and the held-out AUROC (queries: the
other grasps on A; context: K grasps of the region on B) for K = 2 and 8 on each held-out set,
and on HELD_OUT_FLOW flow samples per object their AUROC and the hit share of the TOP best-scored.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import torch
import yaml

from icgrasp_ros.model.context_scorer import ContextScorer, phi_fingerprint
from icgrasp_ros.model.policy import DEFAULT_CHECKPOINT
from icgrasp_ros.planning import learned_steering
from icgrasp_ros.training.outcome_bank import OutcomeBank
from icgrasp_ros.training.steering_bank import Bank, build_bank
from icgrasp_ros.training.steering_outcomes import collect_outcomes, outcome_steering_bank

MIN_HITS = 4
VIEW_FRACTION = 0.3
DEFAULT_CONFIG = Path(__file__).resolve().parents[2] / "config" / "train_steering.yaml"
EVAL_MIN_HITS = 10  # held-out regions with fewer hitting grasps are not scored
EVAL_REGIONS = 4  # per held-out object and context size
HELD_OUT_FLOW = 128  # flow samples per held-out object, whatever the training queries
TOP = 16  # flow samples whose hit share the report gives (a plan's published count)


def auroc(scores: np.ndarray, labels: np.ndarray) -> float:
    """Share of (positive, negative) pairs ordered right, ties half; NaN without both."""
    pos, neg = scores[labels], scores[~labels]
    if not len(pos) or not len(neg):
        return float("nan")
    diff = pos[:, None] - neg[None]
    return float(((diff > 0).sum() + 0.5 * (diff == 0).sum()) / diff.size)


def draw_episodes(bank: Bank, count: int, queries: int, max_context: int, rng) -> tuple:
    """``count`` episodes (module docstring): query features (E, Q, D), context features
    (E, 2 * max_context, D) with their mask (E, 2 * max_context) and labels (E, Q)."""
    O, _, G, D = bank.fA.shape
    nh = bank.hits.sum(-1)
    valid = np.argwhere((nh >= MIN_HITS) & (nh <= G - 8))
    EQ, EC, CM, Y = [], [], [], []
    for o, r in valid[rng.integers(len(valid), size=count)]:
        pos = np.flatnonzero(bank.hits[o, r])
        k = int(min(rng.integers(1, max_context + 1), len(pos) - 2))
        ctx = rng.choice(pos, k, replace=False)
        fq, fc = (bank.fB, bank.fA) if rng.random() < 0.5 else (bank.fA, bank.fB)
        if bank.has_view[o] and rng.random() < VIEW_FRACTION:
            fc = bank.fV
        if bank.fF is None:
            rest = np.setdiff1d(np.arange(G), ctx)
            q = rng.choice(rest, queries, replace=len(rest) < queries)
            EQ.append(fq[o][rng.integers(0, 2, queries), q])
            Y.append(bank.hits[o, r, q])
        else:  # the flow's samples (on A), so the context comes from B or V
            fc = bank.fB if fc is bank.fA else fc
            q = rng.choice(bank.fF.shape[2], queries, replace=bank.fF.shape[2] < queries)
            EQ.append(bank.fF[o][rng.integers(0, 2, queries), q])
            Y.append(bank.hitsF[o, r, q])
        c = np.zeros((2 * max_context, D), np.float16)
        c[: 2 * k] = fc[o][:, ctx].reshape(-1, D)
        EC.append(c)
        CM.append(np.arange(2 * max_context) < 2 * k)
    as_t = lambda xs, dt: torch.as_tensor(np.stack(xs), dtype=dt)
    return (
        as_t(EQ, torch.float32),
        as_t(EC, torch.float32),
        as_t(CM, torch.bool),
        as_t(Y, torch.float32),
    )


def fit(bank: Bank, fingerprint: str, cfg: dict, seed: int, steps: int, progress=None) -> tuple:
    """A scorer trained on ``bank`` for ``steps`` steps (settings ``cfg``); returns it and the
    loss per step."""
    rng = np.random.default_rng(seed)
    with torch.random.fork_rng():
        torch.manual_seed(seed)
        scorer = ContextScorer(bank.fA.shape[-1], cfg["hidden"], cfg["embed"], fingerprint)
    scorer.standardise_on(torch.as_tensor(bank.fA[:, 0].reshape(-1, bank.fA.shape[-1])).float())
    opt = torch.optim.Adam(scorer.parameters(), lr=cfg["lr"], weight_decay=cfg["weight_decay"])
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, steps, eta_min=0.05 * cfg["lr"])
    losses = []
    for step in range(steps):
        q, c, m, y = draw_episodes(bank, cfg["episodes"], cfg["queries"], cfg["max_context"], rng)
        logit = scorer.logits(scorer.embed(q), scorer.embed(c), m)
        loss = torch.nn.functional.binary_cross_entropy_with_logits(logit, y)
        opt.zero_grad()
        loss.backward()
        opt.step()
        sched.step()
        losses.append(float(loss.detach()))
        if progress is not None and (step + 1) % 100 == 0:
            progress(f"step {step + 1}/{steps}  loss {np.mean(losses[-100:]):.4f}")
    return scorer.eval(), losses


def held_out_auroc(scorer: ContextScorer, bank: Bank, seed: int) -> dict:
    """Mean per-task AUROC on ``bank`` for K = 2 and 8 (module docstring), and the task count;
    with flow samples also ``flow``: their AUROC (over tasks where they have hits and misses),
    the hit share of the TOP best-scored and of all of them, per K."""
    rng = np.random.default_rng(seed)
    G = bank.fA.shape[2]
    out, flow = {}, {}
    for k in (2, 8):
        vals, fv = [], []
        for o in range(len(bank.names)):
            nh = bank.hits[o].sum(-1)
            ok = np.flatnonzero((nh >= EVAL_MIN_HITS) & (nh < G))
            for r in rng.choice(ok, min(EVAL_REGIONS, len(ok)), replace=False):
                lab = bank.hits[o, r]
                ctx = rng.choice(np.flatnonzero(lab), k, replace=False)
                keep = np.setdiff1d(np.arange(G), ctx)
                context = bank.fB[o][:, ctx].transpose(1, 0, 2)
                vals.append(auroc(scorer.scores(bank.fA[o, 0, keep], context), lab[keep]))
                if bank.fF is not None:
                    fv.append(_flow_scores(scorer, bank.fF[o], bank.hitsF[o, r], context))
        out[f"K{k}"] = round(float(np.nanmean(vals)), 4) if vals else None
        out["tasks"] = len(vals)
        if fv:
            a, top, share = (round(float(x), 4) for x in np.nanmean(fv, axis=0))
            flow[f"K{k}"] = {"auroc": a, f"top{TOP}": top, "all": share}
    return out | ({"flow": flow} if flow else {})


def _flow_scores(scorer, features: np.ndarray, hits: np.ndarray, context: np.ndarray) -> tuple:
    """AUROC (NaN without both hits and misses), TOP hit share and overall hit share of flow
    samples with features (2, F, D), ranked as the planner ranks them (``learned_steering``)."""
    logits = learned_steering.twin_logits(scorer, features, context)
    return auroc(logits, hits), hits[learned_steering.best_order(logits, TOP)].mean(), hits.mean()


def train_steering(
    policy,
    dataset: str | Path,
    objects: dict,
    steps: int,
    seed: int,
    out_path: str | Path,
    progress: bool = True,
    cfg: dict | None = None,
) -> dict:
    """Train a scorer on ``policy``'s frozen ϕ, save it to ``out_path`` and report on it.
    ``objects``: ``train`` (names) and ``held_out`` ({set name: names}); ``cfg``: the scorer
    and episode settings of ``config/train_steering.yaml`` (its defaults if None)."""
    cfg = {**load_config(DEFAULT_CONFIG), **(cfg or {})}
    say = print if progress else None
    t0 = time.perf_counter()
    if _uses_outcomes(cfg):
        bank = _outcome_bank(policy, dataset, objects["train"], seed, cfg, out_path, progress)
    else:
        bank = build_bank(
            policy,
            dataset,
            objects["train"],
            seed,
            cfg["grasps"],
            cfg["regions"],
            progress,
            cfg["flow_queries"],
        )
    fingerprint = phi_fingerprint(policy)
    scorer, losses = fit(bank, fingerprint, cfg, seed, steps, say)
    report = {
        "steps": steps,
        "seed": seed,
        "train_objects": len(bank.names),
        "train_loss": round(float(np.mean(losses[-100:])), 4),
        "flow_queries": cfg["flow_queries"],
        "queries_from": "outcomes"
        if _uses_outcomes(cfg)
        else ("flow" if cfg["flow_queries"] else "verified"),
        "fingerprint": fingerprint,
    }
    report |= held_out_report(scorer, policy, dataset, objects["held_out"], seed, cfg, progress)
    report["seconds"] = round(time.perf_counter() - t0, 1)
    scorer.save(out_path, report)
    return report


def _uses_outcomes(cfg: dict) -> bool:
    return bool(cfg.get("outcomes") or cfg.get("outcome_scenes"))


def _outcome_bank(policy, dataset, names, seed: int, cfg: dict, out_path, progress) -> Bank:
    """The steering bank on executed outcomes (``steering_outcomes``): of the outcome bank file
    ``outcomes``, else of one collected on ``outcome_scenes`` scenes per kind of
    ``outcome_kinds`` over the training objects (written beside ``out_path``)."""
    if cfg.get("outcomes"):
        outcomes = OutcomeBank.load(cfg["outcomes"])
    else:
        outcomes = collect_outcomes(
            policy,
            names,
            cfg["outcome_kinds"],
            cfg["outcome_scenes"],
            cfg["outcome_grasps"],
            seed,
            progress,
        )
        outcomes.save(Path(out_path).with_suffix(".outcomes.npz"))
    return outcome_steering_bank(
        policy, dataset, outcomes, seed, cfg["grasps"], cfg["regions"], progress
    )


def held_out_report(
    scorer: ContextScorer,
    policy,
    dataset: str | Path,
    held_out: dict,
    seed: int,
    cfg: dict,
    progress: bool = True,
) -> dict:
    """``held_out_auroc`` of ``scorer`` on each held-out set ({name: object names}), its bank
    built with HELD_OUT_FLOW flow samples and seed ``seed`` + 1 + its index."""
    report = {}
    for i, (name, names) in enumerate(held_out.items()):
        held = build_bank(
            policy,
            dataset,
            names,
            seed + 1 + i,
            cfg["grasps"],
            cfg["regions"],
            progress,
            HELD_OUT_FLOW,
        )
        report[name] = {"objects": len(held.names), **held_out_auroc(scorer, held, seed + 100)}
    return report


def load_config(path: str | Path) -> dict:
    return yaml.safe_load(Path(path).read_text())


def resolve_sets(cfg: dict) -> dict:
    """Training and held-out object names of a config (``objects`` minus ``exclude``, at most
    ``max_objects`` of each set, a seeded choice among those with dataset files)."""
    from icgrasp_ros.sim.dataset import file_for
    from icgrasp_ros.sim.objects import resolve_objects

    rng = np.random.default_rng(cfg["seed"])
    exists = lambda names: [n for n in names if file_for(Path(cfg["dataset"]), n).exists()]
    pick = lambda names, n: sorted(rng.choice(names, min(n, len(names)), replace=False).tolist())
    excluded = set(resolve_objects(cfg["exclude"])) if cfg.get("exclude") else set()
    train = exists([n for n in resolve_objects(cfg["objects"]) if n not in excluded])
    held = {spec: exists(resolve_objects(spec)) for spec in cfg["held_out"]}
    return {
        "train": pick(train, cfg["max_objects"]),
        "held_out": {k: pick(v, cfg["held_out_objects"]) for k, v in held.items()},
    }


def run(args) -> dict:
    """``icgrasp train-steering``: train on a checkpoint's ϕ, write the scorer and the report;
    with ``--evaluate``, only the held-out report of a scorer file."""
    from icgrasp_ros.model.policy import GraspPolicy

    torch.set_num_threads(args.threads)
    cfg = load_config(args.config)
    for key in ("steps", "seed", "flow_queries", "outcomes", "outcome_scenes"):
        if getattr(args, key) is not None:
            cfg[key] = getattr(args, key)
    policy = GraspPolicy.load(args.checkpoint)
    if args.evaluate:
        scorer = ContextScorer.load(args.evaluate)
        scorer.check(policy)
        sets = resolve_sets(cfg)["held_out"]
        report = held_out_report(
            scorer, policy, cfg["dataset"], sets, cfg["seed"], cfg, not args.no_progress
        )
        return {"checkpoint": str(args.checkpoint), "evaluated": str(args.evaluate), **report}
    report = train_steering(
        policy,
        cfg["dataset"],
        resolve_sets(cfg),
        cfg["steps"],
        cfg["seed"],
        args.out,
        not args.no_progress,
        cfg,
    )
    return {"checkpoint": str(args.checkpoint), "out": str(args.out), **report}


def add_arguments(p) -> None:
    p.add_argument("--config", default=str(DEFAULT_CONFIG), help="settings (YAML)")
    p.add_argument(
        "--checkpoint", default=DEFAULT_CHECKPOINT, help="policy whose frozen ϕ the scorer reads"
    )
    what = p.add_mutually_exclusive_group(required=True)
    what.add_argument("--out", help="scorer file to write (.pt)")
    what.add_argument(
        "--evaluate",
        metavar="SCORER",
        help="no training: the held-out report of this scorer file on the config's sets",
    )
    p.add_argument("--steps", type=int, default=None, help="training steps (default: config)")
    p.add_argument("--seed", type=int, default=None, help="seed (default: config)")
    p.add_argument(
        "--flow-queries",
        type=int,
        default=None,
        help="flow samples per object the scorer learns to rank, 0: verified grasps (default: "
        "config)",
    )
    p.add_argument(
        "--outcomes",
        default=None,
        help="an outcome bank (.npz, icgrasp train-onpolicy's bank.npz) whose executed samples "
        "are the queries, labelled in the region and held (default: config)",
    )
    p.add_argument(
        "--outcome-scenes",
        type=int,
        default=None,
        help="collect an outcome bank of the checkpoint's own executed samples on this many "
        "training scenes per kind and train on it (written beside --out; default: config)",
    )
    p.add_argument("--threads", type=int, default=1, help="torch threads")
    p.add_argument("--no-progress", action="store_true")
    p.add_argument(
        "--json",
        nargs="?",
        const="-",
        default=None,
        help="print the report as one JSON line last (and write it to the file)",
    )
