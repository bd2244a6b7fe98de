"""The ``icgrasp`` command line: datasets, training, evaluation, demos, experiments, benchmarks."""

from icgrasp_ros.cli.main import main

__all__ = ["main"]
