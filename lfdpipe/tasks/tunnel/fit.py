"""Tunnel fit (paper §II.C): GMM/GMR over [flag, fd, ld, rd, lsp, asp] and the action classifier.

A GMM over [flag, fd, ld, rd, lsp, asp] (K by BIC unless given), GMR from
[flag, fd, ld, rd] to [lsp, asp], and the paper's classifier step: one GMM per action
over the state (the actions as ``lfd segment`` cut them from the commands - not the
annotation), weighted by the action's share, so P(action | state) is the summed
responsibility of that action's components; the most probable action is the decision.
The same is fitted without the flag (arrays ``no_flag.*``: the paper's ablation). For
the closed loop the model also stores what the demonstrations show about the actions:
the median command of each, the angle each turn sweeps, the shortest segment of each,
which action follows which, the route and the flag it ends in - from the episodes that
run the whole route (a correction of ``lfd improve`` covers a stretch of it) - and the
drift width the side sonars read (``drift_width``: ld + rd driving between two walls),
which the closed loop compares with the drift it is in.

An update warm-starts EM from the parent: the joint GMM and each action's classifier
GMM (keeping its number of components).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

from lfdpipe.models.gmm import GMMFit, fit_gmm, update_gmm
from lfdpipe.models.gmr import GMR, log_gaussian
from lfdpipe.tasks.reactive.policy import fit_classifier, predict_actions
from lfdpipe.tasks.tunnel.config import TunnelConfig

__all__ = ["fit_tunnel", "TUNNEL_FEATURES", "mean_log_likelihood"]


TUNNEL_FEATURES = ["flag", "fd", "ld", "rd", "lsp", "asp"]


UNITS = {"flag": "1", "fd": "m", "ld": "m", "rd": "m", "lsp": "m/s", "asp": "rad/s"}


def _fit_gmm_gmr(
    cfg: TunnelConfig,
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
    cfg: TunnelConfig,
    X: np.ndarray,
    labels: np.ndarray,
    actions: list[str],
    warm: dict[str, np.ndarray] | None = None,
) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Fit the action classifier: the reactive family's, one GMM per action over the state.

    Stored as one mixture whose components carry their action, so P(action | state) is
    the sum of the responsibilities of that action's components - the joint GMM's
    components are not used for this because, fitted for the speeds, a component spans
    several actions wherever their states overlap (the end of a turn, the approach to a
    stop) and the majority action swallows the rest (``docs/tunnel-policy.md``).

    Its covariances get their own floor, ``classifier_reg_covar``, so that a tunnel a
    little wider or narrower than the demonstrated one is no new state. With ``warm``
    (the parent's classifier arrays, ``fit --update``) each action's GMM is warm-started
    from the parent's components of that action (:func:`fit_classifier`).
    """
    f = cfg.fit
    index = {a: i for i, a in enumerate(actions)}
    y = np.array([index[a] for a in labels], dtype=np.int64)
    arrays, ks = fit_classifier(
        X, y, len(actions), f.classifier_k_max, f.classifier_reg_covar, f.seed, f.max_iter,
        f.tol, warm,
    )  # fmt: skip
    best = predict_actions(arrays, X, len(actions))
    pred = np.array(actions, dtype=object)[best]
    confusion = np.zeros((len(actions), len(actions)), dtype=np.int64)
    np.add.at(confusion, (y, best), 1)
    return arrays, {
        "components_per_action": {actions[int(i)]: k for i, k in ks.items()},
        "accuracy_train": round(float(np.mean(pred == labels)), 4),
        # rows: the demonstrated action, columns: the classifier's, in ``actions`` order
        "actions": list(actions),
        "confusion_train": confusion.tolist(),
    }


def fit_tunnel(
    cfg: TunnelConfig, feats: pd.DataFrame, segs: pd.DataFrame | None, parent: dict[str, Any] | None
) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Fit the joint GMM/GMR, the classifier, the no-flag ablation and the route statistics.

    ``segs`` is ``segments.parquet`` (command-rate durations for the turn angles and hold
    times); ``parent`` the stored model an update warm-starts from.
    """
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
        "drift_width": _drift_width(feats, cfg.fit.drift_walls_m),
        "ablation": {"no_flag": {"inputs": TUNNEL_FEATURES[1:4], "arrays": "no_flag.*"}},
        "metrics": metrics,
    }
    return arrays, meta


def _drift_width(feats: pd.DataFrame, walls_within_m: float) -> dict[str, Any]:
    """Return the demonstrations' drift width as the side sonars read it (ld + rd, m).

    The median over the decisions driving forward with both side echoes closer than
    ``walls_within_m`` (a drift with a wall on either side, not a junction or a turn);
    the closed loop measures the drift it drives in by the same rule
    (``reproduce.width_window``).
    """
    ld, rd = feats["ld"].to_numpy(dtype=np.float64), feats["rd"].to_numpy(dtype=np.float64)
    forward = feats["segment"].to_numpy() == "forward"
    walls = (ld < walls_within_m) & (rd < walls_within_m) & forward
    return {
        "side_sum_m": round(float(np.median(ld[walls] + rd[walls])), 4) if walls.any() else None,
        "walls_within_m": walls_within_m,
        "decisions": int(walls.sum()),
    }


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


def mean_log_likelihood(arrays: dict[str, np.ndarray], X: np.ndarray) -> float:
    """Mean log-likelihood (nats per sample) of ``X`` under a stored GMM."""
    chol = np.linalg.cholesky(np.asarray(arrays["covariances"], dtype=np.float64))
    ll = log_gaussian(X, np.asarray(arrays["means"], dtype=np.float64), chol)
    ll = ll + np.log(np.asarray(arrays["weights"], dtype=np.float64))[None, :]
    return float(np.mean(np.logaddexp.reduce(ll, axis=1)))
