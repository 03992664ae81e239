"""``check_task``: the contract every task keeps, as one call a plugin's own tests make.

In the spirit of scikit-learn's ``check_estimator``: given a config of the task (and
optionally a small input folder), it runs every stage the task supports and checks what
each wrote against the data contracts of DESIGN.md - the tables' schemas and clocks,
labelled segments in order, a verified model artefact of finite numbers, the scenario
records of ``reproduce`` (none for a task evaluated without a scene), the rounds of
``improve``, a report with finite headline numbers - and that a second look finds
every stage up to date. A task from a user's package calls it from its own test
suite::

    from lfdpipe.testing import check_task

    def test_my_task_keeps_the_contract(tmp_path):
        check_task("configs/mytask.toml", tmp_path / "run")

Every failed check raises :class:`TaskCheckError` naming the stage, the file and what
was expected; the checks do not use ``assert`` (they hold under ``python -O``).
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from lfdpipe.io.artefacts import load_model
from lfdpipe.io.lerobot import dataset_episodes
from lfdpipe.io.sources import log_kind
from lfdpipe.schemas import SEGMENTS, read_table
from lfdpipe.stages.ingest import find_logs
from lfdpipe.stages.run import run, status
from lfdpipe.tasks import get_task, load_config

__all__ = ["check_task", "TaskCheckError", "TaskCheck", "SCENARIO_KEYS"]

#: The keys every scenario record of ``05_reproduce/metrics.json`` has.
SCENARIO_KEYS = frozenset(
    {"name", "kind", "mode", "success", "collisions", "deviation_warnings", "time_s"}
)


class TaskCheckError(AssertionError):
    """A task broke the contract: the message names the stage, the file and the rule."""


@dataclass(frozen=True)
class TaskCheck:
    """What :func:`check_task` ran: the task, its stages, the episodes and the run folder."""

    task: str
    stages: tuple[str, ...]
    episodes: int
    samples: int
    run_dir: Path


def _need(ok: bool, stage: str, where: Path | str, expected: str) -> None:
    if not ok:
        raise TaskCheckError(f"{stage}: {where}: expected {expected}")


def _finite(obj: object, where: str) -> str | None:
    """Return the path of the first non-finite float in a JSON document, or None."""
    if isinstance(obj, dict):
        for k, v in obj.items():
            if (bad := _finite(v, f"{where}.{k}")) is not None:
                return bad
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            if (bad := _finite(v, f"{where}[{i}]")) is not None:
                return bad
    elif isinstance(obj, float) and not math.isfinite(obj):
        return where
    return None


def _json(path: Path, stage: str) -> Any:
    _need(path.is_file(), stage, path, "the file to exist")
    return json.loads(path.read_text())


def check_task(
    config: Path | str,
    run_dir: Path | str,
    sets: Sequence[str] = (),
    input_path: Path | str | None = None,
) -> TaskCheck:
    """Run every stage of the config's task into ``run_dir`` and check the contract.

    Parameters
    ----------
    config : Path or str
        A config of the task (its ``task`` key names it).
    run_dir : Path or str
        An empty folder (or one this check wrote before) for the run.
    sets : sequence of str
        ``section.key=value`` overrides (``--set``), e.g. fewer scenes.
    input_path : Path or str, optional
        The logs to ingest instead of ``ingest.input`` (a small folder keeps it quick).

    Returns
    -------
    TaskCheck
        What ran.

    Raises
    ------
    TaskCheckError
        At the first broken rule, naming the stage, the file and what was expected.
    """
    cfg = load_config(config, list(sets))
    task = get_task(cfg.task)
    out = Path(run_dir)
    inp = Path(input_path) if input_path is not None else None
    ran = run(cfg, out, input_path=inp)
    names = tuple(r["stage"] for r in ran)
    runs = tuple(s for s in task.stages if task.supports(s, cfg))
    _need(names == runs, "run", out, f"the stages {', '.join(runs)}")
    logs = find_logs(inp if inp is not None else cfg.ingest.input)
    episodes = _check_ingest(cfg.task, out, logs)
    samples = _check_extract(task, out)
    _check_segment(out)
    _check_fit(cfg.task, cfg.fit.name, out, samples)
    if task.supports("reproduce", cfg):
        _check_reproduce(cfg.task, cfg.fit.name, out)
    if task.supports("improve", cfg):
        _check_improve(out)
    _check_report(cfg.task, out)
    stale = [s for s in status(cfg, out, inp) if s.state not in ("up to date", "n/a")]
    if stale:
        first = stale[0]
        why = f"{first.stage} is {first.state}: {'; '.join(first.reasons)}"
        raise TaskCheckError(
            f"status: {out}: expected every stage up to date after the run ({why})"
        )
    return TaskCheck(cfg.task, names, episodes, samples, out)


def _check_ingest(name: str, out: Path, logs: list[Path]) -> int:
    path = out / "01_ingest" / "episodes.parquet"
    episodes = read_table(path).to_pandas()
    want = sum(len(dataset_episodes(p)) if log_kind(p) == "lerobot" else 1 for p in logs)
    _need(
        list(episodes["episode_index"]) == list(range(want)), "ingest", path,
        f"episode_index 0..{want - 1}, one per log (a LeRobot dataset: one per episode)",
    )  # fmt: skip
    _need(set(episodes["task"]) == {name}, "ingest", path, f"every episode's task {name!r}")
    return want


def _check_extract(task: Any, out: Path) -> int:
    path = out / "02_extract" / "features.parquet"
    feats = read_table(path)
    want = task.features_schema
    _need(
        feats.schema.names[: len(want)] == want.names, "extract", path,
        f"the task's columns first: {', '.join(want.names)}",
    )  # fmt: skip
    _need(
        task.features_extra or feats.schema.names == want.names, "extract", path,
        "no columns beyond the task's features_schema (features_extra is False)",
    )  # fmt: skip
    f = feats.to_pandas()
    for ei, g in f.groupby("episode_index"):
        _need(
            bool((np.diff(g["timestamp"].to_numpy()) > 0).all()), "extract", path,
            f"timestamps increasing within episode {ei}",
        )  # fmt: skip
    _need(list(f["index"]) == list(range(len(f))), "extract", path, "index 0..n-1")
    return len(f)


def _check_segment(out: Path) -> None:
    path = out / "03_segment" / "segments.parquet"
    segs = read_table(path)
    _need(segs.schema.names == SEGMENTS.names, "segment", path, f"columns {SEGMENTS.names}")
    s = segs.to_pandas()
    rows = out / "03_segment" / "features.parquet"
    _need(
        bool(read_table(rows).to_pandas()["segment"].notna().all()), "segment", rows,
        "a segment label on every row",
    )  # fmt: skip
    for ei, g in s.groupby("episode_index"):
        _need(
            list(g["segment_index"]) == list(range(len(g))), "segment", path,
            f"segment_index 0..n-1 in episode {ei}",
        )  # fmt: skip
        _need(
            bool((g["end_s"] >= g["start_s"]).all()), "segment", path,
            f"end_s >= start_s in episode {ei}",
        )  # fmt: skip


def _check_fit(name: str, model: str, out: Path, samples: int) -> None:
    arrays, meta = load_model(out / "models", model)  # verifies the digests
    where = out / "models" / model
    _need(meta.get("task") == name, "fit", where, f"model.json task {name!r}")
    trained = meta.get("training", {}).get("samples")
    _need(trained == samples, "fit", where, f"training.samples {samples} (got {trained})")
    bad = [k for k, a in arrays.items() if a.dtype.kind == "f" and not np.isfinite(a).all()]
    _need(not bad, "fit", where, f"finite arrays ({bad[0] if bad else ''} is not)")


def _check_reproduce(name: str, model: str, out: Path) -> None:
    path = out / "05_reproduce" / "metrics.json"
    m = _json(path, "reproduce")
    _need(m.get("task") == name, "reproduce", path, f"task {name!r}")
    _need(m.get("model", {}).get("name") == model, "reproduce", path, f"model {model!r}")
    scenarios = m.get("scenarios", [])
    listed = isinstance(scenarios, list)
    _need(listed, "reproduce", path, "scenarios as a list (none without a scene)")
    short = [r.get("name") for r in scenarios if not set(r) >= SCENARIO_KEYS]
    _need(not short, "reproduce", path, f"every scenario with {sorted(SCENARIO_KEYS)}")
    modes = {r["mode"] for r in scenarios}
    _need(
        modes <= {"autonomous", "manual"}, "reproduce", path,
        "scenarios driven by the model (autonomous) or the demonstrations scored (manual)",
    )  # fmt: skip
    for f in ("rollouts.parquet", "events.parquet") if scenarios else ():
        p = out / "05_reproduce" / f
        _need(p.is_file() and p.stat().st_size > 0, "reproduce", p, "a non-empty file")


def _check_improve(out: Path) -> None:
    path = out / "07_improve" / "rounds.json"
    doc = _json(path, "improve")
    _need(isinstance(doc.get("success"), bool), "improve", path, "success true or false")
    _need(len(doc.get("rounds", [])) >= 1, "improve", path, "at least one round")
    curve = doc.get("learning_curve") or [{}]
    _need(curve[0].get("scenes", 0) >= 1, "improve", path, "a learning curve over scenes")


def _check_report(name: str, out: Path) -> None:
    path = out / "06_report" / "metrics.json"
    report = _json(path, "report")
    _need(report.get("task") == name, "report", path, f"task {name!r}")
    _need(bool(report.get("headline")), "report", path, "headline rows")
    bad = _finite(report["headline"], "headline")
    _need(bad is None, "report", path, f"finite headline numbers ({bad} is not)")
    html = out / "06_report" / "report.html"
    _need(html.is_file() and html.stat().st_size > 0, "report", html, "a non-empty report")
