"""The skim report: the dross bath's headline rows and plots (its claims: ``[report.claims]``)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from lfdpipe.report.document import of, plural
from lfdpipe.report.metrics import RunMetrics
from lfdpipe.tasks.base import Figure, HeadlineRow, ReportInputs
from lfdpipe.tasks.frameskill.report import cycle_row, model_figures, timing_comment, timing_rows
from lfdpipe.tasks.rounds import loop_row
from lfdpipe.tasks.skim.config import SKIM_SUBTASKS, SkimConfig
from lfdpipe.tasks.skim.scoring import (
    Dross,
    SkimGroup,
    SkimScenario,
    SkimTiming,
    skim_metrics,
)

__all__ = ["skim_headline", "skim_figures"]


def _cycle_rows(
    auto: SkimGroup, man: SkimGroup, timing: SkimTiming | None,
    speed_factor: float | None,
) -> list[HeadlineRow]:  # fmt: skip
    t_auto, t_man = auto["time_s_mean"]["total"], man["time_s_mean"]["total"]
    retimed = timing is not None and timing.get("source") == "time_optimal"
    note = timing_comment(
        {"speed_factor": speed_factor} if timing is None else timing, retimed
    )  # fmt: skip
    # the manual baseline replayed in fewer scenes (reproduce.manual_scenes): say so
    fewer = (
        f"; manual: the demonstrations of {man['scenes']} of the {auto['scenes']} training "
        "scenes replayed (reproduce.manual_scenes)"
        if man["scenes"] < auto["scenes"]
        else ""
    )
    h_auto, h_man = auto["t2_height_std_m_mean"], man["t2_height_std_m_mean"]
    n_dev = auto.get("deviation_warnings", 0)
    rows: list[HeadlineRow] = [
        cycle_row(t_auto, t_man, auto["scenes"], man["scenes"], SKIM_SUBTASKS, note)
    ]
    if "tracking_max_m" in auto:
        rows.append(
            (
                "tracking (training scenes): largest distance executed to commanded",
                f"{auto['tracking_max_m'] * 1000:.1f} mm, {n_dev} deviation "
                f"{plural(n_dev, 'warning')}",
                "-",
                f"joints held to their velocity limits, peak use {auto['joint_speed_use_max']:.0%}",
            )
        )
    return rows + [
        (
            "bath disturbance in T2 (height std), autonomous vs manual",
            f"{h_auto * 1000:.2f} mm vs {h_man * 1000:.2f} mm",
            "-",
            (
                "autonomous smoother, as in the thesis"
                if h_auto < h_man
                else "autonomous not smoother: differs from the thesis"
            )
            + fewer,
        ),
        (
            "collisions (training scenes), success",
            f"{auto['collisions']}, {of(auto)}",
            "-",
            f"{auto['collisions']} collision {plural(auto['collisions'], 'stop')} and "
            f"{n_dev} deviation {plural(n_dev, 'warning')} in {auto['scenes']} scenes",
        ),
    ]


def _loop_rows(
    metrics: RunMetrics, runs: Sequence[SkimScenario], gen: SkimGroup | None
) -> list[HeadlineRow]:
    rows = loop_row(
        metrics.get("improve"), "demonstrations whose bucket never moved", "moved-bucket scenes",
        "intervention",
    )  # fmt: skip
    if gen:
        failed = [
            r["name"] for r in runs
            if r["kind"] == "generalisation" and r["mode"] == "autonomous" and not r["success"]
        ]  # fmt: skip
        rows.append(
            (
                "unseen scenes completed",
                of(gen),
                "-",
                ("failed: " + ", ".join(failed)) if failed else "every one completed",
            )
        )
    return rows


def _dross_rows(records: Sequence[SkimScenario]) -> list[HeadlineRow]:
    eff = [r for r in records if r.get("efficiency_pct") is not None]
    if not eff:
        return []
    # per mode, each scored run's efficiency and dross
    by_mode: dict[str, list[tuple[float, Dross]]] = {}
    for r in eff:
        by_mode.setdefault(r["mode"], []).append((r["efficiency_pct"], r["dross"]))
    # the demonstrations replayed open loop, kept with the manual (closed-loop) records
    replayed = [(p["efficiency_pct"], p["dross"]) for r in eff if (p := r.get("replay"))]
    if replayed:
        by_mode["replayed"] = replayed
    parts = []
    for mode, rs in by_mode.items():
        pct = np.array([e for e, _ in rs])
        balls = sum(d["balls_in_bucket"] for _, d in rs)
        spilled = sum(d["balls_spilled"] for _, d in rs)
        spread = f" ± {pct.std():.0f}" if len(rs) > 1 else ""
        parts.append(
            f"{mode} {pct.mean():.0f}{spread} % ({balls} in, {spilled} spilled; "
            f"{len(rs)} {plural(len(rs), 'scene')})"
        )
    scored = sorted({r["name"] for r in eff})
    every = {r["name"] for r in records}
    where = (
        f"every one of the {len(every)} scenes"
        if set(scored) == every
        else f"{len(scored)} of {len(every)} scenes ({', '.join(scored)})"
    )
    return [
        (
            "dross removal efficiency in 100 s (balls in the bucket, spilled)",
            "; ".join(parts),
            "-",
            f"scored in {where}; mean ± std over the scenes; manual is the simulated "
            "operator in closed loop (it sees the dross and the scoop), replayed the "
            "demonstrations repeated open loop",
        )
    ]


def skim_headline(metrics: RunMetrics) -> list[HeadlineRow]:
    """(quantity, ours, seed document, comment) rows of the skim report."""
    rep = skim_metrics(metrics.get("reproduce"))
    if rep is None:  # not reproduced: nothing measured to show
        return []
    s = rep.get("summary", {})
    records = rep.get("scenarios", [])
    auto, man = s.get("training_autonomous"), s.get("training_manual")
    rows = (
        _cycle_rows(auto, man, rep.get("timing"), rep.get("speed_factor")) if auto and man else []
    )
    runs = [r for r in records if r["mode"] == "autonomous"]
    rows += timing_rows(runs, "the joint and task limits")
    gen = s.get("generalisation_autonomous")
    return rows + _loop_rows(metrics, records, gen) + _dross_rows(records)


def _rollout_figures(cfg: SkimConfig, data: ReportInputs, figdir: Path) -> list[Figure]:
    """Raking height, time per sub-task, dross over the budget, every scene from above."""
    from lfdpipe.tasks.skim import figures as TF  # matplotlib loads only to draw

    roll, rep = data.rollouts, skim_metrics(data.reproduce)
    if roll is None or rep is None:
        return []
    summ, records = rep.get("summary", {}), rep.get("scenarios", [])
    out: list[Figure] = [
        (
            "raking_height.png",
            TF.fig_raking_height(roll, cfg.scene.zinc_level_m, figdir / "raking_height.png"),
        ),
        ("subtask_times.png", TF.fig_subtask_times(summ, figdir / "subtask_times.png")),
    ]
    sweep = (rep.get("timing") or {}).get("sweep")
    if sweep:
        group = summ.get("training_manual")
        man = group["time_s_mean"].get("total") if group else None
        out.append(("sweep.png", TF.fig_sweep(sweep, man, figdir / "sweep.png")))
    timed = [r for r in records if r["mode"] == "autonomous" and r.get("timing")]
    if timed:
        out.append(("retimed_speed.png", _speed_figure(cfg, roll, timed[0], figdir)))
    if any("dross" in r and r["dross"]["timeline"] for r in records):
        r = cfg.reproduce
        out.append(
            (
                "dross.png",
                TF.fig_dross(
                    records, r.efficiency_per_ball_pct, r.spill_penalty_pct,
                    figdir / "dross.png",
                ),
            )
        )  # fmt: skip
    out.append(("scenes.png", TF.fig_skim_scenes(roll, records, cfg.scene, figdir / "scenes.png")))
    return out


def _speed_figure(cfg: SkimConfig, roll: pd.DataFrame, rec: SkimScenario, figdir: Path) -> str:
    """Draw the tool's speed along the first retimed scene's commanded path, with its limits."""
    from lfdpipe.tasks.frameskill.figures import fig_retimed_speed

    g = roll[(roll["scenario"] == rec["name"]) & (roll["mode"] == "autonomous")]
    limits = {k: vars(v) for k, v in cfg.reproduce.tool_limits.items()}
    return fig_retimed_speed(
        g["t_s"].to_numpy(dtype=float), g[["cmd_x", "cmd_y", "cmd_z"]].to_numpy(dtype=float),
        [str(x) for x in g["subtask"]], limits, rec["timing"], rec["name"],
        figdir / "retimed_speed.png",
    )  # fmt: skip


def skim_figures(cfg: SkimConfig, data: ReportInputs, figdir: Path) -> list[Figure]:
    """Draw the frame-skill family's model figures and the rollouts' figures."""
    return model_figures(data, figdir) + _rollout_figures(cfg, data, figdir)
