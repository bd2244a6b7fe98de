"""Where training runs: the CPU or this rank's GPU, and a CPU policy for validation."""

from __future__ import annotations

import copy
import os

import torch

from icgrasp_ros.model.policy import GraspPolicy


def training_device(name: str) -> torch.device:
    """The CPU, or this rank's GPU (``LOCAL_RANK`` under torchrun)."""
    if name == "cpu":
        return torch.device("cpu")
    if not torch.cuda.is_available():
        raise ValueError("device cuda: torch sees no CUDA device (train with device: cpu)")
    device = torch.device("cuda", int(os.environ.get("LOCAL_RANK", 0)))
    torch.cuda.set_device(device)
    return device


def on_cpu(policy: GraspPolicy) -> GraspPolicy:
    """The policy itself on the CPU, else a CPU copy: validation plans as the planner does."""
    if next(policy.parameters()).device.type == "cpu":
        return policy
    return copy.deepcopy(policy).cpu()
