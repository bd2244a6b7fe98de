"""A flow for few steps, distilled by reflow (``icgrasp train-reflow``).

The teacher (a shipped checkpoint) samples its grasps on seeded training scenes at its own step
count; each sample x1 is paired with the noise x0 it came from. The student starts as a copy of
the teacher and learns the straight path between each pair (rectified flow, Liu et al. 2023:
the flow-matching loss of eq. 2 on the pair's interpolation instead of an independent noise):
its paths get straighter, so its few Euler steps land where the teacher's many did. A share of
the flow times is drawn on the student's own step grid (t = k / ``student_steps``), where its
sampler evaluates it. The context encoder is not trained (no pair has a context), so what a
context does to the flow stays the teacher's.

The student's ϕ moves: a success scorer and a steering scorer trained on the teacher's ϕ no
longer fit it (``icgrasp train-scorer`` and ``icgrasp train-steering`` fit them again). Poses
are in network units about each cloud's centroid, as in training.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import sys
import time
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import numpy as np
import torch

from icgrasp_ros.model.flow_matching import T_MAX, FlowState, sample_prior
from icgrasp_ros.model.policy import DEFAULT_CHECKPOINT, GraspPolicy
from icgrasp_ros.model.scene_encoder import build_scene_graph
from icgrasp_ros.sim.objects import resolve_objects
from icgrasp_ros.training.data import Batch
from icgrasp_ros.training.outcome_bank import draw_scenes, views_of
from icgrasp_ros.training.run_state import (
    add_settings_arguments,
    check_settings,
    save_state,
    settings_from_args,
    truncate_log,
)
from icgrasp_ros.training.train import training_loss


@dataclass(frozen=True)
class ReflowConfig:
    """One reflow run; training objects only (random_urdfs 0800-0899 and the household
    families stay unseen)."""

    checkpoint: str = DEFAULT_CHECKPOINT  # the teacher, and where the student starts
    objects: str = "id"
    kinds: tuple[str, ...] = ("partial", "full")  # cloud kinds of the scenes (outcome_bank)
    scenes: int = 150  # per kind
    grasps: int = 32  # pairs per scene
    teacher_steps: int = 20
    student_steps: int = 5  # the step count the student is for (saved as its flow_steps)
    steps: int = 1500  # optimiser steps
    batch_scenes: int = 8
    batch_grasps: int = 16
    lr: float = 2e-4
    grid_fraction: float = 0.5  # of the flow times drawn on the student's step grid
    grad_clip: float = 1.0
    checkpoint_every: int = 250
    seed: int = 0

    @classmethod
    def from_dict(cls, d: dict) -> "ReflowConfig":
        unknown = set(d) - {f.name for f in fields(cls)}
        if unknown:
            raise ValueError(f"unknown reflow settings: {sorted(unknown)}")
        cfg = cls(**({**d, "kinds": tuple(d["kinds"])} if "kinds" in d else d))
        if not 1 <= cfg.student_steps < cfg.teacher_steps:
            raise ValueError(
                f"student_steps must be in [1, teacher_steps), got {cfg.student_steps}"
            )
        if not 0.0 <= cfg.grid_fraction <= 1.0:
            raise ValueError(f"grid_fraction must be in [0, 1], got {cfg.grid_fraction}")
        return cfg


@dataclass
class Pairs:
    """Per scene its cloud as the network takes it (P, 3, network units, centred) and its
    pairs: the noise x0 and the teacher's sample x1 from it, (S, G) states."""

    clouds: list[np.ndarray]
    x0: FlowState  # R (S, G, 3, 3), p (S, G, 3), w (S, G)
    x1: FlowState

    def save(self, path: Path) -> None:
        tmp = path.with_suffix(".tmp")
        state = lambda x: {"R": x.R, "p": x.p, "w": x.w}
        torch.save({"clouds": self.clouds, "x0": state(self.x0), "x1": state(self.x1)}, tmp)
        tmp.replace(path)

    @staticmethod
    def load(path: Path) -> "Pairs":
        d = torch.load(path, weights_only=False)
        state = lambda x: FlowState(x["R"], x["p"], x["w"])
        return Pairs(d["clouds"], state(d["x0"]), state(d["x1"]))


def teacher_pairs(teacher: GraspPolicy, clouds: list[np.ndarray], cfg: ReflowConfig) -> Pairs:
    """The teacher's ``cfg.grasps`` samples at ``cfg.teacher_steps`` Euler steps on each cloud
    (N, 3; world), each with its noise; clouds the policy refuses are left out."""
    kept, x0s, x1s = [], [], []
    pc = teacher.config
    with torch.inference_mode():
        for k, cloud in enumerate(clouds):
            rng = np.random.default_rng([cfg.seed, k])
            try:
                centred, _ = teacher._normalise(cloud, rng)
            except ValueError:  # a view with too few points
                continue
            scene = teacher.encode_scene(
                build_scene_graph([centred], pc.num_points, pc.level_sizes)
            )
            gen = torch.Generator().manual_seed(int(rng.integers(2**31)))
            x0 = sample_prior(cfg.grasps, gen, pc.noise_std)
            kept.append(centred.astype(np.float32))
            x0s.append(x0)
            x1s.append(teacher.sample(scene, x0, cfg.teacher_steps))
    stack = lambda xs, f: torch.stack([getattr(x, f) for x in xs])
    by_scene = lambda xs: FlowState(stack(xs, "R"), stack(xs, "p"), stack(xs, "w"))
    return Pairs(kept, by_scene(x0s), by_scene(x1s))


def flow_times(n: int, cfg: ReflowConfig, gen: torch.Generator) -> torch.Tensor:
    """(n,) times: a ``grid_fraction`` share on the student's grid k / student_steps, the rest
    uniform in [0, T_MAX) as in training."""
    uniform = torch.rand(n, generator=gen) * T_MAX
    grid = torch.randint(0, cfg.student_steps, (n,), generator=gen) / cfg.student_steps
    return torch.where(torch.rand(n, generator=gen) < cfg.grid_fraction, grid, uniform)


def reflow_loss(
    student: GraspPolicy, pairs: Pairs, cfg: ReflowConfig, rng, gen: torch.Generator
) -> torch.Tensor:
    """The training loss (``train.training_loss``) on ``cfg.batch_scenes`` scenes ×
    ``cfg.batch_grasps`` pairs: each path starts at the pair's noise, not a fresh one."""
    scenes = rng.choice(len(pairs.clouds), cfg.batch_scenes, replace=False)
    grasps = np.stack([rng.choice(cfg.grasps, cfg.batch_grasps, replace=False) for _ in scenes])
    pick = lambda x: FlowState(
        *(getattr(x, f)[scenes[:, None], grasps].flatten(0, 1) for f in ("R", "p", "w"))
    )
    x1 = pick(pairs.x1)
    batch = Batch(
        [pairs.clouds[s] for s in scenes], x1, x0=pick(pairs.x0), t=flow_times(len(x1.w), cfg, gen)
    )
    return training_loss(student, batch, gen)


def _pairs(cfg: ReflowConfig, teacher: GraspPolicy, out: Path, progress: bool) -> Pairs:
    """The run's pairs: read back from ``out`` if this run drew them already."""
    path = out / "pairs.pt"
    if path.exists():
        return Pairs.load(path)
    names = resolve_objects(cfg.objects)
    scenes = [s for kind in cfg.kinds for s in draw_scenes(names, cfg.scenes, kind, cfg.seed)]
    if progress:
        print(f"reflow: {len(scenes)} scenes, {cfg.grasps} teacher samples each", file=sys.stderr)
    pairs = teacher_pairs(teacher, [v.seen for v in views_of(teacher, scenes)], cfg)
    pairs.save(path)
    return pairs


def run_reflow(cfg: ReflowConfig, out: Path, progress: bool = True) -> dict:
    """Draw (or read back) the pairs, then train (or resume) the student in ``out``: its
    ``last.pt`` and ``train_state.pt`` every ``checkpoint_every`` steps, ``log.jsonl`` per step,
    and at the end ``student.pt`` with ``flow_steps`` = ``cfg.student_steps``."""
    from tqdm import tqdm

    out.mkdir(parents=True, exist_ok=True)
    settings = asdict(cfg)
    check_settings(out, settings, "steps")
    teacher = GraspPolicy.load(cfg.checkpoint).eval()
    pairs = _pairs(cfg, teacher, out, progress)
    student, start = _student(teacher, out)
    params = [p for p in student.parameters() if p.requires_grad]
    opt = torch.optim.AdamW(params, lr=cfg.lr, weight_decay=0.0)
    rng, gen = np.random.default_rng(cfg.seed), torch.Generator().manual_seed(cfg.seed)
    state_path, log_path = out / "train_state.pt", out / "log.jsonl"
    if start:
        state = torch.load(state_path, weights_only=False)
        opt.load_state_dict(state["optimizer"])
        rng.bit_generator.state = state["rng"]
        gen.set_state(state["generator"])
        truncate_log(log_path, start)
    student.train()
    began = time.perf_counter()
    with log_path.open("a") as log:
        for step in tqdm(range(start + 1, cfg.steps + 1), disable=not progress, desc="reflow"):
            loss = reflow_loss(student, pairs, cfg, rng, gen)
            opt.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(params, cfg.grad_clip)
            opt.step()
            log.write(json.dumps({"step": step, "loss": float(loss.detach())}) + "\n")
            if step % cfg.checkpoint_every == 0 or step == cfg.steps:
                log.flush()
                save_state(
                    student.eval(), opt, step, rng, gen, settings, out / "last.pt", state_path
                )
                student.train()
    student.eval()
    student.config = dataclasses.replace(student.config, flow_steps=cfg.student_steps)
    student.save(out / "student.pt", meta={"reflow": settings})
    return {"out": str(out), "scenes": len(pairs.clouds), "train_s": time.perf_counter() - began}


def _student(teacher: GraspPolicy, out: Path) -> tuple[GraspPolicy, int]:
    """The student and the last step it was saved at (0: a copy of the teacher); its context
    encoder does not train."""
    last = out / "last.pt"
    if last.exists() and (out / "train_state.pt").exists():
        student = GraspPolicy.load(last)
        start = int(torch.load(out / "train_state.pt", weights_only=False)["step"])
    else:
        student, start = copy.deepcopy(teacher), 0
        # fitted on the teacher's ϕ, which the student moves: icgrasp train-scorer fits its own
        student.success_scorer = None
        student.config = dataclasses.replace(student.config, success_scorer=False)
    if student.context_encoder is not None:
        student.context_encoder.requires_grad_(False)
    return student, start


def run(args) -> dict:
    """``icgrasp train-reflow``."""
    torch.set_num_threads(args.threads)
    settings = settings_from_args(args, ReflowConfig)
    return run_reflow(ReflowConfig.from_dict(settings), Path(args.out), not args.no_progress)


def add_arguments(p) -> None:
    p.add_argument("--out", required=True, help="run folder: pairs, student, log (resumed)")
    defaults = ReflowConfig()
    helps = {
        "checkpoint": "teacher (shipped name or path)",
        "objects": "training objects (see dataset build)",
        "kinds": "cloud kinds of the scenes, comma-separated: table, partial, full",
        "scenes": "scenes per kind",
        "teacher_steps": "Euler steps of the teacher's samples",
        "student_steps": "the step count the student is trained for",
        "steps": "optimiser steps (a resumed run goes on to this many)",
        "lr": "learning rate",
        "seed": "seed of scenes, noise and batches",
    }
    add_settings_arguments(p, defaults, helps)
