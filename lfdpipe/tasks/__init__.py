"""Tasks as plugins: the :class:`Task` contract and the registry that finds tasks by name.

Built in: the families ``reactive`` and ``frameskill``. The two seeds are configs of
them: the tunnel a reactive config whose scene layout and demonstrator are
:mod:`lfdpipe.tasks.tunnel`, the skim a frame-skill config whose cell (the dross bath,
its operator, scoring and supervisor) is :mod:`lfdpipe.tasks.skim`. More tasks come
through the ``lfdpipe.tasks`` entry-point group.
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
