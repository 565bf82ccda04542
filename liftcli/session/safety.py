"""The safety monitor: every cycle, is it still safe to move? If not, why.

It trusts no input: not the plan's forces (capped by the robot's ceilings), not the robot's
readings (impossible values trip), not the clock (staleness is decided by time). Checks, in the
order a trip reports them:

1. the operator's abort (Ctrl-C, SIGTERM, SIGHUP) and an I/O error while recording (the runner
   passes them in);
2. stale sensor data: no fresh sample (``seq`` unchanged) for :data:`STALE_AFTER_S` of session
   time (or 2.5 control periods, whichever is longer), measured on the host's clock, so a late
   loop that reads the same sample twice in quick succession is not a stale sensor;
3. impossible readings: a force that is not a finite number, a chest, armpit or vertical foot
   force below :data:`NEGATIVE_TOLERANCE_N` below zero (a force sensor cannot pull), or a
   force sensor whose value repeats bit for bit over :data:`FROZEN_SAMPLES` fresh samples (real
   sensors carry noise: a frozen value is a sensor that lies);
4. the robot's own status: a latched ``FAULT``, or ``POSE_INFEASIBLE`` (the care-receiver's
   legs cannot follow the holder pose);
5. chest and armpit force above their limits, and the chest force below its floor (the
   contact is lost: the person is no longer on the holder as planned);
6. tracking error, on fresh samples: the measured pose further from the last setpoint than
   :data:`TRACKING_LIMIT_M` (x, y) or :data:`TRACKING_LIMIT_RAD` (alpha).

Force limits are per profile: by default derived from that profile's predicted comfort forces
(:func:`default_limits`), overridable per session, and never above the robot configuration's
ceilings (``[safety]`` in ``liftcli/data/robot.toml``), whatever the input or flag. Every bound is
documented in ``docs/sessions.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from liftcli.errors import InputError
from liftcli.mechanics.statics import ComfortForces
from liftcli.numbers import distinct
from liftcli.robot.interface import Flag, RobotState, Setpoint
from liftcli.robotconfig import ForceCeilings
from liftcli.session.vocabulary import TripCode

CHEST_LIMIT_FACTOR = 1.5
ARMPIT_LIMIT_FACTOR = 1.5
ARMPIT_LIMIT_MARGIN_N = 30.0
CHEST_FLOOR_FRACTION = 0.5  # of the smallest predicted chest force: below it, contact is lost
TRACKING_LIMIT_M = 0.015
TRACKING_LIMIT_RAD = math.radians(2.0)
# No fresh sample for this long (5 periods at 100 Hz) is a stale sensor: the one figure of
# docs/hardware-link.md §7, docs/sessions.md and docs/risks.md H6 (tests/test_protocol_figures.py
# reads them). Below it a loaded host's late cycle, or a lost frame or two, would stop a lift.
STALE_AFTER_S = 0.05
STALE_PERIODS = 2.5  # ... or this many control periods, at slow rates
NEGATIVE_TOLERANCE_N = 5.0  # about six sigma of the sensors' noise below zero
FROZEN_SAMPLES = 10  # fresh samples with a bit-identical force value: a frozen sensor
WARN_FRACTION = 0.8  # a warning event when a force first passes this share of its limit
DEFAULT_PERIOD_S = 0.01

_FAULT = int(Flag.FAULT)
_POSE_INFEASIBLE = int(Flag.POSE_INFEASIBLE)


@dataclass(frozen=True)
class SafetyLimits:
    chest_n: float
    armpit_n: float
    chest_floor_n: float = 0.0
    tracking_m: float = TRACKING_LIMIT_M
    tracking_rad: float = TRACKING_LIMIT_RAD
    stale_after_s: float = STALE_AFTER_S
    period_s: float = DEFAULT_PERIOD_S  # the control period, for callers that give no time
    # The chest floor is armed once the chest force first reaches it, or at this session time,
    # whichever comes first (0: from the start). After the approach the lift starts at the
    # contact's small preload and the person leans on within a fraction of a second.
    floor_arm_s: float = 0.0
    # Until the floor arms, the chest force stays above the contact's own floor (the approach's
    # preload less its tolerance): the person leans on from a contact, never from none. The
    # default is no floor beyond the readings check.
    contact_floor_n: float = -NEGATIVE_TOLERANCE_N
    # How far below zero a force may read (sensor noise). Untared sensors read their bias:
    # the approach backing off before its tare sets this to infinity (the force limits stay).
    negative_tolerance_n: float = NEGATIVE_TOLERANCE_N

    def for_rate(self, rate_hz: float) -> SafetyLimits:
        """These limits for a loop at ``rate_hz``: staleness at least 2.5 periods."""
        period = 1.0 / rate_hz
        return replace(
            self, period_s=period, stale_after_s=max(STALE_AFTER_S, STALE_PERIODS * period)
        )

    def to_dict(self) -> dict[str, float]:
        return {
            "chest_n": self.chest_n,
            "armpit_n": self.armpit_n,
            "chest_floor_n": self.chest_floor_n,
            "tracking_mm": self.tracking_m * 1000.0,
            "tracking_deg": math.degrees(self.tracking_rad),
            "stale_after_ms": self.stale_after_s * 1000.0,
        }


def default_limits(
    forces: tuple[ComfortForces, ...],
    *,
    chest_n: float | None = None,
    armpit_n: float | None = None,
    ceilings: ForceCeilings | None = None,
) -> SafetyLimits:
    """Chest: 1.5 x the largest predicted chest force. Armpit: the larger of 1.5 x and
    +30 N over the largest predicted armpit force (predicted armpit forces are small, so a
    bare factor would sit inside the swing of a correct lift and the sensor noise). Neither
    above the robot's ceilings, whatever the forces or the flags say. Chest floor: half the
    smallest predicted chest force."""
    ceil = ceilings or ForceCeilings()
    max_chest = max(f.chest_n for f in forces)
    max_armpit = max(f.armpit_n for f in forces)
    for name, value in (("chest limit", chest_n), ("armpit limit", armpit_n)):
        if value is not None and not (math.isfinite(value) and value > 0):
            raise InputError(f"{name} {value:g} N must be a positive number")
    for name, peak, ceiling in (
        ("chest", max_chest, ceil.chest_n),
        ("armpit", max_armpit, ceil.armpit_n),
    ):
        if peak >= ceiling:
            raise InputError(
                f"the largest comfort {name} force {peak:.1f} N is not below the robot's "
                f"ceiling {ceiling:g} N: no lift may push that hard; check the forces"
            )
    for name, value, ceiling in (
        ("chest limit", chest_n, ceil.chest_n),
        ("armpit limit", armpit_n, ceil.armpit_n),
    ):
        if value is not None and value > ceiling:
            raise InputError(
                f"{name} {value:g} N is above the robot's ceiling {ceiling:g} N, which no "
                "flag can raise (robot configuration, [safety])"
            )
    derived_chest = min(CHEST_LIMIT_FACTOR * max_chest, ceil.chest_n)
    derived_armpit = min(
        max(ARMPIT_LIMIT_FACTOR * max_armpit, max_armpit + ARMPIT_LIMIT_MARGIN_N), ceil.armpit_n
    )
    chest = derived_chest if chest_n is None else chest_n
    armpit = derived_armpit if armpit_n is None else armpit_n
    if chest_n is not None and chest_n <= max_chest:
        raise InputError(
            f"chest limit {chest_n:g} N is not above the largest predicted comfort chest force "
            f"{max_chest:.1f} N: the lift would stop on its own plan"
        )
    if armpit_n is not None and armpit_n <= max_armpit:
        raise InputError(
            f"armpit limit {armpit_n:g} N is not above the largest predicted comfort armpit "
            f"force {max_armpit:.1f} N: the lift would stop on its own plan"
        )
    floor = CHEST_FLOOR_FRACTION * min(f.chest_n for f in forces)
    return SafetyLimits(chest_n=chest, armpit_n=armpit, chest_floor_n=floor)


@dataclass(frozen=True)
class Trip:
    """Why the monitor wants a protective stop."""

    code: TripCode  # the monitor's checks; the runner adds robot-error (a failing link),
    # robot-refused (a SETPOINT the robot answered with a refusal code) and the approach's
    message: str


class SafetyMonitor:
    def __init__(self, limits: SafetyLimits) -> None:
        self.limits = limits
        self._last_seq: int | None = None
        self._last_fresh_s: float | None = None
        self._calls = 0
        self._repeats = [0, 0, 0, 0]
        self._last_values: tuple[float, ...] | None = None
        self._last_seen_seq: int | None = None
        self._warned: set[TripCode] = set()
        self._floor_armed = False
        self.warnings: list[str] = []  # new warnings since the last check, for the recorder

    def check(
        self,
        state: RobotState,
        setpoint: Setpoint | None,
        *,
        abort: str | None = None,
        io_error: str | None = None,
        now_s: float | None = None,
    ) -> Trip | None:
        """``now_s``: the host's session time of this check (the runner's clock). Without it
        the checks are taken to come one control period apart."""
        self.warnings = []
        now = self._calls * self.limits.period_s if now_s is None else now_s
        self._calls += 1
        if abort:
            return Trip(TripCode.OPERATOR_ABORT, f"operator abort ({abort})")
        if io_error:
            return Trip(TripCode.IO_ERROR, f"recording failed: {io_error}")
        fresh = self._last_seq is None or state.seq != self._last_seq
        return (
            self._staleness(state, now)
            or self._readings(state)
            or self._status(state)
            or self._forces(state, now)
            # A sample that is not fresh says where the holder was, not where it is: tracking
            # is judged on fresh samples only, and a silent robot is a stale sensor, not a
            # tracking error.
            or (self._tracking(state, setpoint) if fresh else None)
        )

    def _staleness(self, state: RobotState, now: float) -> Trip | None:
        fresh = self._last_seq is None or state.seq != self._last_seq
        self._last_seq = state.seq
        if fresh or self._last_fresh_s is None:
            self._last_fresh_s = now
            return None
        age = now - self._last_fresh_s
        if age >= self.limits.stale_after_s - 1e-6:  # session times are whole nanoseconds
            # The host's session time of the last fresh sample, not the stale sample's own
            # ``t_s``: the age is counted from it, and the two figures add up to the stop's time.
            return Trip(
                TripCode.STALE_SENSORS,
                f"no fresh sensor sample for {age * 1000:.0f} ms (limit "
                f"{self.limits.stale_after_s * 1000:.0f} ms); the last fresh one at "
                f"t = {self._last_fresh_s:.3f} s",
            )
        return None

    def _readings(self, state: RobotState) -> Trip | None:
        values = (state.chest_n, state.armpit_n, state.foot_x_n, state.foot_y_n)
        for name, value in zip(_FORCE_NAMES, values, strict=True):
            if not math.isfinite(value):
                return _not_a_number(name, value)
        for name, value in (
            ("chest", state.chest_n),
            ("armpit", state.armpit_n),
            ("vertical foot", state.foot_y_n),
        ):
            if value < -self.limits.negative_tolerance_n:
                return Trip(
                    TripCode.SENSOR_FAULT,
                    f"{name} force reads {value:.1f} N: a force sensor cannot pull (broken "
                    "sensor, or tared under load)",
                )
        if self._last_values is not None and state.seq != self._last_seen_seq:
            for i, (name, value) in enumerate(zip(_FORCE_NAMES, values, strict=True)):
                self._repeats[i] = self._repeats[i] + 1 if value == self._last_values[i] else 0
                if self._repeats[i] >= FROZEN_SAMPLES - 1:
                    return Trip(
                        TripCode.SENSOR_FAULT,
                        f"{name} force reads {value:.2f} N on {FROZEN_SAMPLES} fresh samples in "
                        "a row: a live sensor is never that still (frozen sensor)",
                    )
        self._last_values = values
        self._last_seen_seq = state.seq
        return None

    def _status(self, state: RobotState) -> Trip | None:
        if state.flags & _FAULT:
            return Trip(TripCode.ROBOT_FAULT, "the robot reports a fault")
        if state.flags & _POSE_INFEASIBLE:
            return Trip(
                TripCode.POSE_INFEASIBLE,
                "the care-receiver's legs cannot follow the holder pose (feet unloaded)",
            )
        return None

    def _forces(self, state: RobotState, now: float) -> Trip | None:
        lim = self.limits
        for code, name, value, limit in (
            (TripCode.CHEST_FORCE, "chest", state.chest_n, lim.chest_n),
            (TripCode.ARMPIT_FORCE, "armpit", state.armpit_n, lim.armpit_n),
        ):
            if not math.isfinite(value):  # never "nan N is above its limit": a sensor fault
                return _not_a_number(name, value)
            if value > limit:
                shown, limit_shown = distinct(value, limit, 1)
                return Trip(code, f"{name} force {shown} N is above its limit {limit_shown} N")
            if value > WARN_FRACTION * limit and code not in self._warned:
                self._warned.add(code)
                self.warnings.append(
                    f"{name} force {value:.1f} N passed {WARN_FRACTION:.0%} of its limit "
                    f"{limit:.1f} N"
                )
        if not self._floor_armed:
            self._floor_armed = state.chest_n >= lim.chest_floor_n or (
                now >= lim.floor_arm_s - 1e-6
            )
        if not self._floor_armed and state.chest_n < lim.contact_floor_n:
            shown, floor_shown = distinct(state.chest_n, lim.contact_floor_n, 1)
            return Trip(
                TripCode.CHEST_CONTACT_LOST,
                f"chest force {shown} N is below the contact's floor {floor_shown} N before "
                "the person leaned on: the contact the approach found is gone",
            )
        if self._floor_armed and state.chest_n < lim.chest_floor_n:
            shown, floor_shown = distinct(state.chest_n, lim.chest_floor_n, 1)
            return Trip(
                TripCode.CHEST_CONTACT_LOST,
                f"chest force {shown} N is below its floor {floor_shown} N: the chest is no "
                "longer on the holder as planned (lost contact or a failing sensor)",
            )
        return None

    def _tracking(self, state: RobotState, setpoint: Setpoint | None) -> Trip | None:
        if setpoint is None:
            return None
        lim = self.limits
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
                    TripCode.TRACKING_ERROR,
                    f"axis {axis} is {shown} {unit} from its setpoint (limit {lim_shown} {unit})",
                )
        return None


_FORCE_NAMES = ("chest", "armpit", "horizontal foot", "vertical foot")


def _not_a_number(name: str, value: float) -> Trip:
    return Trip(TripCode.SENSOR_FAULT, f"{name} force reading is not a number ({value})")
