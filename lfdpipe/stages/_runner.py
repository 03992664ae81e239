"""The one shell every stage runs in: up-to-date check, temporary folder, swap, manifest.

A stage plans (:class:`StagePlan`: its folder, the input records and the config it
depends on), then :func:`run_stage` either returns the stored result (up to date) or
builds the outputs in a temporary folder, checks every declared output against its
contract (:mod:`lfdpipe.schemas`), writes the manifest
and swaps the folder into place, so an interrupted run leaves the previous results
intact.
"""

from __future__ import annotations

import json
import re
import shutil
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from lfdpipe._procs import remove_stale
from lfdpipe.documents import InputRecord, JsonObject
from lfdpipe.errors import InputError
from lfdpipe.schemas import OutputSchema, check_file
from lfdpipe.stages._lock import run_folder_lock
from lfdpipe.stages._manifest import MANIFEST, finish_stage, is_up_to_date

__all__ = ["StagePlan", "run_stage", "temp_folder"]


@dataclass(frozen=True)
class StagePlan:
    """What a stage would run with: its output folder, input records and config.

    ``outputs`` names the Parquet files the stage writes (relative to its folder) and
    their contracts; every one is checked before the folder is swapped in.
    """

    stage: str
    folder: Path
    inputs: Sequence[InputRecord]
    config: JsonObject
    outputs: Mapping[str, OutputSchema] = field(default_factory=dict)


def temp_folder(final: Path) -> Path:
    """Return a fresh, empty temporary folder ``.<name>.tmp`` beside ``final``.

    The name is fixed, not per process: paths below it are recorded in the outputs (the
    improve rounds ingest logs linked from there), and a rerun must give the same bytes.
    """
    tmp = final.with_name(f".{final.name}.tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    # an old folder a killed swap left behind (swap_in names it with its PID)
    remove_stale(final.parent, rf"\.{re.escape(final.name)}\.old-(\d+)")
    tmp.mkdir(parents=True)
    return tmp


def _read(path: Path) -> dict[str, Any]:
    doc: dict[str, Any] = json.loads(path.read_text())
    return doc


def _check_owner(plan: StagePlan) -> None:
    """Refuse to write a stage folder that holds another task's outputs.

    Raises
    ------
    InputError
        Naming the run folder and both tasks.
    """
    try:
        other = _read(plan.folder / MANIFEST).get("config", {}).get("task")
    except (OSError, ValueError):
        return
    mine = plan.config.get("task")
    if other and mine and other != mine:
        raise InputError(
            f"{plan.folder.parent}: this run folder holds the outputs of task {other!r}, "
            f"not {mine!r}; give this task its own --run-dir"
        )


def run_stage(
    plan: StagePlan,
    build: Callable[[Path], Mapping[str, object]],
    force: bool = False,
    result: str = MANIFEST,
) -> dict[str, Any]:
    """Run one stage unless it is up to date; return its result document.

    Parameters
    ----------
    plan : StagePlan
        The stage's folder, inputs and config.
    build : callable
        ``build(tmp)`` writes every output into the temporary folder ``tmp`` and returns
        the extra manifest fields (metrics, episodes, ...).
    force : bool
        Rebuild even when up to date.
    result : str
        The JSON file in the stage folder returned as the result (the manifest,
        ``metrics.json``, ``rounds.json``), with ``up_to_date`` added.
    """
    _check_owner(plan)
    if not force and is_up_to_date(plan.folder, plan.inputs, plan.config):
        return _read(plan.folder / result) | {"up_to_date": True}
    with run_folder_lock(plan.folder.parent):
        started = time.perf_counter()
        tmp = temp_folder(plan.folder)
        try:
            fields = build(tmp)
            for name, contract in plan.outputs.items():
                check_file(tmp / name, contract)
            finish_stage(tmp, plan.folder, plan.stage, plan.config, plan.inputs, started, **fields)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
    return _read(plan.folder / result) | {"up_to_date": False}
