"""Training: the seeded, resumable flow-matching loop (``train``), its batches drawn from the
verified dataset (``data``, the paper's §III-B region-steering samples), and the success
scorer fitted on executed outcomes (``scorer``).
"""

from icgrasp_ros.training.train import TrainConfig, train

__all__ = ["TrainConfig", "train"]
