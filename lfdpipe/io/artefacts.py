"""Versioned, verifiable model artefacts: ``models/<name>/vNNNN/model.npz + model.json``.

- ``model.npz`` holds arrays only and is read with ``allow_pickle=False``;
- ``model.json`` holds everything else, including the sha256 of ``model.npz`` (checked
  on load: a tampered artefact is refused) and ``schema_version`` (a newer one than this
  code knows is refused);
- versions are immutable: a version folder is written under a temporary name and
  renamed, never rewritten; fitting again with the same ``fingerprint`` (training data,
  config, code) returns the existing version instead of a duplicate.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import re
import shutil
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from lfdpipe.errors import ArtefactError

__all__ = [
    "ARTEFACT_SCHEMA_VERSION",
    "save_model",
    "find_version",
    "load_model",
    "list_models",
    "parse_ref",
    "model_dir",
]

ARTEFACT_SCHEMA_VERSION = 1
_VERSION_RE = re.compile(r"^v(\d{4})$")


def _versions(root: Path) -> list[int]:
    if not root.is_dir():
        return []
    return sorted(int(m.group(1)) for p in root.iterdir() if (m := _VERSION_RE.match(p.name)))


def model_dir(models: Path, name: str, version: int) -> Path:
    """Folder of one model version."""
    return models / name / f"v{version:04d}"


def model_json(models: Path, name: str, version: int | None = None) -> Path | None:
    """Return the ``model.json`` of a version (the newest when ``version`` is None) or None."""
    found = sorted((models / name).glob("v*/model.json"))
    if version is not None:
        found = [f for f in found if f.parent.name == f"v{version:04d}"]
    return found[-1] if found else None


def parse_ref(ref: str) -> tuple[str, int | None]:
    """Split ``NAME[@VERSION]`` (``tunnel-gmm@3`` or ``tunnel-gmm@v0003``)."""
    name, _, ver = ref.partition("@")
    if not name:
        raise ArtefactError(f"model reference {ref!r}: expected NAME or NAME@VERSION")
    if not ver:
        return name, None
    digits = ver.lstrip("v")
    if not digits.isdigit():
        raise ArtefactError(f"model reference {ref!r}: version must be a number like 3 or v0003")
    return name, int(digits)


def find_version(models: Path, name: str, fingerprint: str) -> int | None:
    """Return the stored version of ``name`` fitted with ``fingerprint``, or None."""
    for v in _versions(models / name):
        try:
            old = json.loads((model_dir(models, name, v) / "model.json").read_text())
        except (OSError, ValueError):
            continue
        if old.get("fingerprint") == fingerprint:
            return v
    return None


def save_model(
    models: Path,
    name: str,
    arrays: Mapping[str, npt.ArrayLike],
    meta: dict[str, Any],
    fingerprint: str,
) -> tuple[int, Path, bool]:
    """Store a model; return (version, folder, created).

    An existing version with the same ``fingerprint`` is returned as is (``created``
    False).
    """
    root = models / name
    found = find_version(models, name, fingerprint)
    if found is not None:
        return found, model_dir(models, name, found), False
    buf = io.BytesIO()
    clean = {k: np.asarray(a) for k, a in arrays.items()}
    for k, a in clean.items():
        if a.dtype == object:
            raise ArtefactError(f"model {name}: array {k!r} has dtype object; arrays only")
    np.savez(buf, **clean)  # type: ignore[arg-type]
    data = buf.getvalue()
    version = (_versions(root) or [0])[-1] + 1
    final = model_dir(models, name, version)
    tmp = root / f".v{version:04d}.tmp{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    try:
        (tmp / "model.npz").write_bytes(data)
        doc = {
            "name": name,
            "version": version,
            "schema_version": ARTEFACT_SCHEMA_VERSION,
            "fingerprint": fingerprint,
            "model_npz_sha256": hashlib.sha256(data).hexdigest(),
            "arrays": {k: list(a.shape) for k, a in clean.items()},
            **meta,
        }
        (tmp / "model.json").write_text(json.dumps(doc, indent=2, sort_keys=False) + "\n")
        os.rename(tmp, final)  # fails if the version appeared meanwhile: never overwrite
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return version, final, True


def load_model(
    models: Path, name: str, version: int | None = None
) -> tuple[dict[str, npt.NDArray[Any]], dict[str, Any]]:
    """Load and verify a model (the newest version when ``version`` is None).

    Raises
    ------
    ArtefactError
        Missing model or version, unreadable json, future schema version, or a
        ``model.npz`` whose sha256 differs from the one recorded.
    """
    versions = _versions(models / name)
    if not versions:
        raise ArtefactError(f"{models / name}: no such model (see lfd models list)")
    v = versions[-1] if version is None else version
    folder = model_dir(models, name, v)
    if not folder.is_dir():
        have = ", ".join(f"v{x:04d}" for x in versions)
        raise ArtefactError(f"{folder}: no such version (have {have})")
    try:
        meta = json.loads((folder / "model.json").read_text())
    except (OSError, ValueError) as exc:
        raise ArtefactError(f"{folder / 'model.json'}: unreadable ({exc})") from None
    sv = meta.get("schema_version")
    if not isinstance(sv, int) or sv > ARTEFACT_SCHEMA_VERSION:
        raise ArtefactError(
            f"{folder / 'model.json'}: schema version {sv}, this lfdpipe reads up to "
            f"{ARTEFACT_SCHEMA_VERSION} (upgrade lfdpipe)"
        )
    try:
        data = (folder / "model.npz").read_bytes()
    except OSError as exc:
        raise ArtefactError(f"{folder / 'model.npz'}: unreadable ({exc.strerror})") from None
    sha = hashlib.sha256(data).hexdigest()
    if sha != meta.get("model_npz_sha256"):
        raise ArtefactError(
            f"{folder / 'model.npz'}: sha256 {sha[:12]}... does not match model.json "
            f"({str(meta.get('model_npz_sha256'))[:12]}...): the artefact was modified; refused"
        )
    with np.load(io.BytesIO(data), allow_pickle=False) as npz:
        arrays = {k: npz[k] for k in npz.files}
    return arrays, meta


def list_models(models: Path) -> list[dict[str, Any]]:
    """Every stored version: name, version, kind, created-from summary."""
    out: list[dict[str, Any]] = []
    if not models.is_dir():
        return out
    for root in sorted(p for p in models.iterdir() if p.is_dir()):
        for v in _versions(root):
            try:
                meta = json.loads((model_dir(models, root.name, v) / "model.json").read_text())
            except (OSError, ValueError):
                meta = {}
            out.append(
                {
                    "name": root.name,
                    "version": v,
                    "kind": meta.get("kind", "?"),
                    "parent": meta.get("parent"),
                    "samples": meta.get("training", {}).get("samples"),
                    "metrics": meta.get("metrics", {}),
                }
            )
    return out
