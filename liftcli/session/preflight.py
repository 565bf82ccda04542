"""The pre-flight's judgment of a robot: what it reports when a host connects, judged once.

Both the session's pre-flight (:func:`liftcli.session.preflight_session.preflight`) and
``robot check`` (:func:`liftcli.link.check.check_robot`) judge a robot with
:func:`judge_robot`, so that "OK" from the check means the session's pre-flight refuses the
robot for nothing it reports, and a refusal reads the same in both. It judges, in this order:

* the handshake's answer (HELLO_ACK, on the link): a watchdog of 1-100 ms, the control rate
  within ``max_rate_hz``, finite numbers, axis ranges with min < max, positive speed and
  acceleration limits (:func:`liftcli.link.client.robot_problems`); a robot of another major
  version never gets this far (the handshake refuses it);
* the four force sensors the safety monitor needs;
* the geometry: the ankle (the foot's position on the pedal) and the saddle within 1 mm of
  the robot configuration the lift is planned on (:func:`liftcli.link.client.geometry_mismatch`);
* the mode of the first state: disabled, or holding a latched fault;
* the holder's pose within the axis ranges the robot itself reported;
* a fault latched by an earlier lift: the person may still be on the holder. This one is not
  a refusal in itself: the session asks the operator and its go clears it
  (:data:`FAULT_LATCHED`); a go given in advance, and ``robot check``, never clear it.

What needs a lift (the lift's poses within the reported limits, the approach's path, where a
lowering starts) is the session's alone: :func:`check_path` and :func:`judge_lowering_start`
here, the trajectory's in the runner. What needs reading
for a while (frozen sensors, the link's losses) is the check's, and the session's monitor
stops a lift on the same. Pure functions: no printing, no I/O; a refusal is a
:class:`~liftcli.errors.PreflightError` whose words are the problem's.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

from liftcli.errors import MessagePart, PreflightError, Remedy, Spell, render_parts
from liftcli.link.client import geometry_mismatch, robot_problems
from liftcli.robot.interface import SENSORS, Flag, RobotInfo, RobotState
from liftcli.session.lean import LeanTarget

if TYPE_CHECKING:
    from liftcli.link import protocol as p
    from liftcli.mechanics.statics import ComfortForces
    from liftcli.robotconfig import ApproachLimits, RobotConfig
    from liftcli.session.approach_path import ApproachPath

# A holder at rest at a lowering's start pose stands this close to it (x and y; alpha): a robot
# that ended its lift there holds its last setpoint within its servo's error (the emulator's
# within 0.1 mm). The leaning-on phase holds the start pose, so it moves the holder no more.
REST_POSE_TOLERANCE_M = 0.005
REST_POSE_TOLERANCE_RAD = math.radians(1.0)

# A pose this far outside an axis's reported range is a sensing error, not rounding.
POSE_SLACK = {"m": 0.001, "rad": math.radians(0.1)}
FAULT_LATCHED = "fault-latched"  # the one problem the operator's go may clear


@dataclass(frozen=True)
class Problem:
    """One reason a robot is not fit for a lift: ``code`` (``robot check --json``: watchdog,
    rate, sensors, not-finite, axis-range, axis-speed, axis-accel, geometry, mode, pose,
    fault-latched, and the check's frozen-sensors and link) and the words, in parts (a
    :class:`~liftcli.errors.Remedy` where they name a setting)."""

    code: str
    parts: tuple[MessagePart, ...]

    @property
    def message(self) -> str:
        """In the core's plain words."""
        return render_parts(self.parts)

    def render(self, spell: Spell | None = None) -> str:
        return render_parts(self.parts, spell)


def judge_robot(
    info: RobotInfo,
    state: RobotState,
    robot: RobotConfig,
    *,
    hello: p.HelloAck | None,
    rate_hz: float,
    fault: str = "",
) -> tuple[Problem, ...]:
    """Every problem with the robot as it reports itself at connect: ``info`` and ``hello``
    (the handshake's answer on the link; None for an in-process robot, which has no wire to
    report on and the configuration's geometry by construction), ``state`` (the first state),
    judged for a lift planned on ``robot`` at ``rate_hz``. ``fault`` names the robot's fault
    now, if it reports one (the link's fault code, in words). Empty: fit for a lift."""
    found: list[Problem] = []
    if hello is not None:
        # The sensors are judged from ``info`` below, for every kind of robot alike.
        found += [
            Problem(pr.code, (pr.message,))
            for pr in robot_problems(hello, rate_hz)
            if pr.code != "sensors"
        ]
    missing = info.missing_sensors()
    if missing:
        found.append(
            Problem(
                "sensors",
                (
                    f"the robot has no {', '.join(missing)} force sensor"
                    f"{'s' if len(missing) > 1 else ''} (the safety monitor needs "
                    f"{', '.join(SENSORS)}): a lift it cannot monitor is refused",
                ),
            )
        )
    if hello is not None:
        mismatch = geometry_mismatch(hello, robot)
        if mismatch is not None:
            found.append(Problem("geometry", mismatch))
    latched = bool(info.latched_fault) or state.has(Flag.FAULT)
    if not latched and (state.has(Flag.ENABLED) or state.has(Flag.STOPPING)):
        found.append(
            Problem(
                "mode",
                (
                    f"the robot reports mode {mode_name(state)} with no fault latched after "
                    "the handshake: a new session begins with the robot disabled (a HELLO "
                    "stops a moving robot), so it is not driven; nothing was tared or moved",
                ),
            )
        )
    # A pose is judged against sound ranges only: outside an empty one it says nothing more.
    ranges_sound = not any(pr.code in ("axis-range", "not-finite") for pr in found)
    where = outside(info, state.position()) if ranges_sound else None
    if where is not None:
        found.append(
            Problem(
                "pose",
                (
                    f"the robot reports the holder at {where}: its position sensing cannot be "
                    "trusted; nothing was moved (check the axis encoders and the robot's "
                    "homing)",
                ),
            )
        )
    if latched:
        found.append(fault_latched(info.latched_fault or fault or "a latched fault", state))
    return tuple(found)


def fault_latched(fault: str, state: RobotState) -> Problem:
    """A fault the robot held when the host connected (an earlier lift's, e.g. a watchdog stop
    after its host vanished), named, with its one remedy."""
    return Problem(
        FAULT_LATCHED,
        (
            f"the robot reports a fault latched by an earlier lift ({fault}), mode "
            f"{mode_name(state)}; the person may still be on the holder: check that no one is "
            "on it, then clear the fault with the operator's go in an interactive `liftcli "
            "session run` (",
            Remedy(
                "assume_go",
                text="{option} never clears a fault",
                plain="a go given in advance never clears a fault",
            ),
            ")",
        ),
    )


def refuse_unfit(problems: Iterable[Problem]) -> None:
    """Raise PreflightError for the first problem the operator cannot clear (all but a latched
    fault): the session is refused before it asks anything, nothing tared or moved."""
    for problem in problems:
        if problem.code != FAULT_LATCHED:
            raise PreflightError(*problem.parts)


def mode_name(state: RobotState) -> str:
    """The robot's mode as the protocol names it (docs/hardware-link.md §4.6), from a state."""
    if state.has(Flag.STOPPING):
        return "stopping"
    if state.has(Flag.HELD):
        return "stopped"
    return "enabled" if state.has(Flag.ENABLED) else "disabled"


def not_ready(state: RobotState, fault: str = "") -> Problem | None:
    """Before any ENABLE: the robot reports no fault and is disabled; else why not. ENABLE
    clears a latched fault, and only the operator's go that named it may send it."""
    if state.has(Flag.FAULT):
        return Problem(
            FAULT_LATCHED,
            (
                "the robot reports a fault"
                + (f" ({fault})" if fault else "")
                + ": not enabling (ENABLE would clear it)",
            ),
        )
    if state.has(Flag.ENABLED) or state.has(Flag.STOPPING):
        return Problem("mode", ("the robot is not disabled: not enabling",))
    return None


def check_ready(state: RobotState, fault: str = "") -> None:
    """:func:`not_ready` as a refusal (PreflightError)."""
    problem = not_ready(state, fault)
    if problem is not None:
        raise PreflightError(*problem.parts)


def outside(info: RobotInfo, pose: Sequence[float], whose: str = "its own") -> str | None:
    """The first axis of ``pose`` outside the robot's reported range (or not finite), in the
    edge's units ("y = 5000.0 mm, outside its own y range 300.0 to 1700.0 mm"); None if none."""
    for axis, value in zip(info.axes, pose, strict=True):
        slack = POSE_SLACK[axis.unit]
        if math.isfinite(value) and axis.min - slack <= value <= axis.max + slack:
            continue
        scale, unit = (1000.0, "mm") if axis.unit == "m" else (180.0 / math.pi, "deg")
        return (
            f"{axis.name} = {value * scale:.1f} {unit}, outside {whose} {axis.name} range "
            f"{axis.min * scale:.1f} to {axis.max * scale:.1f} {unit}"
        )
    return None


def check_path(path: ApproachPath, info: RobotInfo) -> None:
    """Every pose the approach would command lies within the robot's reported limits (its legs
    are straight, so their ends decide); else PreflightError."""
    for leg in path.legs:
        for pose in (leg.start, leg.end):
            where = outside(info, pose, "the robot's")
            if where is not None:
                raise PreflightError(
                    f"the approach's {leg.kind} would command {where}; nothing was moved"
                )


def at_rest_pose(pose: Sequence[float], start_pose: Sequence[float]) -> bool:
    """Whether the holder stands at ``start_pose`` to within the rest tolerances."""
    return (
        abs(pose[0] - start_pose[0]) <= REST_POSE_TOLERANCE_M
        and abs(pose[1] - start_pose[1]) <= REST_POSE_TOLERANCE_M
        and abs(pose[2] - start_pose[2]) <= REST_POSE_TOLERANCE_RAD
    )


def judge_lowering_start(
    state: RobotState,
    start_pose: Sequence[float],
    start_forces: ComfortForces,
    approach: ApproachLimits,
) -> bool:
    """Where a lowering starts when the holder is closer to the person than the standoff: True
    when the person **rests on the holder** at the lowering's start pose (a lift on this robot
    left them there), so the session keeps the robot's zero, does not back off, and starts
    with leaning on; False when the holder is elsewhere, or at the start pose bearing no more
    than the approach's preload (the approach backs off and comes in again, as for any session).

    Resting is: the holder at ``start_pose`` (:func:`at_rest_pose`), the robot's zero kept
    since it powered up (TARED), and the chest and vertical foot forces within the leaning-on
    band of ``start_forces`` (C4's: :class:`liftcli.session.lean.LeanTarget`). Raises
    PreflightError, before anything is tared or moved, for a holder at the start pose on a
    robot with no zero (its readings cannot tell a person resting on it, and it refuses a tare
    under load), and for one pressing with neither the approach's preload nor the start forces.
    """
    if not at_rest_pose(state.position(), start_pose):
        return False
    seen = f"chest {state.chest_n:.1f} N, foot {state.foot_y_n:.1f} N"
    if not state.has(Flag.TARED):
        raise PreflightError(
            f"the holder stands at the lowering's start pose, where a lift leaves the person "
            f"resting on it ({seen} as read), and the robot holds no zero since it powered up "
            "(TARED clear): its forces cannot tell whether someone rests on it, and it refuses "
            "a tare under load; nothing was tared or moved: lower the person with the robot's "
            "own controls (or, with no one on it, move the holder clear of the chest), then "
            "start the session again"
        )
    target = LeanTarget.of(start_forces)
    if target.within(state):
        return True
    if state.chest_n <= approach.preload_n + approach.preload_tolerance_n:
        return False  # no more than the approach's contact: nobody rests on it
    raise PreflightError(
        f"the holder stands at the lowering's start pose pressing with {seen}: neither the "
        f"approach's preload (chest {approach.preload_n:g} ± {approach.preload_tolerance_n:g} N) "
        f"nor the lowering's start forces with the person resting on it ({target.describe()}); "
        "nothing was tared or moved: relieve the person with the robot's own controls, then "
        "start the session again"
    )


def over_approach_limits(state: RobotState, ap: ApproachLimits) -> list[tuple[str, float, float]]:
    """The holder's readings above the approach's limits, as (sensor, reading N, limit N); a
    reading that is not a number counts: it clears nobody."""
    return [
        (name, value, limit)
        for name, value, limit in (
            ("chest", state.chest_n, ap.max_chest_n),
            ("armpit", state.armpit_n, ap.max_armpit_n),
        )
        if not value <= limit
    ]


def resting_loads(state: RobotState, ap: ApproachLimits) -> list[str]:
    """What the holder carries beyond the approach's limits, read against the robot's zero
    (``TARED``): someone rests on it, such as the person on the saddle after a lift. Empty when
    nothing does, or when the readings carry the sensors' power-up bias (no zero: the robot's
    own tare judges those)."""
    if not state.has(Flag.TARED):
        return []
    return [
        f"{name} {value:.1f} N, above the approach's limit {limit:g} N"
        for name, value, limit in over_approach_limits(state, ap)
    ]
