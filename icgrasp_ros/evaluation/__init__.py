"""Evaluations that print figures: the base policy's success and coverage beside an antipodal
sampler (``base``), objects at rest on the table seen once by a robot camera, through the whole
planner (``table``), the paper's Tables I and II by context size (``context``), and their plots
(``figures``). Every scene is seeded; clouds are full surfaces or one camera view.
"""

from icgrasp_ros.evaluation.base import evaluate_base, make_scenes, success_rate
from icgrasp_ros.evaluation.context import evaluate_context, make_region_tasks, tables_markdown
from icgrasp_ros.evaluation.table import evaluate_table, make_table_scenes

__all__ = [
    "evaluate_base",
    "evaluate_context",
    "evaluate_table",
    "make_region_tasks",
    "make_scenes",
    "make_table_scenes",
    "success_rate",
    "tables_markdown",
]
