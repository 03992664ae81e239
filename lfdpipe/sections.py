"""The config sections every task shares, and the base classes of a task's own.

The sections every task shares are defined here: ``synth``, ``ingest`` and the base
classes of ``extract``, ``segment``, ``fit`` and ``improve`` (the keys the stage shells
read, such as ``fit.name``). A task (:mod:`lfdpipe.tasks`) owns the rest: its
:attr:`~lfdpipe.tasks.Task.config_class` is a subclass of :class:`Config` whose section
fields are the task's own dataclasses, so a key of one task never appears in another's.

:func:`lfdpipe.config.load_config` builds them from a TOML file.
"""

from __future__ import annotations

import dataclasses
import re
from dataclasses import dataclass, field
from pathlib import Path

__all__ = [
    "Config",
    "Section",
    "SynthConfig",
    "CsvColumns",
    "IngestConfig",
    "ExtractBase",
    "SegmentBase",
    "FitBase",
    "ImproveBase",
    "section_names",
    "POS",
    "NONNEG",
    "PROB",
    "RANGE",
    "NONNEG_RANGE",
    "POS_RANGE",
    "SIGNAL",
    "SIGNAL_OR_NONE",
    "COVAR",
    "NAME_RE",
    "LABEL_RE",
    "LABEL_RULE",
    "KeyCheck",
]

POS = {"gt": 0.0}
#: A covariance floor (m^2 or the feature's unit squared): positive, at most 1.
COVAR = {"gt": 0.0, "le": 1.0}
#: A model name: a folder below models/, never a path.
NAME_RE = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,63}")
#: A frame, sub-task or action name: it becomes columns (``object.x``), files and rows.
LABEL_RE = re.compile(r"[A-Za-z0-9_-]{1,64}")
#: What :data:`LABEL_RE` asks, for messages.
LABEL_RULE = "expected letters, digits, '_' or '-' (1 to 64; it names columns, files, rows)"
NONNEG = {"ge": 0.0}
PROB = {"ge": 0.0, "le": 1.0}
#: A ``[low, high]`` pair (a uniform range, an interval): low <= high, checked at load.
RANGE: dict[str, object] = {"ordered": True}
NONNEG_RANGE = {"ge": 0.0, "ordered": True}
POS_RANGE = {"gt": 0.0, "ordered": True}
#: A signal's name (a key of ``[ingest.topics]``): a label, as it names ingested files.
SIGNAL: dict[str, object] = {"label": True}
#: A signal's name or "" (none).
SIGNAL_OR_NONE: dict[str, object] = {"label": "optional"}

#: Top-level keys that are not sections.
_TOP = ("task", "run_dir", "source")


class KeyCheck(ValueError):
    """A check across sections failed; ``key`` (``actions.commands.forward``) is to blame.

    :meth:`Config.check` raises it; the loader turns it into a one-line ConfigError
    naming the key, and the file or the ``--set`` that gave the key or one of the
    ``others`` it was checked against (``scene.scan_rate_hz``).
    """

    def __init__(self, key: str, message: str, others: tuple[str, ...] = ()) -> None:
        super().__init__(message)
        self.key = key
        self.others = others


@dataclass(frozen=True)
class Section:
    """Base of a task's own config section (``[scene]``, ``[operator]``, ``[reproduce]``)."""


@dataclass(frozen=True)
class SynthConfig:
    """``lfd synth``: how many simulated demonstrations to record, and where."""

    out: Path = Path("datasets")
    seed: int = field(default=0, metadata=NONNEG)
    demos: int = field(default=4, metadata={"ge": 1, "le": 1000})
    update_demos: int = field(default=0, metadata={"ge": 0, "le": 1000})
    update_seed: int = field(default=1000, metadata=NONNEG)
    # the files' name: <out>/<batch>/<stem>_NNN.mcap ("" = the task's: run, loop, demo)
    stem: str = field(default="", metadata={"label": "optional"})


@dataclass(frozen=True)
class CsvColumns:
    """Column map for CSV/Parquet tables (a spreadsheet export of a robot log).

    ``signals``: feature name -> numeric column (signal ``table``); ``label``: a text
    column that becomes signal ``annotation``; ``labels``: signal name -> text column,
    each its own signal (``data``), as a ``std_msgs/String`` topic would be.
    """

    time: str = "time"
    time_unit: str = field(default="s", metadata={"choices": ("s", "ms", "us", "ns")})
    signals: dict[str, str] = field(default_factory=dict)
    label: str = ""
    labels: dict[str, str] = field(default_factory=dict)

    def check(self) -> None:
        """Raise ValueError for a column named by an empty string (a table has none)."""
        named = {"time": self.time}
        named |= {f"signals.{k}": v for k, v in self.signals.items()}
        named |= {f"labels.{k}": v for k, v in self.labels.items()}
        for key, column in named.items():
            if not column.strip():
                raise ValueError(f"{key} is empty: expected the name of a column of the table")


@dataclass(frozen=True)
class IngestConfig:
    """``lfd ingest``: which topics hold which signal, and how to read the raw logs."""

    input: Path = Path("datasets")
    topics: dict[str, str] = field(default_factory=dict)
    required: tuple[str, ...] = ()
    row_group_rows: int = field(default=65536, metadata={"ge": 1024, "le": 16777216})
    workers: int = field(default=2, metadata={"ge": 1, "le": 64})
    csv: CsvColumns = field(default_factory=CsvColumns)
    # log time may step back this much (reordered transport); more is a clock jump
    max_time_back_s: float = field(default=1.0, metadata=POS)
    # decode PoseStamped, Twist, Odometry and PointCloud payloads of MCAP logs in bulk
    # with numpy (the same columns as message by message, several times faster)
    bulk_decode: bool = True

    def check(self) -> None:
        """Raise ValueError for an empty topic or one with blanks, or a signal required twice."""
        for signal, topic in self.topics.items():
            if not topic or topic != topic.strip() or any(c.isspace() for c in topic):
                raise ValueError(
                    f"topics.{signal} is {topic!r}: expected a topic name without blanks "
                    "(such as /scan)"
                )
        for signal in (*self.topics, *self.required):
            if not LABEL_RE.fullmatch(signal):
                raise ValueError(f"signal name {signal!r}: {LABEL_RULE}")
        twice = sorted({r for r in self.required if self.required.count(r) > 1})
        if twice:
            raise ValueError(f"required lists {twice[0]!r} twice: {list(self.required)}")


@dataclass(frozen=True)
class ExecutorConfig:
    """``[executor]``: where per-episode work runs (:mod:`lfdpipe.executor`).

    Not part of any stage's result: switching it never makes a stage stale.
    """

    kind: str = field(default="local", metadata={"choices": ("local", "dask")})
    # a running dask scheduler (tcp://host:8786); "" starts a LocalCluster of `workers`
    scheduler: str = ""
    # local pool processes (extract; ingest has its own ingest.workers), or LocalCluster
    # workers of one thread each
    workers: int = field(default=2, metadata={"ge": 1, "le": 64})


#: Sections that say where work runs, not what it computes (left out of every record).
PLACEMENT_SECTIONS = ("executor",)


@dataclass(frozen=True)
class ExtractBase(Section):
    """``lfd extract``: the common clock and the gap limits every task has."""

    rate_hz: float = field(default=1.0, metadata={"gt": 0.0, "le": 1000.0})
    # gaps: longer than this between samples is reported; longer than max_gap_s fails
    report_gap_s: float = field(default=0.05, metadata=POS)
    max_gap_s: float = field(default=0.5, metadata=POS)


@dataclass(frozen=True)
class SegmentBase(Section):
    """``lfd segment``: the segmenter's name and the tolerance it is scored with."""

    method: str = ""
    # acceptance of the rule against the annotation (recorded in the manifest)
    boundary_tolerance_s: float = field(default=0.2, metadata={"gt": 0.0, "le": 60.0})


@dataclass(frozen=True)
class FitBase(Section):
    """``lfd fit``: the model's name and the EM settings every mixture model has."""

    name: str = "model"
    reg_covar: float = field(default=1e-4, metadata=COVAR)
    max_iter: int = field(default=500, metadata={"ge": 1, "le": 100000})
    tol: float = field(default=1e-4, metadata={"gt": 0.0, "le": 1.0})
    seed: int = field(default=0, metadata=NONNEG)

    def check(self) -> None:
        """Raise ValueError unless ``name`` is a safe slug: it names a folder of models/."""
        if not NAME_RE.fullmatch(self.name):
            raise ValueError(
                f"name {self.name!r} must be 1-64 letters, digits, '.', '_' or '-', starting "
                "with a letter or digit (it names the folder models/<name>/)"
            )


@dataclass(frozen=True)
class ReportClaims(Section):
    """``lfd report``: what a document claims of this robot, beside what the run measured.

    ``claims`` maps a headline row's quantity (as the report words it) to the claim a
    paper or a requirement makes of it, shown in the headline's seed-document column; a
    claim whose row the run did not measure is listed as not measured.
    """

    claims: dict[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class ImproveBase(Section):
    """``lfd improve``: the weak start, how far the loop may go, and how updates are made."""

    initial_input: Path = Path("datasets")
    max_rounds: int = field(default=5, metadata={"ge": 1, "le": 50})
    corrections_per_round: int = field(default=2, metadata={"ge": 1, "le": 20})
    ll_drop_max: float = field(default=0.5, metadata=NONNEG)
    seed: int = field(default=7, metadata=NONNEG)
    warm_start: bool = True


@dataclass(frozen=True)
class Config:
    """A whole run configuration (one TOML file).

    A task narrows the section types in its own subclass (``TunnelConfig.scene`` is a
    ``TunnelScene``); the stage shells only read the fields declared here.
    """

    task: str
    run_dir: Path
    source: Path
    synth: SynthConfig
    ingest: IngestConfig
    scene: Section
    operator: Section
    extract: ExtractBase
    segment: SegmentBase
    fit: FitBase
    reproduce: Section
    improve: ImproveBase
    executor: ExecutorConfig

    def check(self) -> None:
        """Raise :class:`KeyCheck` when keys of different sections cannot go together.

        Called once the sections are built and each passed its own check; a task's
        config class overrides it (a speed against the sensor's range, home joints
        against the URDF's limits).
        """


def section_names(cls: type[Config]) -> list[str]:
    """Return the section keys of a config class, in declaration order."""
    return [f.name for f in dataclasses.fields(cls) if f.name not in _TOP]
