"""A session's words, typed: control mode, speed, outcome and trip codes.

A leaf module (the CLI parses these at start-up). Each is a ``StrEnum`` whose values are the
strings a recording stores and ``--json`` prints, so a member compares equal to its string.
"""

from __future__ import annotations

from enum import StrEnum


class ControlMode(StrEnum):
    POSITION = "position"  # follow the reference
    COMPLIANT = "compliant"  # comply with the chest force (bounded holder-angle correction)


class Speed(StrEnum):
    REALTIME = "realtime"  # paced by the clock
    MAX = "max"  # unpaced on a simulated clock (a simulated robot only)


class Outcome(StrEnum):
    COMPLETED = "completed"
    PROTECTIVE_STOP = "protective-stop"
    GO_REFUSED = "go-refused"
    ERROR = "error"  # the recording's end record when finishing the session itself failed
    INTERRUPTED = "interrupted"  # a recovered recording's: the session never wrote its end


class TripCode(StrEnum):
    """Why a session stopped: the monitor's checks, then the runner's own."""

    OPERATOR_ABORT = "operator-abort"
    IO_ERROR = "io-error"
    STALE_SENSORS = "stale-sensors"
    SENSOR_FAULT = "sensor-fault"
    ROBOT_FAULT = "robot-fault"
    POSE_INFEASIBLE = "pose-infeasible"
    CHEST_FORCE = "chest-force"
    ARMPIT_FORCE = "armpit-force"
    CHEST_CONTACT_LOST = "chest-contact-lost"
    TRACKING_ERROR = "tracking-error"
    # the runner's: a failing link, a refused SETPOINT, the approach's own checks
    ROBOT_ERROR = "robot-error"
    ROBOT_REFUSED = "robot-refused"
    APPROACH_FORCE = "approach-force"
    APPROACH_EARLY_CONTACT = "approach-early-contact"
    APPROACH_NO_CONTACT = "approach-no-contact"
    APPROACH_CONTACT = "approach-contact"
    DID_NOT_LEAN_ON = "did-not-lean-on"
    GO_REFUSED = "go-refused"
