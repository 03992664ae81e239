"""The metrics documents every task writes and the report reads: their types.

``05_reproduce/metrics.json`` (:class:`ReproduceMetrics`: the model, the scenario records
and their summary, and the task's own keys in a subclass of it), ``07_improve/rounds.json``
(:class:`RoundsDoc`: every round of the supervisor loop, with its :class:`Outcome` per
scene and :class:`Correction` per failed one) and ``06_report/metrics.json``
(:class:`RunMetrics`: every number a report shows, gathered from the stages). They live
below the tasks and the report, which both read them.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, NotRequired, TypedDict

from lfdpipe.documents import JsonObject, ModelName
from lfdpipe.io.artefacts import ModelRef, Training
from lfdpipe.report.scenarios import GroupCounts, ScenarioRecord
from lfdpipe.segment.agreement import SegmentScore

if TYPE_CHECKING:  # annotations only (Python 3.13's typing has it)
    from typing_extensions import ReadOnly

__all__ = [
    "Outcome", "Correction", "RoundUpdate", "RoundEntry", "LearningPoint", "RoundsDoc",
    "ReproduceMetrics", "DatasetRef", "FitDoc", "SegmentSummary", "SegmentMetrics",
    "HeadlineEntry", "RunMetrics",
]  # fmt: skip


class Outcome(TypedDict):
    """One scene driven in a round of the supervisor loop, as ``rounds.json`` holds it.

    ``failure`` says what went wrong (None on success); the rest is the task's: the
    closed loop's ``status``, the run's ``seed``, the route stretch it got wrong
    (``wrong_step``), where it ended (``ended_at``: x, y, t_s), a miss distance.
    """

    scene: str
    success: bool
    failure: NotRequired[str | None]
    status: NotRequired[str]
    seed: NotRequired[int]
    wrong_step: NotRequired[int | None]
    ended_at: NotRequired[dict[str, float] | None]
    miss_m: NotRequired[float]
    #: an arm's: the first sub-task it did not finish, every sub-task's end error (m)
    subtask: NotRequired[str | None]
    end_error_m: NotRequired[dict[str, float]]
    #: the scene's task frames (wxyz poses), to demonstrate a correction in
    frames: NotRequired[dict[str, list[float]]]


class Correction(TypedDict):
    """The supervisor's correction of one failed scene: the raw log it recorded.

    ``episode`` is the log (under ``07_improve``; None when none could be recorded, with
    a ``note``); ``takeover`` where the supervisor took over (t_s, x, y),
    ``takeover_subtask`` the sub-task an arm's supervisor began with,
    ``supervised_s`` how long it drove, ``ended`` how the corrected run ended.
    """

    scene: str
    episode: str | None
    takeover: NotRequired[dict[str, float]]
    takeover_subtask: NotRequired[str]
    supervised_s: NotRequired[float]
    #: a person's correction (``lfd improve --corrections``): "person", the version it corrects
    supervisor: NotRequired[str]
    corrects: NotRequired[str]
    ended: NotRequired[str]
    note: NotRequired[str]


class RoundUpdate(TypedDict):
    """What a round's model update adds to its entry in ``rounds.json``."""

    samples_added: int
    samples: int
    episodes: int
    new_model: str
    parent: ModelRef | None
    initial_data_ll: dict[str, float | bool]


class RoundEntry(TypedDict):
    """One round of ``rounds.json``: the model driven, every scene's outcome, corrections.

    A round that led to an update also holds the :class:`RoundUpdate` fields; one that
    could record no correction, a ``note``.
    """

    round: int
    model: str
    scenes: int
    successes: int
    success: bool
    outcomes: list[Outcome]
    corrections: list[Correction]
    samples_added: NotRequired[int]
    samples: NotRequired[int]
    episodes: NotRequired[int]
    new_model: NotRequired[str]
    parent: NotRequired[ModelRef | None]
    initial_data_ll: NotRequired[dict[str, float | bool]]
    note: NotRequired[str]


class LearningPoint(TypedDict):
    """One round on the learning curve: the model, its successes, the data after it."""

    round: int
    model: str
    successes: int
    scenes: int
    interventions: int
    samples: int | None


class RoundsDoc(TypedDict):
    """``07_improve/rounds.json``: every round, the learning curve, where the loop began."""

    task: str
    success: bool
    rounds: list[RoundEntry]
    learning_curve: list[LearningPoint]
    initial_data_ll: float | None
    initial_samples: int


class ReproduceMetrics(TypedDict):
    """``05_reproduce/metrics.json``: what every task's reproduction writes.

    ``scenarios`` and their ``summary`` (:func:`~lfdpipe.report.scenarios.summarise`)
    are there when the task ran scenes; a task's own keys (an offline evaluation, a
    sweep) are declared by its subclass of this document, which narrows the records and
    the groups to its own (they are read-only here for that).
    """

    task: str
    model: ModelName
    scenarios: ReadOnly[NotRequired[Sequence[ScenarioRecord]]]
    summary: ReadOnly[NotRequired[Mapping[str, GroupCounts]]]


class DatasetRef(TypedDict):
    """One input log of the run, as the report's provenance lists it."""

    path: str
    sha256: str


class FitDoc(TypedDict):
    """The report's view of the model: its fit metrics, what it was fitted on, its choice."""

    metrics: JsonObject
    training: Training
    settings: NotRequired[JsonObject]
    selection: NotRequired[JsonObject]


class SegmentSummary(TypedDict):
    """The segment stage's agreement with the annotation over all episodes (if any)."""

    agreement_min: float | None
    agreement_mean: float | None
    max_boundary_error_s: float | None
    boundary_tolerance_s: float
    episodes_with_all_boundaries: int


class SegmentMetrics(TypedDict, total=False):
    """The segment manifest's ``metrics``: per-episode scores and their summary."""

    episodes: dict[str, SegmentScore]
    summary: SegmentSummary


class HeadlineEntry(TypedDict):
    """One headline row in ``06_report/metrics.json``."""

    quantity: str
    ours: str
    seed: str
    comment: str


class RunMetrics(TypedDict, total=False):
    """``06_report/metrics.json``: every number the report shows, from the stages.

    ``extract`` is the extract manifest's ``metrics`` (per-episode statistics and the
    task's own), ``reproduce`` the reproduction's document (a task reads its own keys
    through its subclass of :class:`ReproduceMetrics`), ``improve`` the loop's rounds.
    """

    task: str
    datasets: list[DatasetRef]
    extract: dict[str, object]
    segment: SegmentMetrics
    model: ModelName
    fit: FitDoc
    reproduce: ReproduceMetrics
    improve: RoundsDoc
    headline: list[HeadlineEntry]
