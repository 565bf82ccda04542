"""The one interface every robot implements: the simulated robot now, the hardware link later.

A session drives a robot through this life cycle::

    info = robot.connect()      # open the link, handshake: the robot reports its limits
    robot.acknowledge_fault()   # only if info.latched_fault: the operator's go to clear it
    robot.tare()                # zero the force sensors
    robot.enable()              # motion allowed from here
    loop: robot.command(setpoint); state = robot.read_state()
    robot.protective_stop()     # decelerate to rest along the current path, then hold
    robot.disable(); robot.close()

Rules every implementation keeps (``tests/test_robot_contract.py`` checks them on each one):

* motion only while enabled: :meth:`Robot.command` on a robot that is not enabled raises
  :class:`~liftcli.errors.RobotStateError` and nothing moves;
* a protective stop (asked for, or the robot's own fault) latches: the robot decelerates to
  rest within its axis limits, holds, reports :attr:`Flag.FAULT`, refuses commands, and only
  :meth:`Robot.acknowledge_fault` (the operator's word, naming that fault) followed by
  :meth:`Robot.enable` clears it (a robot that needs no such word clears it on enable; the
  link never sends ENABLE over a fault nobody acknowledged);
* :meth:`Robot.read_state` never blocks for long and always returns the latest sample; a
  sample that is not fresh keeps its ``seq``, so the caller can tell stale data from new data.

Every value crossing the interface is a frozen dataclass of floats and ints, SI units, so a
byte-stream client can pack it into a frame field by field (``Setpoint.as_tuple`` and
``RobotState.from_tuple`` fix the order).
"""

from __future__ import annotations

import enum
from abc import ABC, abstractmethod
from collections.abc import Callable
from contextlib import AbstractContextManager, nullcontext
from dataclasses import dataclass, fields

from liftcli.robotconfig import AXES, AxisLimits


class Flag(enum.IntFlag):
    """Status bits of a robot state sample (recorded as ``flags`` in ``/state``)."""

    NONE = 0
    CONNECTED = 1 << 0
    TARED = 1 << 1
    ENABLED = 1 << 2
    STOPPING = 1 << 3  # a protective stop is decelerating the axes
    HELD = 1 << 4  # at rest after a protective stop, holding position
    FAULT = 1 << 5  # latched until enable(): a protective stop or the robot's own fault
    POSE_INFEASIBLE = 1 << 6  # the care-receiver's legs cannot follow the holder pose
    AT_LIMIT = 1 << 7  # an axis sits on its range limit

    def names(self) -> list[str]:
        return [f.name.lower() for f in Flag if f and f in self and f.name]


# The session clock's "leaning on" phase (docs/sessions.md, docs/hardware-link.md §3): from
# session time -LEAN_PHASE_S the holder holds the lift's start pose while the person is asked
# to lean on; the lift starts at 0, the clock jumping forward to it as soon as they have. A
# simulated person starts to lean on at -LEAN_PHASE_S; nothing before it carries them.
LEAN_PHASE_S = 8.0

# The force sensors a lift is monitored with: the safety monitor needs every one of them.
SENSORS = ("chest", "armpit", "foot_x", "foot_y")


@dataclass(frozen=True)
class RobotInfo:
    """What the robot reports in the handshake."""

    kind: str  # "mock", "serial", ...
    link: str  # "in-process", "/dev/ttyUSB0@115200", ...
    firmware: str
    axes: tuple[AxisLimits, AxisLimits, AxisLimits]  # x, y, alpha, SI
    simulated: bool  # True: may run on a simulated clock (--speed max)
    sensors: frozenset[str] = frozenset(SENSORS)  # the force sensors the robot reports
    # A fault the robot latched before this session (for example a watchdog stop that ended an
    # earlier lift), in words; "" when none. The person may still be on the holder: the session
    # neither tares nor moves until the operator's go clears it. A robot that reports FAULT in
    # its first state sample is treated the same way.
    latched_fault: str = ""

    def missing_sensors(self) -> tuple[str, ...]:
        """The sensors the monitor needs that this robot does not report, in SENSORS order."""
        return tuple(s for s in SENSORS if s not in self.sensors)

    def axis(self, name: str) -> AxisLimits:
        return self.axes[AXES.index(name)]


@dataclass(frozen=True)
class Setpoint:
    """One cycle's command: chest-holder pose and velocity in the robot frame."""

    t_s: float  # session time the setpoint belongs to
    x_m: float
    y_m: float
    alpha_rad: float
    vx_m_s: float = 0.0
    vy_m_s: float = 0.0
    valpha_rad_s: float = 0.0

    def position(self) -> tuple[float, float, float]:
        return (self.x_m, self.y_m, self.alpha_rad)

    def velocity(self) -> tuple[float, float, float]:
        return (self.vx_m_s, self.vy_m_s, self.valpha_rad_s)

    def as_tuple(self) -> tuple[float, ...]:
        return tuple(getattr(self, f.name) for f in fields(self))


@dataclass(frozen=True)
class RobotState:
    """One sample of the robot: measured pose and velocity, the four forces, status flags.

    ``seq`` increases by one for every fresh sensor sample; it stays put when the sensors did
    not deliver a new one (the safety monitor counts such cycles). ``t_s`` is the robot's
    timestamp of the sample on the session clock.
    """

    seq: int
    t_s: float
    x_m: float
    y_m: float
    alpha_rad: float
    vx_m_s: float
    vy_m_s: float
    valpha_rad_s: float
    chest_n: float
    armpit_n: float
    foot_x_n: float
    foot_y_n: float
    flags: int

    def position(self) -> tuple[float, float, float]:
        return (self.x_m, self.y_m, self.alpha_rad)

    def velocity(self) -> tuple[float, float, float]:
        return (self.vx_m_s, self.vy_m_s, self.valpha_rad_s)

    def has(self, flag: Flag) -> bool:
        return bool(self.flags & flag)

    def at_rest(self, speed_eps: float = 1e-6) -> bool:
        return all(abs(v) <= speed_eps for v in self.velocity())

    def as_tuple(self) -> tuple[float | int, ...]:
        return tuple(getattr(self, f.name) for f in fields(self))

    @classmethod
    def from_tuple(cls, values: tuple[float | int, ...]) -> RobotState:
        names = [f.name for f in fields(cls)]
        kw = dict(zip(names, values, strict=True))
        kw["seq"] = int(kw["seq"])
        kw["flags"] = int(kw["flags"])
        return cls(**kw)  # type: ignore[arg-type]


class Robot(ABC):
    """A piggyback robot's chest holder, seen from the host."""

    @abstractmethod
    def connect(self) -> RobotInfo:
        """Open the link and handshake; the answer carries the robot's axis limits."""

    @abstractmethod
    def tare(self) -> None:
        """Zero the force sensors (before the care-receiver's weight is on them)."""

    @abstractmethod
    def enable(self) -> None:
        """Allow motion; also the only way out of a latched fault."""

    def acknowledge_fault(self) -> None:  # noqa: B027 - a default that does nothing, on purpose
        """The operator's go for clearing a fault latched before this session
        (:attr:`RobotInfo.latched_fault`: the person may still be on the holder): the next
        :meth:`enable` may clear it. A robot that needs no such word does nothing here."""

    @abstractmethod
    def command(self, setpoint: Setpoint) -> None:
        """Stream this cycle's setpoint. Raises RobotStateError unless enabled."""

    @abstractmethod
    def read_state(self) -> RobotState:
        """The latest sample (fresh or not: compare ``seq``)."""

    @abstractmethod
    def protective_stop(self) -> None:
        """Decelerate to rest within the axis limits along the current path, then hold.

        Returns at once; the stop runs on the robot. ``read_state`` shows ``STOPPING`` and
        then ``HELD``. Safe to call in any state, repeatedly.
        """

    @abstractmethod
    def disable(self) -> None:
        """No more motion; the axes hold where they are."""

    @abstractmethod
    def close(self) -> None:
        """Release the link. Safe to call twice."""

    def waiting(self) -> AbstractContextManager[Callable[[], str | None]]:
        """While the session waits for a person outside its loop (the clear-fault question),
        nothing moving: a link keeps itself alive (a robot closes a silent session). Yields a
        function that says what went wrong meanwhile (None: nothing), so the question can be
        withdrawn at once. Nothing to do by default."""
        return nullcontext(_nothing_wrong)

    def fault_description(self) -> str:
        """The fault the robot reports now, in words ("" when none, or when it cannot say
        more than ``Flag.FAULT``)."""
        return ""

    def session_metadata(self) -> dict[str, str]:
        """Entries the robot adds to the recording's end metadata (the link's statistics)."""
        return {}

    def __enter__(self) -> Robot:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _nothing_wrong() -> str | None:
    return None
