"""Steering rows on executed outcomes: the policy's own samples, labelled "in region and held"."""

from pathlib import Path

import numpy as np
import torch
from tiny_policy import tiny_config

from icgrasp_ros.model.policy import GraspPolicy
from icgrasp_ros.sim.regions import grasp_hits
from icgrasp_ros.training.outcome_bank import SUCCESS, BankScene, OutcomeBank
from icgrasp_ros.training.steering_bank import verified_entry
from icgrasp_ros.training.steering_outcomes import outcome_steering_bank

DATASET = Path(__file__).resolve().parents[2] / "data" / "grasps"
NAME = "proc/mug_000"


def _bank_of_verified(held: np.ndarray) -> tuple[OutcomeBank, BankScene]:
    """An outcome bank of one full-cloud scene whose samples are the mug's verified grasps in
    the scene's pose, ending as ``held`` says."""
    from icgrasp_ros.sim.dataset import file_for, load_object_grasps

    grasps = load_object_grasps(file_for(DATASET, NAME)).grasps
    scene = BankScene(NAME, "full", 11)
    pose = scene.eval_scene().pose
    n = len(held)
    bank = OutcomeBank.empty()
    reasons = np.where(held, SUCCESS, SUCCESS + 1)
    bank.add(scene, 0, pose @ grasps.poses[:n], grasps.widths[:n], reasons)
    return bank, scene


def test_outcome_rows_label_a_sample_that_hits_and_held(tmp_path, monkeypatch):
    monkeypatch.setattr("icgrasp_ros.training.steering_bank.CACHE_DIR", tmp_path)
    torch.manual_seed(0)
    policy = GraspPolicy(tiny_config(flow_steps=2, context=True)).eval()
    held = np.arange(24) % 3 != 0
    bank, scene = _bank_of_verified(held)
    rows = outcome_steering_bank(policy, DATASET, bank, seed=5, grasps=16, regions=6)
    assert rows.names == [NAME] and rows.hitsF.shape == (1, 6, 24)
    assert rows.fF.shape[:3] == (1, 2, 24)
    # the labels: the region hit on the object-frame cloud A, and held
    _, A, masks, _, _ = verified_entry(policy, DATASET, NAME, 16, 6, np.random.default_rng(5))
    local = np.linalg.inv(scene.eval_scene().pose) @ bank.poses(np.arange(24))
    for r, mask in enumerate(masks):
        expected = grasp_hits(A, mask, local, bank.width.astype(float)) & held
        np.testing.assert_array_equal(rows.hitsF[0, r], expected)
    assert rows.hitsF.any() and not rows.hitsF[0][:, ~held].any()
    # cached: a second call reads the same rows back
    again = outcome_steering_bank(policy, DATASET, bank, seed=5, grasps=16, regions=6)
    np.testing.assert_array_equal(again.fF, rows.fF)
