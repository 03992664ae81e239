"""Stage manifests (``_manifest.json``) and the atomic replacement of a stage's folder.

A stage writes its whole output folder under a temporary name and swaps it in at the
end, so an interrupted run leaves the previous results intact. The manifest records
the stage, the resolved config, sha256/size of every input and sha256/size/mtime (and
rows, for Parquet) of every output file, the lfdpipe version, the git commit when
available and the wall time. A stage is up to date when its input hashes, config and
code match its manifest *and* its outputs are the ones it wrote: a size that differs,
or a modification time that differs and a sha256 that then differs too, makes it stale
(:func:`output_problems`; :func:`set_full_verify` hashes every output regardless, for
``--verify``).
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import shutil
import subprocess
import time
from collections.abc import Sequence
from pathlib import Path

from lfdpipe import __version__
from lfdpipe.documents import FileRecord, InputRecord, Json, JsonObject, OutputRecord

__all__ = [
    "sha256_file",
    "file_record",
    "git_commit",
    "code_fingerprint",
    "is_up_to_date",
    "swap_in",
    "finish_stage",
    "output_problems",
    "set_full_verify",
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


def file_record(path: Path, root: Path | None = None) -> FileRecord:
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


_FULL_VERIFY = [False]


def set_full_verify(on: bool) -> None:
    """Hash every output in the up-to-date checks of this process (``--verify``)."""
    _FULL_VERIFY[0] = on


def output_problems(folder: Path, outputs: list[OutputRecord]) -> list[str]:
    """Return what differs between a stage's output files and its manifest's records.

    Size first; a modification time that differs from the recorded one (or none
    recorded, or ``--verify``) costs a sha256, and only a different hash counts - a
    file touched but not changed is still the output.
    """
    out = []
    for o in outputs:
        path = folder / o["path"]
        try:
            st = path.stat()
        except OSError:
            out.append(f"output missing: {folder.name}/{o['path']}")
            continue
        if st.st_size != o.get("size"):
            out.append(
                f"output changed: {folder.name}/{o['path']} ({o.get('size')} -> {st.st_size} bytes)"
            )
        elif (_FULL_VERIFY[0] or st.st_mtime_ns != o.get("mtime_ns")) and sha256_file(
            path
        ) != o.get("sha256"):
            out.append(f"output changed: {folder.name}/{o['path']} (sha256 differs)")
    return out


def is_up_to_date(folder: Path, inputs: Sequence[InputRecord], config: JsonObject) -> bool:
    """Whether ``folder`` holds a manifest for exactly these inputs, config and code.

    And whether its outputs are still the files it wrote (:func:`output_problems`).
    """
    try:
        old = json.loads((folder / MANIFEST).read_text())
    except (OSError, ValueError):
        return False
    if old.get("inputs") != inputs or old.get("config") != config:
        return False
    if old.get("lfdpipe_version") != __version__ or old.get("code") != code_fingerprint():
        return False
    return not output_problems(folder, old.get("outputs", []))


def finish_stage(
    tmp: Path,
    final: Path,
    stage: str,
    config: JsonObject,
    inputs: Sequence[InputRecord],
    started: float,
    **fields: object,
) -> None:
    """Write ``_manifest.json`` for the finished folder ``tmp`` and swap it in as ``final``.

    Every file below ``tmp`` (links aside) is recorded with its sha256, size and
    modification time, Parquet files with their rows too; extra ``fields`` (metrics,
    episodes, ...) go into the manifest as given.
    """
    import pyarrow.parquet as pq

    outputs: list[OutputRecord] = []
    for f in sorted(p for p in tmp.rglob("*") if p.is_file() and not p.is_symlink()):
        if f == tmp / MANIFEST:
            continue
        fr = file_record(f, tmp)
        rec = OutputRecord(
            path=fr["path"], size=fr["size"], sha256=fr["sha256"], mtime_ns=f.stat().st_mtime_ns
        )
        if f.suffix == ".parquet":
            rec["rows"] = int(pq.ParquetFile(f).metadata.num_rows)
        outputs.append(rec)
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


def _json_default(obj: object) -> Json:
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
