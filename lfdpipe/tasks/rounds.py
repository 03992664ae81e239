"""The supervisor loop's rounds: their records and their folders.

What the ``improve`` stage's driver and every task's part of the loop
(:class:`~lfdpipe.tasks.base.SupervisorLoop`) share: the ``rounds.json`` records
(:class:`RoundEntry`, :class:`RoundUpdate`), a round's stage folder with the model store
linked in (:func:`round_dir`) and the document (:func:`rounds_doc`). The rounds
themselves - judge, correct, update - are driven by :mod:`lfdpipe.stages.improve`.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any, cast

from lfdpipe.report.document import plural
from lfdpipe.report.metrics import (
    LearningPoint,
    Outcome,
    RoundEntry,
    RoundsDoc,
    RoundUpdate,
)
from lfdpipe.sections import Config
from lfdpipe.tasks.base import HeadlineRow, Progress

__all__ = [
    "IMPROVE_DIR",
    "LearningPoint",
    "RoundEntry",
    "RoundsDoc",
    "RoundUpdate",
    "add_update",
    "GivenLogs",
    "given_logs",
    "given_source",
    "loop_row",
    "round_entry",
    "round_dir",
    "rounds_doc",
    "write_json",
]

#: The improve stage's folder in a run (a correction's ``episode`` is named from it).
IMPROVE_DIR = "07_improve"


def write_json(path: Path, doc: Any) -> None:
    """Write ``doc`` as JSON to ``path`` atomically (temporary file, then rename)."""
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(doc, indent=2) + "\n")
    tmp.replace(path)


def given_logs(initial_input: Path, ingest_input: Path) -> list[Path]:
    """Return the loop's initial logs: those of ``initial_input`` if given, else the data's.

    ``initial_input`` is given when absolute (a config resolves the paths it names); a
    log file is one log, a folder holds its ``.mcap`` logs.
    """
    src = initial_input if initial_input.is_absolute() else ingest_input
    return [src] if src.is_file() else sorted(src.rglob("*.mcap"))


class GivenLogs:
    """A task whose loop starts from given logs unless it records its weak start (mixin).

    Its config's ``[improve]`` has ``weak_start_demos`` and ``initial_input``.
    """

    def improve_inputs(self, cfg: Config) -> list[Path]:
        """Return the loop's initial logs: ``improve.initial_input``, else ``ingest.input``.

        None when the loop records its weak start itself (``improve.weak_start_demos``).
        """
        c = cast("Any", self).config(cfg)  # the task's own check of its config
        if c.improve.weak_start_demos:
            return []
        return given_logs(c.improve.initial_input, c.ingest.input)


def given_source(initial_input: Path, ingest_input: Path) -> str:
    """Say where :func:`given_logs` takes the loop's initial logs from (for ``lfd run``)."""
    if initial_input.is_absolute():
        return f"{initial_input} (improve.initial_input)"
    return f"{ingest_input} (ingest.input)"


def add_update(entry: RoundEntry, update: RoundUpdate) -> None:
    """Record a round's model update in its entry (after its other fields)."""
    entry["samples_added"] = update["samples_added"]
    entry["samples"] = update["samples"]
    entry["episodes"] = update["episodes"]
    entry["new_model"] = update["new_model"]
    entry["parent"] = update["parent"]
    entry["initial_data_ll"] = update["initial_data_ll"]


def round_entry(
    r: int, model: str, outcomes: list[Outcome], progress: Progress | None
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


def rounds_doc(
    cfg: Config, rounds: list[RoundEntry], ll0: float, n0: int, success: bool
) -> RoundsDoc:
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


def loop_row(
    imp: RoundsDoc | None, start: str = "its weak start", scenes: str = "", what: str = "correction"
) -> list[HeadlineRow]:
    """Return the supervisor loop in one headline row: per round, where it ended, its data.

    ``start`` names the weak start, ``scenes`` the kind of scene counted (after the
    count), ``what`` a correction; no row before the loop has run.
    """
    if not imp or not imp["learning_curve"]:
        return []
    lc = imp["learning_curve"]
    n = sum(r["interventions"] for r in lc)
    samples = [r["samples"] for r in lc if r["samples"]]
    ended = "success" if imp["success"] else "no success"
    first = imp["initial_samples"]
    grew = f"{first} -> {samples[-1]}" if samples else f"{first} (no update)"
    kind = f" {scenes}" if scenes else ""
    return [
        (
            f"supervisor loop from {start}: scenes completed per round",
            " -> ".join(f"{r['successes']}" for r in lc) + f" of {lc[-1]['scenes']}{kind}",
            "-",
            f"{ended} in round {lc[-1]['round']}; {n} {plural(n, what)}; samples {grew}",
        )
    ]
