"""Tasks as plugins: the :class:`Task` contract and the registry that finds tasks by name.

Built in: the seed task ``skim`` (:mod:`lfdpipe.tasks.skim`) and the families
``reactive`` and ``frameskill``; the tunnel seed is a config of the reactive family whose
scene layout and demonstrator are :mod:`lfdpipe.tasks.tunnel`; more tasks through the
``lfdpipe.tasks`` entry-point group.
"""

from lfdpipe.tasks.base import (
    ALL_STAGES,
    Correction,
    EpisodeFeatures,
    Figure,
    HeadlineRow,
    ImproveContext,
    Outcome,
    ReportInputs,
    ReproduceContext,
    Segmentation,
    SupervisorLoop,
    SynthRecord,
    Task,
)
from lfdpipe.tasks.registry import ENTRY_POINT_GROUP, get_task, load_config, registered_tasks

__all__ = [
    "ALL_STAGES",
    "Correction",
    "ENTRY_POINT_GROUP",
    "EpisodeFeatures",
    "Figure",
    "HeadlineRow",
    "ImproveContext",
    "Outcome",
    "ReportInputs",
    "ReproduceContext",
    "Segmentation",
    "SupervisorLoop",
    "SynthRecord",
    "Task",
    "get_task",
    "load_config",
    "registered_tasks",
]
