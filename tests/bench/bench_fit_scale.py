"""Benchmark: fit time and peak memory against the number of samples, per model.

The sample runs' training sets, tiled with a little noise to 10^3 ... 10^6 samples:

- ``gmm``: the tunnel's joint GMM over [front, left, right, flag, lsp, asp] (the speeds'
  GMR), K by BIC over the config's ``fit.gmr_k_range`` (scikit-learn's EM), as ``lfd fit``
  does;
- ``classifier``: the tunnel's action classifier, one GMM per action (K by BIC);
- ``tpgmm``: the skim T2 TP-GMM (two frames, [phase, x, y, z] in each; ours).

Each (model, N) is fitted in a fresh process; its wall time and peak RSS (``ru_maxrss``)
are reported, with the process's RSS before the fit (imports and data) as the floor.
The scikit-learn GMM on the same N is the peer of the TP-GMM (time ratio).
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
SIZES = (1_000, 10_000, 100_000, 1_000_000)


def _tile(X: np.ndarray, n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    reps = -(-n // len(X))
    out = np.tile(X, (reps,) + (1,) * (X.ndim - 1))[:n].copy()
    scale = X.reshape(len(X), -1).std(axis=0).reshape(X.shape[1:]) + 1e-9
    out += 0.01 * scale * rng.normal(size=out.shape)
    return out


def _prepare(folder: Path) -> None:
    """Save the tunnel and skim training sets as .npy files (from the sample data)."""
    from lfdpipe.schemas import read_table
    from lfdpipe.stages.extract import extract
    from lfdpipe.stages.ingest import ingest
    from lfdpipe.stages.segment import segment
    from lfdpipe.tasks import load_config
    from lfdpipe.tasks.frameskill.frames import subtask_data

    for task in ("tunnel", "skim"):
        cfg = load_config(ROOT / "configs" / f"{task}.toml")
        run = folder / task
        ingest(cfg, run)
        extract(cfg, run)
        segment(cfg, run)
        feats = read_table(run / "03_segment" / "features.parquet").to_pandas()
        if task == "tunnel":
            cols = ["front", "left", "right", "flag", "lsp", "asp"]
            np.save(folder / "tunnel_X.npy", feats[cols].to_numpy(float))
            np.save(folder / "tunnel_labels.npy", feats["segment"].astype(str).to_numpy())
        else:
            f = cfg.fit
            prefixes = [p.strip() for p in f.frames_subtask["T2"].split(",")]
            X, _ = subtask_data(feats, "T2", prefixes, "phase", f.tilt)
            np.save(folder / "skim_T2.npy", X)


def _fit_one(model: str, n: int, folder: Path) -> dict[str, float]:
    from lfdpipe.models.gmm import fit_gmm
    from lfdpipe.models.tpgmm import TPGMM
    from lfdpipe.tasks import load_config
    from lfdpipe.tasks.reactive.policy import fit_classifier

    floor = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    cfg = load_config(ROOT / "configs" / ("skim.toml" if model == "tpgmm" else "tunnel.toml"))
    warnings.simplefilter("ignore")
    if model == "tpgmm":
        X = _tile(np.load(folder / "skim_T2.npy"), n)
        floor = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        t = time.perf_counter()
        f = cfg.fit
        TPGMM(f.k_subtask["T2"], f.reg_covar, f.max_iter, f.tol, f.tp_init, f.seed).fit(X)
    elif model == "gmm":
        X = _tile(np.load(folder / "tunnel_X.npy"), n)
        floor = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        t = time.perf_counter()
        f = cfg.fit
        fit_gmm(X, tuple(f.gmr_k_range), f.seed, f.gmr_reg_covar, f.max_iter, f.tol)
    else:
        base = np.load(folder / "tunnel_X.npy")
        labels = np.load(folder / "tunnel_labels.npy", allow_pickle=True)
        reps = -(-n // len(base))
        X = _tile(base, n)[:, :4]
        names = list(dict.fromkeys(labels))
        y = np.array([names.index(a) for a in np.tile(labels, reps)[:n]])
        floor = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        t = time.perf_counter()
        f = cfg.fit
        fit_classifier(X, y, len(names), f.k_max, f.reg_covar, f.seed, f.max_iter, f.tol)
    wall = time.perf_counter() - t
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return {"fit_s": round(wall, 2), "peak_rss_mb": round(peak / 1024, 1),
            "floor_rss_mb": round(floor / 1024, 1)}  # fmt: skip


def _rule_cost(n: int, folder: Path) -> dict[str, float]:
    """The joint GMM at ``n`` samples: K by BIC on every sample against the subsample rule."""
    from lfdpipe.models import gmm
    from lfdpipe.tasks import load_config

    f = load_config(ROOT / "configs" / "tunnel.toml").fit
    X = _tile(np.load(folder / "tunnel_X.npy"), n)
    warnings.simplefilter("ignore")
    out: dict[str, float] = {"samples": n, "select_samples": gmm.SELECT_SAMPLES}
    for name, limit in (("rule", gmm.SELECT_SAMPLES), ("every_sample", n)):
        gmm.SELECT_SAMPLES = limit
        t = time.perf_counter()
        fit = gmm.fit_gmm(X, tuple(f.gmr_k_range), f.seed, f.gmr_reg_covar, f.max_iter, f.tol)
        out[f"{name}_s"] = round(time.perf_counter() - t, 1)
        out[f"{name}_k"] = len(fit.weights)
        out[f"{name}_loglik_per_sample"] = round(fit.log_likelihood, 5)
    return out


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument(
        "--rule-cost",
        type=int,
        metavar="N",
        help="the joint GMM at N samples: the subsample rule against BIC on all",
    )
    ap.add_argument("--one", nargs=3, metavar=("MODEL", "N", "FOLDER"))
    ap.add_argument("--sizes", type=int, nargs="+", default=list(SIZES))
    ap.add_argument("--models", nargs="+", default=["gmm", "classifier", "tpgmm"])
    args = ap.parse_args()
    if args.one:
        model, n, folder = args.one
        print(json.dumps(_fit_one(model, int(n), Path(folder))))
        return 0
    if args.rule_cost:
        with tempfile.TemporaryDirectory() as tmp:
            _prepare(Path(tmp))
            print(json.dumps(_rule_cost(args.rule_cost, Path(tmp))))
        return 0
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        _prepare(folder)
        for model in args.models:
            for n in args.sizes:
                cmd = [sys.executable, __file__, "--one", model, str(n), str(folder)]
                res = subprocess.run(cmd, capture_output=True, text=True, check=False)
                if res.returncode != 0:
                    raise SystemExit(f"{model} at {n}: {res.stderr[-2000:]}")
                row = {"model": model, "samples": n} | json.loads(res.stdout.splitlines()[-1])
                row["us_per_sample"] = round(row["fit_s"] / n * 1e6, 2)
                print(json.dumps(row), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
