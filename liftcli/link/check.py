"""``liftcli robot check``: handshake, read the sensors without moving, judge the link.

The check never enables the robot or tares its sensors: it only says HELLO and then asks for
states (HEARTBEAT) at the control rate for a while, which is exactly the traffic of a session
without the setpoints. A robot that was moving is stopped by the HELLO itself (a new session
never inherits motion).
"""

from __future__ import annotations

import itertools
import time
from dataclasses import dataclass

from liftcli.errors import InputError, LinkError
from liftcli.link import protocol as p
from liftcli.link.client import MIN_RATE_HZ, LinkRobot
from liftcli.link.stats import LinkStats
from liftcli.robot.interface import RobotInfo, RobotState

CHECK_DURATION_RANGE_S = (0.1, 60.0)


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
    problem: str | None  # the link's verdict: None within the budget


def check_robot(url: str, *, rate_hz: float = 100.0, duration_s: float = 1.0) -> CheckReport:
    low, high = CHECK_DURATION_RANGE_S
    if not low <= duration_s <= high:
        raise InputError(f"--duration {duration_s:g} s is outside {low:g}-{high:g} s")
    if not MIN_RATE_HZ <= rate_hz <= 1000.0:
        raise InputError(f"--rate {rate_hz:g} Hz is outside {MIN_RATE_HZ:g}-1000 Hz")
    robot = LinkRobot(url, rate_hz=rate_hz)
    try:
        info = robot.connect()
        assert robot.hello_ack is not None
        period_s = 1.0 / rate_hz
        n = max(1, round(duration_s * rate_hz))
        states: list[RobotState] = []
        start = time.monotonic()
        for k in range(n):
            delay = start + k * period_s - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            try:
                states.append(robot.read_state())
            except LinkError:
                if not states:
                    raise
                break  # the link failed: report what was read, and why
        elapsed = time.monotonic() - start
        fresh = sum(1 for a, b in itertools.pairwise(states) if b.seq != a.seq)
        health = robot.health()
        problem = None if health is None else health.removeprefix("link: ")
        wire = robot.wire_state
        assert wire is not None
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
            problem=problem,
        )
    finally:
        robot.close()
