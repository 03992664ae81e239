"""``lfd improve``: the paper's supervisor loop (step 4), run by the task's ``improve`` hook.

"If the robot didn't work properly, the task would be interrupted by a supervisor.
Extra training was performed at the spot where the robot made mistakes, and new
training data was added to the previous training data" (paper §III). Each round the
task drives its scenes with the current model; where a scene fails, the supervisor's
correction is recorded as a raw log; the demonstrations and every correction so far are
ingested, extracted and segmented into ``rounds/round_NN/`` (:func:`prepare_round`) and
the model is updated to a new version whose ``parent`` is the previous one
(:func:`update_model`: EM warm-started from it with ``improve.warm_start``, or refitted
on all the data). Every update is checked against the starting data: the mean
log-likelihood of the initial batch under the new model may drop by at most
``ll_drop_max`` nats per sample (recorded per round).

This module is the shell and the round helpers every task's loop shares; the loops are
the tasks' (:mod:`lfdpipe.tasks.tunnel.improve`, :mod:`lfdpipe.tasks.skim.improve`).

Output: ``07_improve/rounds.json`` (one entry per round: model version, outcome per
scene with the failure and where, the correction episodes written, samples, the new
version), ``corrections/*.mcap``, ``rounds/round_NN/`` (the stage outputs of each
update); the model versions in ``<run-dir>/models/<fit.name>-improve/``.
"""

from __future__ import annotations

import json
import math
import os
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any, NotRequired, TypedDict

import numpy as np

from lfdpipe._configload import to_plain
from lfdpipe.config import Config, section_names
from lfdpipe.io.artefacts import load_model, model_json, parse_ref
from lfdpipe.sections import PLACEMENT_SECTIONS
from lfdpipe.stages._manifest import file_record
from lfdpipe.stages._runner import StagePlan, run_stage
from lfdpipe.stages.extract import extract
from lfdpipe.stages.fit import fit
from lfdpipe.stages.ingest import ingest
from lfdpipe.stages.segment import segment
from lfdpipe.tasks import ImproveContext, get_task
from lfdpipe.tasks.base import Progress

__all__ = [
    "improve",
    "plan",
    "prepare_round",
    "round_dir",
    "round_entry",
    "update_model",
    "RoundEntry",
    "RoundUpdate",
    "add_update",
    "rounds_doc",
    "write_json",
    "STAGE_DIR",
]

STAGE_DIR = "07_improve"


def plan(
    cfg: Config, run_dir: Path, model: str | None = None, max_rounds: int | None = None
) -> StagePlan:
    """Return the stage folder, input records and config this stage would run with.

    ``max_rounds`` equal to the config's changes nothing (it is recorded as None).
    """
    if max_rounds == cfg.improve.max_rounds:
        max_rounds = None
    inputs = [file_record(p) for p in get_task(cfg.task).improve_inputs(cfg)]
    if model:
        found = model_json(run_dir / "models", *parse_ref(model))
        if found is not None:
            inputs.append(file_record(found, run_dir))
    # the loop runs every stage: every section but synth (and where work runs)
    skip = ("synth", *PLACEMENT_SECTIONS)
    sections = [s for s in section_names(type(cfg)) if s not in skip]
    config = {
        "task": cfg.task,
        "model": model,
        "max_rounds": max_rounds,
        **{k: to_plain(getattr(cfg, k)) for k in sections},
    }
    return StagePlan("improve", run_dir / STAGE_DIR, inputs, config)


def improve(
    cfg: Config,
    run_dir: Path,
    model: str | None = None,
    max_rounds: int | None = None,
    force: bool = False,
    progress: Progress | None = None,
) -> dict[str, Any]:
    """Run the supervisor loop; write ``07_improve/``; return ``rounds.json``."""
    rounds_n = max_rounds if max_rounds is not None else cfg.improve.max_rounds
    task = get_task(cfg.task)

    def build(tmp: Path) -> dict[str, Any]:
        (tmp / "corrections").mkdir()
        doc = task.improve(cfg, ImproveContext(run_dir, tmp, model, rounds_n, progress))
        write_json(tmp / "rounds.json", doc)
        return {"success": doc["success"], "rounds": len(doc["rounds"])}

    return run_stage(plan(cfg, run_dir, model, max_rounds), build, force, result="rounds.json")


def prepare_round(cfg: Config, run: Path, logs: list[Path]) -> Path:
    """Ingest, extract and segment ``logs`` into ``run``; return the segmented features."""
    data = run / "input"
    shutil.rmtree(data, ignore_errors=True)
    data.mkdir(parents=True)
    for log in logs:
        link = data / f"{log.parent.name}__{log.name}"
        # relative, so the links survive the swap of the stage folder into place
        os.symlink(os.path.relpath(log.resolve(), data.resolve()), link)
    ingest(cfg, run, data)
    extract(cfg, run)
    segment(cfg, run)
    return run / "03_segment" / "features.parquet"


def write_json(path: Path, doc: Any) -> None:
    """Write ``doc`` as JSON to ``path`` atomically (temporary file, then rename)."""
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(doc, indent=2) + "\n")
    tmp.replace(path)


class RoundUpdate(TypedDict):
    """What a round's model update adds to its entry in ``rounds.json``."""

    samples_added: int
    samples: int
    episodes: int
    new_model: str
    parent: dict[str, Any] | None
    initial_data_ll: dict[str, float | bool]


class RoundEntry(TypedDict):
    """One round of ``rounds.json``: the model driven, every scene's outcome, corrections.

    A round that led to an update also holds the :class:`RoundUpdate` fields; one that
    could record no correction, a ``note``.
    """

    round: int
    model: str
    scenes: int
    successes: int
    success: bool
    outcomes: list[dict[str, Any]]
    corrections: list[dict[str, Any]]
    samples_added: NotRequired[int]
    samples: NotRequired[int]
    episodes: NotRequired[int]
    new_model: NotRequired[str]
    parent: NotRequired[dict[str, Any] | None]
    initial_data_ll: NotRequired[dict[str, float | bool]]
    note: NotRequired[str]


def add_update(entry: RoundEntry, update: RoundUpdate) -> None:
    """Record a round's model update in its entry (after its other fields)."""
    entry["samples_added"] = update["samples_added"]
    entry["samples"] = update["samples"]
    entry["episodes"] = update["episodes"]
    entry["new_model"] = update["new_model"]
    entry["parent"] = update["parent"]
    entry["initial_data_ll"] = update["initial_data_ll"]


def round_entry(
    r: int, model: str, outcomes: list[dict[str, Any]], progress: Progress | None
) -> RoundEntry:
    """Return a round's record before its corrections, and report progress."""
    entry: RoundEntry = {
        "round": r,
        "model": model,
        "scenes": len(outcomes),
        "successes": sum(o["success"] for o in outcomes),
        "success": all(o["success"] for o in outcomes),
        "outcomes": outcomes,
        "corrections": [],
    }
    if progress is not None:
        progress(f"round {r}: {entry['successes']}/{entry['scenes']} scenes with {model}")
    return entry


def update_model(
    cfg_i: Config,
    rd: Path,
    models: Path,
    logs: list[Path],
    version_ref: str,
    n0: int,
    ll0: float,
    ll_of: Callable[[dict[str, np.ndarray], dict[str, Any]], float],
) -> tuple[str, RoundUpdate]:
    """Prepare ``logs`` into ``rd``, ``fit --update`` from ``version_ref``; the round's fields.

    ``ll_of(arrays, meta)`` is the initial data's mean log-likelihood under a model.
    """
    prepare_round(cfg_i, round_dir(rd, models), logs)
    doc = fit(cfg_i, rd, update=version_ref, warm=cfg_i.improve.warm_start)
    name = cfg_i.fit.name
    new_arrays, new_meta = load_model(models, name, doc["version"])
    ll_after = float(ll_of(new_arrays, new_meta))
    return f"{name}@{doc['version']}", {
        "samples_added": int(doc["training"]["samples"] - n0),
        "samples": int(doc["training"]["samples"]),
        "episodes": len(doc["training"]["episodes"]),
        "new_model": f"{name}@{doc['version']}",
        "parent": doc["parent"],
        "initial_data_ll": {
            "before": round(ll0, 4),
            "after": round(ll_after, 4),
            "ok": bool(ll_after >= ll0 - cfg_i.improve.ll_drop_max),
        },
    }


def rounds_doc(
    cfg: Config, rounds: list[RoundEntry], ll0: float, n0: int, success: bool
) -> dict[str, Any]:
    """Return the ``rounds.json`` document: the rounds, the learning curve, the start."""
    return {
        "task": cfg.task,
        "success": success,
        "rounds": rounds,
        "learning_curve": [
            {
                "round": e["round"],
                "model": e["model"],
                "successes": e["successes"],
                "scenes": e["scenes"],
                "interventions": len([c for c in e["corrections"] if c.get("episode")]),
                "samples": e.get("samples"),
            }
            for e in rounds
        ],
        "initial_data_ll": None if math.isnan(ll0) else round(ll0, 4),
        "initial_samples": n0,
    }


def round_dir(folder: Path, models: Path) -> Path:
    """Create a round's stage folder with the shared model store linked in."""
    folder.mkdir(parents=True)
    os.symlink(models.resolve(), folder / "models", target_is_directory=True)
    return folder
