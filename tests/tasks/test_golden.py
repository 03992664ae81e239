"""Golden files: each sample config's task functions on two of its episodes, pinned.

For the tunnel, skim, corridor and reach configs, the first two sample demonstrations
are ingested, extracted (the task's features), segmented and fitted in a temporary run.
Every column of ``02_extract/features.parquet`` and ``03_segment/segments.parquet`` and
every array of the fitted model is compared with ``tests/golden/<config>.json``: dtype,
shape and the sha256 of its bytes - same inputs, byte-identical outputs - and, so that
a failure says how far a column moved, its count, NaNs, min, max and mean. A deliberate
change writes them again, ``pytest tests/tasks/test_golden.py --update-golden``, and
its commit says why the numbers moved.
"""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest

from lfdpipe.io.artefacts import load_model
from lfdpipe.stages.extract import extract
from lfdpipe.stages.fit import fit
from lfdpipe.stages.ingest import ingest
from lfdpipe.stages.segment import segment
from lfdpipe.tasks import load_config
from tests.conftest import CONFIGS, DATASETS, ROOT

GOLDEN = ROOT / "tests" / "golden"
#: config -> the sample folder whose first two logs are pinned
SAMPLES = {
    "tunnel": DATASETS / "tunnel" / "initial",
    "skim": DATASETS / "skim" / "initial",
    "corridor": DATASETS / "corridor" / "initial",
    "reach": DATASETS / "reach" / "initial",
}


def _stats(values: np.ndarray) -> dict[str, Any]:
    """Dtype, shape, sha256 of the bytes, and the numbers that say how far it moved."""
    a = np.asarray(values)
    if a.dtype.kind in "OUS":  # text: the values joined
        data = "\x00".join(map(str, a.ravel())).encode()
        return {"dtype": "text", "shape": list(a.shape), "sha256": hashlib.sha256(data).hexdigest(),
                "distinct": len(set(map(str, a.ravel())))}  # fmt: skip
    a = np.ascontiguousarray(a)
    out: dict[str, Any] = {
        "dtype": str(a.dtype),
        "shape": list(a.shape),
        "sha256": hashlib.sha256(a.tobytes()).hexdigest(),
    }
    f = a.astype(np.float64).ravel()
    finite = f[np.isfinite(f)]
    out["nan"] = int(np.isnan(f).sum())
    if len(finite):
        out |= {"min": float(finite.min()), "max": float(finite.max()),
                "mean": float(finite.mean())}  # fmt: skip
    return out


def _table(path: Path) -> dict[str, Any]:
    df = pd.read_parquet(path)
    return {c: _stats(df[c].to_numpy()) for c in df.columns}


def _pinned(name: str, tmp: Path) -> dict[str, Any]:
    """Run ingest, extract, segment and fit on the config's first two logs."""
    cfg = load_config(CONFIGS / f"{name}.toml")
    logs = tmp / "logs"
    logs.mkdir()
    for src in sorted(SAMPLES[name].glob("*.mcap"))[:2]:
        (logs / src.name).symlink_to(src)
    run = tmp / "run"
    ingest(cfg, run, logs)
    extract(cfg, run)
    segment(cfg, run)
    fit(cfg, run)
    arrays, meta = load_model(run / "models", cfg.fit.name)
    out = {
        "episodes": sorted(p.name for p in logs.iterdir()),
        "features": _table(run / "02_extract" / "features.parquet"),
        "segment_features": _table(run / "03_segment" / "features.parquet"),
        "model": {k: _stats(v) for k, v in sorted(arrays.items())},
        "model_kind": meta.get("kind"),
    }
    seg = run / "03_segment" / "segments.parquet"
    if seg.exists():
        out["segments"] = _table(seg)
    return out


def _moved(want: dict[str, Any], got: dict[str, Any], where: str) -> list[str]:
    """Say, per entry, what differs: missing, extra, or its bytes with how far it moved."""
    lines = [f"{where}: {k} missing" for k in want if k not in got]
    lines += [f"{where}: {k} new" for k in got if k not in want]
    for k in want.keys() & got.keys():
        a, b = want[k], got[k]
        if a == b:
            continue
        if isinstance(a, dict) and "sha256" in a:
            if a.get("shape") != b.get("shape") or a.get("dtype") != b.get("dtype"):
                lines.append(f"{where}: {k} {a['dtype']}{a['shape']} -> {b['dtype']}{b['shape']}")
                continue
            shift = ", ".join(
                f"{s} {a[s]:.6g} -> {b[s]:.6g}"
                for s in ("min", "max", "mean")
                if s in a and s in b and not math.isclose(a[s], b[s], rel_tol=0, abs_tol=0)
            )
            lines.append(f"{where}: {k} bytes differ ({shift or 'the same statistics'})")
        elif isinstance(a, dict):
            lines += _moved(a, b, f"{where}.{k}")
        else:
            lines.append(f"{where}: {k} {a!r} -> {b!r}")
    return sorted(lines)


@pytest.mark.parametrize("name", sorted(SAMPLES))
def test_the_task_functions_give_the_pinned_features_segments_and_model(
    name: str, tmp_path: Path, request: pytest.FixtureRequest
) -> None:
    got = json.loads(json.dumps(_pinned(name, tmp_path)))  # as stored: JSON numbers
    path = GOLDEN / f"{name}.json"
    if request.config.getoption("--update-golden"):
        path.write_text(json.dumps(got, indent=1, sort_keys=True) + "\n")
        pytest.skip(f"wrote {path}")
    want = json.loads(path.read_text())
    moved = _moved(want, got, name)
    assert not moved, "\n".join(moved[:20])
    assert want == got
