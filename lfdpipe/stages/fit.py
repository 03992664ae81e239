"""``lfd fit``: GMM/GMR (tunnel) and TP-GMM per sub-task (skim) into versioned artefacts.

Tunnel (paper §II.C): a GMM over [flag, fd, ld, rd, lsp, asp] (K by BIC unless given),
GMR from [flag, fd, ld, rd] to [lsp, asp], and the paper's classifier step: one GMM per
action over the state (the actions as ``lfd segment`` cut them from the commands - not
the annotation), weighted by the action's share, so P(action | state) is the summed
responsibility of that action's components; the most probable action is the decision.
The same is fitted without the flag (arrays ``no_flag.*``: the paper's ablation). For
the closed loop the model also stores what the demonstrations show about the actions:
the median command of each, the angle each turn sweeps, the shortest segment of each,
which action follows which, the route and the flag it ends in - from the episodes that
run the whole route (a correction of ``lfd improve`` covers a stretch of it).

Skim (thesis §4.2, Table 4.2): one TP-GMM per sub-task over [input, x, y, z] seen from
the sub-task's relevant frames (T1: TP1; T2: TP1, TP2; T3: TP2, TP3), input the DTW
phase (or time). Each training demonstration is reproduced for its own frames and
compared with the demonstration (mean distance, metres); frame relevance over the input
is stored with the model.

``update`` warm-starts EM from a stored model with the current training data (old and
new episodes) - the joint GMM, each action's classifier GMM, each sub-task's TP-GMM -
and records the parent version; ``lfd improve`` can instead refit on all the data and
record the parent (``improve.warm_start = false``, skim's default).
"""

from __future__ import annotations

import hashlib
import json
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from lfdpipe import __version__
from lfdpipe._configload import to_plain
from lfdpipe.config import Config
from lfdpipe.errors import InputError
from lfdpipe.io.artefacts import load_model, parse_ref, save_model
from lfdpipe.models.gmm import GMMFit, fit_gmm, update_gmm
from lfdpipe.models.gmr import GMR
from lfdpipe.models.tpgmm import TPGMM, frame_relevance
from lfdpipe.schemas import read_table
from lfdpipe.signal.geometry import matrix_from_quaternion, yaw_tilt
from lfdpipe.stages._manifest import code_fingerprint, git_commit, sha256_file

__all__ = [
    "fit",
    "TUNNEL_FEATURES",
    "frame_poses",
    "frame_transforms",
    "subtask_data",
    "subtask_model",
]

TUNNEL_FEATURES = ["flag", "fd", "ld", "rd", "lsp", "asp"]
UNITS = {"flag": "1", "fd": "m", "ld": "m", "rd": "m", "lsp": "m/s", "asp": "rad/s"}


def _training(run_dir: Path) -> tuple[pd.DataFrame, Path]:
    path = run_dir / "03_segment" / "features.parquet"
    if not path.exists():
        raise InputError(f"{path}: no segmented features (run lfd segment first)")
    feats = read_table(path).to_pandas()
    segs = path.with_name("segments.parquet")
    if segs.exists():
        feats.attrs["segments"] = read_table(segs).to_pandas()
    return feats, path


def _fit_gmm_gmr(
    cfg: Config,
    X: np.ndarray,
    labels: np.ndarray,
    actions: list[str],
    n_in: int,
    parent: dict[str, np.ndarray] | None,
) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """GMM over [inputs, lsp, asp], GMR to the speeds, and the component -> action map."""
    f = cfg.fit
    if parent is None:
        k: int | tuple[int, int] = f.k if f.k > 0 else (f.k_range[0], f.k_range[1])
        gm = fit_gmm(X, k, f.seed, f.reg_covar, f.max_iter, f.tol)
    else:
        prev = GMMFit(parent["weights"], parent["means"], parent["covariances"], 0.0, 0.0, 0, True)
        gm = update_gmm(prev, X, f.seed, f.reg_covar, f.max_iter, f.tol)
    i_in, i_out = np.arange(n_in), np.array([n_in, n_in + 1])
    model = GMR.from_gmm(gm.weights, gm.means, gm.covariances, i_in, i_out)
    resp = model.responsibilities(X[:, :n_in])
    score = np.stack([resp[labels == a].sum(axis=0) for a in actions])  # (A, K)
    comp_action = np.argmax(score, axis=0)
    p_action = np.stack([resp[:, comp_action == i].sum(axis=1) for i in range(len(actions))], 1)
    pred = np.array(actions, dtype=object)[np.argmax(p_action, axis=1)]
    speeds = model.predict_mean(X[:, :n_in])
    metrics = {
        "log_likelihood": round(gm.log_likelihood, 6),
        "bic": round(gm.bic, 3),
        "bic_curve": {str(k_): round(v, 3) for k_, v in gm.bic_curve.items()},
        "n_components": len(gm.weights),
        "n_iter": gm.n_iter,
        "converged": gm.converged,
        "action_accuracy_train": round(float(np.mean(pred == labels)), 4),
        "speed_rmse": {
            "lsp_mps": round(float(np.sqrt(np.mean((speeds[:, 0] - X[:, n_in]) ** 2))), 4),
            "asp_rad_s": round(float(np.sqrt(np.mean((speeds[:, 1] - X[:, n_in + 1]) ** 2))), 4),
        },
    }
    arrays = {
        "weights": gm.weights,
        "means": gm.means,
        "covariances": gm.covariances,
        "component_action": comp_action.astype(np.int64),
    }
    return arrays, metrics


def _fit_classifier(
    cfg: Config,
    X: np.ndarray,
    labels: np.ndarray,
    actions: list[str],
    warm: dict[str, np.ndarray] | None = None,
) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Fit the action classifier: one GMM per action over the state, weighted by its share.

    Stored as one mixture whose components carry their action, so P(action | state) is
    the sum of the responsibilities of that action's components - the joint GMM's
    components are not used for this because, fitted for the speeds, a component spans
    several actions wherever their states overlap (the end of a turn, the approach to a
    stop) and the majority action swallows the rest (measured: 0.86-0.96 training
    accuracy, and a closed loop that turned at the muck pile).

    Its covariances get their own floor, ``classifier_reg_covar`` (2e-3 m^2, 4.5 cm):
    fitted with the joint GMM's 1e-4, the forward component knew the training tunnel's
    width to 9.5 mm (std of ld + rd), so a tunnel 0.1 m narrower read as another action.

    With ``warm`` (the parent's classifier arrays, ``fit --update``) each action's GMM
    is warm-started from the parent's components of that action, keeping their number:
    an update refines the classifier where the new samples are instead of refitting it
    everywhere.
    """
    f = cfg.fit
    w, m, c, comp = [], [], [], []
    ks = {}
    for i, a in enumerate(actions):
        Xa = X[labels == a]
        if warm is not None and (warm["component_action"] == i).any():
            own = warm["component_action"] == i
            w0 = warm["weights"][own] / warm["weights"][own].sum()
            prev = GMMFit(w0, warm["means"][own], warm["covariances"][own], 0.0, 0.0, 0, True)
            gm = update_gmm(prev, Xa, f.seed, f.classifier_reg_covar, f.max_iter, f.tol)
        else:
            hi = max(1, min(f.classifier_k_max, len(Xa) // (4 * X.shape[1])))
            gm = fit_gmm(Xa, (1, hi), f.seed, f.classifier_reg_covar, f.max_iter, f.tol)
        w.append(gm.weights * (len(Xa) / len(X)))
        m.append(gm.means)
        c.append(gm.covariances)
        comp += [i] * len(gm.weights)
        ks[a] = len(gm.weights)
    arrays = {
        "weights": np.concatenate(w),
        "means": np.vstack(m),
        "covariances": np.vstack(c),
        "component_action": np.asarray(comp, dtype=np.int64),
    }
    # training accuracy
    from lfdpipe.models.gmr import log_gaussian

    chol = np.linalg.cholesky(np.asarray(arrays["covariances"], dtype=np.float64))
    ll = (
        log_gaussian(X, np.asarray(arrays["means"], dtype=np.float64), chol)
        + np.log(arrays["weights"])[None, :]
    )
    score = np.full((len(X), len(actions)), -np.inf)
    for i in range(len(actions)):
        score[:, i] = np.logaddexp.reduce(ll[:, arrays["component_action"] == i], axis=1)
    pred = np.array(actions, dtype=object)[np.argmax(score, axis=1)]
    return arrays, {
        "components_per_action": ks,
        "accuracy_train": round(float(np.mean(pred == labels)), 4),
    }


def _fit_tunnel(
    cfg: Config, feats: pd.DataFrame, parent: dict[str, Any] | None
) -> tuple[dict[str, Any], dict[str, Any]]:
    X = feats[TUNNEL_FEATURES].to_numpy(dtype=np.float64)
    labels = feats["segment"].to_numpy(dtype=object)
    actions = sorted(set(labels))
    prev = parent["arrays"] if parent is not None else None
    parent_actions = parent["meta"].get("actions", []) if parent is not None else []
    arrays, metrics = _fit_gmm_gmr(cfg, X, labels, actions, 4, prev)
    # the paper's ablation: the same data without the flag ([fd, ld, rd] -> [lsp, asp])
    prev_nf = None
    if prev is not None and "no_flag.weights" in prev:
        prev_nf = {k[len("no_flag.") :]: v for k, v in prev.items() if k.startswith("no_flag.")}
    arr_nf, met_nf = _fit_gmm_gmr(cfg, X[:, 1:], labels, actions, 3, prev_nf)
    arrays |= {f"no_flag.{k}": v for k, v in arr_nf.items()}
    metrics["no_flag"] = {k: v for k, v in met_nf.items() if k != "bic_curve"}
    # what the policy commands for each action: the demonstrated median speeds
    nominal = np.array([[float(np.median(X[labels == a, c])) for c in (4, 5)] for a in actions])
    arrays["action_command"] = nominal
    for pre, Xin in (("classifier.", X[:, :4]), ("no_flag.classifier.", X[:, 1:4])):
        warm = None
        if prev is not None and f"{pre}weights" in prev and list(parent_actions) == actions:
            warm = {k[len(pre) :]: v for k, v in prev.items() if k.startswith(pre)}
        arr_c, met_c = _fit_classifier(cfg, Xin, labels, actions, warm)
        arrays |= {f"{pre}{k}": v for k, v in arr_c.items()}
        (metrics if pre == "classifier." else metrics["no_flag"])["classifier"] = met_c
    # the route and its timing from the episodes that run the whole route (a correction
    # of lfd improve covers a stretch of it); the transitions from every episode
    route, complete = _route(feats)
    whole = feats[feats["episode_index"].isin(complete)]
    segs = feats.attrs.get("segments")
    if segs is not None:
        segs = segs[segs["episode_index"].isin(complete)]
    arrays["action_angle"] = _turn_angles(segs, actions, nominal)
    arrays["action_min_s"] = _shortest(segs, actions)
    arrays["action_next"], arrays["action_first"] = _transitions(feats, actions)
    meta = {
        "kind": "gmm-gmr",
        "features": TUNNEL_FEATURES,
        "units": UNITS,
        "inputs": TUNNEL_FEATURES[:4],
        "outputs": TUNNEL_FEATURES[4:],
        "i_in": [0, 1, 2, 3],
        "i_out": [4, 5],
        "actions": actions,
        "route": route,
        "route_end_flag": int(
            whole.groupby("episode_index", sort=True)["flag"].last().mode().iloc[0]
        ),
        "route_episodes": len(complete),
        "ablation": {"no_flag": {"inputs": TUNNEL_FEATURES[1:4], "arrays": "no_flag.*"}},
        "metrics": metrics,
    }
    return {"arrays": arrays}, meta


def _turn_angles(segs: pd.DataFrame | None, actions: list[str], nominal: np.ndarray) -> np.ndarray:
    """Median angle (rad) each turning action sweeps: its segments' duration x its speed.

    Durations come from ``segments.parquet`` (command times, not the 1 Hz decisions);
    0 for actions that do not turn.
    """
    out = np.zeros(len(actions))
    for i, a in enumerate(actions):
        if abs(nominal[i, 1]) < 1e-9 or segs is None:
            continue
        rows = segs[segs["label"] == a]
        if len(rows):
            out[i] = float(np.median(rows["end_s"] - rows["start_s"])) * abs(nominal[i, 1])
    return out


def _shortest(segs: pd.DataFrame | None, actions: list[str]) -> np.ndarray:
    """Return the shortest demonstrated segment of each action (s; ``segments.parquet``)."""
    out = np.zeros(len(actions))
    if segs is not None:
        for i, a in enumerate(actions):
            d = (segs["end_s"] - segs["start_s"])[segs["label"] == a]
            out[i] = float(d.min()) if len(d) else 0.0
    return out


def _transitions(feats: pd.DataFrame, actions: list[str]) -> tuple[np.ndarray, np.ndarray]:
    """Which action follows which in the demonstrations (A, A), and which ones start (A,).

    ``next[i, j]``: some demonstration goes from action i to action j; ``next[i, i]`` is
    set for every action (an action may go on).
    """
    idx = {a: i for i, a in enumerate(actions)}
    nxt = np.eye(len(actions), dtype=bool)
    first = np.zeros(len(actions), dtype=bool)
    for _, g in feats.groupby("episode_index", sort=True):
        lab = [idx[str(x)] for x in g["segment"]]
        first[lab[0]] = True
        for a, b in zip(lab[:-1], lab[1:], strict=True):
            nxt[a, b] = True
    return nxt, first


def _route(feats: pd.DataFrame) -> tuple[list[str], list[int]]:
    """Return the demonstrated action sequence and the episodes that run all of it.

    An episode runs the whole route when its flag ends in the last state any episode
    reaches (the flag counts the route's events); a correction of ``lfd improve`` covers
    a stretch of it. The sequence is the most common one among those.
    """
    last = feats.groupby("episode_index", sort=True)["flag"].last()
    whole = set(last.index[last == last.max()].tolist())
    seqs: dict[tuple[str, ...], list[int]] = {}
    for e, g in feats.groupby("episode_index", sort=True):
        if e not in whole:
            continue
        lab = g["segment"].to_numpy(dtype=object)
        keep = np.r_[True, lab[1:] != lab[:-1]]
        seqs.setdefault(tuple(str(x) for x in lab[keep]), []).append(int(str(e)))
    best = max(seqs.items(), key=lambda kv: (len(kv[1]), kv[0]))
    return list(best[0]), best[1]


def frame_poses(rows: pd.DataFrame) -> dict[str, np.ndarray]:
    """Frame prefix -> [x, y, z, qw, qx, qy, qz] from the ``frames.parquet`` rows of a scene."""
    by = rows.set_index("prefix")
    cols = ["x", "y", "z", "qw", "qx", "qy", "qz"]
    return {str(p): by.loc[p, cols].to_numpy(dtype=np.float64) for p in by.index}


def frame_transforms(
    pose: dict[str, np.ndarray], prefixes: list[str], extra: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """Return A (P, D, D) and b (P, D) of the named frames for [input, x, y, z, extra...].

    The ``extra`` trailing dimensions (the scoop's tilt) are the same in every frame:
    identity rows, no offset.
    """
    D = 4 + extra
    A = np.zeros((len(prefixes), D, D))
    b = np.zeros((len(prefixes), D))
    for j, p in enumerate(prefixes):
        A[j, 0, 0] = 1.0
        A[j, 1:4, 1:4] = matrix_from_quaternion(pose[p][3:][None])[0]
        A[j, 4:, 4:] = np.eye(extra)
        b[j, 1:4] = pose[p][:3]
    return A, b


def subtask_model(arrays: dict[str, np.ndarray], label: str) -> TPGMM:
    """Rebuild the stored TP-GMM of one sub-task."""
    return TPGMM.from_params(
        arrays[f"{label}.weights"], arrays[f"{label}.means"], arrays[f"{label}.covariances"]
    )


def subtask_data(
    feats: pd.DataFrame, label: str, prefixes: list[str], input_col: str, tilt: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """Return one sub-task's samples as (n, P, 4 or 5) frame views, and their episodes.

    With ``tilt`` the scoop's tilt (from the world orientation) is a fifth, frame-
    invariant column.
    """
    rows = feats[feats["segment"] == label]
    extra = []
    if tilt:
        extra = [yaw_tilt(rows[["qw", "qx", "qy", "qz"]].to_numpy(dtype=np.float64))[1]]
    views = [
        np.column_stack(
            [rows[input_col].to_numpy(), rows[[f"{p}.x", f"{p}.y", f"{p}.z"]].to_numpy(), *extra]
        )
        for p in prefixes
    ]
    return np.stack(views, axis=1), rows["episode_index"].to_numpy()


def _fit_skim(
    cfg: Config, feats: pd.DataFrame, frames: pd.DataFrame, parent: dict[str, Any] | None
) -> tuple[dict[str, Any], dict[str, Any]]:
    f = cfg.fit
    input_col = "phase" if f.input == "phase" else "t_sub"
    if input_col == "t_sub":
        feats = feats.copy()
        feats["t_sub"] = feats["timestamp"] - feats.groupby(["episode_index", "segment"])[
            "timestamp"
        ].transform("min")
    arrays: dict[str, Any] = {}
    sub_meta: dict[str, Any] = {}
    grid = np.linspace(
        0.0, 1.0 if f.input == "phase" else float(feats[input_col].max()), f.relevance_points
    )
    for label in sorted(f.k_subtask):
        prefixes = [p.strip() for p in f.frames_subtask[label].split(",")]
        X, ep = subtask_data(feats, label, prefixes, input_col, f.tilt)
        if len(X) == 0:
            raise InputError(f"no samples of sub-task {label} in the segmented features")
        model = TPGMM(f.k_subtask[label], f.reg_covar, f.max_iter, f.tol, f.tp_init, f.seed)
        warm = None
        if parent is not None and f"{label}.weights" in parent["arrays"]:
            a = parent["arrays"]
            warm = (a[f"{label}.weights"], a[f"{label}.means"], a[f"{label}.covariances"])
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            model.fit(X, warm_start=warm)
        # reproduce every demonstration for its own frames; distance to the demonstration
        errs = []
        for e in np.unique(ep):
            A, b = frame_transforms(
                frame_poses(frames[frames["episode_index"] == e]), prefixes, int(f.tilt)
            )
            demo = feats[(feats["episode_index"] == e) & (feats["segment"] == label)]
            mean, _ = model.reproduce(A, b, demo[input_col].to_numpy())
            errs.append(
                float(
                    np.mean(np.linalg.norm(mean[:, :3] - demo[["x", "y", "z"]].to_numpy(), axis=1))
                )
            )
        rel = frame_relevance(model, grid)
        arrays[f"{label}.weights"] = model.weights_
        arrays[f"{label}.means"] = model.means_
        arrays[f"{label}.covariances"] = model.covariances_
        arrays[f"{label}.relevance"] = rel
        sub_meta[label] = {
            "frames": prefixes,
            "n_components": f.k_subtask[label],
            "samples": int(len(X)),
            "log_likelihood": round(float(model.lower_bound_), 6),
            "n_iter": int(model.n_iter_),
            "converged": bool(model.converged_) and not caught,
            "reproduction_error_m": {
                "mean": round(float(np.mean(errs)), 5),
                "max": round(float(np.max(errs)), 5),
            },
            "mean_relevance": dict(
                zip(prefixes, np.round(rel.mean(axis=0), 4).tolist(), strict=True)
            ),
        }
    arrays["relevance_grid"] = grid
    meta = {
        "kind": "tpgmm",
        "features": ["input", "x", "y", "z"] + (["tilt"] if f.tilt else []),
        "units": {"input": "1" if f.input == "phase" else "s", "x": "m", "y": "m", "z": "m"}
        | ({"tilt": "rad"} if f.tilt else {}),
        "input": f.input,
        "i_in": [0],
        "i_out": [1, 2, 3, 4] if f.tilt else [1, 2, 3],
        "extra": ["tilt"] if f.tilt else [],
        "subtasks": sub_meta,
        "metrics": {
            label: {
                k: v
                for k, v in m.items()
                if k in ("log_likelihood", "n_iter", "converged", "reproduction_error_m")
            }
            for label, m in sub_meta.items()
        },
    }
    return {"arrays": arrays}, meta


def fit_fingerprint(
    cfg: Config, features: Path, parent_ref: dict[str, Any] | None = None
) -> tuple[str, dict[str, Any], str]:
    """Training-data sha256, resolved config and the model fingerprint (data, config, code)."""
    data_sha = sha256_file(features)
    config = {"task": cfg.task, "fit": to_plain(cfg.fit)}
    payload = {"data": data_sha, "config": config, "code": code_fingerprint(), "parent": parent_ref}
    fingerprint = hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()
    return data_sha, config, fingerprint


def fit(cfg: Config, run_dir: Path, update: str | None = None, warm: bool = True) -> dict[str, Any]:
    """Fit the task's model on ``03_segment`` and store it; return its model.json.

    ``update`` names the parent version; with ``warm`` (``lfd fit --update``) EM starts
    from it, without it the model is refitted from scratch on all the data and the parent
    is recorded with ``"warm_start": false`` (``lfd improve`` with ``improve.warm_start =
    false``).
    """
    feats, path = _training(run_dir)
    models = run_dir / "models"
    parent = None
    parent_ref = None
    if update:
        name, version = parse_ref(update)
        arrays, pmeta = load_model(models, name, version)
        parent = {"arrays": arrays, "meta": pmeta} if warm else None
        parent_ref = {"name": name, "version": pmeta["version"]}
        if not warm:
            parent_ref["warm_start"] = False
    data_sha, config, fingerprint = fit_fingerprint(cfg, path, parent_ref)
    if cfg.task == "tunnel":
        body, meta = _fit_tunnel(cfg, feats, parent)
    else:
        frames = read_table(run_dir / "02_extract" / "frames.parquet").to_pandas()
        body, meta = _fit_skim(cfg, feats, frames, parent)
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
    version, folder, created = save_model(models, cfg.fit.name, body["arrays"], meta, fingerprint)
    doc: dict[str, Any] = json.loads((folder / "model.json").read_text())
    return doc | {"created": created, "path": str(folder)}
