"""Versioned, verifiable model artefacts: ``models/<name>/vNNNN/model.npz + model.json``.

- ``model.npz`` holds arrays only and is read with ``allow_pickle=False``;
- ``model.json`` holds everything else, including the sha256 of ``model.npz``, the
  ``digest`` - a sha256 over the whole document (canonical JSON, without the digest
  itself), so the metadata that drives behaviour (a route, counts, commands) is covered
  as the arrays are - and ``schema_version`` (a newer one than this code knows is
  refused). :func:`verify_model` checks both on every load, and :func:`find_version`
  passes over a version that fails it;
- no array or metadata number may be non-finite: such a model is refused before it is
  written, naming the array or key;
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
from typing import Any, NotRequired, TypedDict

import numpy as np
import numpy.typing as npt

from lfdpipe._procs import remove_stale
from lfdpipe.errors import ArtefactError

__all__ = [
    "ARTEFACT_SCHEMA_VERSION",
    "ModelMeta",
    "ModelRef",
    "Training",
    "Parent",
    "check_family",
    "save_model",
    "find_version",
    "load_model",
    "list_models",
    "parse_ref",
    "model_dir",
    "model_json",
    "verify_model",
    "damaged_versions",
]

ARTEFACT_SCHEMA_VERSION = 2


class ModelRef(TypedDict):
    """A stored model by name and version (a model's ``parent``)."""

    name: str
    version: int
    #: an update refitted on all the data instead of warm-starting from the parent
    warm_start: NotRequired[bool]


class Training(TypedDict):
    """What a model was fitted on (``model.json`` ``training``)."""

    features_sha256: str
    samples: int
    episodes: list[int]


class ModelMeta(TypedDict, total=False):
    """A model's ``model.json``: the keys every model has.

    The family's fit describes its model (``kind``, ``family`` and its own keys: a
    family reads the document as its TypedDict, a subclass of this one); the fit stage
    adds what it was fitted on and by (``task`` ... ``git_commit``), the store its name,
    version and digests.
    """

    kind: str
    family: str
    name: str
    version: int
    schema_version: int
    fingerprint: str
    model_npz_sha256: str
    arrays: dict[str, list[int]]
    task: str
    parent: ModelRef | None
    training: Training
    config: dict[str, object]
    lfdpipe_version: str
    git_commit: str | None
    digest: str


def check_family(meta: ModelMeta, family: str, key: str, what: str) -> None:
    """Raise ArtefactError unless ``meta`` is a model of ``family`` holding ``key``.

    ``what`` names the family's model for the message (``a reactive policy's GMM``).
    """
    if meta.get("family") != family or key not in meta:
        raise ArtefactError(
            f"model {meta.get('name', '?')} v{meta.get('version', 0):04d} is a "
            f"{meta.get('family', 'unknown')} model ({meta.get('kind', '?')}), not {what}"
        )


class Parent(TypedDict):
    """The stored model an update warm-starts from: its arrays and its metadata."""

    arrays: dict[str, npt.NDArray[Any]]
    meta: ModelMeta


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


def _digest(doc: Mapping[str, Any]) -> str:
    body = {k: v for k, v in doc.items() if k != "digest"}
    text = json.dumps(body, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()


def verify_model(folder: Path) -> str:
    """Return why a stored version fails verification, or "" when it is intact.

    Checks that ``model.json`` parses, its ``digest`` matches the document, and the
    sha256 of ``model.npz`` matches the one it records.
    """
    try:
        meta = json.loads((folder / "model.json").read_text())
    except (OSError, ValueError) as exc:
        return f"{folder / 'model.json'}: unreadable ({exc})"
    if "digest" not in meta:
        return f"{folder / 'model.json'}: no digest (written before artefact schema 2): refit"
    try:
        digest = _digest(meta)
    except ValueError:
        return f"{folder / 'model.json'}: holds a non-finite number"
    if meta.get("digest") != digest:
        return f"{folder / 'model.json'}: its digest does not match its content: modified"
    try:
        sha = sha256_bytes((folder / "model.npz").read_bytes())
    except OSError as exc:
        return f"{folder / 'model.npz'}: unreadable ({exc.strerror})"
    if sha != meta.get("model_npz_sha256"):
        return (
            f"{folder / 'model.npz'}: sha256 {sha[:12]}... does not match model.json "
            f"({str(meta.get('model_npz_sha256'))[:12]}...): modified"
        )
    return ""


def sha256_bytes(data: bytes) -> str:
    """Hex sha256 of a byte string."""
    return hashlib.sha256(data).hexdigest()


def _fitted_with(models: Path, name: str, fingerprint: str) -> list[tuple[int, str]]:
    """Return (version, why it fails verification or "") fitted with ``fingerprint``.

    Oldest first; see :func:`verify_model`.
    """
    out = []
    for v in _versions(models / name):
        folder = model_dir(models, name, v)
        try:
            old = json.loads((folder / "model.json").read_text())
        except (OSError, ValueError):
            continue
        if old.get("fingerprint") == fingerprint:
            out.append((v, verify_model(folder)))
    return out


def find_version(models: Path, name: str, fingerprint: str) -> int | None:
    """Return the stored version of ``name`` fitted with ``fingerprint``, or None.

    A version that fails :func:`verify_model` does not count: it is never used again,
    and a fit makes a new version instead.
    """
    return next((v for v, why in _fitted_with(models, name, fingerprint) if not why), None)


def damaged_versions(models: Path, name: str, fingerprint: str) -> list[str]:
    """Return why each version of ``name`` fitted with ``fingerprint`` fails verification."""
    return [why for _, why in _fitted_with(models, name, fingerprint) if why]


def _check_finite(name: str, arrays: Mapping[str, np.ndarray], meta: Any, key: str = "") -> None:
    for k, a in arrays.items():
        if a.dtype.kind in "fc" and not np.isfinite(a).all():
            i = np.unravel_index(int(np.flatnonzero(~np.isfinite(a.ravel()))[0]), a.shape)
            raise ArtefactError(
                f"model {name}: array {k!r} holds a non-finite number at index "
                f"{tuple(int(x) for x in i)}; no model is stored (check the training data)"
            )
    stack: list[tuple[str, Any]] = [(key, meta)]
    while stack:
        where, obj = stack.pop()
        if isinstance(obj, dict):
            stack += [(f"{where}.{k}" if where else str(k), v) for k, v in obj.items()]
        elif isinstance(obj, list | tuple):
            stack += [(f"{where}[{i}]", v) for i, v in enumerate(obj)]
        elif isinstance(obj, float) and not np.isfinite(obj):
            raise ArtefactError(
                f"model {name}: metadata {where!r} is {obj}; no model is stored "
                "(check the training data)"
            )


def save_model(
    models: Path,
    name: str,
    arrays: Mapping[str, npt.ArrayLike],
    meta: ModelMeta,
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
    _check_finite(name, clean, meta)
    np.savez(buf, **clean)  # type: ignore[arg-type]
    data = buf.getvalue()
    remove_stale(root, r"\.v\d{4}\.tmp(\d+)")  # left by a killed fit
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
        doc["digest"] = _digest(doc)
        (tmp / "model.json").write_text(json.dumps(doc, indent=2, sort_keys=False) + "\n")
        os.rename(tmp, final)  # fails if the version appeared meanwhile: never overwrite
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return version, final, True


def load_model(
    models: Path, name: str, version: int | None = None
) -> tuple[dict[str, npt.NDArray[Any]], ModelMeta]:
    """Load and verify a model (the newest version when ``version`` is None).

    Raises
    ------
    ArtefactError
        Missing model or version, unreadable json, future schema version, or a
        ``model.npz`` whose sha256 differs from the one recorded, or a ``model.json``
        whose digest does not match its content.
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
        meta: ModelMeta = json.loads((folder / "model.json").read_text())
    except (OSError, ValueError) as exc:
        raise ArtefactError(f"{folder / 'model.json'}: unreadable ({exc})") from None
    sv = meta.get("schema_version")
    if not isinstance(sv, int) or sv > ARTEFACT_SCHEMA_VERSION:
        raise ArtefactError(
            f"{folder / 'model.json'}: schema version {sv}, this lfdpipe reads up to "
            f"{ARTEFACT_SCHEMA_VERSION} (upgrade lfdpipe)"
        )
    problem = verify_model(folder)
    if problem:
        raise ArtefactError(f"{problem}; refused")
    data = (folder / "model.npz").read_bytes()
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
