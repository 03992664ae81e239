"""The reactive family's part of the supervisor loop: drive, correct where it goes wrong.

Each round every scene - the first ``improve.scenes`` start poses of ``[scene]`` and
``improve.unseen_scenes`` unseen worlds of the layout, driven as ``lfd reproduce``
drives them (same sensor noise) - is driven by the current model and judged by the
closed loop's rules (the route done; with ``reproduce.route``, that sequence of
actions). For up to ``improve.corrections_per_round`` failed scenes the run is repeated
identically with the config's demonstrator (``[operator] kind``, the one ``lfd synth``
records with) watching (:class:`~lfdpipe.tasks.reactive.watch.Watch`); it notes where
the robot's action differs from its own, and the run is repeated once more with the
demonstrator taking over where the first disagreement that matters began
(:func:`~lfdpipe.tasks.reactive.watch.takeover_time`) and driving for
``improve.correction_s``. That run is written as a raw log in the sensor's own message
layout (:class:`~lfdpipe.tasks.reactive.synth.ReactiveLog`): the robot's part and the
demonstrator's, marked in the annotation (``mode``, ``takeover``), ingested like any
demonstration. The rounds are the ``improve`` stage's
(:func:`lfdpipe.stages.improve.supervise`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lfdpipe.executor import map_ordered
from lfdpipe.io.artefacts import ModelMeta
from lfdpipe.io.rollouts import EPOCH_NS
from lfdpipe.io.ros2write import Ros2McapWriter
from lfdpipe.tasks.base import Correction, ImproveContext, Outcome
from lfdpipe.tasks.reactive.config import ReactiveConfig, demonstrator, unseen_scene
from lfdpipe.tasks.reactive.demonstrated import SideWidth
from lfdpipe.tasks.reactive.drive import drive_one
from lfdpipe.tasks.reactive.fit import reactive_meta, training_arrays
from lfdpipe.tasks.reactive.speeds import mean_log_likelihood
from lfdpipe.tasks.reactive.synth import ReactiveLog
from lfdpipe.tasks.reactive.watch import Watch, first_wrong, takeover_time
from lfdpipe.tasks.reactive.windows import at_inputs, model_config, segmented_at
from lfdpipe.tasks.rounds import IMPROVE_DIR

__all__ = ["ReactiveLoop", "loop_scenes", "LoopScene"]


@dataclass(frozen=True)
class LoopScene:
    """One scene of the loop: its name, its world's config, the start, the sensor noise."""

    name: str
    cfg: ReactiveConfig
    start: int
    noise: int


def loop_scenes(cfg: ReactiveConfig) -> list[LoopScene]:
    """Return the loop's scenes: start poses, then unseen worlds (as reproduce names them)."""
    imp = cfg.improve
    starts = len(cfg.scene.geometry.starts)
    n = min(imp.scenes or starts, starts)
    out = [LoopScene(f"start_{i:02d}", cfg, i, i) for i in range(n)]
    for k in range(imp.unseen_scenes):
        world = dataclasses.replace(cfg, scene=unseen_scene(cfg, k))
        out.append(LoopScene(f"unseen_{k:02d}", world, 0, starts + k))
    return out


@dataclass(frozen=True)
class _Policy:
    """What every drive of a round reads from the model (pickled to a worker)."""

    arrays: dict[str, np.ndarray]
    actions: tuple[str, ...]
    side_width: SideWidth | None
    #: the model's inputs: the scans averaged per decision, the decisions remembered
    inputs: tuple[int, int]


@dataclass(frozen=True)
class _Judge:
    scene: LoopScene
    policy: _Policy


def _judge_one(job: _Judge) -> Outcome:
    """Drive one scene; return its outcome (success, failure, the wrong stretch, the end)."""
    sc, p = job.scene, job.policy
    cfg = at_inputs(sc.cfg, *p.inputs)
    rec, rows, _ = drive_one(cfg, p.arrays, p.actions, sc.start, p.side_width, sc.noise)
    ok = bool(rec["success"])
    names = [r["action"] for r in rows]
    driven = [a for k, a in enumerate(names) if k == 0 or a != names[k - 1]]
    route = list(sc.cfg.reproduce.route)
    last = rows[-1] if rows else {"x": float("nan"), "y": float("nan")}
    return {
        "scene": sc.name,
        "success": ok,
        "status": rec["status"],
        "failure": None if ok else rec.get("failure", rec["status"]),
        "wrong_step": None if ok or not route else first_wrong(driven, route),
        "ended_at": None
        if ok
        else {"x": round(last["x"], 3), "y": round(last["y"], 3), "t_s": rec["time_s"]["total"]},
    }


@dataclass(frozen=True)
class _Correct:
    scene: LoopScene
    policy: _Policy
    outcome: Outcome
    round: int
    k: int
    root: Path


def _correct_one(job: _Correct) -> tuple[Correction, Path | None]:
    """Record the demonstrator's correction of one failed scene: its record and its log."""
    sc, p, o = job.scene, job.policy, job.outcome
    cfg, imp = at_inputs(sc.cfg, *p.inputs), sc.cfg.improve
    path = job.root / "corrections" / f"round_{job.round:02d}_{o['scene']}.mcap"
    sup_seed = imp.seed * 1000 + job.round * 10 + job.k
    # each correction's log an hour after the one before it (any seed: the stamps' seconds
    # stay a ROS time)
    t0_ns = EPOCH_NS + (job.round * 10 + job.k) * 3_600_000_000_000
    demo = demonstrator(cfg.operator.kind)
    # 1. the same run, the demonstrator watching: where does the robot go wrong?
    _, run = demo.begin(cfg, np.random.default_rng(sup_seed), sc.start)
    shadow = Watch(run)
    rec, _, _ = drive_one(cfg, p.arrays, p.actions, sc.start, p.side_width, sc.noise, shadow)
    t_d = takeover_time(
        shadow.disagreements, rec["time_s"]["total"], o["wrong_step"], imp.takeover_after_s,
        imp.takeover_late_s,
    )  # fmt: skip
    none: Correction = {"scene": o["scene"], "episode": None, "note": "no takeover"}
    if t_d is None:
        return none, None
    # 2. again, identically, and the demonstrator takes over where it began, logged
    _, run = demo.begin(cfg, np.random.default_rng(sup_seed), sc.start)
    tmp = path.with_name(f".{path.name}.tmp")
    with Ros2McapWriter(tmp) as out:
        log = ReactiveLog(out, np.random.default_rng(sup_seed + 1), t0_ns, cfg)
        watch = Watch(run, t_d, imp.correction_s, log)
        rec, _, _ = drive_one(cfg, p.arrays, p.actions, sc.start, p.side_width, sc.noise, watch)
    if watch.takeover is None:
        tmp.unlink(missing_ok=True)
        return none, None
    tmp.replace(path)
    return {
        "scene": o["scene"],
        "episode": f"{IMPROVE_DIR}/{path.relative_to(job.root)}",
        "takeover": watch.takeover,
        "supervised_s": round(rec["time_s"]["total"] - watch.takeover["t_s"], 2),
        "ended": rec["status"],
    }, path


class ReactiveLoop:
    """The reactive family's part of the supervisor loop.

    A :class:`~lfdpipe.tasks.base.SupervisorLoop`: the scenes of :func:`loop_scenes`, the
    initial data's log-likelihood under the policy's joint GMM.
    """

    def __init__(self, cfg: ReactiveConfig, ctx: ImproveContext) -> None:
        self.cfg = cfg
        self.scenes = loop_scenes(cfg)
        self.root, self.start, self.features = ctx.out, ctx.start, ctx.features
        self._initial: dict[tuple[int, int], np.ndarray] = {}
        self._driven: _Policy | None = None

    def log_likelihood(self, arrays: dict[str, np.ndarray], meta: ModelMeta) -> float:
        """Return the initial data's mean log-likelihood per sample under the policy's GMM.

        The initial data as the model's inputs: at its decision window and context.
        """
        mcfg = model_config(self.cfg, reactive_meta(meta).get("settings"))
        key = (mcfg.extract.window, mcfg.fit.context)
        if key not in self._initial:
            feats = self.features
            if key[0] != self.cfg.extract.window:
                episodes = np.unique(feats["episode_index"].to_numpy())
                feats, _ = segmented_at(mcfg, self.start, episodes)
            self._initial[key] = training_arrays(mcfg, feats)[0]
        return float(mean_log_likelihood(arrays, self._initial[key]))

    def judge(self, arrays: dict[str, np.ndarray], meta: ModelMeta) -> list[Outcome]:
        """Drive every scene with the model's policy; return the outcomes."""
        model = reactive_meta(meta)
        mcfg = model_config(self.cfg, model.get("settings"))
        inputs = (mcfg.extract.window, mcfg.fit.context)
        self._driven = _Policy(arrays, tuple(model["actions"]), model.get("side_width"), inputs)
        jobs = [_Judge(s, self._driven) for s in self.scenes]
        return list(map_ordered(_judge_one, jobs, self.cfg.executor, "scenes"))

    def correct(
        self, failed: list[Outcome], round_index: int
    ) -> list[tuple[Correction, Path | None]]:
        """Record the demonstrator's takeover in each failed scene of the last judgement."""
        if self._driven is None:
            raise RuntimeError("correct() before judge()")
        by_name = {s.name: s for s in self.scenes}
        jobs = [
            _Correct(by_name[o["scene"]], self._driven, o, round_index, k, self.root)
            for k, o in enumerate(failed)
        ]
        return list(map_ordered(_correct_one, jobs, self.cfg.executor, "corrections"))
