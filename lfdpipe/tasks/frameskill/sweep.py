"""The limit sweep: the largest value of one tool limit a frame skill's runs allow.

A limit of the retimed skill (``reproduce.sweep_limit``, ``<sub-task>.<key>`` of
``[reproduce.tool_limits]``: how fast the tool may move in a sub-task, how fast it may
turn) is measured rather than set: the skill is retimed at each of ``sweep_values`` and
executed in the scenes of the demonstrations, and the largest value that passes, with
every value from the smallest (the reference: the most careful) up to it passing too,
is the one the reproduction uses (:func:`choose_limit`; ``metrics.json: timing.sweep``
keeps the table). A value passes when every run succeeds within the tracking bound
(``sweep_tracking_max_m``) and the runs add up to no more deviation warnings than at
the reference; a cell adds numbers of its own to watch (:class:`Watch`: the skim's
spilled balls, no more than at the reference, and its raking height's std, within a
bound).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import replace
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from lfdpipe.report.document import plural
from lfdpipe.sim.retime import ToolLimits

if TYPE_CHECKING:
    from lfdpipe.tasks.frameskill.config import ArmControl

__all__ = [
    "Measure", "Watch", "run_record", "choose_limit", "search_limits", "with_limit",
    "limits_record", "sweep_limit",
]  # fmt: skip


def with_limit(limits: dict[str, ToolLimits], limit: str, value: float) -> dict[str, ToolLimits]:
    """Return ``limits`` with ``limit`` (``<sub-task>.<key>``) set to ``value``."""
    sub, key = limit.split(".")
    return limits | {sub: replace(limits.get(sub, ToolLimits()), **{key: value})}


def limits_record(limits: dict[str, ToolLimits]) -> dict[str, dict[str, float]]:
    """Return tool limits as ``metrics.json`` keeps them: the ones set, per sub-task."""
    return {
        sub: {k: v for k, v in vars(lim).items() if math.isfinite(v)} for sub, lim in limits.items()
    }


class Watch(NamedTuple):
    """A number of every sweep run that a cell adds, and how a value's runs are judged by it.

    ``key``: the run record's key; ``total``: ``"sum"`` over a value's runs (the row's
    ``key``) or ``"mean"`` (the row's ``<key>_mean``). ``rule``: ``"no_more"`` - a value
    fails when its total exceeds the reference's; ``"at_most"`` - when it exceeds
    ``bound`` (0: unbounded; recorded as ``bound_key``); ``""`` - kept, not judged.
    ``say`` words a failure from the total.
    """

    key: str
    total: str = "sum"
    rule: str = ""
    bound: float = 0.0
    bound_key: str = ""
    say: Callable[[float], str] = str

    @property
    def row_key(self) -> str:
        """The key of the total in a value's row."""
        return self.key if self.total == "sum" else f"{self.key}_mean"


def run_record(rec: Mapping[str, Any], extra: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Return what the sweep keeps of one run: success, warnings, time, tracking, ``extra``."""
    return {
        "name": rec["name"],
        "success": rec["success"],
        "deviation_warnings": rec["deviation_warnings"],
        "time_s": rec["time_s"]["total"],
        "tracking_max_m": rec["tracking_m"]["max"],
        "joint_speed_use": rec["joint_speed_use"],
        **(extra or {}),
    }


def _row(value: float, runs: list[dict[str, Any]], watches: Sequence[Watch]) -> dict[str, Any]:
    """Return one value's row of the sweep: the totals over the runs, and the runs."""
    sums = {w.row_key: sum(r[w.key] for r in runs) for w in watches if w.total == "sum"}
    means = {
        w.row_key: round(float(np.mean([r[w.key] for r in runs])), 5)
        for w in watches
        if w.total == "mean"
    }
    return {
        "value": value,
        "successes": sum(r["success"] for r in runs),
        "deviation_warnings": sum(r["deviation_warnings"] for r in runs),
        **sums,
        "tracking_max_m": round(max(r["tracking_max_m"] for r in runs), 5),
        "joint_speed_use_max": round(max(r["joint_speed_use"] for r in runs), 4),
        **means,
        "time_s_mean": round(float(np.mean([r["time_s"] for r in runs])), 2),
        "time_s_std": round(float(np.std([r["time_s"] for r in runs])), 2),
        "scenes": runs,
    }


def _failures(
    r: dict[str, Any], ref: dict[str, Any], tracking: float, watches: Sequence[Watch]
) -> list[tuple[str, bool]]:
    """Return why a row fails against the reference row, each with whether more runs can undo it.

    Empty: it passes. A sum only grows with more runs, and a maximum too: those failures
    stand; a mean bound can still be met (the flag is True then).
    """
    why = []
    if r["successes"] < len(r["scenes"]):
        why.append((f"{len(r['scenes']) - r['successes']} unsuccessful", False))
    if r["tracking_max_m"] > tracking:
        why.append((f"tracking {r['tracking_max_m'] * 1000:.1f} mm", False))
    if r["deviation_warnings"] > ref["deviation_warnings"]:
        n = r["deviation_warnings"]
        why.append((f"{n} deviation {plural(n, 'warning')}", False))
    for w in (w for w in watches if w.rule):
        v = r[w.row_key]
        over_ref = w.rule == "no_more" and v > ref[w.row_key]
        over_bound = w.rule == "at_most" and 0 < w.bound < v
        if over_ref or over_bound:
            why.append((w.say(v), w.total == "mean"))
    return why


def choose_limit(
    rows: list[dict[str, Any]], tracking_max_m: float, watches: Sequence[Watch] = ()
) -> dict[str, Any]:
    """Mark each sweep row passed or not and choose the value (the module's rule).

    The reference is the smallest value; the chosen value is the largest one that
    passes with every value from the reference up to it; the reference when it does not
    pass itself (``reference_passed`` false). ``stopped_by``: the first value above the
    reference that failed, and on what (None when the largest passed).
    """
    rows = sorted(rows, key=lambda r: r["value"])
    ref = rows[0]
    for r in rows:
        r["failed_on"] = [text for text, _ in _failures(r, ref, tracking_max_m, watches)]
        r["passed"] = not r["failed_on"]
    chosen, stopped_by = ref["value"], None
    for r in rows[1:] if ref["passed"] else []:
        if not r["passed"]:
            stopped_by = {"value": r["value"], "failed_on": r["failed_on"]}
            break
        chosen = r["value"]
    return {
        "source": "sweep",
        "chosen": chosen,
        "stopped_by": stopped_by,
        "reference_passed": bool(ref["passed"]),
        "tracking_max_m": tracking_max_m,
        **{w.bound_key: w.bound for w in watches if w.bound_key},
        "sweep": rows,
    }


#: Measures the sweep's runs given as (value, run index) pairs, all in one batch of work:
#: one :func:`run_record` dict each, in order.
Measure = Callable[[list[tuple[float, int]]], list[dict[str, Any]]]


def search_limits(
    values: list[float], n: int, measure: Measure, tracking_max_m: float, mode: str,
    chunk: int = 1, watches: Sequence[Watch] = (),
) -> list[dict[str, Any]]:  # fmt: skip
    """Measure the sweep's rows: every value in all ``n`` runs, or only until one fails.

    ``mode = "every"``: every value in every run, in one call (the whole table).
    ``"until_failure"``: the smallest value in every run, then the larger ones in
    ascending order while the largest so far passes, each in ``chunk`` runs at a time,
    stopping at the first chunk that fails it for good (a count or a maximum only grows;
    a mean bound needs every run). The value :func:`choose_limit` picks from the rows
    is the same in both modes.
    """
    values = sorted(values)
    if mode == "every":
        runs = measure([(v, i) for v in values for i in range(n)])  # one batch: the executor
        return [_row(float(v), runs[k * n : (k + 1) * n], watches) for k, v in enumerate(values)]
    rows = [_row(values[0], measure([(values[0], i) for i in range(n)]), watches)]
    for v in values[1:]:
        if not choose_limit(rows, tracking_max_m, watches)["sweep"][-1]["passed"]:
            break  # the largest value so far failed: no larger one can be chosen
        done: list[dict[str, Any]] = []
        for k in range(0, n, chunk):
            done += measure([(v, i) for i in range(k, min(n, k + chunk))])
            trial = _row(float(v), done, watches)
            why = _failures(trial, rows[0], tracking_max_m, watches)
            if why and (len(done) == n or any(not undo for _, undo in why)):
                break
        rows.append(_row(float(v), done, watches))
    return rows


def sweep_limit(
    r: ArmControl, n: int, measure: Measure, workers: int, scenes: dict[str, int],
    watches: Sequence[Watch] = (),
) -> dict[str, Any]:  # fmt: skip
    """Sweep ``r.sweep_limit`` over ``r.sweep_values`` in ``n`` runs; return its document.

    The rows (:func:`search_limits`, ``r.sweep_search``; a value's runs ``workers`` at a
    time) and the choice (:func:`choose_limit`), then the limit, ``scenes`` (how many
    were swept, of how many training scenes, with how many layouts each) and the search.
    """
    chunk = max(1, workers)  # a value's scenes: as many at once as run at once
    rows = search_limits(
        list(r.sweep_values), n, measure, r.sweep_tracking_max_m, r.sweep_search, chunk, watches
    )
    out = choose_limit(rows, r.sweep_tracking_max_m, watches)
    out["limit"] = r.sweep_limit
    out["scenes"] = scenes
    out["search"] = r.sweep_search
    return out
