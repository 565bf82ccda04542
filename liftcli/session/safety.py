"""The safety monitor: every cycle, is it still safe to move? If not, why.

Checks, in the order a trip reports them:

1. the operator's abort (Ctrl-C, SIGTERM) and an I/O error while recording (the runner
   passes them in);
2. stale sensor data: no fresh sample (``seq`` unchanged) for :data:`STALE_CYCLES` cycles;
3. the robot's own status: a latched ``FAULT``, or ``POSE_INFEASIBLE`` (the care-receiver's
   legs cannot follow the holder pose);
4. chest and armpit force above their limits;
5. tracking error: the measured pose further from the last setpoint than
   :data:`TRACKING_LIMIT_M` (x, y) or :data:`TRACKING_LIMIT_RAD` (alpha).

Force limits are per profile: by default derived from that profile's predicted comfort forces
(:func:`default_limits`, documented in ``docs/sessions.md``), overridable per session.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from liftcli.errors import InputError
from liftcli.numbers import distinct
from liftcli.robot.interface import Flag, RobotState, Setpoint
from liftcli.statics import ComfortForces

CHEST_LIMIT_FACTOR = 1.5
ARMPIT_LIMIT_FACTOR = 1.5
ARMPIT_LIMIT_MARGIN_N = 30.0
TRACKING_LIMIT_M = 0.015
TRACKING_LIMIT_RAD = math.radians(2.0)
STALE_CYCLES = 3
WARN_FRACTION = 0.8  # a warning event when a force first passes this share of its limit

_FAULT = int(Flag.FAULT)
_POSE_INFEASIBLE = int(Flag.POSE_INFEASIBLE)


@dataclass(frozen=True)
class SafetyLimits:
    chest_n: float
    armpit_n: float
    tracking_m: float = TRACKING_LIMIT_M
    tracking_rad: float = TRACKING_LIMIT_RAD
    stale_cycles: int = STALE_CYCLES

    def to_dict(self) -> dict[str, float]:
        return {
            "chest_n": self.chest_n,
            "armpit_n": self.armpit_n,
            "tracking_mm": self.tracking_m * 1000.0,
            "tracking_deg": math.degrees(self.tracking_rad),
            "stale_cycles": self.stale_cycles,
        }


def default_limits(
    forces: tuple[ComfortForces, ...],
    *,
    chest_n: float | None = None,
    armpit_n: float | None = None,
) -> SafetyLimits:
    """Chest: 1.5 x the largest predicted chest force. Armpit: the larger of 1.5 x and
    +30 N over the largest predicted armpit force (predicted armpit forces are small, so a
    bare factor would sit inside the swing of a correct lift and the sensor noise)."""
    max_chest = max(f.chest_n for f in forces)
    max_armpit = max(f.armpit_n for f in forces)
    chest = CHEST_LIMIT_FACTOR * max_chest if chest_n is None else chest_n
    armpit = (
        max(ARMPIT_LIMIT_FACTOR * max_armpit, max_armpit + ARMPIT_LIMIT_MARGIN_N)
        if armpit_n is None
        else armpit_n
    )
    for name, value in (("chest limit", chest), ("armpit limit", armpit)):
        if not (math.isfinite(value) and value > 0):
            raise InputError(f"{name} {value:g} N must be a positive number")
    if chest_n is not None and chest_n <= max_chest:
        raise InputError(
            f"chest limit {chest_n:g} N is not above the largest predicted comfort chest force "
            f"{max_chest:.0f} N: the lift would stop on its own plan"
        )
    if armpit_n is not None and armpit_n <= max_armpit:
        raise InputError(
            f"armpit limit {armpit_n:g} N is not above the largest predicted comfort armpit "
            f"force {max_armpit:.0f} N: the lift would stop on its own plan"
        )
    return SafetyLimits(chest_n=chest, armpit_n=armpit)


@dataclass(frozen=True)
class Trip:
    """Why the monitor wants a protective stop."""

    code: str  # operator-abort, io-error, stale-sensors, robot-fault, pose-infeasible,
    # chest-force, armpit-force, tracking-error; the runner adds robot-error (a failing link)
    message: str


class SafetyMonitor:
    def __init__(self, limits: SafetyLimits) -> None:
        self.limits = limits
        self._last_seq: int | None = None
        self._stale = 0
        self._warned: set[str] = set()
        self.warnings: list[str] = []  # new warnings since the last check, for the recorder

    def check(
        self,
        state: RobotState,
        setpoint: Setpoint | None,
        *,
        abort: str | None = None,
        io_error: str | None = None,
    ) -> Trip | None:
        self.warnings = []
        if abort:
            return Trip("operator-abort", f"operator abort ({abort})")
        if io_error:
            return Trip("io-error", f"recording failed: {io_error}")
        lim = self.limits
        if self._last_seq is not None and state.seq == self._last_seq:
            self._stale += 1
            if self._stale >= lim.stale_cycles:
                return Trip(
                    "stale-sensors",
                    f"no fresh sensor sample for {self._stale} cycles (last at "
                    f"t = {state.t_s:.2f} s)",
                )
        else:
            self._stale = 0
        self._last_seq = state.seq
        if state.flags & _FAULT:
            return Trip("robot-fault", "the robot reports a fault")
        if state.flags & _POSE_INFEASIBLE:
            return Trip(
                "pose-infeasible",
                "the care-receiver's legs cannot follow the holder pose (feet unloaded)",
            )
        for code, name, value, limit in (
            ("chest-force", "chest", state.chest_n, lim.chest_n),
            ("armpit-force", "armpit", state.armpit_n, lim.armpit_n),
        ):
            if not math.isfinite(value):
                return Trip(code, f"{name} force reading is not a number ({value})")
            if value > limit:
                shown, limit_shown = distinct(value, limit, 1)
                return Trip(code, f"{name} force {shown} N is above its limit {limit_shown} N")
            if value > WARN_FRACTION * limit and code not in self._warned:
                self._warned.add(code)
                self.warnings.append(
                    f"{name} force {value:.1f} N passed {WARN_FRACTION:.0%} of its limit "
                    f"{limit:.1f} N"
                )
        if setpoint is not None:
            for axis, err, limit, unit, scale in (
                ("x", state.x_m - setpoint.x_m, lim.tracking_m, "mm", 1000.0),
                ("y", state.y_m - setpoint.y_m, lim.tracking_m, "mm", 1000.0),
                (
                    "alpha",
                    state.alpha_rad - setpoint.alpha_rad,
                    lim.tracking_rad,
                    "deg",
                    180.0 / math.pi,
                ),
            ):
                if abs(err) > limit:
                    shown, lim_shown = distinct(abs(err) * scale, limit * scale, 1)
                    return Trip(
                        "tracking-error",
                        f"axis {axis} is {shown} {unit} from its setpoint "
                        f"(limit {lim_shown} {unit})",
                    )
        return None
