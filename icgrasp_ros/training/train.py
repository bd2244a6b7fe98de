"""``icgrasp train``: seeded, resumable flow-matching training with logs, plots and validation.

Runs on one process, or on several through torch.distributed (``torchrun --nproc_per_node N
-m icgrasp_ros.training.train --config ...``; gloo on CPU, nccl on GPU), each rank drawing its own
batches. Checkpoints (``last.pt`` policy + ``train_state.pt`` optimiser/step/RNG) are written
atomically every ``checkpoint_every`` steps; ``--resume`` continues from them exactly.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
import yaml
from tqdm import tqdm

from icgrasp_ros.evaluation.base import make_scenes, success_rate
from icgrasp_ros.evaluation.table import make_table_scenes, raw_success
from icgrasp_ros.model.flow_matching import (
    T_MAX,
    displacement,
    flow_loss,
    interpolate,
    nearest_symmetric,
    sample_prior,
)
from icgrasp_ros.model.policy import GraspPolicy, PolicyConfig
from icgrasp_ros.model.posterior_target import posterior_displacement
from icgrasp_ros.model.scene_encoder import build_scene_graph
from icgrasp_ros.sim.objects import resolve_objects
from icgrasp_ros.training.data import Batch, draw_batch, load_samples
from icgrasp_ros.training.devices import on_cpu, training_device
from icgrasp_ros.training.plots import plot_losses
from icgrasp_ros.training.run_state import save_state, truncate_log

TARGETS = ("sample", "posterior")
WIDTH_TARGETS = ("contact", "free")
DEPTH_TARGETS = ("verified", "free")
DEVICES = ("cpu", "cuda")
AMP = ("off", "bf16")


@dataclass
class TrainConfig:
    dataset: str = "data/grasps"
    objects: str = "id"
    val_objects: str = "rand/0000-0799"
    policy: dict = field(default_factory=dict)
    steps: int = 20000
    scenes_per_batch: int = 8
    grasps_per_scene: int = 16
    lr: float = 2e-3
    lr_min: float = 1e-4
    weight_decay: float = 1e-5
    grad_clip: float = 1.0
    partial_fraction: float = 0.5
    # flow-matching target: "sample" (the displacement to the drawn grasp) or "posterior" (its
    # mean over the scene's grasps given x_t, model.posterior_target: same optimum, less noise)
    target: str = "sample"
    # the grasps' width: "contact" (the dataset's, the distance between the contacts) or "free"
    # (the widest opening the fingers sweep without collision, training.free_targets.free_widths)
    width_target: str = "contact"
    # the grasps' depth: "verified" (the dataset's) or "free" (backed off along the approach as
    # far as the grasp still holds, training.free_targets.free_depths)
    depth_target: str = "verified"
    # views per object resting on the table (training.table_views), and the share of the
    # scenes without context that show one
    table_views: int = 0
    table_edge_mix: float = 0.0  # flying pixels in those views (sim.camera.RobotView.edge_mix)
    table_fraction: float = 0.0
    # m the palm and fingers of a target grasp on the table stay above it (training.table_views)
    table_clearance: float = 0.0
    # > 0: region-steering batches with up to this many context grasps
    max_context: int = 0
    # learning-rate factor of the context encoder (it starts from scratch)
    context_lr_scale: float = 10.0
    init_from: str = ""  # checkpoint whose matching weights start the run (e.g. base)
    checkpoint_every: int = 250
    val_every: int = 1000
    val_scenes: int = 16
    val_grasps: int = 8
    # > 0: also validate raw success on this many scenes on the table (evaluation.table)
    val_table_scenes: int = 0
    threads: int = 2
    seed: int = 0
    # "cpu" or "cuda"; amp "bf16" runs the forward pass in bfloat16 autocast (no loss scaling
    # needed), "off" in float32
    device: str = "cpu"
    amp: str = "off"

    @classmethod
    def from_file(cls, path: str | Path) -> "TrainConfig":
        data = yaml.safe_load(Path(path).read_text()) or {}
        unknown = set(data) - set(cls.__dataclass_fields__)
        if unknown:
            raise ValueError(f"{path}: unknown training config keys {sorted(unknown)}")
        cfg = cls(**data)
        for key, allowed in (
            ("target", TARGETS),
            ("width_target", WIDTH_TARGETS),
            ("depth_target", DEPTH_TARGETS),
            ("device", DEVICES),
            ("amp", AMP),
        ):
            if getattr(cfg, key) not in allowed:
                raise ValueError(
                    f"{path}: {key} must be one of {allowed}, got {getattr(cfg, key)!r}"
                )
        return cfg


def _dist_info() -> tuple[int, int]:
    return int(os.environ.get("RANK", 0)), int(os.environ.get("WORLD_SIZE", 1))


def training_loss(
    policy: GraspPolicy,
    batch: Batch,
    gen: torch.Generator,
    target: str = "sample",
    amp: bool = False,
) -> torch.Tensor:
    """Flow-matching loss of one batch (``flow_matching.flow_loss``), conditioned on the batch's
    context when it has one (paper §III-B: trained end to end); ``target`` as in TrainConfig.
    The noise, path and target are computed in full precision on ``gen``'s device, which must
    be the policy's; ``amp`` runs the network in bfloat16 autocast."""
    cfg, device = policy.config, gen.device
    if next(policy.parameters()).device != device:
        raise ValueError(f"the generator is on {device}, the policy elsewhere")
    x1 = batch.x1.to(device)
    x0 = sample_prior(len(x1.w), gen, cfg.noise_std) if batch.x0 is None else batch.x0.to(device)
    x1.R = nearest_symmetric(x0.R, x1.R)
    t = (
        torch.rand(len(x1.w), generator=gen, device=device) * T_MAX
        if batch.t is None
        else batch.t.to(device)
    )
    xt = interpolate(x0, x1, t)
    goal = (
        posterior_displacement(xt, t, x1, [p.to(device) for p in batch.pools], cfg.noise_std)
        if target == "posterior"
        else displacement(xt, x1)
    )
    with torch.autocast(device.type, torch.bfloat16, enabled=amp):
        graph = build_scene_graph(batch.clouds, cfg.num_points, cfg.level_sizes).to(device)
        scene = policy.encode_scene(graph)
        context, mask = None, None
        if batch.context_x is not None:
            graph = build_scene_graph(batch.context_clouds, cfg.num_points, cfg.level_sizes)
            queries = policy.context_queries(graph.to(device), batch.context_x.to(device))
            context, mask = queries.per_scene(len(batch.clouds)), batch.context_mask.to(device)
        pred = policy.displacement(scene, xt, t, context, mask)
    weights = None if batch.weights is None else batch.weights.to(device)
    return flow_loss(tuple(p.float() for p in pred), goal, t, weights=weights)


class Objective(torch.nn.Module):
    """The loss as a module, so DistributedDataParallel can wrap it and all-reduce gradients."""

    def __init__(self, policy: GraspPolicy, target: str = "sample", amp: bool = False):
        super().__init__()
        self.policy = policy
        self.target = target
        self.amp = amp

    def forward(self, batch: Batch, gen: torch.Generator) -> torch.Tensor:
        return training_loss(self.policy, batch, gen, self.target, self.amp)


def validate(
    policy: GraspPolicy, scenes, table_scenes, num_grasps: int, seed: int
) -> dict[str, float]:
    """Success rate in the executor of grasps planned on full clouds of floating ``scenes``
    (``val_success``) and, if any, raw success on ``table_scenes`` (``val_table_raw``,
    ``evaluation.table``)."""
    policy.eval()
    results = []
    for s in scenes:
        ex = s.executor()
        poses, widths = policy.plan(s.cloud("full", ex), num_grasps, seed=seed + s.seed)
        results += ex.execute_many(poses, widths)
    out = {"val_success": success_rate(results)}
    if table_scenes:
        out["val_table_raw"] = raw_success(policy, table_scenes, num_grasps, seed)
    policy.train()
    return out


def lr_at(step: int, cfg: TrainConfig) -> float:
    """Cosine decay from lr to lr_min after a short warm-up."""
    warm = min(1.0, (step + 1) / 200)
    cos = 0.5 * (1 + np.cos(np.pi * min(step / max(cfg.steps, 1), 1.0)))
    return warm * (cfg.lr_min + (cfg.lr - cfg.lr_min) * cos)


def train(
    cfg: TrainConfig,
    out_dir: Path,
    resume: bool = False,
    progress: bool = True,
    stop_after: int | None = None,
) -> Path:
    """Train and return the path of the checkpoint (``out_dir/last.pt``). ``stop_after`` ends
    the run early at that step (checkpointed), e.g. to fit a time slot; resume continues it."""
    rank, world = _dist_info()
    if world > 1 and not torch.distributed.is_initialized():
        torch.distributed.init_process_group("nccl" if cfg.device == "cuda" else "gloo")
    torch.set_num_threads(max(1, cfg.threads // world))
    out_dir.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(cfg.seed)
    policy = GraspPolicy(PolicyConfig.from_dict(cfg.policy)).train()
    if cfg.init_from and not resume:
        missing = policy.load_state_dict(
            GraspPolicy.load(cfg.init_from).state_dict(), strict=False
        ).missing_keys
        print(
            f"initialised from {cfg.init_from}; new: {len(missing)} tensors "
            "(e.g. the context encoder)"
        )
    device = training_device(cfg.device)
    policy.to(device)
    opt = torch.optim.AdamW(
        _param_groups(policy, cfg.context_lr_scale), lr=cfg.lr, weight_decay=cfg.weight_decay
    )
    # the flow's noise is drawn where the model runs; a run resumes on the device kind it began
    step, rng, gen = (
        0,
        np.random.default_rng([cfg.seed, rank]),
        torch.Generator(device=device).manual_seed(cfg.seed * 1000 + rank),
    )
    state_path, ckpt_path, log_path = (
        out_dir / "train_state.pt",
        out_dir / "last.pt",
        out_dir / "log.jsonl",
    )
    if resume and state_path.exists():
        policy.load_state_dict(GraspPolicy.load(ckpt_path).state_dict())
        state = torch.load(state_path, map_location="cpu", weights_only=False)
        began = state.get("device", "cpu")
        if began != device.type:
            raise ValueError(f"{state_path}: the run began on {began}; resume it there")
        opt.load_state_dict(state["optimizer"])
        step, gen_state = state["step"], state["generator"]
        rng.bit_generator.state = state["rng"]
        gen.set_state(gen_state)
        if rank == 0:
            truncate_log(log_path, step)
    model = Objective(policy, cfg.target, cfg.amp == "bf16")
    if world > 1:
        model = torch.nn.parallel.DistributedDataParallel(model)
    samples = load_samples(
        Path(cfg.dataset),
        resolve_objects(cfg.objects),
        cfg.seed,
        progress and rank == 0,
        cfg.table_views,
        cfg.table_edge_mix,
        cfg.width_target == "free",
        cfg.table_clearance,
        cfg.depth_target == "free",
    )
    if not samples:
        raise ValueError(f"no training objects with grasps in {cfg.dataset} for '{cfg.objects}'")
    val_names = resolve_objects(cfg.val_objects)
    val_scenes = make_scenes(val_names, cfg.val_scenes, cfg.seed + 7)
    val_table = make_table_scenes(val_names, cfg.val_table_scenes, cfg.seed + 7)
    pc = policy.config
    bar = tqdm(
        total=cfg.steps, initial=step, desc="train", unit="step", disable=not progress or rank
    )
    start = time.time()
    end = min(cfg.steps, stop_after or cfg.steps)
    while step < end:
        for g in opt.param_groups:
            g["lr"] = lr_at(step, cfg) * g["scale"]
        batch = draw_batch(
            samples,
            cfg.scenes_per_batch,
            cfg.grasps_per_scene,
            pc.num_points,
            pc.pos_scale,
            cfg.partial_fraction,
            rng,
            cfg.max_context,
            cfg.table_fraction,
            pc.support_margin,
        )
        loss = model(batch, gen)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(policy.parameters(), cfg.grad_clip)
        opt.step()
        step += 1
        bar.update()
        bar.set_postfix(loss=f"{loss.item():.3f}")
        if rank:
            continue
        row = {
            "step": step,
            "loss": loss.item(),
            "lr": lr_at(step, cfg),
            "elapsed_s": time.time() - start,
        }
        if step % cfg.val_every == 0 or step == cfg.steps:
            row |= validate(on_cpu(policy), val_scenes, val_table, cfg.val_grasps, cfg.seed)
            tqdm.write(f"step {step}: val success {row['val_success']:.3f}")
            if "val_table_raw" in row:
                tqdm.write(f"step {step}: raw success on the table {row['val_table_raw']:.3f}")
        with log_path.open("a") as f:
            f.write(json.dumps(row) + "\n")
        if step % cfg.checkpoint_every == 0 or step == end:
            save_state(policy, opt, step, rng, gen, asdict(cfg), ckpt_path, state_path)
            plot_losses(log_path, out_dir / "loss.png")
    bar.close()
    if world > 1:
        torch.distributed.barrier()
    return ckpt_path


def _param_groups(policy: GraspPolicy, context_scale: float) -> list[dict]:
    """The context encoder in its own group (learning rate times ``context_scale``)."""
    ctx = list(policy.context_encoder.parameters()) if policy.context_encoder is not None else []
    ids = {id(p) for p in ctx}
    groups = [{"params": [p for p in policy.parameters() if id(p) not in ids], "scale": 1.0}]
    return groups + ([{"params": ctx, "scale": context_scale}] if ctx else [])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="icgrasp train", description=__doc__.splitlines()[0])
    add_arguments(parser)
    args = parser.parse_args(argv)
    return run(args)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--config", required=True, help="YAML training config (see config/train_base.yaml)"
    )
    parser.add_argument(
        "--out", required=True, help="output folder: last.pt, train_state.pt, log.jsonl, loss.png"
    )
    parser.add_argument(
        "--resume", action="store_true", help="continue from the checkpoint in --out"
    )
    parser.add_argument(
        "--steps", type=int, default=None, help="override the config's number of steps"
    )
    parser.add_argument(
        "--stop-after",
        type=int,
        default=None,
        help="stop (with a checkpoint) at this step; --resume continues the same schedule",
    )
    parser.add_argument(
        "--threads", type=int, default=None, help="override the config's torch CPU threads"
    )
    parser.add_argument(
        "--device", choices=DEVICES, default=None, help="override the config's device"
    )
    parser.add_argument(
        "--amp",
        choices=AMP,
        default=None,
        help="override the config's mixed precision (bf16: bfloat16 autocast)",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    cfg = TrainConfig.from_file(args.config)
    if args.steps is not None:
        cfg.steps = args.steps
    for key in ("threads", "device", "amp"):
        if getattr(args, key) is not None:
            setattr(cfg, key, getattr(args, key))
    path = train(
        cfg,
        Path(args.out),
        resume=args.resume,
        progress=not args.no_progress,
        stop_after=args.stop_after,
    )
    if _dist_info()[0] == 0:
        print(f"checkpoint: {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
