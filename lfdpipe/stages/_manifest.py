"""Stage manifests (``_manifest.json``) and the atomic replacement of a stage's folder.

A stage writes its whole output folder under a temporary name and swaps it in at the
end, so an interrupted run leaves the previous results intact. The manifest records
the stage, the resolved config, sha256/size of every input and sha256/size/rows of
every output, the lfdpipe version, the git commit when available and the wall time; a
stage whose input hashes and config match its manifest is up to date.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import shutil
import subprocess
import time
from pathlib import Path
from typing import Any

from lfdpipe import __version__

__all__ = [
    "sha256_file",
    "file_record",
    "git_commit",
    "code_fingerprint",
    "is_up_to_date",
    "swap_in",
    "finish_stage",
    "MANIFEST",
]

MANIFEST = "_manifest.json"


def sha256_file(path: Path) -> str:
    """Return the hex sha256 of a file, read in 1 MiB blocks."""
    h = hashlib.sha256()
    with path.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def file_record(path: Path, root: Path | None = None) -> dict[str, Any]:
    """Path (relative to ``root`` when given), size and sha256 of a file."""
    name = str(path.relative_to(root)) if root else str(path)
    return {"path": name, "size": path.stat().st_size, "sha256": sha256_file(path)}


def git_commit() -> str:
    """Commit of the lfdpipe source tree, or "" outside a git checkout."""
    here = Path(__file__).resolve().parent
    try:
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True, timeout=5
        )
    except (OSError, subprocess.SubprocessError):
        return ""
    return out.stdout.strip() if out.returncode == 0 else ""


@functools.cache
def code_fingerprint() -> str:
    """Sha256 over lfdpipe's own source files: a code change makes every stage stale."""
    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    for f in sorted(root.rglob("*.py")):
        h.update(str(f.relative_to(root)).encode())
        h.update(f.read_bytes())
    return h.hexdigest()


def is_up_to_date(folder: Path, inputs: list[dict[str, Any]], config: dict[str, Any]) -> bool:
    """Whether ``folder`` holds a manifest for exactly these inputs, config and code."""
    try:
        old = json.loads((folder / MANIFEST).read_text())
    except (OSError, ValueError):
        return False
    if old.get("inputs") != inputs or old.get("config") != config:
        return False
    if old.get("lfdpipe_version") != __version__ or old.get("code") != code_fingerprint():
        return False
    return all((folder / o["path"]).is_file() for o in old.get("outputs", []))


def finish_stage(
    tmp: Path,
    final: Path,
    stage: str,
    config: dict[str, Any],
    inputs: list[dict[str, Any]],
    started: float,
    **fields: Any,
) -> dict[str, Any]:
    """Write ``_manifest.json`` for the finished folder ``tmp`` and swap it in as ``final``.

    Every Parquet file below ``tmp`` is recorded with its sha256, size and rows; extra
    ``fields`` (metrics, episodes, ...) go into the manifest as given.
    """
    import pyarrow.parquet as pq

    outputs = [
        file_record(f, tmp) | {"rows": int(pq.ParquetFile(f).metadata.num_rows)}
        for f in sorted(tmp.rglob("*.parquet"))
    ]
    manifest = {
        "stage": stage,
        "config": config,
        "inputs": inputs,
        "outputs": outputs,
        **fields,
        "lfdpipe_version": __version__,
        "code": code_fingerprint(),
        "git_commit": git_commit(),
        "wall_s": round(time.perf_counter() - started, 3),
    }
    (tmp / MANIFEST).write_text(json.dumps(manifest, indent=2, default=_json_default) + "\n")
    swap_in(tmp, final)
    return manifest


def _json_default(obj: Any) -> Any:
    import math

    import numpy as np

    if isinstance(obj, np.integer | np.floating):
        v = obj.item()
        return None if isinstance(v, float) and not math.isfinite(v) else v
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def swap_in(tmp: Path, final: Path) -> None:
    """Replace ``final`` by the finished folder ``tmp`` (rename, then drop the old one)."""
    old = final.with_name(f".{final.name}.old-{os.getpid()}")
    if final.exists():
        os.replace(final, old)
    os.replace(tmp, final)
    shutil.rmtree(old, ignore_errors=True)
