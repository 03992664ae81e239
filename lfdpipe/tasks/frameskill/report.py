"""The frame-skill report: TP-GMM against the world-frame model on unseen placements."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from lfdpipe.report.document import of
from lfdpipe.tasks.base import Figure, HeadlineRow, ReportInputs
from lfdpipe.tasks.frameskill.config import FrameSkillConfig

__all__ = ["frameskill_headline", "frameskill_figures"]


def _errors(s: dict[str, Any]) -> str:
    return ", ".join(f"{k} {v * 1000:.1f}" for k, v in s["end_error_m_mean"].items())


def frameskill_headline(metrics: dict[str, Any]) -> list[HeadlineRow]:
    """Rows of numbers this run measured."""
    rows: list[HeadlineRow] = []
    rep = metrics.get("reproduce", {})
    summ = rep.get("summary", {})
    tp, world = (
        summ.get("generalisation_autonomous"),
        summ.get("generalisation_autonomous_world_frame"),
    )
    tol = rep.get("tolerance_m", 0.01)
    if tp:
        rows.append(
            (
                f"unseen placements: every sub-task within {tol * 100:g} cm, no collision (TP-GMM)",
                f"{of(tp)}, {tp['collisions']} collisions",
                "-",
                f"mean end error per sub-task (mm): {_errors(tp)}",
            )
        )
    if world:
        rows.append(
            (
                "the same placements, plain GMR in the world frame",
                f"{of(world)}, {world['collisions']} collisions",
                "-",
                f"mean end error per sub-task (mm): {_errors(world)}",
            )
        )
    man = summ.get("training_manual")
    if man:
        rows.append(
            (
                "the demonstrations, scored by the same rule",
                of(man),
                "-",
                f"mean end error per sub-task (mm): {_errors(man)}",
            )
        )
    return rows


def frameskill_figures(cfg: FrameSkillConfig, data: ReportInputs, figdir: Path) -> list[Figure]:
    """Draw the unseen placements' tool paths (top view) for both models, and end errors."""
    from lfdpipe.tasks.frameskill import figures as TF

    out: list[Figure] = []
    rep = data.reproduce or {}
    if data.rollouts is not None and len(data.rollouts) and "scenarios" in rep:
        name = "placements.png"
        out.append((name, TF.fig_frameskill_paths(data.rollouts, rep["scenarios"], figdir / name)))
        name = "end_errors.png"
        cap = TF.fig_frameskill_errors(rep["summary"], rep["tolerance_m"], figdir / name)
        out.append((name, cap))
    return out
