"""The tunnel report: headline rows next to the paper's figures, and the task's plots."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from lfdpipe.report.document import Table, confusion_table, of, plural
from lfdpipe.tasks.base import Figure, HeadlineRow, ReportInputs
from lfdpipe.tasks.tunnel.config import TunnelConfig

__all__ = ["tunnel_headline", "tunnel_figures", "tunnel_tables"]

#: what each policy variant of the ablation is, for the report's table
_VARIANT_TEXT = {
    "": "shipped policy (classifier, committed turns, transition table, holds, lane keeping, "
    "limiter, junction creep, width adaptation)",
    "no_flag": "shipped policy, model fitted without the flag",
    "paper": "the paper's policy: GMR speeds from [flag, fd, ld, rd] -> the nearest action",
    "gmr_action": "shipped, but the action nearest to GMR's speeds instead of the classifier's",
    "no_committed_turns": "shipped without committed turns (a turn ends when the policy says)",
    "no_transition_table": "shipped without the learned transition table",
    "no_hold": "shipped without hold times",
    "no_lane_keeping": "shipped without lane keeping",
    "no_limiter": "shipped without the forward speed limiter",
    "no_junction_creep": "shipped without the junction creep (turns pivot where they start)",
    "no_width_adapt": "shipped without the width adaptation (fd, ld, rd as measured)",
}


def _flag_rows(metrics: dict[str, Any]) -> list[HeadlineRow]:
    rows: list[HeadlineRow] = []
    amb = metrics.get("extract", {}).get("ambiguity", {})
    if "with_flag" in amb:
        acc = amb["with_flag"]["knn_accuracy"]
        within = amb["with_flag"].get("knn_accuracy_within_action", math.nan)
        hist = amb.get("with_flag_history", {}).get("knn_accuracy", math.nan)
        comment = f"target 0.97: {'met' if acc >= 0.97 else 'not met'}"
        if within > acc:
            comment += (
                f"; {within:.3f} away from the first decision after each action change, "
                "whose sonar window still holds the previous action"
            )
        if not math.isnan(hist):
            comment += f"; k-NN on the last 3 s of distances: {hist:.3f}"
        rows.append(
            (
                "action accuracy from the state (k-NN), without vs with the flag",
                f"{amb['without_flag']['knn_accuracy']:.3f} vs {acc:.3f} "
                f"({within:.3f} away from action changes)",
                "with IE a state leads to only one action (paper Figs. 2-3)",
                comment,
            )
        )
    fit = metrics.get("fit", {})
    if fit:
        folders: dict[str, int] = {}
        for d in metrics.get("datasets", []):
            name = Path(str(d.get("path", ""))).parent.name
            folders[name] = folders.get(name, 0) + 1
        n = len(fit.get("training", {}).get("episodes", []))
        rows.append(
            (
                "training samples (1 Hz decisions)",
                str(fit.get("training", {}).get("samples", "-")),
                "610 to initialise, 1271 to update (paper §III)",
                f"{n} {plural(n, 'loop')} of the route from "
                + ", ".join(f"{k} ({v})" for k, v in folders.items()),
            )
        )
    return rows


def _fewer(part: dict[str, Any] | None, whole: dict[str, Any] | None, kind: str) -> str:
    """Say that a comparison drove fewer scenes than the shipped policy ("" when not)."""
    if not part or not whole or part["scenes"] >= whole["scenes"]:
        return ""
    return f"{part['scenes']} of the {whole['scenes']} {kind}"


def _compared_in(s: dict[str, Any], key: str, lead: str = "; driven") -> str:
    """Say where a comparison drove fewer scenes ("<lead> in 3 of the 10 ...") or ""."""
    parts = [
        _fewer(s.get(f"training_{key}"), s.get("training_autonomous"), "training scenes"),
        _fewer(
            s.get(f"generalisation_{key}"), s.get("generalisation_autonomous"), "unseen tunnels"
        ),
    ]
    said = [p for p in parts if p]
    if not said:
        return ""
    return (
        f"{lead} in {' and '.join(said)} (reproduce.comparison_scenes; "
        "lfd run --evaluate full drives every one)"
    )


def _drive_rows(cfg: TunnelConfig, s: dict[str, Any]) -> list[HeadlineRow]:
    rows: list[HeadlineRow] = []
    auto, nf = s.get("training_autonomous"), s.get("training_autonomous_no_flag")
    man = s.get("training_manual")
    if auto:
        rows.append(
            (
                "route completed autonomously (training scenes), collisions",
                f"{of(auto)}, {auto['collisions']}",
                "the robot finished the task independently (paper Fig. 6)",
                f"{cfg.reproduce.decision_hz:g} Hz decisions from {cfg.extract.sonar_window} "
                "averaged scans (settings)"
                + (f"; failed: {'; '.join(auto['failures'][:3])}" if auto["failures"] else ""),
            )
        )
    if nf:
        where = (nf.get("deviations") or nf["failures"])[:3]
        rows.append(
            (
                "the same, model fitted without the flag",
                of(nf),
                "without IE similar states call for different actions (paper Figs. 1-2)",
                (("where the runs first leave the route: " + "; ".join(where))
                 if where else "every run completed the route")
                + _compared_in(s, "autonomous_no_flag"),
            )
        )  # fmt: skip
    if auto and man and auto.get("time_s_mean") is not None:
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


def _unseen_comment(records: list[dict[str, Any]]) -> str:
    """Which unseen tunnels were driven, and where the failures were (from the records)."""
    runs = [
        r for r in records
        if r["kind"] == "generalisation" and r["mode"] == "autonomous" and not r.get("ablation")
    ]  # fmt: skip
    if not runs:
        return "-"
    widths = [r["scene"]["width_m"] for r in runs]
    text = f"widths {min(widths):.2f}-{max(widths):.2f} m"
    failed = [r for r in runs if not r["success"]]
    if failed:
        text += "; failed: " + "; ".join(
            f"{r['name']} ({r['scene']['width_m']:.2f} m wide: {r.get('failure') or r['ended']})"
            for r in failed[:4]
        )
    else:
        text += "; every one completed"
    return text


def _loop_rows(metrics: dict[str, Any], s: dict[str, Any]) -> list[HeadlineRow]:
    rows: list[HeadlineRow] = []
    imp = metrics.get("improve")
    if imp and imp.get("learning_curve"):
        lc = imp["learning_curve"]
        last = imp["rounds"][-1]
        samples = [r["samples"] for r in lc if r.get("samples")]
        n = sum(r["interventions"] for r in lc)
        rows.append(
            (
                "supervisor loop from the initial batch: rounds, interventions, samples",
                f"{'success' if imp['success'] else 'no success'} in round {last['round']}; "
                f"{n} {plural(n, 'intervention')}; samples "
                f"{imp.get('initial_samples', '-')} -> {samples[-1] if samples else '-'}",
                "repeated until the robot finished independently; 610 -> 1271 samples (paper §III)",
                f"{lc[0]['successes']} -> {lc[-1]['successes']} of {lc[-1]['scenes']} scenes; "
                "each correction is a raw log from where the supervisor took over",
            )
        )
    gen = s.get("generalisation_autonomous")
    if gen:
        rows.append(
            (
                "unseen tunnels (other lengths and widths) completed",
                of(gen),
                "the kernel applies to similar domains (paper §IV)",
                _unseen_comment(metrics.get("reproduce", {}).get("scenarios", [])),
            )
        )
    return rows


def _paper_row(s: dict[str, Any]) -> list[HeadlineRow]:
    train, unseen = s.get("training_autonomous_paper"), s.get("generalisation_autonomous_paper")
    if not train:
        return []
    where = (train.get("deviations") or train["failures"])[:2]
    return [
        (
            "the paper's policy alone (GMR speeds -> nearest action), closed loop",
            f"{of(train)} training, {of(unseen) if unseen else '-'} unseen; "
            f"{train['collisions'] + (unseen or {}).get('collisions', 0)} collisions",
            "the robot finished the task independently (paper Fig. 6)",
            (("first off the route: " + "; ".join(where)) if where else "every run completed")
            + _compared_in(s, "autonomous_paper"),
        )
    ]


def tunnel_headline(cfg: TunnelConfig, metrics: dict[str, Any]) -> list[HeadlineRow]:
    """(quantity, ours, seed document, comment) rows of the tunnel report."""
    s = metrics.get("reproduce", {}).get("summary", {})
    return _flag_rows(metrics) + _drive_rows(cfg, s) + _paper_row(s) + _loop_rows(metrics, s)


def _confusion_table(metrics: dict[str, Any]) -> list[Table]:
    clf = metrics.get("fit", {}).get("metrics", {}).get("classifier", {})
    m, actions = clf.get("confusion_train"), clf.get("actions")
    if not m or not actions:
        return []
    total = sum(map(sum, m))
    right = sum(m[i][i] for i in range(len(m)))
    return [
        confusion_table(
            "Action classifier: confusion matrix (training decisions)", actions, m,
            f"{right} of {total} training decisions classified as demonstrated (in sample: "
            "the closed loop above is the held-out test)",
            "demonstrated \\ classified",
        )
    ]  # fmt: skip


def tunnel_tables(metrics: dict[str, Any]) -> list[Table]:
    """Tabulate the classifier's confusion and the closed-loop ablation of the policy."""
    return _confusion_table(metrics) + _ablation_table(metrics)


def _ablation_table(metrics: dict[str, Any]) -> list[Table]:
    s = metrics.get("reproduce", {}).get("summary", {})
    names = [""] + [v for v in _VARIANT_TEXT if v and f"training_autonomous_{v}" in s]
    if len(names) < 3:  # only the shipped policy and the no-flag model: in the headline
        return []
    rows = []
    for v in names:
        key = "autonomous" + (f"_{v}" if v else "")
        train, unseen = s.get(f"training_{key}"), s.get(f"generalisation_{key}")
        if not train:
            continue
        where = (train.get("deviations") or train["failures"])[:1]
        rows.append(
            (
                v or "shipped",
                _VARIANT_TEXT[v],
                of(train),
                of(unseen) if unseen else "-",
                str(train["collisions"] + (unseen or {}).get("collisions", 0)),
                where[0] if where else "-",
            )
        )
    return [
        Table(
            "Policy ablation (closed loop)",
            (
                "variant",
                "what it is",
                "training",
                "unseen",
                "collisions",
                "where training runs first leave the route",
            ),
            rows,
            "Every variant drives the same scenes from the same start poses "
            "(reproduce.variants); the shipped policy is the default."
            + _compared_in(s, f"autonomous_{names[1]}", " Variants driven"),
        )  # fmt: skip
    ]


def tunnel_figures(cfg: TunnelConfig, data: ReportInputs, figdir: Path) -> list[Figure]:
    """Draw the flag's effect, the demonstrated and driven routes, segmentation, the GMM."""
    from lfdpipe.report import figures as F  # matplotlib loads only to draw
    from lfdpipe.tasks.tunnel import figures as TF

    feats = data.features
    out: list[Figure] = []
    if feats is None:
        return out
    out.append(("flag_ambiguity.png", TF.fig_flag_ambiguity(feats, figdir / "flag_ambiguity.png")))
    out.append(("routes.png", TF.fig_tunnel_routes(feats, figdir / "routes.png")))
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
                TF.fig_tunnel_driven(
                    data.rollouts, data.reproduce["scenarios"], cfg.scene.stub_length_m,
                    figdir / "driven_routes.png",
                ),
            )
        )  # fmt: skip
    return out
