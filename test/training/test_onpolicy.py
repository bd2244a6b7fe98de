"""On-policy rounds: the outcome bank, the weighted loss, a round's effect, and resuming."""

import json

import numpy as np
import pytest
import torch

from icgrasp_ros.model.flow_matching import flow_loss
from icgrasp_ros.model.policy import GraspPolicy, resolve_checkpoint
from icgrasp_ros.training.data import Batch
from icgrasp_ros.training.onpolicy import (
    OnPolicyConfig,
    RunState,
    fine_tune,
    run_rounds,
)
from icgrasp_ros.training.outcome_bank import (
    SUCCESS,
    BankScene,
    OutcomeBank,
    collect,
    draw_scenes,
    scene_view,
    views_of,
)
from icgrasp_ros.training.train import training_loss

OBJECTS = ["proc/box_010", "proc/mug_010", "proc/bottle_010"]


@pytest.fixture(scope="module")
def table_policy():
    torch.set_num_threads(1)
    return GraspPolicy.load(resolve_checkpoint("table"))


def test_weights_of_one_give_the_plain_loss():
    g = torch.Generator().manual_seed(0)
    pred = tuple(torch.randn(6, d, generator=g) for d in (3, 3, 1))
    goal = tuple(torch.randn(6, d, generator=g) for d in (3, 3, 1))
    pred, goal = (pred[0], pred[1], pred[2][:, 0]), (goal[0], goal[1], goal[2][:, 0])
    t = torch.rand(6, generator=g)
    plain = flow_loss(pred, goal, t)
    assert torch.allclose(flow_loss(pred, goal, t, weights=torch.ones(6)), plain)
    # a weight of 0 takes a target out: the loss of the others alone
    w = torch.tensor([1.0, 1, 1, 0, 0, 0])
    first = flow_loss(tuple(x[:3] for x in pred), tuple(x[:3] for x in goal), t[:3])
    assert torch.allclose(flow_loss(pred, goal, t, weights=w), first)
    assert not torch.allclose(flow_loss(pred, goal, t, weights=w), plain)


def test_training_loss_with_unit_weights_is_plain(table_policy, views):
    from icgrasp_ros.model.flow_matching import FlowState

    pts = views[0][: table_policy.config.num_points]
    cloud = (pts - pts.mean(0)) / table_policy.config.pos_scale
    g = torch.Generator().manual_seed(1)
    R = torch.linalg.qr(torch.randn(4, 3, 3, generator=g))[0]
    R = R * torch.sign(torch.det(R))[:, None, None]
    x1 = FlowState(R, torch.randn(4, 3, generator=g) * 0.1, torch.full((4,), 0.04))
    plain = training_loss(table_policy, Batch([cloud], x1), torch.Generator().manual_seed(2))
    weighted = training_loss(
        table_policy, Batch([cloud], x1, weights=torch.ones(4)), torch.Generator().manual_seed(2)
    )
    assert torch.allclose(plain, weighted)


def test_scenes_are_seeded_and_views_made_again_bit_for_bit(table_policy):
    scenes = draw_scenes(OBJECTS, 4, "table", 3)
    assert scenes == draw_scenes(OBJECTS, 4, "table", 3)
    assert scenes != draw_scenes(OBJECTS, 4, "table", 4)
    assert {s.name for s in scenes} == set(OBJECTS)
    a, b = scene_view(table_policy, scenes[0]), scene_view(table_policy, scenes[0])
    assert np.array_equal(a.cloud, b.cloud) and np.array_equal(a.seen, b.seen)
    with pytest.raises(ValueError, match="kind"):
        draw_scenes(OBJECTS, 2, "shelf", 0)


def test_bank_keeps_every_sample_and_reads_back(table_policy, tmp_path):
    views = views_of(table_policy, draw_scenes(OBJECTS, 2, "table", 0))
    bank = OutcomeBank.empty()
    rate = collect(table_policy, views, bank, 1, 8, 0)
    assert len(bank) == 16 and set(bank.scene) == {0, 1}
    assert rate == pytest.approx(bank.success.mean())
    # the stored pose is the executed one: executing it again ends the same way
    rows = np.flatnonzero(bank.scene == 0)
    again = [r.success for r in views[0].executor.execute_many(bank.poses(rows), bank.width[rows])]
    assert np.array_equal(again, bank.reason[rows] == SUCCESS)
    bank.save(tmp_path / "bank.npz")
    back = OutcomeBank.load(tmp_path / "bank.npz")
    assert back.scenes == bank.scenes and np.array_equal(back.R, bank.R)
    assert back.summary() == bank.summary()
    assert bank.summary()[0]["samples"] == 16
    (tmp_path / "bad.npz").write_bytes(b"not a bank")
    with pytest.raises(ValueError, match="bad.npz"):
        OutcomeBank.load(tmp_path / "bad.npz")


def test_one_round_raises_raw_success_on_its_scenes(table_policy):
    policy = GraspPolicy.load(resolve_checkpoint("table"))
    views = views_of(policy, draw_scenes(OBJECTS, 3, "table", 5))
    # measured on other flow noise than the round sampled
    before = collect(policy, views, OutcomeBank.empty(), 0, 32, 99)
    bank = OutcomeBank.empty()
    collect(policy, views, bank, 1, 32, 0)
    assert bank.success.any()
    cfg = OnPolicyConfig(steps=60, batch_scenes=3, batch_grasps=16, lr=1e-3, verified_fraction=0)
    opt = torch.optim.AdamW(policy.parameters(), lr=cfg.lr)
    state = RunState(0, opt, np.random.default_rng(0), torch.Generator().manual_seed(0), 0.0)
    fine_tune(policy, bank, np.arange(len(bank)), dict(enumerate(views)), [], cfg, state)
    after = collect(policy, views, OutcomeBank.empty(), 0, 32, 99)
    assert after > before + 0.05


def test_resuming_reproduces_the_next_round(tmp_path):
    settings = dict(
        objects=",".join(OBJECTS),
        scenes=2,
        grasps=8,
        steps=3,
        batch_scenes=2,
        batch_grasps=4,
        verified_fraction=0.5,
        verified_objects="proc/box_000",
        holdout=0,
        coverage_scenes=0,
    )
    straight, stopped = tmp_path / "straight", tmp_path / "stopped"
    run_rounds(OnPolicyConfig(rounds=2, **settings), straight, 1, progress=False)
    run_rounds(OnPolicyConfig(rounds=1, **settings), stopped, 1, progress=False)
    rows = run_rounds(OnPolicyConfig(rounds=2, **settings), stopped, 1, progress=False)
    assert [r["round"] for r in rows] == [0, 1, 2]
    a, b = (
        torch.load(d / "last.pt", weights_only=False)["state_dict"] for d in (straight, stopped)
    )
    assert all(torch.equal(a[k], b[k]) for k in a)
    start = GraspPolicy.load(resolve_checkpoint("table")).state_dict()
    assert any(not torch.equal(a[k], start[k]) for k in a)  # the rounds did train
    banks = [OutcomeBank.load(d / "bank.npz") for d in (straight, stopped)]
    assert banks[0].scenes == banks[1].scenes and np.array_equal(banks[0].p, banks[1].p)
    logged = [json.loads(x)["loss"] for x in (straight / "log.jsonl").read_text().splitlines()[1:]]
    assert logged == [r["loss"] for r in rows[1:]]
    assert (stopped / "rounds.png").stat().st_size > 0
    with pytest.raises(ValueError, match="other settings"):
        run_rounds(OnPolicyConfig(rounds=2, **{**settings, "steps": 4}), stopped, 1, False)


def test_config_refuses_unknown_or_bad_settings():
    with pytest.raises(ValueError, match="unknown"):
        OnPolicyConfig.from_dict({"round": 3})
    with pytest.raises(ValueError, match="kinds"):
        OnPolicyConfig.from_dict({"kinds": ["shelf"]})
    assert OnPolicyConfig.from_dict({"kinds": ["table", "full"]}).kinds == ("table", "full")
    assert BankScene("proc/box_010", "full", 1).eval_scene().table is False


def test_held_out_scenes_are_the_protocols_first_scenes():
    from icgrasp_ros.evaluation.base import make_scenes
    from icgrasp_ros.evaluation.table import make_table_scenes
    from icgrasp_ros.sim.objects import resolve_objects
    from icgrasp_ros.training.onpolicy_report import holdout_scenes

    held = holdout_scenes(OnPolicyConfig(kinds=("table", "full"), holdout=2))
    assert sorted(held) == ["id", "id full", "ood", "ood full"]
    table = make_table_scenes(resolve_objects("ood"), 2, 0)
    floating = make_scenes(resolve_objects("ood"), 2, 0)
    for ours, theirs in zip(held["ood"] + held["ood full"], table + floating):
        assert ours.name == theirs.obj.name
        np.testing.assert_array_equal(ours.eval_scene().pose, theirs.pose)


def test_the_rounds_table_has_a_row_per_round():
    from icgrasp_ros.training.onpolicy_report import rounds_markdown

    rows = [
        {"round": 0, "core_hours": 0.0, "raw": {"id": 0.25, "ood": None}, "coverage_full": 0.9},
        {
            "round": 1,
            "core_hours": 0.1,
            "train_raw": 0.3,
            "raw": {"id": 0.3, "ood": None},
            "coverage_full": 0.91,
        },
    ]
    lines = rounds_markdown(rows).splitlines()
    assert lines[0] == "| round | core-hours | raw, its training scenes | raw, id | coverage |"
    assert lines[2:] == [
        "| 0 | 0.00 | — | 0.250 | 0.900 |",
        "| 1 | 0.10 | 0.300 | 0.300 | 0.910 |",
    ]


def test_coverage_skips_a_view_the_policy_cannot_use_without_shifting_the_others(table_policy):
    from dataclasses import replace

    from icgrasp_ros.training.onpolicy_report import raw_coverage

    cfg = OnPolicyConfig(grasps=16)
    good = scene_view(table_policy, BankScene("proc/box_000", "full", 3))
    mug = scene_view(table_policy, BankScene("proc/mug_000", "full", 4))
    unusable = replace(mug, seen=mug.seen[:4])  # too few points to plan on
    alone = raw_coverage(table_policy, [good], cfg)
    assert alone > 0
    assert raw_coverage(table_policy, [unusable, good], cfg) == alone
