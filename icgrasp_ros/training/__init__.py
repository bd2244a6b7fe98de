"""Training: the seeded, resumable flow-matching loop (``train``), its batches drawn from the
verified dataset (``data``, the paper's §III-B region-steering samples), and the success
scorer fitted on executed outcomes (``scorer``).
"""

# ``train`` stays the module's name here (``icgrasp_ros.training.train.train`` is the loop)
from icgrasp_ros.training.train import TrainConfig

__all__ = ["TrainConfig"]
