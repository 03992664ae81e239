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

This module is the shell; the loops are the tasks' (:mod:`lfdpipe.tasks.tunnel.improve`,
:mod:`lfdpipe.tasks.skim.improve`), their round records and the model update
:mod:`lfdpipe.tasks.rounds`. The shell hands a loop the stage work it needs
(:func:`prepare_round`, :func:`lfdpipe.stages.fit.fit`) as a
:class:`~lfdpipe.tasks.base.RoundStages`.

Output: ``07_improve/rounds.json`` (one entry per round: model version, outcome per
scene with the failure and where, the correction episodes written, samples, the new
version), ``corrections/*.mcap``, ``rounds/round_NN/`` (the stage outputs of each
update); the model versions in ``<run-dir>/models/<fit.name>-improve/``.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path
from typing import Any

from lfdpipe._configload import to_plain
from lfdpipe.config import Config, section_names
from lfdpipe.io.artefacts import model_json, parse_ref
from lfdpipe.sections import PLACEMENT_SECTIONS
from lfdpipe.stages._manifest import file_record
from lfdpipe.stages._runner import StagePlan, run_stage
from lfdpipe.stages.extract import extract
from lfdpipe.stages.fit import fit
from lfdpipe.stages.ingest import ingest
from lfdpipe.stages.segment import segment
from lfdpipe.tasks import ImproveContext, get_task
from lfdpipe.tasks.base import Progress
from lfdpipe.tasks.rounds import IMPROVE_DIR, RoundStages, write_json

__all__ = ["improve", "plan", "prepare_round", "STAGE_DIR"]

STAGE_DIR = IMPROVE_DIR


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
        stages = RoundStages(prepare=prepare_round, fit=fit)
        ctx = ImproveContext(run_dir, tmp, model, rounds_n, stages, progress)
        doc = task.improve(cfg, ctx)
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
