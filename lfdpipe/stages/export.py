"""``lfd export``: a run's segmented demonstrations in another tool's format.

``lerobot``: a LeRobot v3 dataset (:mod:`lfdpipe.io.lerobot`) of ``03_segment``'s frames
at the extract clock (``fps`` = ``extract.rate_hz``). The task says what the state, the
action and the environment state are (``Task.lerobot_features``); each frame's task is
its sub-task or action label. The folder is new: an export never overwrites one.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from lfdpipe import __version__
from lfdpipe.config import Config
from lfdpipe.errors import InputError, SchemaError
from lfdpipe.io.lerobot import export_dataset
from lfdpipe.stages._manifest import file_record
from lfdpipe.tasks import get_task

__all__ = ["export_lerobot"]


def export_lerobot(cfg: Config, run_dir: Path, out: Path) -> dict[str, Any]:
    """Write the run's segmented demonstrations to ``out`` as a LeRobot v3 dataset.

    Returns
    -------
    dict
        The dataset's ``info.json``.

    Raises
    ------
    InputError
        For a task without LeRobot features, a clock that is not a whole number of
        frames per second, a run not segmented yet, or an existing ``out``.
    """
    task = get_task(cfg.task)
    spec = task.lerobot_features(cfg)
    if spec is None:
        raise InputError(f"task {cfg.task!r} declares no LeRobot features (Task.lerobot_features)")
    fps = float(cfg.extract.rate_hz)
    if fps < 1 or abs(fps - round(fps)) > 1e-9:
        raise InputError(
            f"extract.rate_hz = {fps:g}: a LeRobot dataset's fps is a whole number of frames "
            "per second"
        )
    segmented = run_dir / "03_segment" / "features.parquet"
    if not segmented.is_file():
        raise InputError(f"{segmented}: no such file (run lfd segment first)")
    try:
        table = task.lerobot_table(cfg, run_dir)
    except SchemaError as exc:
        raise InputError(str(exc)) from None
    provenance = {
        "lfdpipe_version": __version__,
        "task": cfg.task,
        "segmented": file_record(segmented, run_dir),
    }
    return export_dataset(table, spec, round(fps), out, provenance=provenance)
