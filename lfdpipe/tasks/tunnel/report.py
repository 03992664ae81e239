"""The tunnel report: headline rows next to the paper's figures, and the task's plots."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from lfdpipe.tasks.base import Figure, HeadlineRow, ReportInputs
from lfdpipe.tasks.tunnel.config import TunnelConfig

__all__ = ["tunnel_headline", "tunnel_figures"]


def _flag_rows(metrics: dict[str, Any]) -> list[HeadlineRow]:
    rows: list[HeadlineRow] = []
    amb = metrics.get("extract", {}).get("ambiguity", {})
    if "with_flag" in amb:
        rows.append(
            (
                "action accuracy from the state (k-NN), without vs with the flag",
                f"{amb['without_flag']['knn_accuracy']:.3f} vs "
                f"{amb['with_flag']['knn_accuracy']:.3f} "
                f"({amb['with_flag'].get('knn_accuracy_within_action', math.nan):.3f} "
                "away from action changes)",
                "with IE a state leads to only one action (paper Figs. 2-3)",
                "target 0.97; the first decision after a change blends two actions in its "
                "1 s sonar window; k-NN on the last 3 s of distances reaches "
                f"{amb.get('with_flag_history', {}).get('knn_accuracy', math.nan):.3f}",
            )
        )
    fit = metrics.get("fit", {})
    if fit:
        rows.append(
            (
                "training samples (1 Hz decisions)",
                str(fit.get("training", {}).get("samples")),
                "610 to initialise, 1271 to update (paper §III)",
                f"{len(fit.get('training', {}).get('episodes', []))} loops of the route "
                "(both sample batches)",
            )
        )
    return rows


def _drive_rows(s: dict[str, Any]) -> list[HeadlineRow]:
    rows: list[HeadlineRow] = []
    auto, nf = s.get("training_autonomous"), s.get("training_autonomous_no_flag")
    man = s.get("training_manual")
    if auto:
        rows.append(
            (
                "route completed autonomously (training scenes), collisions",
                f"{auto['success_rate']:.0%} of {auto['scenes']}, {auto['collisions']}",
                "the robot finished the task independently (paper Fig. 6)",
                "1 Hz decisions from 10 averaged scans, as in the paper; turns run "
                "through their learned angle and pivot where the demonstrations did",
            )
        )
    if nf:
        rows.append(
            (
                "the same, model fitted without the flag",
                f"{nf['success_rate']:.0%} of {nf['scenes']}",
                "without IE similar states call for different actions (paper Figs. 1-2)",
                "where the runs first leave the route: "
                + "; ".join((nf.get("deviations") or nf["failures"])[:3]),
            )
        )
    if auto and man:
        rows.append(
            (
                "time per loop, autonomous vs the demonstrations; path error",
                f"{auto['time_s_mean']:.0f} s vs {man['time_s_mean']:.0f} s; "
                f"{auto.get('path_error_m_mean', float('nan')):.2f} m",
                "-",
                "mean distance of the driven path to the nearest demonstrated path",
            )
        )
    return rows


def _loop_rows(metrics: dict[str, Any], s: dict[str, Any]) -> list[HeadlineRow]:
    rows: list[HeadlineRow] = []
    imp = metrics.get("improve")
    if imp and imp.get("learning_curve"):
        lc = imp["learning_curve"]
        last = imp["rounds"][-1]
        samples = [r["samples"] for r in lc if r.get("samples")]
        rows.append(
            (
                "supervisor loop from the initial batch: rounds, interventions, samples",
                f"{'success' if imp['success'] else 'no success'} in round {last['round']}; "
                f"{sum(r['interventions'] for r in lc)} interventions; samples "
                f"{imp.get('initial_samples', '-')} -> {samples[-1] if samples else '-'}",
                "repeated until the robot finished independently; 610 -> 1271 samples (paper §III)",
                "each correction is a raw log: the supervisor takes over where the robot "
                "goes wrong",
            )
        )
    gen = s.get("generalisation_autonomous")
    if gen:
        rows.append(
            (
                "unseen tunnels (other lengths and widths) completed",
                f"{gen['success_rate']:.0%} of {gen['scenes']}",
                "the kernel applies to similar domains (paper §IV)",
                "a junction turn pivots where the demonstrations pivoted (junction creep); "
                "tunnels 3.25 m wide and more still fail: the side distances encode "
                "the one width all demonstrations come from",
            )
        )
    return rows


def tunnel_headline(metrics: dict[str, Any]) -> list[HeadlineRow]:
    """(quantity, ours, seed document, comment) rows of the tunnel report."""
    s = metrics.get("reproduce", {}).get("summary", {})
    return _flag_rows(metrics) + _drive_rows(s) + _loop_rows(metrics, s)


def tunnel_figures(cfg: TunnelConfig, data: ReportInputs, figdir: Path) -> list[Figure]:
    """Draw the flag's effect, the demonstrated and driven routes, segmentation, the GMM."""
    from lfdpipe.report import figures as F  # matplotlib loads only to draw

    feats = data.features
    out: list[Figure] = []
    if feats is None:
        return out
    out.append(("flag_ambiguity.png", F.fig_flag_ambiguity(feats, figdir / "flag_ambiguity.png")))
    out.append(("routes.png", F.fig_tunnel_routes(feats, figdir / "routes.png")))
    out.append(
        ("segmentation.png", F.fig_segmentation(feats, "timestamp", figdir / "segmentation.png"))
    )
    if data.model is not None:
        arrays, meta = data.model
        out.append(("bic.png", F.fig_bic(meta, figdir / "bic.png")))
        ix = np.array([1, 5])  # fd, asp
        panel = (
            "tunnel GMM: fd vs asp",
            feats[["fd", "asp"]].to_numpy(),
            arrays["means"][:, ix],
            arrays["covariances"][:, ix[:, None], ix[None, :]],
            ("fd (m)", "asp (rad/s)"),
        )
        out.append(("components.png", F.fig_components([panel], figdir / "components.png")))
    if data.rollouts is not None and data.reproduce is not None:
        out.append(
            (
                "driven_routes.png",
                F.fig_tunnel_driven(
                    data.rollouts, data.reproduce["scenarios"], cfg.scene.stub_length_m,
                    figdir / "driven_routes.png",
                ),
            )
        )  # fmt: skip
    return out
