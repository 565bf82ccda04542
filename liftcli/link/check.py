"""``liftcli robot check``: handshake, read the sensors without moving, judge robot and link.

The check never enables the robot or tares its sensors: it only says HELLO and then asks for
states (HEARTBEAT) at the control rate for a while, which is exactly the traffic of a session
without the setpoints. A robot that was moving is stopped by the HELLO itself (a new session
never inherits motion).

It judges what a session needs of the robot, so that "OK" means a session would not refuse it
for what the robot reports (``docs/hardware-link.md``, section 12):

* the handshake (:func:`~liftcli.link.client.robot_problems`): a watchdog of 1-100 ms, the
  control rate within ``max_rate_hz``, all four force sensors the safety monitor needs, axis
  ranges with min < max, positive speed and acceleration limits, finite numbers;
* the sensors: they delivered fresh samples while read (a ``sample_seq`` that stands still is
  a frozen sensor, which the monitor stops a lift on);
* the link: lost and corrupt frames within the budget of :mod:`liftcli.link.stats`;
* no fault latched: a robot holding one (an earlier lift's, e.g. WATCHDOG after its host
  vanished) may still have that lift's person on the holder, and a session asks the operator
  before it clears it. The check reports it and never clears it (it sends no ENABLE).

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
from typing import Any

from liftcli.errors import InputError, LinkError, Remedy
from liftcli.link import protocol as p
from liftcli.link.client import (
    MIN_RATE_HZ,
    LinkRobot,
    PortLike,
    RobotProblem,
    fault_name,
    robot_problems,
)
from liftcli.link.stats import LinkStats
from liftcli.robot.interface import SENSORS, Flag, RobotInfo, RobotState

CHECK_DURATION_RANGE_S = (0.1, 60.0)
FROZEN_AFTER_READS = 3  # reads without a new sample: what the monitor calls stale
NOT_TRIED = (
    "PLAN, TARE, ENABLE and motion (the check only reads); robot conformance tries them, "
    "with nobody on the holder"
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
    problems: tuple[RobotProblem, ...]  # empty: fit for a lift

    @property
    def ok(self) -> bool:
        return not self.problems

    def verdict(self) -> str:
        if self.ok:
            return "OK: robot and link fit for a lift"
        return "NOT OK: " + "; ".join(pr.message for pr in self.problems)

    def to_dict(self) -> dict[str, Any]:
        """The report as data (``robot check --json``): SI units, None for a missing figure."""
        h, s, st = self.hello, self.last, self.stats
        return {
            "robot": {
                "name": h.name,
                "firmware": h.firmware,
                "protocol": f"{h.major}.{h.minor}",
                "port": self.info.link,
                "watchdog_ms": h.watchdog_ms,
                "max_rate_hz": h.max_rate_hz,
            },
            "sensors": {
                "present": [n for n in SENSORS if n in self.info.sensors],
                "missing": list(self.info.missing_sensors()),
            },
            "mode": self.wire.mode.name.lower(),
            "fault": fault_name(self.wire.fault) if self.wire.fault else None,
            "axes": {
                a.name: {
                    "unit": a.unit,
                    "min": _num(a.min),
                    "max": _num(a.max),
                    "max_speed": _num(a.max_speed),
                    "max_accel": _num(a.max_accel),
                    "now": _num(pos),
                }
                for a, pos in zip(self.info.axes, s.position(), strict=True)
            },
            "geometry": {
                "ankle_x_m": _num(h.ankle_x_m),
                "ankle_y_m": _num(h.ankle_y_m),
                "saddle_height_m": _num(h.saddle_height_m),
            },
            "forces_n": {
                "chest": _num(s.chest_n),
                "armpit": _num(s.armpit_n),
                "foot_x": _num(s.foot_x_n),
                "foot_y": _num(s.foot_y_n),
                "tared": s.has(Flag.TARED),
            },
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


def _num(value: float) -> float | None:
    return value if math.isfinite(value) else None  # JSON has no NaN


def _sensor_problems(states: list[RobotState]) -> list[RobotProblem]:
    if len(states) >= FROZEN_AFTER_READS and all(s.seq == states[0].seq for s in states):
        return [
            RobotProblem(
                "frozen-sensors",
                f"the force sensors delivered no new sample in {len(states)} reads (sample_seq "
                f"stands at {states[0].seq}, so a lift would stop on stale sensors at once)",
            )
        ]
    return []


def _fault_problems(state: p.State) -> list[RobotProblem]:
    if not state.fault:
        return []
    return [
        RobotProblem(
            "fault-latched",
            f"the robot holds with fault {fault_name(state.fault)} latched (mode "
            f"{state.mode.name.lower()}): an earlier lift's person may still be on the holder; "
            "the check does not clear it: check that no one is on the holder and clear it with "
            "the operator's go in an interactive `liftcli session run`",
        )
    ]


def check_robot(
    url: str,
    *,
    rate_hz: float = 100.0,
    duration_s: float = 1.0,
    open_port: Callable[[str], PortLike] | None = None,
    monotonic: Callable[[], float] = time.monotonic,
    sleep: Callable[[float], None] = time.sleep,
) -> CheckReport:
    """The check of the robot on ``url`` (the module's docstring says what it judges).

    ``open_port`` makes ``url`` a port (default: pyserial's), and the link's clock and the
    pacing of the reads are ``monotonic`` and ``sleep``: a simulated line gives all three."""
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
    # The check reports an unfit robot's problems rather than refusing it at the handshake.
    robot = LinkRobot(
        url, rate_hz=rate_hz, refuse_unfit=False, monotonic=monotonic, open_port=open_port
    )
    try:
        info = robot.connect()
        assert robot.hello_ack is not None
        period_s = 1.0 / rate_hz
        n = max(1, round(duration_s * rate_hz))
        states: list[RobotState] = []
        start = monotonic()
        for k in range(n):
            delay = start + k * period_s - monotonic()
            if delay > 0:
                sleep(delay)
            try:
                states.append(robot.read_state())
            except LinkError:
                if not states:
                    raise
                break  # the link failed: report what was read, and why
        elapsed = monotonic() - start
        fresh = sum(1 for a, b in itertools.pairwise(states) if b.seq != a.seq)
        problems = list(robot_problems(robot.hello_ack, rate_hz))
        health = robot.health()
        if health is None:
            problems += _sensor_problems(states)
        else:  # a silent link repeats its last sample too: the link is the problem named
            problems.append(RobotProblem("link", health.removeprefix("link: ")))
        wire = robot.wire_state
        assert wire is not None
        problems[:0] = _fault_problems(wire)  # first: what stands before any other
        return CheckReport(
            info=info,
            hello=robot.hello_ack,
            wire=wire,
            first=states[0],
            last=states[-1],
            samples=len(states),
            fresh=fresh + 1,
            duration_s=elapsed,
            rate_hz=rate_hz,
            stats=robot.link_stats(),
            problems=tuple(problems),
        )
    finally:
        robot.close()
