"""The ``Task`` contract: the hooks a task fills, and the records they exchange with stages.

A task is one robot, its sensors and its skill. The stage shells (:mod:`lfdpipe.stages`)
own everything a stage does for every task - finding inputs, the up-to-date check, the
temporary folder and atomic swap, schema checks, the manifest - and call the task's
hooks for the parts that differ, as scikit-learn's ``BaseMixture.fit_predict`` drives
``_initialize`` and ``_m_step``. A new task subclasses :class:`Task`, fills the hooks of
the stages it supports (:attr:`Task.stages`) and is found by name in the registry
(:mod:`lfdpipe.tasks.registry`), which also reads the ``lfdpipe.tasks`` entry-point
group.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar, Generic, Never, Protocol, TypeVar, cast

import numpy as np
import pandas as pd
import pyarrow as pa

from lfdpipe._configload import to_plain
from lfdpipe.documents import Json
from lfdpipe.errors import ConfigError, InputError
from lfdpipe.io.artefacts import ModelMeta, Parent
from lfdpipe.io.episode import EpisodeSignals
from lfdpipe.io.lerobot import LeRobotFeatures
from lfdpipe.io.signals import IngestContext
from lfdpipe.report.document import Table
from lfdpipe.report.metrics import Correction, Outcome, ReproduceMetrics, RunMetrics
from lfdpipe.schemas import SegmentRow
from lfdpipe.sections import Config
from lfdpipe.segment.agreement import SegmentScore

__all__ = [
    "Task",
    "EpisodeFeatures",
    "Segmentation",
    "ReproduceContext",
    "ImproveContext",
    "SupervisorLoop",
    "Policy",
    "Shadow",
    "ReportInputs",
    "Outcome",
    "Correction",
    "SynthRecord",
    "SynthBatch",
    "HeadlineRow",
    "Figure",
    "Table",
    "ALL_STAGES",
]

C = TypeVar("C", bound=Config)

#: Every stage a task can support, in pipeline order.
ALL_STAGES = ("ingest", "extract", "segment", "fit", "reproduce", "improve", "report")

#: One row of the report's headline table: quantity, ours, seed document, comment.
HeadlineRow = tuple[str, str, str, str]
#: One report figure: file name under ``figures/`` and its caption.
Figure = tuple[str, str]
#: A progress callback: one short line of what is happening.
Progress = Callable[[str], None]


@dataclass
class EpisodeFeatures:
    """What the ``features`` hook returns for one episode.

    Attributes
    ----------
    table : DataFrame
        One row per sample on the task clock: ``frame_index``, ``timestamp`` (s from the
        episode start), ``t_ns`` and the task's feature columns.
    stats : dict
        The episode's entry in the extract manifest (gaps, samples, ...).
    frames : dict of str to ndarray of shape (7,)
        Task frames seen in the episode, prefix -> [x, y, z, qw, qx, qy, qz] (frame-skill
        tasks; written to ``frames.parquet``). Empty for tasks without frames.
    frame_names : dict of str to str
        Prefix -> frame name (the ``/tf_static`` child frame) of each entry of ``frames``.
    """

    table: pd.DataFrame
    stats: dict[str, Json]
    frames: dict[str, np.ndarray] = field(default_factory=dict)
    frame_names: dict[str, str] = field(default_factory=dict)


@dataclass
class Segmentation:
    """What the ``segment`` hook returns for all episodes.

    Attributes
    ----------
    segments : list of dict
        Rows of ``segments.parquet`` (``episode_index, segment_index, label,
        action_index, start_frame, end_frame, start_s, end_s, method``).
    labels : ndarray of shape (n_samples,)
        The segment label of every feature row.
    action_index : ndarray of shape (n_samples,)
        The 1-based segment number of every feature row within its episode.
    columns : dict of str to ndarray of shape (n_samples,)
        Extra per-row columns the task adds (skim: ``phase``).
    episodes : dict
        Per-episode scores against the annotation, for the manifest.
    """

    segments: list[SegmentRow]
    labels: np.ndarray
    action_index: np.ndarray
    columns: dict[str, np.ndarray] = field(default_factory=dict)
    episodes: dict[str, SegmentScore] = field(default_factory=dict)


@dataclass(frozen=True)
class ReproduceContext:
    """What the ``reproduce`` hook gets: the model, the training data and where to write."""

    run_dir: Path
    out: Path
    model_name: str
    arrays: dict[str, np.ndarray]
    meta: ModelMeta
    features: pd.DataFrame
    gui: bool = False


@dataclass(frozen=True)
class ImproveContext:
    """What the ``supervisor`` hook gets: the run, the loop's folder, and its round 0.

    ``start`` is round 0's stage folder (the initial logs ingested, extracted and
    segmented: ``02_extract/``, ``03_segment/``), ``initial`` those logs, ``features``
    their segmented features and ``arrays``/``meta`` the model the loop starts from.
    """

    run_dir: Path
    out: Path
    start: Path
    initial: list[Path]
    features: pd.DataFrame
    arrays: dict[str, np.ndarray]
    meta: ModelMeta
    progress: Progress | None = None


Obs = TypeVar("Obs", contravariant=True)
Dec = TypeVar("Dec", covariant=True)


class Policy(Protocol[Obs, Dec]):
    """A fitted model that drives: :meth:`reset` before a run, :meth:`act` per observation.

    A family's runtime (``lfdpipe.policy.load_policy`` gives it) is the object its closed
    loop drives with, so what ``lfd reproduce`` measured is what the robot runs.
    """

    def reset(self) -> None:
        """Forget the last run: the next :meth:`act` starts a new one."""
        ...

    def act(self, observation: Obs) -> Dec:
        """Take one observation; return the decision in force after it."""
        ...


@dataclass(frozen=True)
class Shadow:
    """A policy run along logs without acting (``lfd act``): per decision, and in sum.

    ``rows``: one per decision, what the policy would have done beside what the
    operator did; ``summary``: the agreement (per action or sub-task) and where they
    part; ``tables``: the report's section (``lfd report`` adds it).
    """

    rows: pd.DataFrame
    summary: Mapping[str, object]  # the family's TypedDict, written as JSON
    tables: list[Table]


class SupervisorLoop(Protocol):
    """A task's part of the supervisor loop; the ``improve`` stage drives the rounds.

    Each round the stage loads the current model and calls :meth:`judge`; when a scene
    failed it calls :meth:`correct` for up to ``improve.corrections_per_round`` of them,
    adds the correction logs to the data, updates the model and checks it with
    :meth:`log_likelihood` (the initial data's mean log-likelihood per sample).
    """

    def log_likelihood(self, arrays: dict[str, np.ndarray], meta: ModelMeta) -> float:
        """Return the initial data's mean log-likelihood per sample under a model."""
        ...

    def judge(self, arrays: dict[str, np.ndarray], meta: ModelMeta) -> list[Outcome]:
        """Drive every scene with the model; return each one's outcome.

        An outcome holds at least ``scene`` and ``success``, and for a failure what
        went wrong and where.
        """
        ...

    def correct(
        self, failed: list[Outcome], round_index: int
    ) -> list[tuple[Correction, Path | None]]:
        """Record the supervisor's correction of each failed scene of the last judgement.

        Returns per scene its record in ``rounds.json`` (``episode``: the log, None when
        none could be recorded) and the raw log written (None when none).
        """
        ...


@dataclass(frozen=True)
class ReportInputs:
    """What the report's figure hook draws from; each part None when not yet made."""

    run_dir: Path
    features: pd.DataFrame | None
    model: tuple[dict[str, np.ndarray], ModelMeta] | None
    rollouts: pd.DataFrame | None
    reproduce: ReproduceMetrics | None


@dataclass(frozen=True)
class SynthBatch:
    """One folder of ``lfd synth``'s output: ``demos`` logs, seeds from ``seed``.

    ``cfg`` is the config its demonstrations are recorded with (a scene of its own: the
    skim's weak start keeps the bucket still); ``note`` says what the batch is for, in
    the dataset's README.
    """

    name: str
    demos: int
    seed: int
    cfg: Config
    note: str = ""


@dataclass(frozen=True)
class SynthRecord:
    """What recording one simulated demonstration produced."""

    duration_s: float
    messages: dict[str, int]
    collisions: int
    detail: Mapping[str, object]


class Task(ABC, Generic[C]):
    """One task: its config sections and the hooks the stage shells call.

    Subclasses set :attr:`name`, :attr:`config_class` and :attr:`description`, and fill
    the hooks of every stage in :attr:`stages`. Hooks receive the generic
    :class:`~lfdpipe.config.Config`; :meth:`config` narrows it to the task's own class.
    """

    #: The name a config's ``task`` key selects.
    name: ClassVar[str]
    #: One line for ``lfd tasks``.
    description: ClassVar[str] = ""
    #: The task's config class (a :class:`~lfdpipe.config.Config` subclass).
    config_class: ClassVar[type[Config]]
    #: The stages this task supports; the others are ``n/a`` in ``lfd run``/``status``.
    stages: ClassVar[tuple[str, ...]] = ALL_STAGES
    #: Config sections a stage depends on beyond its own (reproduce: the scene ...).
    depends: ClassVar[Mapping[str, tuple[str, ...]]] = {}
    #: The extract table's pyarrow schema, and whether extra columns may follow it.
    features_schema: ClassVar[pa.Schema]
    features_extra: ClassVar[bool] = False

    def config(self, cfg: Config) -> C:
        """Return ``cfg`` as this task's config class.

        Raises
        ------
        ConfigError
            When ``cfg`` belongs to another task.
        """
        if not isinstance(cfg, self.config_class):
            raise ConfigError(
                f"task {self.name!r} got a config of task {cfg.task!r} "
                f"({type(cfg).__name__}, expected {self.config_class.__name__})"
            )
        return cast(C, cfg)

    def config_class_for(self, data: Mapping[str, object]) -> type[Config]:
        """Return the class a config file of this task is built as, from its tables.

        The default is :attr:`config_class`; a family whose sections depend on one of
        its keys (the frame-skill family's ``[scene] kind``) picks the class here.

        Raises
        ------
        KeyCheck
            Naming the key, when it names no class the task knows.
        """
        return self.config_class

    def plugins(self) -> dict[str, list[str]]:
        """Return the registered plugins a config picks by name, per key (``lfd tasks``).

        The reactive family's ``sensor.kind``, ``scene.layout`` and ``operator.kind``;
        the frame-skill family's ``scene.kind`` (its cells). None by default.
        """
        return {}

    def supports(self, stage: str, cfg: Config | None = None) -> bool:
        """Whether the task has this stage (with ``cfg``: whether that config runs it)."""
        return stage in self.stages

    def stage_config(self, stage: str, cfg: Config) -> dict[str, Json]:
        """Return the config values ``stage`` depends on beyond its own section.

        The default serialises the sections named in :attr:`depends`; a task may narrow
        this to single keys (the tunnel's ingest depends on the sonar geometry only).
        """
        return {s: to_plain(getattr(cfg, s)) for s in self.depends.get(stage, ())}

    def extra_inputs(self, cfg: Config, stage: str, run_dir: Path) -> list[Path]:
        """Return files beyond the stage's usual inputs whose change makes it stale.

        Only ``segment`` asks (its usual inputs are ``02_extract``'s tables): a task
        that segments signals of ``01_ingest`` names them here.
        """
        return []

    # ingest ------------------------------------------------------------------------
    def ingest_context(self, cfg: Config) -> IngestContext:
        """Return what the signal flatteners need beyond the messages (default: nothing)."""
        return IngestContext()

    # extract -----------------------------------------------------------------------
    @abstractmethod
    def features(self, cfg: Config, episode: EpisodeSignals) -> EpisodeFeatures:
        """Compute one episode's feature rows on the task clock (pure: tables in, out).

        Raises
        ------
        InputError
            Naming the episode, for data the task cannot use.
        """

    def extract_metrics(self, cfg: Config, features: pd.DataFrame) -> dict[str, object]:
        """Return task metrics over all episodes' features for the extract manifest."""
        return {}

    # segment -----------------------------------------------------------------------
    @abstractmethod
    def segment(
        self, cfg: Config, run_dir: Path, features: pd.DataFrame, episode_ids: dict[int, str]
    ) -> Segmentation:
        """Cut every episode of ``features`` into labelled segments."""

    # fit ---------------------------------------------------------------------------
    @abstractmethod
    def fit(
        self, cfg: Config, run_dir: Path, features: pd.DataFrame, parent: Parent | None
    ) -> tuple[dict[str, np.ndarray], ModelMeta]:
        """Fit the model on the segmented features; return its arrays and metadata.

        The metadata describes the model (``kind``, ``family`` and the task's own keys:
        its TypedDict, a :class:`~lfdpipe.io.artefacts.ModelMeta`); ``parent`` is the
        stored model an update warm-starts from, or None.
        """

    # reproduce, improve ------------------------------------------------------------
    def reproduce(
        self, cfg: Config, ctx: ReproduceContext
    ) -> tuple[ReproduceMetrics, dict[str, object]]:
        """Reproduce and score every scene into ``ctx.out``.

        Writes ``rollouts.parquet``, ``events.parquet``, ``metrics.json`` and
        ``repro.mcap``; returns the metrics and the extra manifest fields.
        """
        raise InputError(f"task {self.name!r} has no reproduce stage")

    def improve_inputs(self, cfg: Config) -> list[Path]:
        """Return the raw logs the improve stage starts from (for its up-to-date check)."""
        return sorted(Path(cfg.improve.initial_input).rglob("*.mcap"))

    def improve_source(self, cfg: Config) -> str:
        """Say where the improve stage's initial data come from (for ``lfd run``)."""
        return f"{cfg.improve.initial_input} (improve.initial_input)"

    def improve_logs(self, cfg: Config, out: Path) -> list[Path]:
        """Return the raw logs the supervisor loop starts from (it builds in ``out``).

        The default: the ``.mcap`` logs of ``improve.initial_input``; a task may record
        its own weak start into ``out`` here.
        """
        return self.improve_inputs(cfg)

    def supervisor(self, cfg: Config, ctx: ImproveContext) -> SupervisorLoop:
        """Return the task's part of the supervisor loop (:class:`SupervisorLoop`)."""
        raise InputError(f"task {self.name!r} has no improve stage")

    def policy(
        self, cfg: Config, arrays: dict[str, np.ndarray], meta: ModelMeta
    ) -> Policy[Never, object]:
        """Return the fitted model as the policy that drives (``lfdpipe.policy``).

        Its observation type is the family's own (a scan, a tool pose with its frames).
        """
        raise InputError(f"{self.name!r} has no policy runtime (lfdpipe.policy, lfd act)")

    def shadow(
        self, cfg: Config, arrays: dict[str, np.ndarray], meta: ModelMeta,
        episodes: list[EpisodeSignals],
    ) -> Shadow:  # fmt: skip
        """Run the policy along ingested episodes as if it drove (``lfd act``)."""
        raise InputError(f"{self.name!r} has no shadow mode (lfd act)")

    # report ------------------------------------------------------------------------
    def headline(self, cfg: Config, metrics: RunMetrics) -> list[HeadlineRow]:
        """Return the report's headline rows from the run's metrics."""
        return []

    def figures(self, cfg: Config, data: ReportInputs, figdir: Path) -> list[Figure]:
        """Draw the task's report figures into ``figdir``; return names and captions."""
        return []

    def claims(self, cfg: Config) -> Mapping[str, str]:
        """Return what a document claims per headline quantity (the seed column; none)."""
        return {}

    def tables(self, cfg: Config, metrics: RunMetrics) -> list[Table]:
        """Return the task's own report tables (after the scenes and the safety events)."""
        return []

    # export ------------------------------------------------------------------------
    def lerobot_features(self, cfg: Config) -> LeRobotFeatures | None:
        """Return what ``lfd export lerobot`` writes for this task, or None (no export)."""
        return None

    def lerobot_table(self, cfg: Config, run_dir: Path) -> pd.DataFrame:
        """Return the frames to export: the segmented features, one row per sample.

        A task adds columns here that its :meth:`lerobot_features` names but the
        segmented table lacks (the frame-skill family: each task frame's pose).

        Raises
        ------
        SchemaError
            When the segment stage has not run.
        """
        from lfdpipe.schemas import read_table

        table: pd.DataFrame = read_table(run_dir / "03_segment" / "features.parquet").to_pandas()
        return table

    # synth -------------------------------------------------------------------------
    #: What ``lfd synth`` simulates in, for the dataset README.
    synth_world: ClassVar[str] = "PyBullet scene"
    #: Stem of the recorded log files (``loop_000.mcap``).
    synth_stem: ClassVar[str] = "demo"
    #: What a recorded log holds: (topic, type, rate, content) rows for its README.
    synth_topics: ClassVar[tuple[tuple[str, str, str, str], ...]] = ()

    def synth_world_of(self, cfg: Config) -> str:
        """Return what ``cfg``'s demonstrations are simulated in (default: :attr:`synth_world`)."""
        return self.synth_world

    def synth_topic_rows(self, cfg: Config) -> tuple[tuple[str, str, str, str], ...]:
        """Return what ``cfg``'s recorded logs hold (default: :attr:`synth_topics`)."""
        return self.synth_topics

    def record(self, cfg: Config, seed: int, index: int, path: Path) -> SynthRecord:
        """Record one simulated demonstration to ``path``."""
        raise InputError(f"task {self.name!r} has no simulator (lfd synth)")

    def synth_batches(self, cfg: Config) -> list[SynthBatch]:
        """Return the folders ``lfd synth`` records: the initial and the update batch."""
        sy = cfg.synth
        return [
            SynthBatch("initial", sy.demos, sy.seed, cfg),
            SynthBatch("update", sy.update_demos, sy.update_seed, cfg),
        ]
