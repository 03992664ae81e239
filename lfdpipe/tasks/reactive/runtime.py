"""The reactive policy at run time: one scan in, the command out.

:class:`ReactivePolicy` is what drives the robot, in ``lfd reproduce``'s closed loop and
on a real robot alike: each scan goes into the same :class:`~.sensing.OnlineSectors`
that ``lfd extract`` runs, a decision picks the most probable action of the stored
classifier (through the driver's options of ``[reproduce]``: demonstrated transitions,
holds, committed turns, the lane reflex, the forward limiter), and the monitor says how
far the features are from every state the demonstrations showed of that action.

When to decide: by sensor time, as ``lfd extract`` does (the first decision once
``extract.window`` scans have come, then every ``1 / extract.rate_hz`` s; a decision due
at ``t`` reads the scans stamped up to ``t``, so a scan stamped after it is read once
the decision is taken) - or at the caller's clock (``act(scan, decide=...)``: the
simulator's every ``n``-th scan, a robot's control timer).
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy.stats import chi2

from lfdpipe.errors import InputError, ObservationError
from lfdpipe.models.gmr import GMR
from lfdpipe.sim.driving import (
    JunctionRule,
    SideOpening,
    WidthAdapter,
    choose_among,
    junction_creep,
    lane_reflex,
    limiter_scale,
    side_offset,
)
from lfdpipe.tasks.reactive.config import ReactiveConfig, ReactiveReproduce
from lfdpipe.tasks.reactive.demonstrated import SideWidth
from lfdpipe.tasks.reactive.policy import Classifier, Context
from lfdpipe.tasks.reactive.sensing import OnlineSectors, clean_ranges
from lfdpipe.tasks.reactive.synth import robot_at

__all__ = [
    "ReactivePolicy", "RangeScan", "Odometry", "ReactiveDecision", "MONITOR_QUANTILE",
    "needs_odometry",
]  # fmt: skip

Array = npt.NDArray[np.float64]

#: The monitor warns where the features lie outside this share of every component of the
#: chosen action (its Gaussian's chi-square region): a state the demonstrations did not show.
MONITOR_QUANTILE = 0.999


@dataclass(frozen=True)
class Odometry:
    """The robot's odometry with a scan: the odometer (m), the heading (rad), the speed (m/s)."""

    distance_m: float
    yaw_rad: float
    speed_mps: float


@dataclass(frozen=True)
class RangeScan:
    """One observation: the scan's time (s), its ranges in the config's beam order, odometry.

    ``ranges`` has ``[sensor]``'s beams in their order (the headings of ``lfd extract``);
    a reading that is not finite or not in (0, ``max_range_m``] is no echo (REP 117).
    ``odometry`` is needed when the driver turns by angle or creeps past openings
    (``reproduce.commit_turns``, ``reproduce.junction_open_m``).
    """

    t_s: float
    ranges: npt.ArrayLike
    odometry: Odometry | None = None


@dataclass(frozen=True)
class ReactiveDecision:
    """What the policy commands after a scan, and how sure it is.

    ``t_s`` is the scan's time, ``decision_t_s`` the time of the decision in force
    (``lfd extract``'s decision time: a decision due before this scan was taken on the
    scans before it). ``decided``: a decision was taken on this scan (else the last one
    is in force; ``action`` is None before the first). ``probability``: P(action | features) of the
    decision in force. ``mahalanobis``: the features' distance from the nearest component
    of that action, ``deviation_warning`` when it is beyond the monitor's limit.
    """

    t_s: float
    decision_t_s: float
    action: str | None
    linear_mps: float
    angular_rps: float
    decided: bool
    probability: float
    mahalanobis: float
    deviation_warning: bool
    features: tuple[float, ...]


_DRIVER_ARRAYS = ("action_angle", "action_min_s", "action_next", "action_first")


def _uses_demonstrated(rep: ReactiveReproduce) -> bool:
    return rep.transitions or rep.hold_fraction > 0 or rep.commit_turns


def needs_odometry(cfg: ReactiveConfig) -> bool:
    """Whether the driver reads odometry: turns by angle, creeps past openings."""
    return cfg.reproduce.commit_turns or cfg.reproduce.junction_open_m > 0


def refuse_commandless(actions: tuple[str, ...], arrays: dict[str, np.ndarray]) -> None:
    """Raise InputError for an action the closed loop cannot drive (no command)."""
    missing = [a for a, ok in zip(actions, arrays["action_has_command"], strict=True) if not ok]
    if missing:
        raise InputError(
            f"action {missing[0]!r} has no command for the closed loop: no command was logged "
            "with it; give it one in [actions.commands]"
        )


def _number(v: object) -> float:
    return math.nan if v is None else float(v)  # type: ignore[arg-type]


def _check_model(
    rep: ReactiveReproduce, arrays: dict[str, np.ndarray], side_width: SideWidth | None
) -> None:
    """Raise InputError when the model lacks what the driver's options read."""
    if _uses_demonstrated(rep):
        missing = [k for k in _DRIVER_ARRAYS if k not in arrays]
        if missing:
            raise InputError(
                f"the model has no {missing[0]} (fitted before lfdpipe stored what the "
                "demonstrations show about the actions): run lfd fit again"
            )
    for on, key in ((rep.forward_from_gmr, "forward_from_gmr"), (rep.choose == "gmr", "choose")):
        if on and "gmr.means" not in arrays:
            raise InputError(
                f"reproduce.{key} reads the speeds' GMR, which the model has not: "
                "fit it with fit.speeds_gmr = true"
            )
    if rep.width_window > 0 and side_width is None:
        raise InputError(
            "reproduce.width_window reads the demonstrations' width between the walls, which "
            "the model has not: fit it with fit.width_sectors"
        )


class _Driver:
    """The driver's options between the policy and the wheels (state of one run)."""

    def __init__(
        self,
        cfg: ReactiveConfig,
        arrays: dict[str, np.ndarray],
        classifier: Classifier,
        side_width: SideWidth | None,
    ) -> None:
        self.rep = rep = cfg.reproduce
        self.arrays, self.classifier = arrays, classifier
        self.context = Context(cfg.fit.context)
        self.commands = arrays["action_commands"]
        _check_model(rep, arrays, side_width)
        vocab = cfg.actions.actions
        self.forward = vocab.index(rep.forward_action) if rep.forward_action in vocab else -1
        self.rate_hz = cfg.scene.scan_rate_hz
        self.act = -1
        self.p_act = math.nan  # P(action | x) of the decision in force
        self.x = np.empty(0)  # the features of the last decision
        self.quad = np.empty(0)  # ... their squared Mahalanobis distance from every component
        self.cmd = np.zeros(2)
        self.hold_until = 0.0
        self.turn_left = 0.0  # the committed turn's angle (rad; 0: none under way)
        self.yaw_total = 0.0  # the heading turned so far, unwrapped (rad)
        self.turn_from = 0.0  # ... when the committed turn began
        self.turn_done = False
        self.creeping = False  # a committed turn's junction creep is under way
        self.offsets: list[float] = []
        self.front = math.inf
        self.odo = 0.0  # the odometer (m)
        self.v = 0.0  # the robot's forward speed now (m/s)
        self.brake: Callable[[], float] = lambda: 1.0  # the robot's braking now (m/s^2)
        self.sides = {1: SideOpening(), -1: SideOpening()}  # left (1), right (-1)
        self.rule = JunctionRule(
            rep.junction_open_m, rep.junction_window_m, rep.junction_offset_m,
            rep.junction_arc_deg, rep.junction_creep_mps, 1.0,
        )  # fmt: skip
        names = list(cfg.extract.sectors)
        self.width: WidthAdapter | None = None
        if rep.width_window > 0 and side_width is not None:
            left, right = side_width["sectors"]
            self.i_width = (
                names.index(rep.width_front_sector) if rep.width_front_sector else -1,
                names.index(left),
                names.index(right),
            )
            self.width = WidthAdapter(
                _number(side_width.get("side_sum_m")), float(side_width["walls_within_m"]),
                rep.width_window, rep.width_front_m, cfg.sensor.max_range_m,
            )  # fmt: skip
        self.gmr: GMR | None = None
        self.scale = np.maximum(np.abs(self.commands).max(axis=0), 1e-9)
        if rep.forward_from_gmr or rep.choose == "gmr":
            d = arrays["gmr.means"].shape[1] - 2
            self.gmr = GMR.from_gmm(
                arrays["gmr.weights"], arrays["gmr.means"], arrays["gmr.covariances"],
                np.arange(d), np.array([d, d + 1]),
            )  # fmt: skip

    def scan(self, online: OnlineSectors) -> bool:
        """Take the last scan: the side offset, the openings, the nearest echo ahead.

        Returns True when a committed turn just ended (its angle turned).
        """
        rep = self.rep
        if rep.side_sectors:
            left, right = (online.nearest(s) for s in rep.side_sectors)
            self.offsets.append(side_offset(left, right, rep.lane_side_max_m))
            del self.offsets[:-10]
            for sgn, near in ((1, left), (-1, right)):
                self.sides[sgn].scan(near > rep.junction_open_m > 0, self.odo)
        if rep.limiter_sector:
            self.front = online.nearest(rep.limiter_sector)
        return self.turn_progress()

    def turn_progress(self) -> bool:
        """End a junction creep after its arc and a committed turn after its angle.

        Returns True when a committed turn just ended.
        """
        swept = abs(self.yaw_total - self.turn_from)
        if self.creeping and swept >= math.radians(self.rep.junction_arc_deg):
            self.creeping = False
            self.cmd[0] = self.commands[self.act][0]
        if self.turn_left > 0.0 and swept >= self.turn_left:
            self.turn_left = 0.0
            self.turn_done = True
            return True
        return False

    def adapt(self, tick: bool) -> Callable[[list[float]], list[float]] | None:
        """Return the width adaptation of the sector values (None: off)."""
        width = self.width
        if width is None:
            return None
        observe = tick and self.act == self.forward and self.turn_left == 0.0
        i_front, i_left, i_right = self.i_width

        def adapted(vals: list[float]) -> list[float]:
            front = vals[i_front] if i_front >= 0 else math.nan
            f, left, right = width.read(front, vals[i_left], vals[i_right], observe)
            out = list(vals)
            out[i_left], out[i_right] = left, right
            if i_front >= 0:
                out[i_front] = f
            return out

        return adapted

    def tick(self, online: OnlineSectors, t: float) -> int:
        """Decide at the decision rate (advancing the flag and the context)."""
        return self.decide(self.context.inputs(online.decide(self.adapt(True)), True), t)

    def between(self, online: OnlineSectors, t: float) -> int:
        """Decide between ticks: the sectors now, the flag as its last tick left it."""
        return self.decide(self.context.inputs(online.peek(self.adapt(False)), False), t)

    def decide(self, x: np.ndarray, t: float) -> int:
        """One decision on features ``x``; act on it unless a turn or a hold is under way."""
        rep = self.rep
        self.x = x
        logp, self.quad = self.classifier.score(x)
        if rep.choose == "gmr" and self.gmr is not None:
            # the paper's mapping: the action whose command is nearest to GMR's speeds
            speeds = self.gmr.predict_mean(x[None, :])[0]
            d2 = (((self.commands - speeds) / self.scale) ** 2).sum(axis=1)
            p = np.exp(-0.5 * (d2 - d2.min()))
        elif rep.transitions:
            p = np.exp(logp)
        else:
            p = None
        if p is None:
            a = int(np.argmax(logp))
        elif rep.transitions:
            nxt, first = self.arrays["action_next"], self.arrays["action_first"]
            a, _ = choose_among(p, self.act, self.turn_done, nxt, first)
        else:
            a = int(np.argmax(p))
        if self.act >= 0 and (self.turn_left > 0.0 or t < self.hold_until):
            self.p_act = float(np.exp(logp[self.act]))
            return self.act
        if a != self.act and rep.hold_fraction > 0:
            self.hold_until = t + rep.hold_fraction * float(self.arrays["action_min_s"][a])
        self.act, self.turn_done, self.creeping = a, False, False
        self.p_act = float(np.exp(logp[a]))
        self.cmd = np.array(self.commands[a], dtype=np.float64)
        if a == self.forward and self.gmr is not None:
            # the learned speed: the demonstrations slow down where they turn or stop
            speed = float(self.gmr.predict_mean(x[None, :])[0, 0])
            self.cmd[0] = min(self.cmd[0], max(rep.forward_min_mps, speed))
        angle = float(self.arrays["action_angle"][a]) if rep.commit_turns else 0.0
        if angle > 0.0:
            self.turn_left, self.turn_from = angle, self.yaw_total
            # the robot's braking: its acceleration limit, or for a first-order robot (time
            # constant tau, stopping from v within v tau) the constant v / (2 tau)
            rule = dataclasses.replace(self.rule, acc_mps2=self.brake())
            opened = {sgn: side.at for sgn, side in self.sides.items()}
            creep = junction_creep(angle, float(self.cmd[1]), self.odo, self.v, opened, rule)
            if creep is not None:
                self.cmd[0], self.creeping = creep, True
        return a

    def command(self) -> tuple[float, float]:
        """Return the wheel command: the action's, with the reflex and the limiter forward."""
        rep = self.rep
        lin, ang = float(self.cmd[0]), float(self.cmd[1])
        if self.act != self.forward or self.forward < 0:
            return lin, ang
        if rep.side_sectors and rep.lane_gain_dps_per_m > 0:
            ang += lane_reflex(
                self.offsets, rep.lane_gain_dps_per_m, rep.lane_damping_s, rep.lane_max_dps,
                self.rate_hz,
            )  # fmt: skip
        if rep.limiter_sector:
            lin *= limiter_scale(self.front, rep.limiter_slow_m, rep.limiter_stop_m)
        return lin, ang

    def moved(self, odometer_m: float, dyaw: float, v: float) -> None:
        """Take the robot's odometry: the odometer (m), the heading turned since (rad), speed."""
        self.yaw_total += dyaw
        self.v = v
        self.odo = odometer_m


class ReactivePolicy:
    """A fitted reactive policy that drives from scans: :meth:`reset`, then :meth:`act`.

    Parameters
    ----------
    cfg : ReactiveConfig
        The config the model drives with (``[sensor]``, ``[extract]``, ``[reproduce]``'s
        driver; for a model whose fit chose a window and a context, the config at them).
    arrays : dict
        The stored model's arrays (``lfd fit``'s reactive policy).
    actions : tuple of str
        The model's action vocabulary (its ``model.json``'s ``actions``).
    side_width : SideWidth, optional
        The model's width between the walls (``reproduce.width_window`` reads it).
    """

    def __init__(
        self,
        cfg: ReactiveConfig,
        arrays: dict[str, np.ndarray],
        actions: tuple[str, ...],
        side_width: SideWidth | None = None,
    ) -> None:
        refuse_commandless(actions, arrays)
        self.cfg, self.arrays, self.actions, self.side_width = cfg, arrays, actions, side_width
        self.classifier = Classifier(arrays, len(actions))
        self.n_beams = len(cfg.sensor.headings)
        self.odometry_needed = needs_odometry(cfg)
        self.period_ns = round(1e9 / cfg.extract.rate_hz)
        dim = arrays["means"].shape[1]
        self.monitor_limit = math.sqrt(float(chi2.ppf(MONITOR_QUANTILE, dim)))
        self.reset()

    def reset(self) -> None:
        """Forget every scan and decision: the next :meth:`act` starts a new run."""
        self.online = OnlineSectors(self.cfg.sensor, self.cfg.extract)
        self.driver = _Driver(self.cfg, self.arrays, self.classifier, self.side_width)
        self._robot = robot_at(self.cfg, 0.0, 0.0, 0.0)  # its braking, at the odometry's speed
        self.driver.brake = self._robot.brake_mps2
        self._scans = 0
        self._due_ns: int | None = None  # the next decision's time (sensor time, ns)
        self._last_ns: int | None = None
        self._yaw: float | None = None
        self._decided = False
        self._dist = math.nan  # the monitor's distance at the last decision
        self._at = math.nan  # the last decision's time (s)

    def _check(self, obs: RangeScan) -> tuple[int, Array]:
        """Return the scan's time (ns) and cleaned ranges, or raise ObservationError."""
        t = obs.t_s
        if not isinstance(t, numbers.Real) or not math.isfinite(t):
            raise ObservationError(f"scan time t_s is {t!r}; expected a finite number of seconds")
        t_ns = round(t * 1e9)
        if self._last_ns is not None and t_ns < self._last_ns:
            raise ObservationError(
                f"scan at t_s {t:.6f} is older than the last ({self._last_ns / 1e9:.6f} s); "
                "expected scans in time order"
            )
        try:
            raw = np.asarray(obs.ranges, dtype=np.float64)
        except (TypeError, ValueError):
            raise ObservationError(f"scan at t_s {t:.6f}: ranges are not numbers") from None
        if raw.shape != (self.n_beams,):
            raise ObservationError(
                f"scan at t_s {t:.6f} has {raw.size} ranges in shape {raw.shape}; the config's "
                f"[sensor] ({self.cfg.sensor.kind}) has {self.n_beams} beams"
            )
        odo = obs.odometry
        if odo is None and self.odometry_needed:
            raise ObservationError(
                f"scan at t_s {t:.6f} has no odometry; the driver turns by angle or creeps "
                "past openings (reproduce.commit_turns, reproduce.junction_open_m) and needs it"
            )
        if odo is not None:
            for key in ("distance_m", "yaw_rad", "speed_mps"):
                v = getattr(odo, key)
                if not isinstance(v, numbers.Real) or not math.isfinite(v):
                    raise ObservationError(
                        f"scan at t_s {t:.6f}: odometry {key} is {v!r}; expected a finite number"
                    )
        return t_ns, clean_ranges(raw, self.cfg.sensor.max_range_m)

    def _odometry(self, odo: Odometry | None) -> None:
        if odo is None:
            return
        if self._yaw is not None:
            dyaw = (odo.yaw_rad - self._yaw + math.pi) % (2 * math.pi) - math.pi
            self.driver.moved(odo.distance_m, dyaw, odo.speed_mps)
            self._robot.v = odo.speed_mps
        self._yaw = odo.yaw_rad

    def _tick(self, t: float) -> None:
        self.driver.tick(self.online, t)
        self._decided, self._at = True, t
        self._dist = self.classifier.mahalanobis(self.driver.quad, self.driver.act)

    def act(self, obs: RangeScan, decide: bool | None = None) -> ReactiveDecision:
        """Take one scan and return the command in force after it.

        ``decide``: None decides by sensor time as ``lfd extract`` does (the module's
        note); True or False says whether this scan is a decision tick. Between ticks a
        committed turn that just ended gets a decision of its own (no hold under way).

        Raises
        ------
        ObservationError
            A time that is not finite or goes back, ranges of another layout, odometry
            missing where the driver needs it or not finite.
        """
        t_ns, ranges = self._check(obs)
        dr = self.driver
        decided = False
        if decide is None:  # the decisions due before this scan read the scans before it
            while self._due_ns is not None and self._due_ns < t_ns:
                self._tick(self._due_ns / 1e9)
                self._due_ns += self.period_ns
                decided = True
        self._last_ns = t_ns
        self._odometry(obs.odometry)
        self.online.push(ranges)
        self._scans += 1
        just_done = dr.scan(self.online)
        if decide is None:
            if self._scans == self.cfg.extract.window:
                self._due_ns = t_ns
            decide = self._due_ns == t_ns
            if decide:
                self._due_ns = t_ns + self.period_ns
        if decide:
            self._tick(obs.t_s)
            decided = True
        elif just_done and obs.t_s >= dr.hold_until and self._decided:
            dr.between(self.online, obs.t_s)
            self._at = obs.t_s
            self._dist = self.classifier.mahalanobis(dr.quad, dr.act)
            decided = True
        return self._decision(obs.t_s, decided)

    def _decision(self, t: float, decided: bool) -> ReactiveDecision:
        dr = self.driver
        if not self._decided:
            return ReactiveDecision(
                t, math.nan, None, 0.0, 0.0, False, math.nan, math.nan, False, ()
            )
        lin, ang = dr.command()
        dist = self._dist
        return ReactiveDecision(
            t_s=t, decision_t_s=self._at, action=self.actions[dr.act], linear_mps=lin,
            angular_rps=ang, decided=decided, probability=dr.p_act, mahalanobis=dist,
            deviation_warning=dist > self.monitor_limit, features=tuple(dr.x.tolist()),
        )  # fmt: skip
