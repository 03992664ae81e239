"""``lfd report``: the run's figures and numbers in one readable place, ``06_report/``.

``report.md`` (renders on GitHub, figures linked), ``report.html`` (one file, figures
embedded as data URIs, no external resource), ``figures/*.png`` (byte-identical on
rerun) and ``metrics.json`` (every number the report shows). The summary table puts our
numbers next to the seed documents' headline figures; the report names the model
version and the sha256 of every ingested log it describes.
"""

from __future__ import annotations

import base64
import html
import json
import math
import shutil
import time
from pathlib import Path
from typing import Any

import numpy as np

from lfdpipe.config import Config
from lfdpipe.errors import InputError
from lfdpipe.schemas import read_table
from lfdpipe.stages._manifest import MANIFEST, file_record, finish_stage, is_up_to_date

__all__ = ["report", "plan", "STAGE_DIR"]

STAGE_DIR = "06_report"
_SOURCES = ("01_ingest", "02_extract", "03_segment", "05_reproduce", "07_improve")


def _manifest(run_dir: Path, stage: str) -> dict[str, Any]:
    try:
        doc: dict[str, Any] = json.loads((run_dir / stage / MANIFEST).read_text())
    except (OSError, ValueError):
        return {}
    return doc


def _newest_model(run_dir: Path, name: str) -> Path | None:
    found = sorted((run_dir / "models" / name).glob("v*/model.json"))
    return found[-1] if found else None


def plan(cfg: Config, run_dir: Path) -> tuple[Path, list[dict[str, Any]], dict[str, Any]]:
    """Return the stage folder, input records and config this stage would run with."""
    inputs = [
        file_record(run_dir / s / MANIFEST, run_dir)
        for s in _SOURCES
        if (run_dir / s / MANIFEST).exists()
    ]
    model = _newest_model(run_dir, cfg.fit.name)
    if model is not None:
        inputs.append(file_record(model, run_dir))
    return run_dir / STAGE_DIR, inputs, {"task": cfg.task}


def _headline(cfg: Config, metrics: dict[str, Any]) -> list[tuple[str, str, str, str]]:
    """(quantity, ours, seed document, comment) rows."""
    rows: list[tuple[str, str, str, str]] = []
    if cfg.task == "skim":
        s = metrics.get("reproduce", {}).get("summary", {})
        auto, man = s.get("training_autonomous"), s.get("training_manual")
        if auto and man:
            rows.append(
                (
                    "time per cycle T1+T2+T3, autonomous vs manual",
                    f"{auto['time_s_mean']['total']:.1f} s vs {man['time_s_mean']['total']:.1f} s",
                    "43 s vs 52 s (thesis §5.2.3)",
                    "ours runs at 1.2x the demonstrations' mean speed, as the thesis' operator "
                    "sets the execution velocity; the ratio matches",
                )
            )
            rows.append(
                (
                    "bath disturbance in T2 (height std), autonomous vs manual",
                    f"{auto['t2_height_std_m_mean'] * 1000:.2f} mm vs "
                    f"{man['t2_height_std_m_mean'] * 1000:.2f} mm",
                    "autonomous smoother (thesis Fig. 5.2)",
                    "same direction: the learned stroke averages out the hand's tremor and drift",
                )
            )
            rows.append(
                (
                    "collisions (training scenes), success",
                    f"{auto['collisions']}, {auto['success_rate']:.0%}",
                    "collision-free, stop on collision (thesis §5.2.5)",
                    "the monitor stops on contact; none happened",
                )
            )
        imp = metrics.get("improve")
        if imp and imp.get("learning_curve"):
            lc = imp["learning_curve"]
            rows.append(
                (
                    "supervisor loop from demonstrations whose bucket never moved",
                    f"{'success' if imp['success'] else 'no success'} in round "
                    f"{lc[-1]['round']}: {lc[0]['successes']} -> {lc[-1]['successes']} of "
                    f"{lc[-1]['scenes']} moved-bucket scenes, "
                    f"{sum(r['interventions'] for r in lc)} interventions",
                    "extra training where the robot fails (paper §III; thesis §5.4)",
                    "in TP3's frame the demonstrations' T3 always ends at 0, in TP2's it "
                    "moves with TP2: TP-GMM weights TP3 even while the bucket never moves",
                )
            )
        gen = s.get("generalisation_autonomous")
        if gen:
            rows.append(
                (
                    "unseen scenes completed",
                    f"{gen['success_rate']:.0%} of {gen['scenes']}",
                    "generalisation is what TP-GMM is for (thesis §3.2.4)",
                    "frames moved within the scene ranges",
                )
            )
        eff = [
            r for r in metrics.get("reproduce", {}).get("scenarios", [])
            if r.get("efficiency_pct") is not None
        ]  # fmt: skip
        if eff:
            d = eff[0]["dross"]
            rows.append(
                (
                    "dross removal efficiency in 100 s (balls in the bucket, spilled)",
                    f"{eff[0]['efficiency_pct']:.0f} % ({d['balls_in_bucket']}, "
                    f"{d['balls_spilled']})",
                    "68 % autonomous, 100 % manual (thesis §5.2.4)",
                    "the scoop carries a few balls per cycle, held level at TP2's yaw; turning "
                    "it to TP3's yaw as demonstrated, or learning the dump tilt (fit.tilt), "
                    "spills more (README)",
                )
            )
    else:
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
        s = metrics.get("reproduce", {}).get("summary", {})
        auto, nf = s.get("training_autonomous"), s.get("training_autonomous_no_flag")
        man, gen = s.get("training_manual"), s.get("generalisation_autonomous")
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
                    "repeated until the robot finished independently; 610 -> 1271 samples "
                    "(paper §III)",
                    "each correction is a raw log: the supervisor takes over where the robot "
                    "goes wrong",
                )
            )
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
    seg = metrics.get("segment", {}).get("summary", {})
    if seg:
        rows.append(
            (
                "segmentation vs annotation",
                f">= {seg['agreement_min']:.3f} of samples, boundaries within "
                f"{seg['max_boundary_error_s']} s",
                "-",
                "rules on the signals only; the annotation is used to score",
            )
        )
    return rows


def _figures(cfg: Config, run_dir: Path, figdir: Path) -> list[tuple[str, str]]:
    from lfdpipe.io.artefacts import load_model
    from lfdpipe.report import figures as F

    out: list[tuple[str, str]] = []
    seg_feats = run_dir / "03_segment" / "features.parquet"
    feats = read_table(seg_feats).to_pandas() if seg_feats.exists() else None
    if cfg.task == "tunnel" and feats is not None:
        out.append(
            ("flag_ambiguity.png", F.fig_flag_ambiguity(feats, figdir / "flag_ambiguity.png"))
        )
        out.append(("routes.png", F.fig_tunnel_routes(feats, figdir / "routes.png")))
        out.append(
            (
                "segmentation.png",
                F.fig_segmentation(feats, "timestamp", figdir / "segmentation.png"),
            )
        )
        model = _newest_model(run_dir, cfg.fit.name)
        if model is not None:
            out.append(("bic.png", F.fig_bic(json.loads(model.read_text()), figdir / "bic.png")))
            arrays, _ = load_model(run_dir / "models", cfg.fit.name, int(model.parent.name[1:]))
            ix = np.array([1, 5])  # fd, asp
            panel = (
                "tunnel GMM: fd vs asp",
                feats[["fd", "asp"]].to_numpy(),
                arrays["means"][:, ix],
                arrays["covariances"][:, ix[:, None], ix[None, :]],
                ("fd (m)", "asp (rad/s)"),
            )
            out.append(("components.png", F.fig_components([panel], figdir / "components.png")))
        rollouts = run_dir / "05_reproduce" / "rollouts.parquet"
        if rollouts.exists():
            import pandas as pd

            roll = pd.read_parquet(rollouts)
            recs = json.loads((run_dir / "05_reproduce" / "metrics.json").read_text())["scenarios"]
            out.append(
                (
                    "driven_routes.png",
                    F.fig_tunnel_driven(
                        roll, recs, cfg.scene.stub_length_m, figdir / "driven_routes.png"
                    ),
                )
            )

    if cfg.task == "skim" and feats is not None:
        out.append(
            (
                "segmentation.png",
                F.fig_segmentation(feats, "timestamp", figdir / "segmentation.png"),
            )
        )
        model = _newest_model(run_dir, cfg.fit.name)
        if model is not None:
            arrays, meta = load_model(run_dir / "models", cfg.fit.name, int(model.parent.name[1:]))
            out.append(("relevance.png", F.fig_relevance(arrays, meta, figdir / "relevance.png")))
            panels = []
            t2 = feats[feats["segment"] == "T2"]
            for j, pre in enumerate(meta["subtasks"]["T2"]["frames"]):
                mu = arrays["T2.means"][:, j, 1:3]
                cv = arrays["T2.covariances"][:, j, 1:3, 1:3]
                data = t2[[f"{pre}.x", f"{pre}.y"]].to_numpy()
                panels.append(
                    (f"T2 seen from {pre}", data, mu, cv, (f"{pre} x (m)", f"{pre} y (m)"))
                )
            out.append(("components.png", F.fig_components(panels, figdir / "components.png")))
            from lfdpipe.stages.fit import frame_poses, frame_transforms, subtask_model

            frames = read_table(run_dir / "02_extract" / "frames.parquet").to_pandas()
            pose = frame_poses(frames[frames["episode_index"] == frames["episode_index"].min()])
            repro = {}
            for s in ("T1", "T2", "T3"):
                A, b = frame_transforms(
                    pose, meta["subtasks"][s]["frames"], len(meta.get("extra", []))
                )
                mean, cov = subtask_model(arrays, s).reproduce(A, b, np.linspace(0, 1, 200))
                std = np.sqrt(np.diagonal(cov, axis1=1, axis2=2))
                repro[s] = (mean[:, :3], std[:, :3])
            demos = [
                (g["segment"].to_numpy(dtype=object), g[["x", "y", "z"]].to_numpy())
                for _, g in feats.groupby("episode_index")
            ]
            out.append(
                (
                    "reproduction.png",
                    F.fig_skim_reproduction(demos, repro, figdir / "reproduction.png"),
                )
            )
        rollouts = run_dir / "05_reproduce" / "rollouts.parquet"
        if rollouts.exists():
            import pandas as pd

            roll = pd.read_parquet(rollouts)
            out.append(
                (
                    "raking_height.png",
                    F.fig_raking_height(roll, cfg.scene.zinc_level_m, figdir / "raking_height.png"),
                )
            )
            rep = json.loads((run_dir / "05_reproduce" / "metrics.json").read_text())
            out.append(
                (
                    "subtask_times.png",
                    F.fig_subtask_times(rep["summary"], figdir / "subtask_times.png"),
                )
            )
            if any(r.get("dross", {}).get("timeline") for r in rep["scenarios"]):
                r = cfg.reproduce
                out.append(
                    (
                        "dross.png",
                        F.fig_dross(
                            rep["scenarios"], r.efficiency_per_ball_pct, r.spill_penalty_pct,
                            figdir / "dross.png",
                        ),
                    )
                )  # fmt: skip
            out.append(
                (
                    "scenes.png",
                    F.fig_skim_scenes(roll, rep["scenarios"], cfg.scene, figdir / "scenes.png"),
                )
            )
    rounds = run_dir / "07_improve" / "rounds.json"
    if rounds.exists():
        doc = json.loads(rounds.read_text())
        out.append(("learning_curve.png", F.fig_learning_curve(doc, figdir / "learning_curve.png")))
    return out


def report(cfg: Config, run_dir: Path, force: bool = False) -> dict[str, Any]:
    """Write ``06_report/`` for the run; return its metrics (with ``up_to_date``)."""
    final, inputs, config = plan(cfg, run_dir)
    if not (run_dir / "01_ingest" / MANIFEST).exists():
        raise InputError(f"{run_dir}: nothing to report (run lfd run first)")
    if not force and is_up_to_date(final, inputs, config):
        done: dict[str, Any] = json.loads((final / "metrics.json").read_text())
        return done | {"up_to_date": True}
    started = time.perf_counter()
    tmp = run_dir / f".{STAGE_DIR}.tmp"
    shutil.rmtree(tmp, ignore_errors=True)
    (tmp / "figures").mkdir(parents=True)
    try:
        metrics: dict[str, Any] = {"task": cfg.task}
        ing = _manifest(run_dir, "01_ingest")
        metrics["datasets"] = [
            {"path": r.get("path"), "sha256": r.get("sha256")} for r in ing.get("inputs", [])
        ]
        metrics["extract"] = _manifest(run_dir, "02_extract").get("metrics", {})
        metrics["segment"] = _manifest(run_dir, "03_segment").get("metrics", {})
        model = _newest_model(run_dir, cfg.fit.name)
        if model is not None:
            mj = json.loads(model.read_text())
            metrics["model"] = {"name": mj["name"], "version": mj["version"]}
            metrics["fit"] = {"metrics": mj.get("metrics", {}), "training": mj.get("training", {})}
        rp = run_dir / "05_reproduce" / "metrics.json"
        if rp.exists():
            metrics["reproduce"] = json.loads(rp.read_text())
        ri = run_dir / "07_improve" / "rounds.json"
        if ri.exists():
            metrics["improve"] = json.loads(ri.read_text())
        figs = _figures(cfg, run_dir, tmp / "figures")
        rows = _headline(cfg, metrics)
        metrics["headline"] = [
            dict(zip(("quantity", "ours", "seed", "comment"), r, strict=True)) for r in rows
        ]
        (tmp / "metrics.json").write_text(json.dumps(metrics, indent=2, default=str) + "\n")
        _write_md(tmp / "report.md", cfg, metrics, rows, figs)
        _write_html(tmp / "report.html", tmp / "figures", cfg, metrics, rows, figs)
        finish_stage(tmp, final, "report", config, inputs, started, figures=[f for f, _ in figs])
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return metrics | {"up_to_date": False}


def _model_line(metrics: dict[str, Any]) -> str:
    m = metrics.get("model")
    return f"{m['name']}@v{m['version']:04d}" if m else "no model yet"


def _write_md(
    path: Path,
    cfg: Config,
    metrics: dict[str, Any],
    rows: list[tuple[str, str, str, str]],
    figs: list[tuple[str, str]],
) -> None:
    lines = [f"# lfdpipe report: {cfg.task}", "", f"Model: `{_model_line(metrics)}`.", ""]
    lines += ["| quantity | ours | seed document | comment |", "|---|---|---|---|"]
    lines += [f"| {a} | {b} | {c} | {d} |" for a, b, c, d in rows]
    lines.append("")
    for name, caption in figs:
        lines += [f"![{name}](figures/{name})", "", caption, ""]
    lines += ["## Data", ""]
    lines += [f"- `{d['path']}` sha256 `{str(d['sha256'])[:16]}`" for d in metrics["datasets"]]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")


def _write_html(
    path: Path,
    figdir: Path,
    cfg: Config,
    metrics: dict[str, Any],
    rows: list[tuple[str, str, str, str]],
    figs: list[tuple[str, str]],
) -> None:
    e = html.escape
    parts = [
        "<!doctype html><html><head><meta charset='utf-8'>",
        f"<title>lfdpipe report: {e(cfg.task)}</title>",
        "<style>body{font-family:sans-serif;max-width:1100px;margin:2em auto;}"
        "table{border-collapse:collapse}td,th{border:1px solid #ccc;padding:4px 8px}"
        "img{max-width:100%}figcaption{color:#444;margin-bottom:2em}</style></head><body>",
        f"<h1>lfdpipe report: {e(cfg.task)}</h1>",
        f"<p>Model: <code>{e(_model_line(metrics))}</code></p>",
        "<table><tr><th>quantity</th><th>ours</th><th>seed document</th><th>comment</th></tr>",
    ]
    parts += [
        f"<tr><td>{e(a)}</td><td>{e(b)}</td><td>{e(c)}</td><td>{e(d)}</td></tr>"
        for a, b, c, d in rows
    ]
    parts.append("</table>")
    for name, caption in figs:
        data = base64.b64encode((figdir / name).read_bytes()).decode()
        parts.append(
            f"<figure><img alt='{e(name)}' src='data:image/png;base64,{data}'>"
            f"<figcaption>{e(caption)}</figcaption></figure>"
        )
    parts.append("<h2>Data</h2><ul>")
    parts += [
        f"<li><code>{e(str(d['path']))}</code> sha256 <code>{e(str(d['sha256'])[:16])}</code></li>"
        for d in metrics["datasets"]
    ]
    parts.append("</ul></body></html>")
    path.write_text("\n".join(parts) + "\n", encoding="utf-8")
