"""The supervisor loop's rounds: their records, their folders, the model update.

What every task's ``improve`` hook (:meth:`lfdpipe.tasks.Task.improve`) shares: the
``rounds.json`` records (:class:`RoundEntry`, :class:`RoundUpdate`), a round's stage
folder with the model store linked in (:func:`round_dir`), the update of the model on
the demonstrations and every correction so far (:func:`update_model`) and the document
(:func:`rounds_doc`). Preparing a round's data and fitting are the stage shells' work:
the ``improve`` stage hands them to the hook as :class:`RoundStages` in its context, so
a task never imports a stage.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any, NotRequired, TypedDict

import numpy as np

from lfdpipe.io.artefacts import load_model
from lfdpipe.sections import Config
from lfdpipe.tasks.base import Progress, RoundStages

__all__ = [
    "IMPROVE_DIR",
    "RoundStages",
    "RoundEntry",
    "RoundUpdate",
    "add_update",
    "round_entry",
    "round_dir",
    "rounds_doc",
    "update_model",
    "write_json",
]

#: The improve stage's folder in a run (a correction's ``episode`` is named from it).
IMPROVE_DIR = "07_improve"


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
    stages: RoundStages,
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

    ``stages`` does the stage work (the context's :class:`RoundStages`).

    ``ll_of(arrays, meta)`` is the initial data's mean log-likelihood under a model.
    """
    stages.prepare(cfg_i, round_dir(rd, models), logs)
    doc = stages.fit(cfg_i, rd, update=version_ref, warm=cfg_i.improve.warm_start)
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
