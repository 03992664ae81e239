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

from lfdpipe.tasks.reactive.demonstrated import (
    route,
    shortest_segments,
    side_sum,
    transitions,
    turn_angles,
)
from lfdpipe.tasks.reactive.policy import fit_classifier, predict_actions
from lfdpipe.tasks.reactive.speeds import fit_speeds_gmr
from lfdpipe.tasks.tunnel.config import TunnelConfig

__all__ = ["fit_tunnel", "TUNNEL_FEATURES"]


TUNNEL_FEATURES = ["flag", "fd", "ld", "rd", "lsp", "asp"]


UNITS = {"flag": "1", "fd": "m", "ld": "m", "rd": "m", "lsp": "m/s", "asp": "rad/s"}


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
    f = cfg.fit
    k: int | tuple[int, int] = f.k if f.k > 0 else (f.k_range[0], f.k_range[1])
    em = (k, f.seed, f.reg_covar, f.max_iter, f.tol)
    arrays, metrics = fit_speeds_gmr(X, labels, actions, 4, *em, prev)
    # the paper's ablation: the same data without the flag ([fd, ld, rd] -> [lsp, asp])
    prev_nf = None
    if prev is not None and "no_flag.weights" in prev:
        prev_nf = {k[len("no_flag.") :]: v for k, v in prev.items() if k.startswith("no_flag.")}
    arr_nf, met_nf = fit_speeds_gmr(X[:, 1:], labels, actions, 3, *em, prev_nf)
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
    sequence, complete = route(feats)
    whole = feats[feats["episode_index"].isin(complete)]
    if segs is not None:
        segs = segs[segs["episode_index"].isin(complete)]
    arrays["action_angle"] = turn_angles(segs, actions, nominal)
    arrays["action_min_s"] = shortest_segments(segs, actions)
    arrays["action_next"], arrays["action_first"] = transitions(feats, actions)
    meta = {
        "kind": "gmm-gmr",
        "features": TUNNEL_FEATURES,
        "units": UNITS,
        "inputs": TUNNEL_FEATURES[:4],
        "outputs": TUNNEL_FEATURES[4:],
        "i_in": [0, 1, 2, 3],
        "i_out": [4, 5],
        "actions": actions,
        "route": sequence,
        "route_end_flag": int(
            whole.groupby("episode_index", sort=True)["flag"].last().mode().iloc[0]
        ),
        "route_episodes": len(complete),
        "drift_width": side_sum(feats, "ld", "rd", cfg.fit.drift_walls_m),
        "ablation": {"no_flag": {"inputs": TUNNEL_FEATURES[1:4], "arrays": "no_flag.*"}},
        "metrics": metrics,
    }
    return arrays, meta
