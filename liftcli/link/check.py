"""``liftcli robot check``: handshake, read the sensors without moving, judge robot and link.

The check never enables the robot or tares its sensors: it only says HELLO and then asks for
states (HEARTBEAT) at the control rate for a while, which is exactly the traffic of a session
without the setpoints. A robot that was moving is stopped by the HELLO itself (a new session
never inherits motion).

It judges the robot with the session's own pre-flight judgment,
:func:`liftcli.session.preflight.judge_robot`, so that "OK" means a session's pre-flight would
refuse it for nothing it reports, and a refusal reads the same in both
(``docs/hardware-link.md``, section 12): the handshake (watchdog, rate, finite numbers, axis
limits), the four force sensors, the geometry (ankle and saddle) against the robot
configuration a session plans on (``robot_config``: the built-in one unless told), the mode,
the holder's pose within the reported ranges, and a fault latched by an earlier lift (whose
person may still be on the holder: the check names it and never clears it, it sends no
ENABLE; a session's go clears it with the operator's word). On top, what reading for a while
shows, which a session's monitor stops a lift on:

* the sensors delivered fresh samples while read (a ``sample_seq`` that stands still is a
  frozen sensor);
* the link: lost and corrupt frames within the budget of :mod:`liftcli.link.stats`.

Every problem is named in the report; the check fails (exit 2) when there is any.

It sends no PLAN, TARE, ENABLE or SETPOINT: it has no person to plan for, and a PLAN is not
a reading (a simulated robot simulates the person it names from then on, a real one logs a
lift). So "OK" says what reading shows, no more: whether the robot takes a session's PLAN,
tares and follows setpoints is what ``robot conformance`` tries (:data:`NOT_TRIED`).

Time and the port are given (issue 20, one clock), as to the link client: ``monotonic``,
``sleep`` and ``open_port``, the wall clock and pyserial unless told;
:class:`liftcli.link.conformance.EmulatorLine` gives all three in simulated time, over the
emulator's robot on a simulated serial line (``--port sim://emulator``).
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from liftcli.errors import InputError, LinkError, MessagePart, Remedy, Spell, render_parts
from liftcli.link import protocol as p
from liftcli.link.client import MIN_RATE_HZ, LinkRobot, PortLike, fault_name
from liftcli.link.stats import LinkStats
from liftcli.robot.interface import SENSORS, Flag, RobotInfo, RobotState
from liftcli.robotconfig import RobotConfig, load_robot_config
from liftcli.session.preflight import FAULT_LATCHED, Problem, judge_robot, resting_loads

CHECK_DURATION_RANGE_S = (0.1, 60.0)
FROZEN_AFTER_READS = 3  # reads without a new sample: what the monitor calls stale
NOT_TRIED = (
    "PLAN, TARE, ENABLE and motion (the check only reads); robot conformance tries them, "
    "with nobody on the holder; a session also checks its own lift against the axis limits "
    "reported"
)


@dataclass(frozen=True)
class CheckReport:
    info: RobotInfo
    hello: p.HelloAck
    wire: p.State  # the last state as sent: mode and fault code
    first: RobotState
    last: RobotState
    samples: int  # states read
    fresh: int  # of which carried a new sensor sample
    duration_s: float
    rate_hz: float
    stats: LinkStats
    problems: tuple[Problem, ...]  # empty: fit for a lift
    robot_name: str = ""  # the robot configuration the geometry was judged against
    # what the holder carries against the robot's zero beyond the approach's limits: someone
    # rests on it (a lift is refused until they are put down)
    resting: tuple[str, ...] = ()

    @property
    def ok(self) -> bool:
        return not self.problems

    def problem_parts(self) -> tuple[MessagePart, ...]:
        """Every problem, in parts, one after another ("; " between)."""
        parts: list[MessagePart] = []
        for k, pr in enumerate(self.problems):
            parts += ["; "] if k else []
            parts += pr.parts
        return tuple(parts)

    def verdict(self, spell: Spell | None = None) -> str:
        """One line; ``spell`` names the settings a problem names (the CLI's flags)."""
        if self.ok and self.resting:
            return render_parts(
                (
                    "OK: robot and link fit, but someone rests on the holder ("
                    + "; ".join(self.resting)
                    + "): a lift is refused until they are put down (",
                    Remedy("lower", True, "{option}", "a lowering"),
                    ")",
                ),
                spell,
            )
        if self.ok:
            return "OK: robot and link fit for a lift"
        return "NOT OK: " + render_parts(self.problem_parts(), spell)

    def to_dict(self) -> dict[str, Any]:
        """The report as data (``robot check --json``): SI units, None for a missing figure."""
        st = self.stats
        return {
            "robot": _robot_dict(self.hello, self.info),
            "sensors": {
                "present": [n for n in SENSORS if n in self.info.sensors],
                "missing": list(self.info.missing_sensors()),
            },
            "mode": self.wire.mode.name.lower(),
            "fault": fault_name(self.wire.fault) if self.wire.fault else None,
            "axes": _axes_dict(self.info, self.last),
            "geometry": {
                "ankle_x_m": _num(self.hello.ankle_x_m),
                "ankle_y_m": _num(self.hello.ankle_y_m),
                "saddle_height_m": _num(self.hello.saddle_height_m),
            },
            "forces_n": _forces_dict(self.last),
            "resting_on_holder": list(self.resting),
            "samples": {
                "read": self.samples,
                "fresh": self.fresh,
                "duration_s": round(self.duration_s, 4),
                "rate_hz": self.rate_hz,
            },
            "link": {
                "frames_sent": st.sent,
                "frames_received": st.received,
                "frames_lost": st.lost,
                "frames_corrupt": st.corrupt,
                "frames_answered": st.answered,
                "rtt_samples": st.timed,
                "rtt_p50_ms": _num(st.rtt_p50_ms),
                "rtt_p99_ms": _num(st.rtt_p99_ms),
                "rtt_max_ms": _num(st.rtt_max_ms),
                "robot_rx_lost": st.robot_rx_lost,
                "robot_rx_corrupt": st.robot_rx_corrupt,
            },
            "ok": self.ok,
            "verdict": self.verdict(),
            "problems": [{"code": pr.code, "message": pr.message} for pr in self.problems],
        }


def _robot_dict(hello: p.HelloAck, info: RobotInfo) -> dict[str, Any]:
    """Who the robot says it is, on which port, and its watchdog and rate."""
    return {
        "name": hello.name,
        "firmware": hello.firmware,
        "protocol": f"{hello.major}.{hello.minor}",
        "port": info.link,
        "watchdog_ms": hello.watchdog_ms,
        "max_rate_hz": hello.max_rate_hz,
    }


def _axes_dict(info: RobotInfo, state: RobotState) -> dict[str, dict[str, Any]]:
    """Each axis's reported limits and where ``state`` has it, as :meth:`CheckReport.to_dict`
    gives them."""
    return {
        a.name: {
            "unit": a.unit,
            "min": _num(a.min),
            "max": _num(a.max),
            "max_speed": _num(a.max_speed),
            "max_accel": _num(a.max_accel),
            "now": _num(pos),
        }
        for a, pos in zip(info.axes, state.position(), strict=True)
    }


def _forces_dict(state: RobotState) -> dict[str, Any]:
    """The four forces ``state`` measured (N), and whether they were tared."""
    return {
        "chest": _num(state.chest_n),
        "armpit": _num(state.armpit_n),
        "foot_x": _num(state.foot_x_n),
        "foot_y": _num(state.foot_y_n),
        "tared": state.has(Flag.TARED),
    }


def _num(value: float) -> float | None:
    return value if math.isfinite(value) else None  # JSON has no NaN


def _sensor_problems(states: list[RobotState]) -> list[Problem]:
    if len(states) >= FROZEN_AFTER_READS and all(s.seq == states[0].seq for s in states):
        return [
            Problem(
                "frozen-sensors",
                (
                    f"the force sensors delivered no new sample in {len(states)} reads "
                    f"(sample_seq stands at {states[0].seq}, so a lift would stop on stale "
                    "sensors at once)",
                ),
            )
        ]
    return []


def check_robot(
    url: str,
    *,
    rate_hz: float = 100.0,
    duration_s: float = 1.0,
    robot_config: Path | None = None,
    open_port: Callable[[str], PortLike] | None = None,
    monotonic: Callable[[], float] = time.monotonic,
    sleep: Callable[[float], None] = time.sleep,
) -> CheckReport:
    """The check of the robot on ``url`` (the module's docstring says what it judges), its
    geometry against ``robot_config`` (a TOML file over the built-in configuration, as a
    session's ``robot_config``).

    ``open_port`` makes ``url`` a port (default: pyserial's), and the link's clock and the
    pacing of the reads are ``monotonic`` and ``sleep``: a simulated line gives all three."""
    _check_settings(duration_s, rate_hz)
    config = load_robot_config(robot_config)  # bad input before anything is sent
    # The check reports an unfit robot's problems rather than refusing it at the handshake.
    robot = LinkRobot(
        url, rate_hz=rate_hz, refuse_unfit=False, monotonic=monotonic, open_port=open_port
    )
    try:
        info = robot.connect()
        assert robot.hello_ack is not None
        reading = _Reading.of(robot, info, rate_hz, duration_s, monotonic, sleep)
        states = reading.states
        problems = _problems(robot, info, reading, config, rate_hz)
        wire = robot.wire_state
        assert wire is not None
        return CheckReport(
            info=info,
            hello=robot.hello_ack,
            wire=wire,
            first=states[0],
            last=states[-1],
            samples=len(states),
            fresh=reading.fresh() + 1,
            duration_s=reading.elapsed_s,
            rate_hz=rate_hz,
            stats=robot.link_stats(),
            problems=problems,
            robot_name=config.name,
            resting=tuple(resting_loads(states[-1], config.approach)),
        )
    finally:
        robot.close()


def _check_settings(duration_s: float, rate_hz: float) -> None:
    """An :class:`InputError` for a duration or a rate the check does not read at."""
    low, high = CHECK_DURATION_RANGE_S
    if not low <= duration_s <= high:
        raise InputError(
            Remedy("duration_s", duration_s, "{option} {value:g} s"),
            f" is outside {low:g}-{high:g} s",
        )
    if not MIN_RATE_HZ <= rate_hz <= 1000.0:
        raise InputError(
            Remedy("rate_hz", rate_hz, "{option} {value:g} Hz"),
            f" is outside {MIN_RATE_HZ:g}-1000 Hz",
        )


@dataclass(frozen=True)
class _Reading:
    """The states the check read, at least one; the fault the first one names, as the session
    reads it; how long the reading took (s)."""

    states: list[RobotState]
    fault: str
    elapsed_s: float

    @classmethod
    def of(
        cls,
        robot: LinkRobot,
        info: RobotInfo,
        rate_hz: float,
        duration_s: float,
        monotonic: Callable[[], float],
        sleep: Callable[[float], None],
    ) -> _Reading:
        """The states of the connected ``robot`` over ``duration_s``, one per period of
        ``rate_hz`` (at least one). A link that fails after the first is reported with what
        was read (its health says why); one that fails on the first raises."""
        period_s = 1.0 / rate_hz
        n = max(1, round(duration_s * rate_hz))
        states: list[RobotState] = []
        fault = ""  # the robot's fault as the first state names it (as the session reads it)
        start = monotonic()
        for k in range(n):
            delay = start + k * period_s - monotonic()
            if delay > 0:
                sleep(delay)
            try:
                states.append(robot.read_state())
                if k == 0:
                    fault = info.latched_fault or robot.fault_description()
            except LinkError:
                if not states:
                    raise
                break  # the link failed: report what was read, and why
        return cls(states, fault, monotonic() - start)

    def fresh(self) -> int:
        """How many states after the first carried a new sensor sample."""
        return sum(1 for a, b in itertools.pairwise(self.states) if b.seq != a.seq)


def _problems(
    robot: LinkRobot, info: RobotInfo, reading: _Reading, config: RobotConfig, rate_hz: float
) -> tuple[Problem, ...]:
    """What the session's pre-flight judges, on the first state as the session reads it, and
    what reading for a while shows: frozen sensors, or the link's health. A latched fault
    first."""
    assert robot.hello_ack is not None
    states = reading.states
    problems = list(
        judge_robot(
            info, states[0], config, hello=robot.hello_ack, rate_hz=rate_hz, fault=reading.fault
        )
    )
    health = robot.health()
    if health is None:
        problems += _sensor_problems(states)
    else:  # a silent link repeats its last sample too: the link is the problem named
        problems.append(Problem("link", (health.removeprefix("link: "),)))
    # A latched fault first: it stands before any other (the person may be on the holder).
    problems.sort(key=lambda pr: pr.code != FAULT_LATCHED)
    return tuple(problems)
