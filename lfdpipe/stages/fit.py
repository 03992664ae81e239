"""``lfd fit``: the task's model fitted on ``03_segment`` into a versioned artefact.

The shell finds the training data, the parent of an update and the fingerprint (data,
config, code, parent) and stores what the task's ``fit`` hook returns as
``models/<name>/vNNNN/`` (:mod:`lfdpipe.io.artefacts`); the task fits (reactive: the
per-action GMM classifier and the speeds' GMR; skim: one TP-GMM per sub-task).

``update`` names the parent version: with ``warm`` (``lfd fit --update``) the task's EM
starts from it; without it the model is refitted from scratch on all the data and the
parent is recorded with ``"warm_start": false`` (``lfd improve`` with
``improve.warm_start = false``).
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

import pandas as pd

from lfdpipe import __version__
from lfdpipe._configload import to_plain
from lfdpipe.config import Config
from lfdpipe.errors import InputError
from lfdpipe.io.artefacts import (
    ModelRef,
    Parent,
    find_version,
    load_model,
    model_dir,
    parse_ref,
    save_model,
)
from lfdpipe.schemas import read_table
from lfdpipe.stages._lock import run_folder_lock
from lfdpipe.stages._manifest import code_fingerprint, git_commit, sha256_file
from lfdpipe.tasks import get_task

__all__ = ["fit", "fit_fingerprint", "training_path", "config_model"]


def training_path(run_dir: Path) -> Path:
    """Return the segmented features a fit trains on."""
    return run_dir / "03_segment" / "features.parquet"


def _training(run_dir: Path) -> tuple[pd.DataFrame, Path]:
    path = training_path(run_dir)
    if not path.exists():
        raise InputError(f"{path}: no segmented features (run lfd segment first)")
    return read_table(path).to_pandas(), path


def fit_fingerprint(
    cfg: Config, features: Path, parent_ref: ModelRef | None = None
) -> tuple[str, dict[str, Any], str]:
    """Training-data sha256, resolved config and the model fingerprint (data, config, code)."""
    data_sha = sha256_file(features)
    config = {"task": cfg.task, "fit": to_plain(cfg.fit)}
    config |= get_task(cfg.task).stage_config("fit", cfg)
    payload = {"data": data_sha, "config": config, "code": code_fingerprint(), "parent": parent_ref}
    fingerprint = hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()
    return data_sha, config, fingerprint


def config_model(cfg: Config, run_dir: Path, model: str | None = None) -> tuple[str, int | None]:
    """Return the model (name, version) the downstream stages use.

    ``model`` (``NAME[@V]``, ``--model``) as given; otherwise the version of
    ``fit.name`` fitted on the current segmented features with the current config and
    code - the one ``lfd fit`` reports as up to date - so a one-off fit with other
    settings never leaks into a run that claims to follow the config. Without such a
    version (fit is stale), the newest one, which ``lfd status`` reports as stale.
    """
    if model:
        return parse_ref(model)
    feats = training_path(run_dir)
    if feats.exists():
        found = find_version(run_dir / "models", cfg.fit.name, fit_fingerprint(cfg, feats)[2])
        if found is not None:
            return cfg.fit.name, found
    return cfg.fit.name, None


def fit(cfg: Config, run_dir: Path, update: str | None = None, warm: bool = True) -> dict[str, Any]:
    """Fit the task's model on ``03_segment`` and store it; return its model.json.

    ``update`` names the parent version; with ``warm`` (``lfd fit --update``) EM starts
    from it, without it the model is refitted from scratch on all the data and the parent
    is recorded with ``"warm_start": false`` (``lfd improve`` with ``improve.warm_start =
    false``).
    """
    feats, path = _training(run_dir)
    models = run_dir / "models"
    parent: Parent | None = None
    parent_ref: ModelRef | None = None
    if update:
        name, version = parse_ref(update)
        arrays, pmeta = load_model(models, name, version)
        parent = {"arrays": arrays, "meta": pmeta} if warm else None
        parent_ref = {"name": name, "version": pmeta["version"]}
        if not warm:
            parent_ref["warm_start"] = False
    data_sha, config, fingerprint = fit_fingerprint(cfg, path, parent_ref)
    found = find_version(models, cfg.fit.name, fingerprint)
    if found is not None:  # these data, config, code and parent were fitted: no refit
        done = load_model(models, cfg.fit.name, found)[1]
        return {**done, "created": False, "path": str(model_dir(models, cfg.fit.name, found))}
    with run_folder_lock(run_dir):
        return _fit_and_store(
            cfg, run_dir, feats, parent, parent_ref, data_sha, config, fingerprint
        )


def _fit_and_store(
    cfg: Config, run_dir: Path, feats: pd.DataFrame, parent: Parent | None,
    parent_ref: ModelRef | None, data_sha: str, config: dict[str, Any], fingerprint: str,
) -> dict[str, Any]:  # fmt: skip
    models = run_dir / "models"
    try:
        arrays, meta = get_task(cfg.task).fit(cfg, run_dir, feats, parent)
    except ValueError as exc:  # the estimators' own complaint (too few samples, ...)
        sizes = feats.groupby("episode_index").size()
        short = int(str(sizes.idxmin())) if len(sizes) else -1
        raise InputError(
            f"fit {cfg.fit.name}: {exc} - on {len(feats)} samples from {len(sizes)} "
            f"episode(s), the shortest episode {short} with {int(sizes.min()) if len(sizes) else 0}"
        ) from None
    meta |= {
        "task": cfg.task,
        "parent": parent_ref,
        "training": {
            "features_sha256": data_sha,
            "samples": int(len(feats)),
            "episodes": sorted(int(e) for e in feats["episode_index"].unique()),
        },
        "config": config,
        "lfdpipe_version": __version__,
        "git_commit": git_commit(),
    }
    version, folder, created = save_model(models, cfg.fit.name, arrays, meta, fingerprint)
    doc: dict[str, Any] = json.loads((folder / "model.json").read_text())
    return doc | {"created": created, "path": str(folder)}
