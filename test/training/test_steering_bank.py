"""The steering bank's flow samples: features and labels as the verified grasps', episodes that
query them, and the held-out figures on them."""

from pathlib import Path

import numpy as np
import torch
from tiny_policy import tiny_config

from icgrasp_ros.model.context_scorer import ContextScorer
from icgrasp_ros.model.policy import GraspPolicy
from icgrasp_ros.sim.dataset import file_for, load_object_grasps
from icgrasp_ros.training.steering import TOP, draw_episodes, held_out_auroc
from icgrasp_ros.training.steering_bank import Bank, object_entry

DATASET = Path(__file__).resolve().parents[2] / "data" / "grasps"
NAME = "proc/mug_000"


def test_flow_samples_are_featured_and_labelled_as_the_verified_grasps(monkeypatch):
    """With a flow that returns the object's sampled verified grasps, the flow rows must equal
    the verified rows on cloud A: same features, same hits under every region."""
    torch.manual_seed(0)
    policy = GraspPolicy(tiny_config(flow_steps=2, context=True)).eval()
    grasps = load_object_grasps(file_for(DATASET, NAME)).grasps
    # object_entry's first draw: the verified grasps of the bank
    idx = np.random.default_rng(4).choice(len(grasps), 16, replace=len(grasps) < 16)
    rngs = [np.random.default_rng(4), np.random.default_rng(4)]
    entry = lambda flow: object_entry(policy, DATASET, NAME, 16, 6, rngs[flow > 0], flow)
    plain = entry(0)

    def as_verified(points, count, seed=0, **kw):
        half = idx[-count:] if "start" in kw else idx[:count]  # the prior's half comes first
        return grasps.poses[half], grasps.widths[half]

    monkeypatch.setattr(policy, "plan", as_verified)
    row = entry(16)
    assert row["fF"].shape == row["fA"].shape and row["hitsF"].shape == row["hits"].shape
    for key in ("fA", "fB", "hits"):  # the flow rows draw from a generator of their own
        np.testing.assert_array_equal(row[key], plain[key])
    assert rngs[0].bit_generator.state == rngs[1].bit_generator.state  # the next object's too
    np.testing.assert_array_equal(row["fF"], row["fA"])
    np.testing.assert_array_equal(row["hitsF"], row["hits"])


def synthetic_bank(flow: bool) -> Bank:
    """Two objects, 24 verified grasps, 20 flow samples, 3 regions; features that name their
    row (object, kind, index) so an episode's draw can be traced."""
    O, G, F, R, D = 2, 24, 20, 3, 3
    rng = np.random.default_rng(0)
    f = lambda kind, n: np.stack(
        [np.broadcast_to(np.stack([[o, kind, i] for i in range(n)]), (2, n, D)) for o in range(O)]
    ).astype(np.float16)
    hits = rng.random((O, R, G)) < 0.5
    return Bank(
        ["a", "b"],
        f(0, G),
        f(1, G),
        f(2, G),
        np.array([True, False]),
        hits,
        f(3, F) if flow else None,
        (rng.random((O, R, F)) < 0.4) if flow else None,
    )


def test_episodes_query_the_flow_samples_when_the_bank_has_them():
    bank = synthetic_bank(flow=True)
    q, c, m, y = draw_episodes(bank, 8, 12, 4, np.random.default_rng(1))
    o, kind, i = (q[..., j].long().numpy() for j in range(3))
    assert (kind == 3).all()  # every query is a flow sample
    for e in range(len(o)):
        assert (o[e] == o[e, 0]).all()
        labels = [bank.hitsF[o[e, 0], r, i[e]] for r in range(bank.hitsF.shape[1])]
        assert any(np.array_equal(lab, y[e].numpy().astype(bool)) for lab in labels)
    assert set(c[..., 1][m].long().tolist()) <= {1, 2}  # context on B or the view, not A
    q, *_ = draw_episodes(synthetic_bank(flow=False), 8, 12, 4, np.random.default_rng(1))
    assert set(q[..., 1].long().flatten().tolist()) <= {0, 1}  # verified grasps on A or B


class FirstIsBest:
    """A stand-in scorer that ranks samples by their index, the lowest first."""

    def scores(self, query_features, context_features):
        return -np.asarray(query_features, np.float32)[:, 2]


def test_held_out_report_ranks_the_flow_samples_as_the_planner_does():
    bank = synthetic_bank(flow=True)
    bank.hitsF[:] = False
    bank.hitsF[..., :8] = True  # the 8 lowest-index samples hit under every region
    out = held_out_auroc(FirstIsBest(), bank, 0)
    assert set(out["flow"]) == {"K2", "K8"}
    for v in out["flow"].values():
        assert v["auroc"] == 1.0 and v[f"top{TOP}"] == 0.5 and v["all"] == 0.4
    bank.hitsF[:] = ~bank.hitsF  # now the 8 best-ranked miss, the other 12 hit
    for v in held_out_auroc(FirstIsBest(), bank, 0)["flow"].values():
        assert v["auroc"] == 0.0 and v[f"top{TOP}"] == 0.5 and v["all"] == 0.6
    assert "flow" not in held_out_auroc(ContextScorer(3, 16, 8, ""), synthetic_bank(False), 0)
