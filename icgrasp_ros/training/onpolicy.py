"""``icgrasp train-onpolicy``: on-policy rounds that fine-tune the flow on its own executed grasps.

Each round samples the current flow on fresh training scenes (``outcome_bank.draw_scenes``: an
object at rest on the table seen once by the robot camera first, then floating views and full
clouds if asked), executes every sample in the twin and adds them to the outcome bank, then takes
``steps`` flow-matching steps whose targets are the samples that held (rejection sampling: the
reward-weighted loss of ``flow_matching.flow_loss`` with a weight of 1 on a success and 0 on a
failure). So that the flow does not collapse onto the few modes that hold most often, a share of
every batch are verified dataset targets (``verified_fraction``) drawn as the starting
checkpoint's own supervised training drew them (its width and depth targets, its shares of
single views and table views: ``supervised_recipe``), and every round measures the coverage of
the verified grasps. Raw success is measured on the held-out scenes of the table
protocol (``evaluation.table``, the same scenes ``icgrasp eval --clouds table`` starts with).

A run's folder holds ``last.pt`` (the policy), ``state.pt`` (optimiser, round, generators),
``bank.npz`` (every executed sample), ``log.jsonl`` (one row per round) and ``rounds.png``; it
is written after every round and a run started again on the folder resumes after the last one
it finished, with the same draws as if it had not stopped.
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import numpy as np
import torch

from icgrasp_ros.model.flow_matching import FlowState
from icgrasp_ros.model.policy import GraspPolicy, resolve_checkpoint
from icgrasp_ros.sim.objects import resolve_objects
from icgrasp_ros.training.data import Batch, as_state, draw_batch, load_samples
from icgrasp_ros.training.onpolicy_report import (
    coverage_scenes,
    holdout_scenes,
    measure,
    plot_rounds,
    rounds_markdown,
)
from icgrasp_ros.training.outcome_bank import (
    KINDS,
    BankScene,
    OutcomeBank,
    SceneView,
    collect,
    draw_scenes,
    scene_view,
    views_of,
)
from icgrasp_ros.training.run_state import (
    add_settings_arguments,
    check_settings,
    settings_from_args,
)
from icgrasp_ros.training.train import training_loss


@dataclass(frozen=True)
class OnPolicyConfig:
    checkpoint: str = "table"
    # training objects: those the shipped checkpoints were trained on (in other poses than the
    # evaluation's, which draws its scenes with another seed); random_urdfs 0800-0899 and the
    # household families stay unseen
    objects: str = "id"
    kinds: tuple[str, ...] = ("table",)
    rounds: int = 8
    scenes: int = 150  # new training scenes per round and kind
    grasps: int = 32  # samples per scene
    steps: int = 300  # fine-tuning steps per round
    batch_scenes: int = 8
    batch_grasps: int = 16
    lr: float = 1e-4
    weight_decay: float = 1e-5
    window: int = 1  # the newest rounds of the bank whose successes are targets
    verified_fraction: float = 0.125  # of each batch's scenes: verified dataset targets
    verified_objects: str = "proc:3,rand/0000-0149"  # dataset objects they come from
    grad_clip: float = 1.0  # the gradient's largest norm
    dataset: str = "data/grasps"
    holdout: int = 40  # held-out table scenes per set (id, ood)
    coverage_scenes: int = 20  # full floating clouds of id objects for the coverage figure
    seed: int = 0

    @classmethod
    def from_dict(cls, d: dict) -> "OnPolicyConfig":
        known = {f.name for f in fields(cls)}
        unknown = set(d) - known
        if unknown:
            raise ValueError(f"unknown on-policy settings: {sorted(unknown)}")
        if "kinds" in d:
            d = {**d, "kinds": tuple(d["kinds"])}
        cfg = cls(**d)
        bad = [k for k in cfg.kinds if k not in KINDS]
        if bad or not cfg.kinds:
            raise ValueError(f"kinds must be among {KINDS}, got {list(cfg.kinds)}")
        if not 0.0 <= cfg.verified_fraction < 1.0:
            raise ValueError(f"verified_fraction must be in [0, 1), got {cfg.verified_fraction}")
        return cfg


@dataclass
class RunState:
    """What a resumed run needs besides the policy and the bank."""

    round: int
    opt: torch.optim.Optimizer
    rng: np.random.Generator
    gen: torch.Generator
    core_s: float  # core-seconds spent collecting and fine-tuning so far


def round_scenes(cfg: OnPolicyConfig, names: list[str], round_index: int) -> list[BankScene]:
    """The round's training scenes: new ones every round, seeded by the run and the round."""
    return [
        s
        for kind in cfg.kinds
        for s in draw_scenes(names, cfg.scenes, kind, cfg.seed * 1000 + round_index)
    ]


def bank_batch(
    policy,
    bank: OutcomeBank,
    rows: np.ndarray,
    views: dict[int, SceneView],
    num_scenes: int,
    num_grasps: int,
    rng: np.random.Generator,
) -> Batch:
    """``num_scenes`` scenes drawn alike among those with a success in ``rows``, each with
    ``num_grasps`` of its successes (with replacement) as targets, in network units about a
    random subset of the cloud the policy saw."""
    ok = rows[bank.success[rows]]
    by_scene = {s: ok[bank.scene[ok] == s] for s in np.unique(bank.scene[ok])}
    chosen = rng.choice(np.array(sorted(by_scene)), num_scenes)
    clouds, R, p, w = [], [], [], []
    scale = policy.config.pos_scale
    for s in chosen:
        pts, centroid = policy._normalise(views[int(s)].seen, rng)
        g = rng.choice(by_scene[s], num_grasps)
        clouds.append(pts.astype(np.float32))
        R.append(bank.R[g])
        p.append((bank.p[g] - centroid) / scale)
        w.append(bank.width[g])
    return Batch(clouds, as_state(R, p, w))


def joined(a: Batch, b: Batch | None) -> Batch:
    """Two context-free batches as one."""
    if b is None:
        return a
    cat = lambda f: torch.cat([getattr(a.x1, f), getattr(b.x1, f)])
    return Batch(a.clouds + b.clouds, FlowState(cat("R"), cat("p"), cat("w")))


def fine_tune(
    policy,
    bank: OutcomeBank,
    rows: np.ndarray,
    views: dict[int, SceneView],
    verified: list,
    cfg: OnPolicyConfig,
    state: RunState,
    recipe: dict | None = None,
) -> float:
    """``cfg.steps`` optimiser steps on the successes of ``rows`` (and verified targets, drawn by
    ``recipe``, ``supervised_recipe``'s); returns the mean loss of the last 50."""
    if not bank.success[rows].any():
        return float("nan")  # nothing held: no target this round
    policy.train()
    n_verified = round(cfg.verified_fraction * cfg.batch_scenes) if verified else 0
    recipe = recipe or {}
    losses = []
    for _ in range(cfg.steps):
        batch = bank_batch(
            policy, bank, rows, views, cfg.batch_scenes - n_verified, cfg.batch_grasps, state.rng
        )
        if n_verified:
            other = draw_batch(
                verified,
                n_verified,
                cfg.batch_grasps,
                policy.config.num_points,
                policy.config.pos_scale,
                recipe.get("partial_fraction", 0.5),
                state.rng,
                table_fraction=recipe.get("table_fraction", 0.0),
                support_margin=policy.config.support_margin,
            )
            batch = joined(batch, Batch(other.clouds, other.x1))
        loss = training_loss(policy, batch, state.gen)
        state.opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(policy.parameters(), cfg.grad_clip)
        state.opt.step()
        losses.append(float(loss.detach()))
    policy.eval()
    return float(np.mean(losses[-50:]))


def run_rounds(cfg: OnPolicyConfig, out: Path, threads: int, progress: bool = True) -> list[dict]:
    """Run (or resume) the rounds of ``cfg`` in ``out``; returns the log's rows."""
    from tqdm import tqdm

    out.mkdir(parents=True, exist_ok=True)
    check_settings(out, asdict(cfg), "rounds")
    policy, bank, state = _start(cfg, out)
    names = resolve_objects(cfg.objects)
    recipe = supervised_recipe(cfg.checkpoint)
    verified = (
        load_samples(
            Path(cfg.dataset),
            resolve_objects(cfg.verified_objects),
            cfg.seed,
            progress,
            table=2 if recipe["table_fraction"] > 0 else 0,
            free_width=recipe["free_width"],
            table_clearance=recipe["table_clearance"],
            free_depth=recipe["free_depth"],
        )
        if cfg.verified_fraction > 0
        else []
    )
    holdout = {k: views_of(policy, v) for k, v in holdout_scenes(cfg).items()}
    cover = views_of(policy, coverage_scenes(cfg))
    log = out / "log.jsonl"
    if state.round == 0:
        log.write_text(
            json.dumps({"round": 0, "core_hours": 0.0, **measure(policy, holdout, cover, cfg)})
            + "\n"
        )
    for r in range(state.round, cfg.rounds):
        t0 = time.perf_counter()
        scenes = round_scenes(cfg, names, r + 1)
        views = views_of(policy, scenes)
        with tqdm(
            total=len(views), desc=f"round {r + 1} collect", unit="scene", disable=not progress
        ) as bar:
            train_raw = collect(
                policy, views, bank, r + 1, cfg.grasps, cfg.seed + 1000 * (r + 1), bar
            )
        t_collect = time.perf_counter() - t0
        rows = bank.select(range(r + 2 - cfg.window, r + 2))
        views_by_index = _views_by_index(policy, bank, rows, views)
        loss = fine_tune(policy, bank, rows, views_by_index, verified, cfg, state, recipe)
        t_train = time.perf_counter() - t0 - t_collect
        state.round, state.core_s = r + 1, state.core_s + (t_collect + t_train) * threads
        row = {
            "round": r + 1,
            "core_hours": state.core_s / 3600,
            "train_raw": train_raw,
            "train_scenes": len(views),
            "loss": loss,
            "collect_s": t_collect,
            "train_s": t_train,
            **measure(policy, holdout, cover, cfg),
        }
        _save(policy, bank, state, cfg, out)
        with log.open("a") as f:
            f.write(json.dumps(row) + "\n")
        plot_rounds(log, out / "rounds.png")
        if progress:
            tqdm.write(json.dumps(row))
    return [json.loads(x) for x in log.read_text().splitlines()]


def supervised_recipe(checkpoint: str) -> dict:
    """How the checkpoint's supervised training drew its targets (its ``train_config``: width
    and depth targets, table clearance, shares of single views and table views); the dataset's
    plain targets on floating clouds for a checkpoint that does not say."""
    meta = torch.load(resolve_checkpoint(checkpoint), weights_only=False).get("meta", {})
    train = meta.get("train_config", {})
    return {
        "free_width": train.get("width_target") == "free",
        "free_depth": train.get("depth_target") == "free",
        "table_clearance": float(train.get("table_clearance", 0.0)),
        "partial_fraction": float(train.get("partial_fraction", 0.5)),
        "table_fraction": float(train.get("table_fraction", 0.0)),
    }


def _views_by_index(policy, bank, rows, new: list[SceneView]) -> dict[int, SceneView]:
    """Views of the bank scenes ``rows`` read: this round's as collected, older ones made
    again (bit for bit)."""
    made = {v.scene: v for v in new}
    return {
        int(s): made.get(bank.scenes[s]) or scene_view(policy, bank.scenes[s])
        for s in np.unique(bank.scene[rows])
    }


def _start(cfg: OnPolicyConfig, out: Path) -> tuple[GraspPolicy, OutcomeBank, RunState]:
    """The policy, bank and state to go on from: the folder's if a round was finished, else the
    configured checkpoint, an empty bank and fresh generators."""
    resumed = (out / "state.pt").exists()
    policy = GraspPolicy.load(out / "last.pt" if resumed else resolve_checkpoint(cfg.checkpoint))
    opt = torch.optim.AdamW(
        [q for n, q in policy.named_parameters() if not n.startswith("success_scorer.")],
        lr=cfg.lr,
        weight_decay=cfg.weight_decay,
    )
    state = RunState(0, opt, np.random.default_rng(cfg.seed), torch.Generator(), 0.0)
    state.gen.manual_seed(cfg.seed)
    if not resumed:
        return policy, OutcomeBank.empty(), state
    saved = torch.load(out / "state.pt", weights_only=False)
    opt.load_state_dict(saved["optimizer"])
    state.rng.bit_generator.state = saved["rng"]
    state.gen.set_state(saved["generator"])
    state.round, state.core_s = saved["round"], saved["core_s"]
    return policy, OutcomeBank.load(out / "bank.npz"), state


def _save(policy, bank: OutcomeBank, state: RunState, cfg: OnPolicyConfig, out: Path) -> None:
    """Bank, then policy, then state (the state names a finished round only once the rest is
    written)."""
    bank.save(out / "bank.npz")
    policy.save(out / "last.pt", meta={"onpolicy": asdict(cfg), "round": state.round})
    saved = {
        "optimizer": state.opt.state_dict(),
        "rng": state.rng.bit_generator.state,
        "generator": state.gen.get_state(),
        "round": state.round,
        "core_s": state.core_s,
    }
    tmp = out / "state.pt.tmp"
    torch.save(saved, tmp)
    tmp.replace(out / "state.pt")
    (out / "bank_summary.json").write_text(json.dumps(bank.summary(), indent=1) + "\n")


def run(args) -> dict:
    """``icgrasp train-onpolicy``."""
    import yaml

    torch.set_num_threads(args.threads)
    settings = yaml.safe_load(Path(args.config).read_text()) if args.config else {}
    settings = settings_from_args(args, OnPolicyConfig, settings)
    cfg = OnPolicyConfig.from_dict(settings)
    rows = run_rounds(cfg, Path(args.out), args.threads, progress=not args.no_progress)
    print(rounds_markdown(rows), file=sys.stderr)
    return {"out": args.out, "settings": asdict(cfg), "rounds": rows}


def add_arguments(p) -> None:
    p.add_argument("--out", required=True, help="run folder: written every round, resumed")
    p.add_argument("--config", default=None, help="settings (YAML, OnPolicyConfig's fields)")
    defaults = OnPolicyConfig()
    helps = {
        "checkpoint": "policy to start from (shipped name or path)",
        "objects": "training objects (see dataset build)",
        "kinds": "cloud kinds, comma-separated: table, partial, full",
        "rounds": "rounds in all (a resumed run goes on to this many)",
        "scenes": "new training scenes per round and kind",
        "grasps": "flow samples executed per scene",
        "steps": "fine-tuning steps per round",
        "verified_fraction": "share of each batch's scenes with verified dataset targets",
        "holdout": "held-out table-protocol scenes per set (id, ood)",
        "seed": "seed of scenes, samples and batches",
    }
    add_settings_arguments(p, defaults, helps)
