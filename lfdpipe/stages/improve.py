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

This module drives the rounds for every task (:func:`supervise`): round 0 (the initial
logs prepared, the starting model given or fitted), then judge, correct, update until
every scene succeeds, no correction could be recorded, or ``max_rounds``; it writes
``rounds.json`` after every round. What differs per task - its scenes, how a run is
judged, how the simulated supervisor corrects it - is the task's
:class:`~lfdpipe.tasks.base.SupervisorLoop` (:meth:`~lfdpipe.tasks.Task.supervisor`:
:mod:`lfdpipe.tasks.reactive.improve`, the skim cell's :mod:`lfdpipe.tasks.skim.improve`); the round
records are :mod:`lfdpipe.tasks.rounds`.

Output: ``07_improve/rounds.json`` (one entry per round: model version, outcome per
scene with the failure and where, the correction episodes written, samples, the new
version), ``corrections/*.mcap``, ``rounds/round_NN/`` (the stage outputs of each
update); the model versions in ``<run-dir>/models/<fit.name>-improve/``.
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from lfdpipe._configload import to_plain
from lfdpipe.config import Config, section_names
from lfdpipe.errors import InputError
from lfdpipe.io.artefacts import ModelMeta, load_model, model_json, parse_ref
from lfdpipe.schemas import read_table
from lfdpipe.sections import PLACEMENT_SECTIONS
from lfdpipe.stages._manifest import MANIFEST, file_record
from lfdpipe.stages._runner import StagePlan, run_stage
from lfdpipe.stages.extract import extract
from lfdpipe.stages.fit import fit
from lfdpipe.stages.ingest import ingest
from lfdpipe.stages.segment import segment
from lfdpipe.tasks import ImproveContext, Task, get_task
from lfdpipe.tasks.base import Progress, SupervisorLoop
from lfdpipe.tasks.rounds import (
    IMPROVE_DIR,
    RoundEntry,
    RoundsDoc,
    RoundUpdate,
    add_update,
    round_dir,
    round_entry,
    rounds_doc,
    write_json,
)

__all__ = [
    "improve", "plan", "prepare_round", "supervise", "update_model", "person_rounds",
    "export_failures", "read_batch", "current_model", "taken_corrections", "Batch", "FAILURES",
    "STAGE_DIR",
]  # fmt: skip

STAGE_DIR = IMPROVE_DIR


def plan(
    cfg: Config, run_dir: Path, model: str | None = None, max_rounds: int | None = None,
    corrections: Sequence[Path] = (),
) -> StagePlan:  # fmt: skip
    """Return the stage folder, input records and config this stage would run with.

    ``max_rounds`` equal to the config's changes nothing (it is recorded as None);
    ``corrections``: a person's correction batches (every file in them is an input).
    """
    if max_rounds == cfg.improve.max_rounds:
        max_rounds = None
    inputs = [file_record(p) for p in get_task(cfg.task).improve_inputs(cfg)]
    for batch in corrections:
        inputs += [file_record(p) for p in sorted(batch.rglob("*")) if p.is_file()]
    if model:
        found = model_json(run_dir / "models", *parse_ref(model))
        if found is not None:
            inputs.append(file_record(found, run_dir))
    # the loop runs every stage, and a weak start it records itself is seeded by synth:
    # every section but where the work runs and what the report claims
    skip = (*PLACEMENT_SECTIONS, "report")
    sections = [s for s in section_names(type(cfg)) if s not in skip]
    config = {
        "task": cfg.task,
        "model": model,
        "max_rounds": max_rounds,
        **({"corrections": [str(b) for b in corrections]} if corrections else {}),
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
    corrections: Sequence[Path] = (),
) -> dict[str, Any]:
    """Run the supervisor loop; write ``07_improve/``; return ``rounds.json``.

    With ``corrections`` a person is the supervisor: each folder is one batch of
    correction logs (:func:`person_rounds`), and ``force`` also takes a batch made for
    another model version.
    """
    rounds_n = max_rounds if max_rounds is not None else cfg.improve.max_rounds
    task = get_task(cfg.task)
    batches = [read_batch(b) for b in corrections]

    def build(tmp: Path) -> dict[str, object]:
        (tmp / "corrections").mkdir()
        if batches:
            doc = person_rounds(cfg, task, run_dir, tmp, model, batches, force, progress)
        else:
            doc = supervise(cfg, task, run_dir, tmp, model, rounds_n, progress)
        write_json(tmp / "rounds.json", doc)
        return {"success": doc["success"], "rounds": len(doc["rounds"])}

    p = plan(cfg, run_dir, model, max_rounds, corrections)
    return run_stage(p, build, force, result="rounds.json")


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


def _start(
    cfg: Config, cfg_i: Config, task: Task[Any], run_dir: Path, out: Path, model: str | None,
    progress: Progress | None,
) -> tuple[str, ImproveContext]:  # fmt: skip
    """Round 0: the initial logs prepared and the model the loop starts from."""
    models = run_dir / "models"
    models.mkdir(parents=True, exist_ok=True)
    initial = task.improve_logs(cfg, out)
    if not initial:
        raise InputError(f"{task.improve_source(cfg)}: no .mcap logs for the initial model")
    r0 = round_dir(out / "rounds" / "round_00", models)
    feats0 = read_table(prepare_round(cfg_i, r0, initial)).to_pandas()
    if model:
        name, version = parse_ref(model)
        _, meta = load_model(models, name, version)
        version_ref = f"{name}@{meta['version']}"
    else:
        version_ref = f"{cfg_i.fit.name}@{fit(cfg_i, r0)['version']}"
    arrays, meta = load_model(models, *parse_ref(version_ref))
    return version_ref, ImproveContext(run_dir, out, r0, initial, feats0, arrays, meta, progress)


def supervise(
    cfg: Config,
    task: Task[Any],
    run_dir: Path,
    out: Path,
    model: str | None,
    max_rounds: int,
    progress: Progress | None = None,
) -> RoundsDoc:
    """Run the supervisor loop's rounds in ``out``; return the ``rounds.json`` document.

    Round 0 prepares the task's initial logs (:meth:`~lfdpipe.tasks.Task.improve_logs`)
    and starts from ``model`` or a model fitted on them (``<fit.name>-improve``). Each
    round judges every scene with the current model; if one fails, the task corrects
    up to ``improve.corrections_per_round`` of them and the model is updated on the
    initial logs and every correction so far (:func:`update_model`). The loop ends when
    every scene succeeds, when no correction could be recorded, or after
    ``max_rounds``; ``rounds.json`` is written after every round.
    """
    imp = cfg.improve
    lp = _Loop.begin(cfg, task, run_dir, out, model, progress)
    version_ref = lp.version
    corrections: list[Path] = []
    rounds: list[RoundEntry] = []
    success = False
    for r in range(1, max_rounds + 1):
        entry = lp.judge(r, version_ref)
        if entry["success"]:
            rounds.append(entry)
            success = True
            break
        failed = [o for o in entry["outcomes"] if not o["success"]][: imp.corrections_per_round]
        for record, path in lp.loop.correct(failed, r):
            entry["corrections"].append(record)
            if path is not None:
                corrections.append(path)
        if not any(c.get("episode") for c in entry["corrections"]):
            rounds.append(entry | {"note": "no correction could be recorded"})
            break
        # the update: the initial logs and every correction so far
        version_ref = lp.update(r, corrections, version_ref, entry, rounds)
    return lp.doc(rounds, success)


@dataclass
class _Loop:
    """One run of the loop's rounds: round 0's context, the task's loop, the start's data."""

    cfg: Config
    cfg_i: Config
    out: Path
    models: Path
    ctx: ImproveContext
    loop: SupervisorLoop
    version: str
    ll0: float
    n0: int
    progress: Progress | None

    @classmethod
    def begin(
        cls, cfg: Config, task: Task[Any], run_dir: Path, out: Path, model: str | None,
        progress: Progress | None,
    ) -> _Loop:  # fmt: skip
        """Round 0: the initial logs prepared, the starting model, the task's loop."""
        cfg_i = replace(cfg, fit=replace(cfg.fit, name=f"{cfg.fit.name}-improve"))
        version, ctx = _start(cfg, cfg_i, task, run_dir, out, model, progress)
        loop = task.supervisor(cfg, ctx)
        ll0 = float(loop.log_likelihood(ctx.arrays, ctx.meta))
        return cls(cfg, cfg_i, out, run_dir / "models", ctx, loop, version, ll0,
                   len(ctx.features), progress)  # fmt: skip

    def judge(self, r: int, version_ref: str) -> RoundEntry:
        """Return round ``r``'s record: every scene judged with ``version_ref``."""
        arrays, meta = load_model(self.models, *parse_ref(version_ref))
        return round_entry(r, version_ref, self.loop.judge(arrays, meta), self.progress)

    def update(
        self, r: int, logs: list[Path], version_ref: str, entry: RoundEntry,
        rounds: list[RoundEntry],
    ) -> str:  # fmt: skip
        """Update on the initial logs and ``logs``; record round ``r``; return the new version."""
        new, fields = update_model(
            self.cfg_i, self.out / "rounds" / f"round_{r:02d}", self.models,
            self.ctx.initial + logs, version_ref, self.n0, self.ll0, self.loop.log_likelihood,
        )  # fmt: skip
        add_update(entry, fields)
        rounds.append(entry)
        write_json(self.out / "rounds.json", self.doc(rounds, False))
        return new

    def doc(self, rounds: list[RoundEntry], success: bool) -> RoundsDoc:
        """Return the ``rounds.json`` document of ``rounds``."""
        return rounds_doc(self.cfg, rounds, self.ll0, self.n0, success)


def update_model(
    cfg_i: Config,
    rd: Path,
    models: Path,
    logs: list[Path],
    version_ref: str,
    n0: int,
    ll0: float,
    ll_of: Callable[[dict[str, np.ndarray], ModelMeta], float],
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


#: A correction batch's sidecar, written by :func:`export_failures`: the model version
#: the batch corrects and where it fails.
FAILURES = "failures.json"


@dataclass(frozen=True)
class Batch:
    """A person's correction logs for one model version (one folder)."""

    folder: Path
    model: str
    logs: list[Path]


def read_batch(folder: Path) -> Batch:
    """Read a folder of correction logs and the version its ``failures.json`` names.

    Every entry of the folder but the sidecar and hidden ones is a log (a file, or a
    folder such as a rosbag2 recording), in any format ``lfd ingest`` reads.

    Raises
    ------
    InputError
        No such folder, no sidecar naming a model version, or no log beside it.
    """
    if not folder.is_dir():
        raise InputError(f"{folder}: no such folder of correction logs")
    side = folder / FAILURES
    try:
        doc = json.loads(side.read_text())
        model = str(doc["model"])
        parse_ref(model)
    except (OSError, ValueError, KeyError, TypeError) as exc:
        why = "missing" if not side.exists() else f"unreadable ({exc})"
        raise InputError(
            f"{side}: {why}: a batch of corrections names the model version it corrects "
            f"in {FAILURES} (written by lfd improve --export-failures {folder})"
        ) from None
    logs = sorted(p for p in folder.iterdir() if p.name != FAILURES and not p.name.startswith("."))
    if not logs:
        raise InputError(f"{folder}: no correction logs beside {FAILURES}")
    return Batch(folder, model, logs)


def _copy_logs(batch: Batch, dest: Path) -> list[Path]:
    """Copy a batch's logs into the stage folder (the run keeps what it learned from)."""
    dest.mkdir(parents=True)
    out = []
    for log in batch.logs:
        to = dest / log.name
        if log.is_dir():
            shutil.copytree(log, to)
        else:
            shutil.copyfile(log, to)
        out.append(to)
    return out


def person_rounds(
    cfg: Config, task: Task[Any], run_dir: Path, out: Path, model: str | None,
    batches: list[Batch], force: bool = False, progress: Progress | None = None,
) -> RoundsDoc:  # fmt: skip
    """Run the loop with a person as the supervisor; return the ``rounds.json`` document.

    Round 0 prepares the initial logs as :func:`supervise`'s and starts from ``model``,
    else the version the first batch corrects. Then per batch, in order: it must correct
    the current model (the version its ``failures.json`` names; ``force`` takes it
    anyway); the
    current model's scenes are judged, the batch's logs are copied into
    ``corrections/person_NN/`` and the model updated on the initial logs and every batch
    so far. A last round re-evaluates the model after the last batch.

    Raises
    ------
    InputError
        A batch made for another version than the current one (without ``force``).
    """
    lp = _Loop.begin(cfg, task, run_dir, out, model or batches[0].model, progress)
    version_ref = lp.version
    logs: list[Path] = []
    rounds: list[RoundEntry] = []
    for r, batch in enumerate(batches, start=1):
        if batch.model != version_ref and not force:
            raise InputError(
                f"{batch.folder / FAILURES}: the corrections are for {batch.model}, the "
                f"current model is {version_ref}: record them for it "
                f"(lfd improve --export-failures), or pass --force"
            )
        entry = lp.judge(r, version_ref)
        copied = _copy_logs(batch, out / "corrections" / f"person_{r:02d}")
        for p in copied:
            entry["corrections"].append({
                "scene": "-", "episode": f"{IMPROVE_DIR}/{p.relative_to(out)}",
                "supervisor": "person", "corrects": batch.model,
            })  # fmt: skip
        logs += copied
        version_ref = lp.update(r, logs, version_ref, entry, rounds)
    # the re-evaluation of the model the last batch made
    last = lp.judge(len(batches) + 1, version_ref)
    rounds.append(last)
    return lp.doc(rounds, last["success"])


def taken_corrections(run_dir: Path) -> list[Path]:
    """Return the person's correction batches the stage last took (none: the simulated loop).

    ``lfd run`` reruns the loop with them, so a person's rounds are not replaced by the
    simulated supervisor's.
    """
    try:
        doc = json.loads((run_dir / STAGE_DIR / MANIFEST).read_text())
        return [Path(str(p)) for p in doc["config"].get("corrections", [])]
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return []


def current_model(run_dir: Path) -> str | None:
    """Return the supervisor loop's current model (``rounds.json``'s last), None if none ran."""
    try:
        doc = json.loads((run_dir / STAGE_DIR / "rounds.json").read_text())
        last = doc["rounds"][-1]
    except (OSError, ValueError, KeyError, IndexError):
        return None
    return str(last.get("new_model") or last["model"])


def export_failures(
    cfg: Config, run_dir: Path, dest: Path, model: str | None = None,
    progress: Progress | None = None,
) -> dict[str, Any]:  # fmt: skip
    """Judge the current model's scenes; write where it fails to ``dest/failures.json``.

    The model is ``model``, else the loop's current one (:func:`current_model`), else
    the one round 0 fits on the loop's initial logs. The sidecar names it, so the
    correction logs an operator records into ``dest`` for the listed scenes are taken
    by ``lfd improve --corrections dest`` for that version only.

    Raises
    ------
    InputError
        ``dest`` already holds a ``failures.json`` (never overwritten).
    """
    side = dest / FAILURES
    if side.exists():
        raise InputError(f"{side}: exists; export into a new folder (a batch is one version)")
    task = get_task(cfg.task)
    cfg_i = replace(cfg, fit=replace(cfg.fit, name=f"{cfg.fit.name}-improve"))
    scratch = run_dir / f".{STAGE_DIR}.export"
    shutil.rmtree(scratch, ignore_errors=True)
    try:
        version_ref, ctx = _start(
            cfg, cfg_i, task, run_dir, scratch, model or current_model(run_dir), progress
        )
        loop = task.supervisor(cfg, ctx)
        arrays, meta = load_model(run_dir / "models", *parse_ref(version_ref))
        outcomes = loop.judge(arrays, meta)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    failed = [o for o in outcomes if not o["success"]]
    doc = {
        "task": cfg.task,
        "model": version_ref,
        "scenes": len(outcomes),
        "failures": failed,
        "how": (
            "record a correction log for each failure (the scene, where it went wrong) "
            f"into this folder, then: lfd improve CONFIG --corrections {dest}"
        ),
    }
    dest.mkdir(parents=True, exist_ok=True)
    write_json(side, doc)
    return doc
