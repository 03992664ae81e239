"""Reactive fit: the per-action GMM classifier over the features, and each action's command.

Inputs are the feature columns of :func:`~.features.feature_names` (the sectors, then
the flag); the labels are the segment of every decision (``lfd segment``: the operator's
label or the cut commands - never ``truth``). The model also stores the command each
action drives in closed loop (:func:`~.policy.command_table`).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

from lfdpipe.errors import InputError
from lfdpipe.tasks.reactive.config import ReactiveConfig
from lfdpipe.tasks.reactive.features import feature_names
from lfdpipe.tasks.reactive.policy import command_table, fit_classifier, predict_actions

__all__ = ["fit_reactive", "training_arrays"]


def training_arrays(cfg: ReactiveConfig, features: pd.DataFrame) -> tuple[np.ndarray, np.ndarray]:
    """Return the inputs (n_samples, n_features) and action indices (n_samples,).

    Raises
    ------
    InputError
        When a feature column is missing or not finite, or a segment is not an action of
        the vocabulary.
    """
    names = feature_names(cfg)
    missing = [n for n in names if n not in features.columns]
    if missing:
        raise InputError(
            f"segmented features have no column {missing[0]!r} (the config's sectors changed "
            "since lfd extract ran: run it again)"
        )
    X = features[names].to_numpy(dtype=np.float64)
    bad = np.flatnonzero(~np.isfinite(X).all(axis=1))
    if bad.size:
        r = features.iloc[int(bad[0])]
        raise InputError(
            f"episode {int(r['episode_index'])}, decision {int(r['frame_index'])}: a feature "
            f"is not finite ({', '.join(f'{n}={r[n]}' for n in names)})"
        )
    vocab = cfg.actions.actions
    idx = {a: i for i, a in enumerate(vocab)}
    labels = features["segment"].astype(str).to_numpy()
    unknown = sorted(set(labels) - set(vocab))
    if unknown:
        raise InputError(
            f"segment label {unknown[0]!r} is not in [actions] vocabulary {', '.join(vocab)}"
        )
    return X, np.array([idx[a] for a in labels], dtype=np.int64)


def fit_reactive(
    cfg: ReactiveConfig, features: pd.DataFrame
) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Fit the policy on the segmented features; return the model arrays and metadata."""
    f, vocab = cfg.fit, cfg.actions.actions
    X, y = training_arrays(cfg, features)
    arrays, ks = fit_classifier(X, y, len(vocab), f.k_max, f.reg_covar, f.seed, f.max_iter, f.tol)
    labels = features["segment"].astype(str).to_numpy()
    cmds, sources = command_table(
        vocab,
        cfg.actions.commands,
        labels,
        features["lsp"].to_numpy(dtype=np.float64),
        features["asp"].to_numpy(dtype=np.float64),
    )
    # an action without a command (labels only, no cmd_vel) drives nothing: 0 and a mask,
    # so the artefact holds no NaN; the closed loop refuses such an action
    arrays["action_has_command"] = np.asarray(np.isfinite(cmds).all(axis=1))
    arrays["action_commands"] = np.where(np.isfinite(cmds), cmds, 0.0)
    pred = predict_actions(arrays, X, len(vocab))
    counts = {a: int(np.sum(y == i)) for i, a in enumerate(vocab)}
    meta = {
        "kind": "gmm-action-classifier",
        "family": "reactive",
        "inputs": feature_names(cfg),
        "actions": list(vocab),
        "action_source": cfg.actions.source,
        "components_per_action": {vocab[int(k)]: v for k, v in ks.items()},
        "commands": {
            a: {
                "linear_mps": _num(cmds[i, 0]),
                "angular_dps": _num(np.degrees(cmds[i, 1])),
                "from": sources[a],
            }
            for i, a in enumerate(vocab)
        },  # fmt: skip
        "metrics": {
            "samples_per_action": counts,
            "action_accuracy_train": round(float(np.mean(pred == y)), 4),
            "n_components": int(len(arrays["weights"])),
        },
    }
    return arrays, meta


def _num(v: float) -> float | None:
    return round(float(v), 6) if np.isfinite(v) else None
