"""A plugin task with a supervisor loop: the tiny task, and an operator who corrects it.

The robot commands a speed from one range reading. The operator's rule is
:func:`operator_speed` (proportional to the range, saturating at ``TOP_MPS``); the
initial demonstrations (written by the test) cover ranges 1-2 m only, where the rule is
linear, so the fitted GMR extrapolates a straight line beyond them. A scene is a range
the robot meets (``improve.scenes_m``): it succeeds when the model's speed there (GMR,
range -> speed) is within ``improve.tolerance_mps`` of the operator's. For a failed scene
the operator demonstrates the ranges around it (``improve.window_m``), written as a CSV
log like the demonstrations, unless the scene is beyond what the operator can reach
(``improve.operator_reach_m``): then no correction is recorded. Registered as
``tinyloop`` by ``tests/stages/test_improve_plugin.py``: the ``improve`` stage's driver
runs its rounds, as it runs the tunnel's and the skim's.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy.special import logsumexp
from tinytask import TinyConfig, TinyTask

from lfdpipe.config import Config, ImproveBase
from lfdpipe.models.gmr import GMR, log_gaussian
from lfdpipe.tasks import ImproveContext, SupervisorLoop
from lfdpipe.tasks.rounds import IMPROVE_DIR

#: The operator's top speed (m/s).
TOP_MPS = 1.2


def operator_speed(range_m: np.ndarray) -> np.ndarray:
    """The operator's speed (m/s) at a range (m): 0.3 m/s per metre, at most TOP_MPS."""
    return np.minimum(TOP_MPS, 0.3 * np.asarray(range_m, dtype=np.float64))


def write_log(path: Path, ranges: np.ndarray, rate_hz: float = 20.0) -> None:
    """Write the operator driving through ``ranges`` as the tiny task's CSV log."""
    t = np.arange(len(ranges)) / rate_hz
    rows = ["t,range_m,speed_mps"] + [
        f"{a:.3f},{b:.4f},{c:.4f}"
        for a, b, c in zip(t, ranges, operator_speed(ranges), strict=True)
    ]
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text("\n".join(rows) + "\n")
    tmp.replace(path)


@dataclass(frozen=True)
class TinyImprove(ImproveBase):
    """The scenes the robot meets and what the operator can show."""

    scenes_m: tuple[float, ...] = (1.5, 5.0)
    tolerance_mps: float = field(default=0.1, metadata={"gt": 0.0})
    window_m: float = field(default=1.5, metadata={"gt": 0.0})
    operator_reach_m: float = field(default=8.0, metadata={"gt": 0.0})


@dataclass(frozen=True)
class TinyLoopConfig(TinyConfig):
    """The tiny task's config with its supervisor loop."""

    improve: TinyImprove


class TinyLoop:
    """The tiny task's part of the loop: scenes are ranges, the operator corrects."""

    def __init__(self, cfg: TinyLoopConfig, ctx: ImproveContext) -> None:
        self.cfg = cfg
        self.out = ctx.out
        self.X0 = ctx.features[["range", "speed"]].to_numpy(dtype=np.float64)

    def log_likelihood(self, arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> float:
        """Return the initial data's mean log-likelihood per sample under the GMM."""
        chol = np.linalg.cholesky(arrays["covariances"])
        lp = log_gaussian(self.X0, arrays["means"], chol) + np.log(arrays["weights"])[None, :]
        return float(logsumexp(lp, axis=1).mean())

    def judge(self, arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> list[dict[str, Any]]:
        """Return every scene's outcome: the model's speed against the operator's."""
        gmr = GMR.from_gmm(
            arrays["weights"], arrays["means"], arrays["covariances"], np.array([0]),
            np.array([1]),
        )  # fmt: skip
        scenes = np.asarray(self.cfg.improve.scenes_m, dtype=np.float64)
        ours = gmr.predict_mean(scenes[:, None])[:, 0]
        theirs = operator_speed(scenes)
        tol = self.cfg.improve.tolerance_mps
        return [
            {
                "scene": f"range_{r:g}m",
                "success": bool(abs(a - b) <= tol),
                "failure": None if abs(a - b) <= tol else f"speed {a:.3f} m/s, operator {b:.3f}",
                "range_m": float(r),
            }
            for r, a, b in zip(scenes, ours, theirs, strict=True)
        ]

    def correct(
        self, failed: list[dict[str, Any]], round_index: int
    ) -> list[tuple[dict[str, Any], Path | None]]:
        """Record the operator's drive through the ranges around each failed scene."""
        imp = self.cfg.improve
        out: list[tuple[dict[str, Any], Path | None]] = []
        for o in failed:
            r = o["range_m"]
            if r > imp.operator_reach_m:
                out.append(({"scene": o["scene"], "episode": None, "note": "out of reach"}, None))
                continue
            path = self.out / "corrections" / f"round_{round_index:02d}_{o['scene']}.csv"
            write_log(path, np.linspace(r + imp.window_m, max(0.1, r - imp.window_m), 200))
            episode = f"{IMPROVE_DIR}/{path.relative_to(self.out)}"
            out.append(({"scene": o["scene"], "episode": episode}, path))
        return out


class TinyLoopTask(TinyTask):
    """The tiny task with a supervisor loop (``lfd improve``)."""

    name = "tinyloop"
    description = "the tiny task and an operator who corrects it (test plugin)"
    config_class = TinyLoopConfig
    stages = ("ingest", "extract", "segment", "fit", "improve", "report")

    def improve_inputs(self, cfg: Config) -> list[Path]:
        """Return the initial demonstrations: the CSV logs of ``improve.initial_input``."""
        return sorted(Path(cfg.improve.initial_input).rglob("*.csv"))

    def supervisor(self, cfg: Config, ctx: ImproveContext) -> SupervisorLoop:
        """Return the loop whose operator corrects the speed where the model is wrong."""
        return TinyLoop(self.config(cfg), ctx)
