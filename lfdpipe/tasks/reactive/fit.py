"""Reactive fit: the per-action GMM classifier over the features, and each action's command.

Inputs are the feature columns of :func:`~.features.feature_names` (the sectors, then
the flag), with ``fit.context`` each one's change over the last decisions too
(:func:`input_names`); the labels are the segment of every decision (``lfd segment``:
the operator's label or the cut commands - never ``truth``). With ``fit.select`` the
settings - and with ``fit.select_window`` / ``fit.select_context`` the decision window
and the context - are chosen by held-out accuracy (:mod:`~.select`, :mod:`~.windows`).
The model also stores the command each action drives in closed loop
(:func:`~.policy.command_table`) and what the demonstrations show about the actions
(:mod:`~.demonstrated`): the angle each turn sweeps, each action's shortest segment,
which action follows which; with the route flag the route and the episodes that run all
of it; optionally the width between the walls (``fit.width_sectors``) and a GMM/GMR to
the speeds (``fit.speeds_gmr``, arrays ``gmr.*``). ``lfd fit --update`` warm-starts each
action's GMM (and the GMR's mixture) from the parent, keeping their number of
components.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, NotRequired, TypedDict, cast

import numpy as np
import pandas as pd

from lfdpipe.errors import InputError
from lfdpipe.io.artefacts import ModelMeta, Parent, check_family
from lfdpipe.tasks.reactive.config import ReactiveConfig
from lfdpipe.tasks.reactive.demonstrated import (
    SideWidth,
    route,
    shortest_segments,
    side_sum,
    transitions,
    turn_angles,
)
from lfdpipe.tasks.reactive.features import feature_names
from lfdpipe.tasks.reactive.policy import (
    command_table,
    fit_classifier,
    predict_actions,
    with_context,
)
from lfdpipe.tasks.reactive.select import Grid, InputKey, Selection, grid_of, select_settings
from lfdpipe.tasks.reactive.speeds import SpeedsMetrics, fit_speeds_gmr
from lfdpipe.tasks.reactive.windows import at_inputs, segmented_at, window_tables

_CLASSIFIER = ("weights", "means", "covariances", "component_action")

__all__ = [
    "ReactiveMeta", "Settings", "fit_reactive", "reactive_meta", "selection_grid",
    "training_arrays", "inputs_of", "input_names",
]  # fmt: skip


class Settings(TypedDict):
    """The classifier's settings and where they come from (``model.json`` ``settings``).

    ``window``: the scans averaged per decision of the features it was fitted on;
    ``context``: the decisions back over which each feature's change is an input too.
    """

    k_max: int
    reg_covar: float
    window: int
    context: int
    source: str


#: The command an action drives (``model.json`` ``commands.<action>``).
CommandMeta = TypedDict(
    "CommandMeta", {"linear_mps": float | None, "angular_dps": float | None, "from": str}
)


class ReactiveFitMetrics(TypedDict):
    """``model.json`` ``metrics``: the training data per action, the fit on it."""

    samples_per_action: dict[str, int]
    action_accuracy_train: float
    n_components: int
    gmr: NotRequired[SpeedsMetrics]


class ReactiveMeta(ModelMeta):
    """A reactive model's ``model.json``: the per-action GMM classifier and its actions."""

    inputs: list[str]
    actions: list[str]
    action_source: str
    components_per_action: dict[str, int]
    settings: NotRequired[Settings]
    selection: NotRequired[Selection]
    commands: dict[str, CommandMeta]
    route: NotRequired[list[str]]
    route_end_flag: NotRequired[int]
    route_episodes: NotRequired[int]
    side_width: NotRequired[SideWidth]
    metrics: ReactiveFitMetrics


def reactive_meta(meta: ModelMeta) -> ReactiveMeta:
    """Return ``meta`` as a reactive model's.

    Raises
    ------
    ArtefactError
        When the model is another family's (naming it).
    """
    check_family(meta, "reactive", "actions", "a reactive policy's per-action GMM")
    return cast(ReactiveMeta, meta)


def input_names(cfg: ReactiveConfig) -> list[str]:
    """Return the policy's inputs: the features, then each one's change over the last decisions.

    ``<feature>.d<k>``: its change since the decision ``k`` back (``fit.context``).
    """
    names = feature_names(cfg)
    return names + [f"{n}.d{k}" for k in range(1, cfg.fit.context + 1) for n in names]


def training_arrays(cfg: ReactiveConfig, features: pd.DataFrame) -> tuple[np.ndarray, np.ndarray]:
    """Return the inputs (n_samples, n_inputs) and action indices (n_samples,).

    The inputs are :func:`input_names`: with ``fit.context`` each feature's change over
    the last decisions of its episode (the rows of an episode in decision order).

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
    if cfg.fit.context:
        position = features.groupby("episode_index", sort=False).cumcount().to_numpy()
        X = with_context(X, position, cfg.fit.context)
    vocab = cfg.actions.actions
    idx = {a: i for i, a in enumerate(vocab)}
    labels = features["segment"].astype(str).to_numpy()
    unknown = sorted(set(labels) - set(vocab))
    if unknown:
        raise InputError(
            f"segment label {unknown[0]!r} is not in [actions] vocabulary {', '.join(vocab)}"
        )
    return X, np.array([idx[a] for a in labels], dtype=np.int64)


def _warm(
    cfg: ReactiveConfig, parent: Parent | None
) -> tuple[dict[str, np.ndarray] | None, dict[str, np.ndarray] | None]:
    """Return the parent's classifier and GMR arrays when they fit the same inputs."""
    if parent is None:
        return None, None
    meta, arrays = parent["meta"], parent["arrays"]
    same = meta.get("actions") == list(cfg.actions.actions)
    if not same or meta.get("inputs") != input_names(cfg):
        return None, None
    classifier = {k: arrays[k] for k in _CLASSIFIER if k in arrays}
    gmr = {k[len("gmr.") :]: v for k, v in arrays.items() if k.startswith("gmr.")}
    return (classifier if len(classifier) == len(_CLASSIFIER) else None), (gmr or None)


def fit_reactive(
    cfg: ReactiveConfig,
    features: pd.DataFrame,
    segments: pd.DataFrame | None = None,
    parent: Parent | None = None,
    run_dir: Path | None = None,
) -> tuple[dict[str, np.ndarray], ReactiveMeta]:
    """Fit the policy on the segmented features; return the model arrays and metadata.

    ``segments`` is ``segments.parquet`` (the durations behind the turn angles and the
    shortest segments; None: both 0); ``parent`` the stored model an update
    warm-starts from. ``run_dir`` holds the ingested episodes the features came from:
    a decision window other than the extract's (``fit.select_window``, or the parent's)
    computes the features and segments again from them at that window.
    """
    X, y = training_arrays(cfg, features)
    episodes = features["episode_index"].to_numpy()
    settings, selection = _settings(cfg, X, y, episodes, parent, features, run_dir)
    if (settings["window"], settings["context"]) != (cfg.extract.window, cfg.fit.context):
        cfg, features, segments = _at_settings(cfg, settings, features, segments, run_dir)
        X, y = training_arrays(cfg, features)
    f, vocab = cfg.fit, cfg.actions.actions
    warm, warm_gmr = _warm(cfg, parent)
    arrays, ks = fit_classifier(
        X, y, len(vocab), settings["k_max"], settings["reg_covar"], f.seed, f.max_iter, f.tol,
        warm,
    )  # fmt: skip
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
    # what the demonstrations show about the actions (for the closed loop's driver)
    actions = list(vocab)
    arrays["action_angle"] = turn_angles(segments, actions, np.where(np.isfinite(cmds), cmds, 0.0))
    arrays["action_min_s"] = shortest_segments(segments, actions)
    arrays["action_next"], arrays["action_first"] = transitions(features, actions)
    pred = predict_actions(arrays, X, len(vocab))
    counts = {a: int(np.sum(y == i)) for i, a in enumerate(vocab)}
    extra = _route_and_width(cfg, features)
    gmr_metrics: SpeedsMetrics | None = None
    if f.speeds_gmr:
        gmr, gmr_metrics = _speeds_gmr(cfg, features, X, labels, warm_gmr)
        arrays |= {f"gmr.{name}": v for name, v in gmr.items()}
    # built in model.json's key order, its optional keys in place: then typed
    meta: dict[str, Any] = {
        "kind": "gmm-action-classifier",
        "family": "reactive",
        "inputs": input_names(cfg),
        "actions": list(vocab),
        "action_source": cfg.actions.source,
        "components_per_action": {vocab[int(k)]: v for k, v in ks.items()},
        # with fit.select: the settings fitted, where from, and the grid tried
        **({"settings": settings} if f.select else {}),
        **({"selection": selection} if selection is not None else {}),
        "commands": {
            a: {
                "linear_mps": _num(cmds[i, 0]),
                "angular_dps": _num(np.degrees(cmds[i, 1])),
                "from": sources[a],
            }
            for i, a in enumerate(vocab)
        },  # fmt: skip
        **extra,
        "metrics": {
            "samples_per_action": counts,
            "action_accuracy_train": round(float(np.mean(pred == y)), 4),
            "n_components": int(len(arrays["weights"])),
            **({"gmr": gmr_metrics} if gmr_metrics is not None else {}),
        },
    }
    return arrays, cast(ReactiveMeta, meta)


def _at_settings(
    cfg: ReactiveConfig,
    settings: Settings,
    features: pd.DataFrame,
    segments: pd.DataFrame | None,
    run_dir: Path | None,
) -> tuple[ReactiveConfig, pd.DataFrame, pd.DataFrame | None]:
    """Return the config, features and segments at the chosen (or the parent's) inputs.

    Another decision window computes the features and segments again at it.
    """
    window, context = settings["window"], settings["context"]
    out = at_inputs(cfg, window, context)
    if window != cfg.extract.window:
        episodes = np.unique(features["episode_index"].to_numpy())
        features, segments = segmented_at(out, _ingested(run_dir), episodes)
    return out, features, segments


def _ingested(run_dir: Path | None) -> Path:
    if run_dir is None:
        raise ValueError("a decision window other than the extract's needs the run folder")
    return run_dir


def _settings(
    cfg: ReactiveConfig,
    X: np.ndarray,
    y: np.ndarray,
    episodes: np.ndarray,
    parent: Parent | None,
    features: pd.DataFrame,
    run_dir: Path | None,
) -> tuple[Settings, Selection | None]:
    """Return the config's settings, or with ``fit.select`` its grid's best.

    An update keeps the settings its parent was fitted with (its components are
    warm-started, not chosen again); one episode leaves nothing to hold out: the config's.
    """
    f, window, context = cfg.fit, cfg.extract.window, cfg.fit.context
    plain: Settings = {
        "k_max": f.k_max, "reg_covar": f.reg_covar, "window": window, "context": context,
        "source": "config",
    }  # fmt: skip
    if not f.select:
        return plain, None
    if parent is not None:
        got = parent["meta"].get("settings")
        if isinstance(got, dict) and {"k_max", "reg_covar"} <= set(got):
            s: Settings = {
                "k_max": int(got["k_max"]),
                "reg_covar": float(got["reg_covar"]),
                "window": int(got.get("window", window)),
                "context": int(got.get("context", context)),
                "source": "parent",
            }
            return s, None
    if len(np.unique(episodes)) < 2:
        return plain | {"source": "config (one episode: none to hold out for fit.select)"}, None
    g = selection_grid(cfg)
    if g.inputs == ((window, context),):
        sel = select_settings(X, y, episodes, g, cfg.executor)
    else:
        xs, y, episodes, _ = inputs_of(cfg, run_dir, g.inputs, features)
        sel = select_settings(xs, y, episodes, g, cfg.executor)
    best = sel["chosen"]
    return {
        "k_max": best["k_max"], "reg_covar": best["reg_covar"], "window": best["window"],
        "context": best["context"], "source": "selection",
    }, sel  # fmt: skip


def inputs_of(
    cfg: ReactiveConfig, run_dir: Path | None, keys: tuple[InputKey, ...], features: pd.DataFrame
) -> tuple[dict[InputKey, np.ndarray], np.ndarray, np.ndarray, pd.DataFrame]:
    """Return the inputs of each (window, context), the actions, the episodes, the table.

    ``features`` are the segmented features at the extract's window. Other windows'
    are computed again from ``run_dir``'s ingested episodes, every window's on the same
    decisions (:func:`~.windows.window_tables`); the table is then the largest
    window's (its labels and ground truth are every window's), else ``features``.
    """
    windows = sorted({w for w, _ in keys})
    episodes = features["episode_index"].to_numpy()
    if windows == [cfg.extract.window]:
        tables = {windows[0]: features}
    else:
        tables = window_tables(cfg, _ingested(run_dir), windows, np.unique(episodes))
    xs = {(w, c): training_arrays(at_inputs(cfg, w, c), tables[w])[0] for w, c in keys}
    last = tables[windows[-1]]
    _, y = training_arrays(at_inputs(cfg, windows[-1], 0), last)
    return xs, y, last["episode_index"].to_numpy(), last


def selection_grid(cfg: ReactiveConfig) -> Grid:
    """Return the windows x contexts x ``fit.select_k_max`` x ``fit.select_reg_covar``.

    Without ``fit.select_window`` the one window is the extract's; without
    ``fit.select_context`` the one context is ``fit.context``.
    """
    f = cfg.fit
    return grid_of(
        f.select_k_max, f.select_reg_covar, len(cfg.actions.actions), f.seed, f.max_iter, f.tol,
        f.select_window or (cfg.extract.window,), f.select_context or (f.context,),
    )  # fmt: skip


def _route_and_width(cfg: ReactiveConfig, features: pd.DataFrame) -> dict[str, Any]:
    """Return the route (with the route flag) and the width between the walls."""
    out: dict[str, Any] = {}
    if cfg.extract.flag == "route":
        sequence, complete = route(features)
        ends = features[features["episode_index"].isin(complete)]
        last = ends.groupby("episode_index", sort=True)["flag"].last()
        out |= {
            "route": sequence,
            "route_end_flag": int(last.mode().iloc[0]),
            "route_episodes": len(complete),
        }
    if cfg.fit.width_sectors:
        left, right = cfg.fit.width_sectors
        width = side_sum(features, left, right, cfg.fit.walls_within_m)
        out["side_width"] = {
            "side_sum_m": width["side_sum_m"], "walls_within_m": width["walls_within_m"],
            "decisions": width["decisions"], "sectors": [left, right],
        }  # fmt: skip
    return out


def _speeds_gmr(
    cfg: ReactiveConfig,
    features: pd.DataFrame,
    X: np.ndarray,
    labels: np.ndarray,
    warm: dict[str, np.ndarray] | None,
) -> tuple[dict[str, np.ndarray], SpeedsMetrics]:
    """Fit the GMM over [features, lsp, asp] with GMR to the speeds (``fit.speeds_gmr``)."""
    f = cfg.fit
    speeds = features[["lsp", "asp"]].to_numpy(dtype=np.float64)
    if not np.isfinite(speeds).all():
        raise InputError(
            "fit.speeds_gmr needs the commanded speeds at every decision (lsp, asp): "
            "some episode has no command signal"
        )
    k: int | tuple[int, int] = f.gmr_k if f.gmr_k > 0 else (f.gmr_k_range[0], f.gmr_k_range[1])
    return fit_speeds_gmr(
        np.column_stack([X, speeds]), labels.astype(object), list(cfg.actions.actions),
        X.shape[1], k, f.seed, f.gmr_reg_covar, f.max_iter, f.tol, warm,
    )  # fmt: skip


def _num(v: float) -> float | None:
    return round(float(v), 6) if np.isfinite(v) else None
