"""Training: a tiny model overfits one object; resume; two-process DDP."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest
import torch
import yaml
from tiny_policy import TINY

from icgrasp_ros.geometry.gripper import tcp_positions
from icgrasp_ros.model.policy import GraspPolicy, PolicyConfig
from icgrasp_ros.sim import dataset
from icgrasp_ros.training.data import draw_batch, load_samples
from icgrasp_ros.training.train import TrainConfig, train, training_loss

OBJECT = "proc/cylinder_001"


@pytest.fixture(scope="module")
def one_object(tmp_path_factory):
    out = tmp_path_factory.mktemp("ds")
    dataset.build(
        [OBJECT], out, dataset.BuildConfig(max_grasps=64, max_candidates=300), progress=False
    )
    return out


@pytest.mark.parametrize("target", ["sample", "posterior"])
def test_tiny_model_overfits_one_object(one_object, target):
    torch.manual_seed(0)
    samples = load_samples(one_object, [OBJECT], seed=0, progress=False)
    policy = GraspPolicy(PolicyConfig.from_dict(TINY)).train()
    opt = torch.optim.Adam(policy.parameters(), lr=3e-3)
    rng, gen = np.random.default_rng(0), torch.Generator().manual_seed(0)
    losses = []
    for _ in range(200):
        batch = draw_batch(samples, 2, 16, 128, policy.config.pos_scale, 0.0, rng)
        loss = training_loss(policy, batch, gen, target)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    # flow matching has an irreducible loss floor (the conditional mean at small t), so the
    # loss need only fall by 1.5x; the sampled grasps are the real check
    assert np.mean(losses[-30:]) < np.mean(losses[:5]) / 1.5
    policy.eval()
    s = samples[0]
    poses, _ = policy.plan(s.surface, 32, seed=1)
    ref = s.positions + 0.1034 * s.rotations[:, :, 2]
    d = np.linalg.norm(tcp_positions(poses)[:, None] - ref[None], axis=-1).min(1)
    assert np.median(d) < 0.02  # median fingertip distance to a verified grasp: 2 cm


def test_batches_carry_the_pool_each_scene_drew_its_targets_from(one_object):
    samples = load_samples(one_object, [OBJECT], seed=0, progress=False, table=2)
    batch = draw_batch(samples, 6, 4, 128, 0.1, 0.5, np.random.default_rng(0), table_fraction=0.5)
    sizes = {len(pool.w) for pool in batch.pools}
    assert len(batch.pools) == 6 and max(sizes) == len(samples[0].widths)
    assert min(sizes) == min(int(v.allowed.sum()) for v in samples[0].table)  # table scenes
    for i, pool in enumerate(batch.pools):
        p = batch.x1.p[4 * i : 4 * i + 4]
        assert (p[:, None] - pool.p[None]).norm(dim=-1).min(1).values.max() < 1e-6


def test_unknown_target_is_refused(one_object, tmp_path):
    with pytest.raises(ValueError, match="target"):
        TrainConfig.from_file(_config(tmp_path / "c.yaml", one_object, 2, target="mean"))


def _config(path, one_object, steps, **changes):
    cfg = dict(
        dataset=str(one_object),
        objects=OBJECT,
        val_objects=OBJECT,
        policy=TINY,
        steps=steps,
        scenes_per_batch=2,
        grasps_per_scene=4,
        checkpoint_every=3,
        val_every=3,
        val_scenes=1,
        val_grasps=2,
        threads=1,
    )
    path.write_text(yaml.safe_dump(cfg | changes))
    return path


def test_train_resume_continues_the_same_run(one_object, tmp_path):
    cfg_path = _config(tmp_path / "c.yaml", one_object, 6)
    full = tmp_path / "full"
    train(TrainConfig.from_file(cfg_path), full, progress=False)
    part = tmp_path / "part"
    # an interrupted run
    train(TrainConfig.from_file(cfg_path), part, progress=False, stop_after=3)
    with (part / "log.jsonl").open("a") as f:  # a step logged after the checkpoint, then killed
        f.write(json.dumps({"step": 4, "loss": 0.0}) + "\n" + '{"step": 5, "lo')  # cut short
    train(TrainConfig.from_file(cfg_path), part, resume=True, progress=False)
    a, b = GraspPolicy.load(full / "last.pt"), GraspPolicy.load(part / "last.pt")
    for (name, pa), pb in zip(a.state_dict().items(), b.state_dict().values()):
        torch.testing.assert_close(pa, pb, msg=name)
    rows = [json.loads(l) for l in (part / "log.jsonl").read_text().splitlines()]
    assert [r["step"] for r in rows] == list(range(1, 7)) and "val_success" in rows[-1]
    assert (part / "loss.png").stat().st_size > 1000


def test_table_scenes_train_resume_exactly_and_validate_on_the_table(one_object, tmp_path):
    changes = dict(
        policy=TINY | {"support_margin": 0.03},
        table_views=2,
        table_fraction=1.0,
        val_table_scenes=1,
    )
    cfg_path = _config(tmp_path / "c.yaml", one_object, 6, **changes)
    full, part = tmp_path / "full", tmp_path / "part"
    train(TrainConfig.from_file(cfg_path), full, progress=False)
    train(TrainConfig.from_file(cfg_path), part, progress=False, stop_after=3)
    with (part / "log.jsonl").open("a") as f:  # a step logged after the checkpoint, then killed
        f.write(json.dumps({"step": 4, "loss": 0.0}) + "\n" + '{"step": 5, "lo')  # cut short
    train(TrainConfig.from_file(cfg_path), part, resume=True, progress=False)
    logs = [
        [json.loads(l) for l in (d / "log.jsonl").read_text().splitlines()] for d in (full, part)
    ]
    assert [r["loss"] for r in logs[0]] == [r["loss"] for r in logs[1]]
    assert all(0.0 <= r["val_table_raw"] <= 1.0 for r in logs[1] if "val_success" in r)
    assert "val_table_raw" in logs[1][-1]


def test_two_process_ddp_training(one_object, tmp_path):
    cfg_path = _config(tmp_path / "c.yaml", one_object, 3)
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    cmd = [
        sys.executable,
        "-m",
        "torch.distributed.run",
        "--standalone",
        "--nproc_per_node",
        "2",
        "-m",
        "icgrasp_ros.training.train",
        "--config",
        str(cfg_path),
        "--out",
        str(tmp_path / "ddp"),
        "--no-progress",
    ]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert GraspPolicy.load(tmp_path / "ddp" / "last.pt").meta["step"] == 3


def test_context_batches_train_on_the_posterior_over_the_region(one_object, tmp_path):
    samples = load_samples(one_object, [OBJECT], seed=0, progress=False)
    batch = draw_batch(samples, 3, 4, 128, 0.1, 0.0, np.random.default_rng(1), max_context=4)
    s = samples[0]
    for i, pool in enumerate(batch.pools):
        # the pool is the region's grasps: every target is in it, and it is not all of them
        p = batch.x1.p[4 * i : 4 * i + 4]
        assert (p[:, None] - pool.p[None]).norm(dim=-1).min(1).values.max() < 1e-6
        assert len(pool.w) < len(s.widths)
    changes = dict(policy=TINY | {"context": True}, max_context=4, target="posterior")
    cfg_path = _config(tmp_path / "c.yaml", one_object, 2, **changes)
    train(TrainConfig.from_file(cfg_path), tmp_path / "run", progress=False)
    rows = [json.loads(l) for l in (tmp_path / "run" / "log.jsonl").read_text().splitlines()]
    assert len(rows) == 2 and all(np.isfinite(r["loss"]) for r in rows)


def test_bf16_autocast_leaves_the_noise_path_and_target_in_full_precision(one_object, monkeypatch):
    from icgrasp_ros.training import train as train_module

    samples = load_samples(one_object, [OBJECT], seed=0, progress=False)
    policy = GraspPolicy(PolicyConfig.from_dict(TINY)).train()
    seen = []
    flow_loss = train_module.flow_loss
    monkeypatch.setattr(
        train_module,
        "flow_loss",
        lambda pred, goal, t, **kw: seen.append((pred, goal)) or flow_loss(pred, goal, t, **kw),
    )
    for amp in (False, True):
        batch = draw_batch(samples, 2, 8, 128, 0.1, 0.5, np.random.default_rng(0))
        training_loss(policy, batch, torch.Generator().manual_seed(0), "posterior", amp)
    (pred32, goal32), (pred16, goal16) = seen
    for a, b in zip(goal32, goal16):
        assert b.dtype == torch.float32
        torch.testing.assert_close(a, b, rtol=0, atol=0)
    # the network did run in bfloat16: its output differs, a little
    diff = max((a - b).abs().max().item() for a, b in zip(pred32, pred16))
    assert 0 < diff < 0.5


def test_bf16_autocast_trains_and_a_missing_gpu_is_refused(one_object, tmp_path):
    cfg_path = _config(tmp_path / "c.yaml", one_object, 2, amp="bf16")
    train(TrainConfig.from_file(cfg_path), tmp_path / "bf16", progress=False)
    rows = [json.loads(l) for l in (tmp_path / "bf16" / "log.jsonl").read_text().splitlines()]
    assert len(rows) == 2 and all(np.isfinite(r["loss"]) for r in rows)
    with pytest.raises(ValueError, match="amp"):
        TrainConfig.from_file(_config(tmp_path / "d.yaml", one_object, 2, amp="fp8"))
    if not torch.cuda.is_available():
        cfg = TrainConfig.from_file(_config(tmp_path / "e.yaml", one_object, 2, device="cuda"))
        with pytest.raises(ValueError, match="CUDA"):
            train(cfg, tmp_path / "cuda", progress=False)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
@pytest.mark.parametrize("target", ["sample", "posterior"])
def test_cuda_predicts_what_the_cpu_does_and_trains(one_object, target):
    """The same batch and weights give the CPU's displacement on the GPU (the speed path is the
    reference path), and a training step there runs with finite loss and gradients."""
    from icgrasp_ros.model.flow_matching import interpolate, sample_prior
    from icgrasp_ros.model.scene_encoder import build_scene_graph

    samples = load_samples(one_object, [OBJECT], seed=0, progress=False)
    policy = GraspPolicy(PolicyConfig.from_dict(TINY | {"context": True})).train()
    batch = draw_batch(samples, 2, 8, 128, 0.1, 0.5, np.random.default_rng(0), max_context=3)
    cfg = policy.config
    x0 = sample_prior(len(batch.x1.w), torch.Generator().manual_seed(0), cfg.noise_std)
    t = torch.linspace(0.0, 0.9, len(batch.x1.w))
    xt = interpolate(x0, batch.x1, t)
    graphs = [
        build_scene_graph(c, cfg.num_points, cfg.level_sizes)
        for c in (batch.clouds, batch.context_clouds)
    ]
    out = []
    for device in ("cpu", "cuda"):
        policy.to(device)
        scene = policy.encode_scene(graphs[0].to(device))
        queries = policy.context_queries(graphs[1].to(device), batch.context_x.to(device))
        pred = policy.displacement(
            scene, xt.to(device), t.to(device), queries.per_scene(2), batch.context_mask.to(device)
        )
        out.append([p.detach().cpu() for p in pred])
    for a, b in zip(*out):
        torch.testing.assert_close(b, a, atol=1e-4, rtol=1e-3)
    loss = training_loss(policy, batch, torch.Generator(device="cuda").manual_seed(0), target)
    loss.backward()
    assert torch.isfinite(loss) and all(
        torch.isfinite(p.grad).all() for p in policy.parameters() if p.grad is not None
    )
