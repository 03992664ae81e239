"""The dross bath's config sections: the bath, the operator, the scoring, the supervisor.

A frame-skill config whose ``[scene] kind`` is ``dross_bath`` is a :class:`SkimConfig`:
the family's ``[extract]``, ``[skill]``, ``[segment]`` and ``[fit]`` with the cell's
``[scene]``, ``[operator]``, ``[reproduce]`` and ``[improve]``; ``configs/skim.toml``
documents each key.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from lfdpipe.sections import (
    NONNEG,
    POS,
    Config,
    ImproveBase,
    KeyCheck,
    ReportClaims,
    SynthConfig,
)
from lfdpipe.sim.skim_params import SkimOperator, SkimScene
from lfdpipe.tasks.frameskill.config import (
    ArmControl,
    FrameSkillExtract,
    FrameSkillFit,
    FrameSkillSegment,
    Skill,
)

#: The skim cell's task frames and sub-tasks, by name (``[skill]``).
SKIM_FRAMES = ("tp1", "tp2", "tp3")
SKIM_SUBTASKS = ("T1", "T2", "T3")

__all__ = [
    "SKIM_FRAMES",
    "SKIM_SUBTASKS",
    "SkimConfig",
    "SkimSynth",
    "SkimScene",
    "DrossBathScene",
    "SkimOperator",
    "SkimReproduce",
    "SkimImprove",
]


@dataclass(frozen=True)
class DrossBathScene(SkimScene):
    """``[scene]`` of the dross bath (``kind = "dross_bath"``): the bath, strip, bucket, iiwa."""

    kind: str = field(default="dross_bath", metadata={"choices": ("dross_bath",)})


@dataclass(frozen=True)
class SkimReproduce(ArmControl):
    """``lfd reproduce`` (skim): execution speed, safety limits, scenes, the dross budget.

    The arm's control and monitor are the family's (:class:`ArmControl`), with the
    skim's defaults: IK every 5 ticks, the monitor's reach 5 cm, deviations of 1 cm.
    """

    speed_factor: float = field(default=1.2, metadata={"gt": 0.0, "le": 5.0})
    rate_hz: float = field(default=100.0, metadata={"gt": 0.0, "le": 1000.0})
    time_step_s: float = field(default=0.01, metadata={"gt": 0.0, "le": 0.05})
    solver_iterations: int = field(default=10, metadata={"ge": 1, "le": 500})
    ik_every: int = field(default=5, metadata={"ge": 1, "le": 100})
    monitor_reach_m: float = field(default=0.05, metadata=NONNEG)
    deviation_limit: float = field(default=4.0, metadata=POS)
    deviation_min_m: float = field(default=0.01, metadata=NONNEG)
    generalisation_scenes: int = field(default=3, metadata={"ge": 0, "le": 100})
    generalisation_seed: int = field(default=500, metadata=NONNEG)
    budget_s: float = field(default=100.0, metadata={"gt": 0.0, "le": 3600.0})
    budget_scenes: int = field(default=1, metadata={"ge": 0, "le": 20})
    efficiency_per_ball_pct: float = field(default=100.0 / 30.0, metadata=POS)
    spill_penalty_pct: float = field(default=2.0, metadata=NONNEG)
    balls: bool = True
    # join the sub-tasks' reproductions without a jump: the next one starts where the last
    # ended and its offset fades out (smoothstep) as slowly as the cycle's own steps allow
    blend: bool = True
    # the limit sweep's bounds in the bath (the family's sweep_* keys): the raking height's
    # std (mean over the scenes) at most sweep_height_std_max_m (0: unbounded), with
    # sweep_seeds dross layouts (ball seeds) per training scene and value
    sweep_height_std_max_m: float = field(default=0.0, metadata=NONNEG)
    sweep_seeds: int = field(default=1, metadata={"ge": 1, "le": 20})


@dataclass(frozen=True)
class SkimImprove(ImproveBase):
    """``lfd improve``: the weak start and the bucket moves of the scenes."""

    bucket_moves_m: tuple[tuple[float, float, float], ...] = (
        (-0.15, 0.0, 0.0), (0.1, -0.1, 0.0), (0.0, -0.1, 0.0), (-0.12, -0.06, 0.0),
    )  # fmt: skip
    reach_margin_m: float = field(default=0.02, metadata=NONNEG)
    fixed_bucket_demos: int = field(default=0, metadata={"ge": 0, "le": 50})
    fixed_layout: bool = False
    warm_start: bool = False


@dataclass(frozen=True)
class SkimSynth(SynthConfig):
    """``lfd synth``: the two batches, and the supervisor loop's weak start.

    ``weak_start_demos`` demonstrations whose bucket never moves go to
    ``<out>/weak_start``, with the initial batch's seeds: what ``lfd improve`` starts
    from (``improve.initial_input``), recorded once with the sample data instead of in
    every run.
    """

    weak_start_demos: int = field(default=0, metadata={"ge": 0, "le": 1000})


@dataclass(frozen=True)
class SkimConfig(Config):
    """A skim run configuration: the generic one with the skim's sections."""

    synth: SkimSynth
    scene: DrossBathScene
    operator: SkimOperator
    extract: FrameSkillExtract
    segment: FrameSkillSegment
    fit: FrameSkillFit
    reproduce: SkimReproduce
    improve: SkimImprove
    skill: Skill
    report: ReportClaims

    def check(self) -> None:
        """Raise KeyCheck unless ``[skill]`` is the cell's: TP1-TP3 on /tf_static, T1-T3.

        The skim's scenes, operator and scoring place and drive these frames and
        sub-tasks by name; the frame-skill family takes any.
        """
        for key, have, want, what in (
            ("skill.frames", list(self.skill.frames), SKIM_FRAMES, "the skim cell's task frames"),
            ("skill.subtasks", list(self.skill.subtasks), SKIM_SUBTASKS, "the cycle's sub-tasks"),
        ):
            if have != list(want):
                got = ", ".join(have) or "none"
                raise KeyCheck(key, f"must be {', '.join(want)} in order, got {got} ({what})")
        self.reproduce.check_timing(list(self.skill.subtasks))
        for name, src in self.skill.frames.items():
            if not src.tf_child:
                raise KeyCheck(
                    f"skill.frames.{name}",
                    "the skim logs its task frames on /tf_static: name the child frame (tf_child)",
                )
