"""Whether the robot the handshake found is fit to be driven: what in its HELLO_ACK makes it
unfit (:func:`robot_problems`: watchdog, rate, sensors, axis limits) and whether its geometry
is the host's (:func:`geometry_mismatch`). The link client refuses such a robot before anything
moves; ``robot check`` reports the same judgement.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from liftcli.errors import MessagePart, Remedy
from liftcli.link import protocol as p
from liftcli.robot.interface import SENSORS
from liftcli.robotconfig import RobotConfig

GEOMETRY_TOL_M = 0.001  # the robot's ankle and saddle may differ from the host's this much

SENSOR_BITS = dict(
    zip(SENSORS, (p.Sensor.CHEST, p.Sensor.ARMPIT, p.Sensor.FOOT_X, p.Sensor.FOOT_Y), strict=True)
)

# Judged by the session itself (it names what the monitor needs): not refused by connect().
LEFT_TO_THE_SESSION = frozenset({"sensors"})


@dataclass(frozen=True)
class RobotProblem:
    """One reason a robot is not fit for a lift, as ``robot check`` names it."""

    code: str  # watchdog, rate, sensors, axis-range, axis-speed, axis-accel, not-finite, ...
    message: str  # one line, what is wrong with the value the robot reported


def robot_problems(ack: p.HelloAck, rate_hz: float) -> tuple[RobotProblem, ...]:
    """What in the robot's HELLO_ACK makes it unfit to be driven at ``rate_hz``.

    The protocol's major version is not judged here: a robot of another major version is
    refused at the handshake, since none of its fields can be read.
    """
    found = [*_watchdog_problems(ack), *_rate_and_sensor_problems(ack, rate_hz)]
    values = (ack.ankle_x_m, ack.ankle_y_m, ack.saddle_height_m)
    for name, v in zip(p.HelloAck.FLOAT_FIELDS[:3], values, strict=True):
        if not math.isfinite(v):
            found.append(RobotProblem("not-finite", f"the robot reports {name} = {v}"))
    for axis_name, a, unit in (("x", ack.x, "m"), ("y", ack.y, "m"), ("alpha", ack.alpha, "rad")):
        found += _axis_problems(axis_name, a, unit)
    return tuple(found)


def _watchdog_problems(ack: p.HelloAck) -> list[RobotProblem]:
    limit_ms = round(p.WATCHDOG_S * 1000)
    if ack.watchdog_ms == 0:
        return [
            RobotProblem(
                "watchdog",
                f"the robot reports a watchdog of 0 ms, that is none: it would never stop on "
                f"its own when the host falls silent (liftcli needs 1-{limit_ms} ms)",
            )
        ]
    if ack.watchdog_ms > limit_ms:
        return [
            RobotProblem(
                "watchdog",
                f"the robot's watchdog is {ack.watchdog_ms} ms (liftcli needs {limit_ms} ms or "
                "less)",
            )
        ]
    return []


def _rate_and_sensor_problems(ack: p.HelloAck, rate_hz: float) -> list[RobotProblem]:
    found = []
    if ack.max_rate_hz < rate_hz:
        found.append(
            RobotProblem(
                "rate",
                f"the robot takes setpoints at up to {ack.max_rate_hz} Hz, not {rate_hz:g} Hz",
            )
        )
    missing = [name for name, bit in SENSOR_BITS.items() if not ack.sensors & bit]
    if missing:
        found.append(
            RobotProblem(
                "sensors",
                f"the robot has no {', '.join(missing)} force sensor"
                f"{'s' if len(missing) > 1 else ''} (the safety monitor needs "
                f"{', '.join(SENSORS)})",
            )
        )
    return found


def _axis_problems(axis_name: str, a: p.AxisInfo, unit: str) -> list[RobotProblem]:
    numbers = {"min": a.min, "max": a.max, "max_speed": a.max_speed, "max_accel": a.max_accel}
    bad = [k for k, v in numbers.items() if not math.isfinite(v)]
    if bad:
        return [
            RobotProblem(
                "not-finite",
                f"axis {axis_name}: the robot reports "
                + ", ".join(f"{k} = {numbers[k]}" for k in bad),
            )
        ]
    found = []
    if a.min >= a.max:
        found.append(
            RobotProblem(
                "axis-range",
                f"axis {axis_name}: range {a.min:g} to {a.max:g} {unit} is empty or "
                "inverted (min >= max)",
            )
        )
    if a.max_speed <= 0:
        found.append(
            RobotProblem(
                "axis-speed",
                f"axis {axis_name}: speed limit {a.max_speed:g} {unit}/s is not positive",
            )
        )
    if a.max_accel <= 0:
        found.append(
            RobotProblem(
                "axis-accel",
                f"axis {axis_name}: acceleration limit {a.max_accel:g} {unit}/s^2 is not positive",
            )
        )
    return found


def geometry_mismatch(ack: p.HelloAck, robot: RobotConfig) -> tuple[MessagePart, ...] | None:
    """One line (its parts) when the robot's ankle or saddle differ from the host's
    configuration."""
    pairs = (
        ("ankle x", ack.ankle_x_m, robot.ankle_x_m),
        ("ankle y", ack.ankle_y_m, robot.ankle_y_m),
        ("saddle height", ack.saddle_height_m, robot.saddle_height_m),
    )
    if all(abs(r - h) <= GEOMETRY_TOL_M for _, r, h in pairs):
        return None
    robot_side = ", ".join(f"{n} {r * 1000:.0f} mm" for n, r, _ in pairs)
    host_side = ", ".join(f"{n} {h * 1000:.0f} mm" for n, _, h in pairs)
    return (
        f"the robot reports {robot_side}; liftcli's robot configuration ({robot.name}) has "
        f"{host_side}: the lift would be planned on another geometry (give ",
        Remedy("robot_config"),
        " the machine's figures)",
    )
