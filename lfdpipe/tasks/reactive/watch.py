"""A demonstrator watching the reactive closed loop: where it disagrees, and its takeover.

The simulated supervisor of ``lfd improve`` (:mod:`lfdpipe.tasks.reactive.improve`) is
the config's demonstrator (``[operator] kind``) shadowing a run of the policy: at every
scan it sees the robot's true pose and the reading and says what it would do; where
its action differs from the robot's, the disagreement is recorded with the robot's
stretch (the how-many-th run of one action it is in). From ``take_at`` it drives
(:meth:`Watch.step` returns its command) for ``correction_s``, up to its next change of
action, so the run's log holds whole actions; then the run ends (``corrected``). With a
:class:`~lfdpipe.tasks.reactive.synth.ReactiveLog` the whole run is written as the
robot's raw log would hold it: the robot's part and the supervisor's, the
annotation's ``mode`` and ``takeover`` marking which is which.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, TypedDict

from lfdpipe.io.rollouts import Event
from lfdpipe.sim.diffdrive import DiffDrive
from lfdpipe.tasks.reactive.config import Act, Array, DemoRun
from lfdpipe.tasks.reactive.synth import ReactiveLog

__all__ = ["Watch", "Disagreement", "takeover_time", "first_wrong"]


class Disagreement(TypedDict):
    """A stretch of time where the robot's action differs from the demonstrator's."""

    start_s: float
    end_s: float | None
    step: int
    robot: str
    supervisor: str


def first_wrong(driven: list[str], route: list[str]) -> int:
    """Return the index of the first stretch that leaves the route (or where it stopped)."""
    for i, (a, b) in enumerate(zip(driven, route, strict=False)):
        if a != b:
            return i
    return min(len(driven), len(route) - 1)


def takeover_time(
    disagreements: list[Disagreement],
    end_s: float,
    wrong_step: int | None,
    after_s: float,
    late_s: float,
) -> float | None:
    """When the supervisor takes over: the start of the first disagreement that matters.

    A disagreement in the stretch the robot got wrong (or later; every one when no
    stretch is known to be wrong) matters once it lasts ``after_s``; one before it only
    once it lasts ``late_s`` (the robot's timing differs from the supervisor's by a
    decision or two without harm). Taking over at its start keeps every robot action in
    the log one the supervisor agreed with.
    """
    for d in disagreements:
        dur = (d["end_s"] if d["end_s"] is not None else end_s) - d["start_s"]
        at_fault = wrong_step is None or d["step"] >= wrong_step
        if dur >= (after_s if at_fault else late_s) - 1e-9:
            return float(d["start_s"])
    return None


@dataclass
class Watch:
    """A demonstrator run shadowing the robot; from ``take_at`` (s) it drives."""

    run: DemoRun
    take_at: float | None = None
    correction_s: float = 20.0
    log: ReactiveLog | None = None
    disagreements: list[Disagreement] = field(default_factory=list)
    takeover: dict[str, float] | None = None
    events: list[Event] = field(default_factory=list)
    over: bool = False
    in_control: bool = False
    _t_take: float = 0.0
    _at_limit: str | None = None
    _stretch: int = -1
    _last: str = ""

    def step(self, t: float, robot: DiffDrive, true: Array, seen: Array, mine: str) -> Act:
        """Watch one scan where the robot does ``mine``; return what the demonstrator does.

        It drives from the scan ``in_control`` turns True on.
        """
        a = self.run.act(t, robot.x, robot.y, robot.yaw, true, seen)
        if mine != self._last:
            self._stretch, self._last = self._stretch + 1, mine
        if self.in_control:
            if t - self._t_take >= self.correction_s - 1e-9 and self._at_limit is None:
                self._at_limit = a.action
            if self.run.done or (self._at_limit is not None and a.action != self._at_limit):
                self.over = True
            return a
        differs = mine != a.action
        open_ = bool(self.disagreements) and self.disagreements[-1]["end_s"] is None
        if differs and not open_:
            self.disagreements.append(
                {"start_s": round(t, 3), "end_s": None, "step": self._stretch,
                 "robot": mine, "supervisor": a.action}
            )  # fmt: skip
        elif not differs and open_:
            self.disagreements[-1]["end_s"] = round(t, 3)
        if self.take_at is None or t < self.take_at - 1e-9:
            return a
        self.in_control, self._t_take = True, t
        self.takeover = {"t_s": round(t, 3), "x": round(robot.x, 3), "y": round(robot.y, 3)}
        self.events.append(
            Event(t_s=round(t, 6), kind="intervention", subtask=mine, obstacle="",
                  distance_m=math.nan,
                  note=f"supervisor took over: robot {mine}, supervisor {a.action}")
        )  # fmt: skip
        return a

    def write(self, t: float, seen: Array, act: Act, robot: DiffDrive, taking_over: bool) -> None:
        """Write one scan of the run to the log (when there is one)."""
        if self.log is None:
            return
        note: dict[str, Any] = {
            "action": act.truth if act.truth is not None else act.action,
            "mode": "supervisor" if self.in_control else "robot",
            "takeover": taking_over,
            "x": round(robot.x, 4),
            "y": round(robot.y, 4),
        }
        self.log.scan(t, seen, act, note, robot)
