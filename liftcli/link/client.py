"""``--robot link --port URL``: the robot interface over the wire protocol.

The port is anything pyserial's ``serial_for_url`` opens: a serial device (``/dev/ttyUSB0``,
optionally ``/dev/ttyUSB0@921600`` for another baud rate) or ``socket://HOST:PORT`` for a robot
(or ``liftcli robot emulate``) on TCP.

Every host frame after HELLO is answered by one STATE, in order (``docs/hardware-link.md``).
:meth:`LinkRobot.read_state` sends a HEARTBEAT (a request for a sample now) and waits at
most :data:`REPLY_WAIT_S` for its answer, so the client never blocks for long;
:meth:`LinkRobot.command` sends a SETPOINT and does not wait. ``read_state`` returns the
newest state that has arrived (the same ``seq`` again when the robot sent nothing new); a STATE
older, by the robot's frame ``seq``, than one already taken (reordered on its way) is dropped,
and a command's answer is the STATE answering one of its own copies (``docs/hardware-link.md``
§3, "Frames out of order").

The link's own judgement, :meth:`LinkRobot.health`, is ``None`` while the link is sound and a
one-line reason once it is not: the connection is gone, no valid state for
:data:`~liftcli.link.protocol.WATCHDOG_S` although frames are waiting for an answer (the
host's watchdog), more lost or corrupt frames than the budget in :mod:`liftcli.link.stats`
allows, or an answer no sound robot gives (an unknown answer code, NO_SESSION after the
handshake, UNSUPPORTED for a message of the protocol, anything but OK to a HEARTBEAT or a STOP).
Every answer code of every message gets the reaction of ``docs/hardware-link.md`` §4.6's table
(:func:`host_reaction`). ``read_state`` raises :class:`LinkFailed` with that reason and its
kind, and the session runner makes a protective stop on it (:func:`robot_error_reason` words
it by what the robot did).

Protocol 2.0: every frame's ``t_us`` is the link clock (microseconds since the port opened,
monotonic for the connection); the session clock, which the runner re-bases at the lift's
start, travels in HEARTBEAT and SETPOINT (``session_t_us``), and a STATE's sample time is put
back on it through the stamps of the frame it answers. A SETPOINT answered with anything but OK
fails the link with the code named (:class:`SetpointRefused`, a protective stop). Commands are
resent with the same request id, so the robot carries each out once. With the session's plan,
:meth:`LinkRobot.connect` refuses a robot of another geometry and sends the plan (PLAN). The
host tares only while the holder is known to be unloaded, and a fault the robot held when the
session began (``RobotInfo.latched_fault``) is cleared by ENABLE only after
:meth:`LinkRobot.acknowledge_fault`, the operator's go.

The robot is trusted with nothing it reports. :func:`robot_problems` judges the handshake's
answer (watchdog, rate, sensors, axis limits) and :meth:`LinkRobot.connect` refuses a robot
it cannot drive safely, before anything moves; ``robot check`` reports the same judgement.
Every refusal of the robot (a TARE or ENABLE it does not carry out, a robot that answers HELLO
with BUSY because it serves another host, a handshake answered only with malformed frames) is a
:class:`~liftcli.errors.LinkError`: one line, exit 2, never a traceback.
"""

from __future__ import annotations

import contextlib
import math
import secrets
import select
import threading
import time
from collections import OrderedDict
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from enum import StrEnum
from typing import TYPE_CHECKING, Any, Protocol

from liftcli.errors import (
    InputError,
    LiftError,
    LinkError,
    MessagePart,
    MissingDependencyError,
    Remedy,
    RobotStateError,
)
from liftcli.link import protocol as p
from liftcli.link.stats import LinkCounter, LinkStats
from liftcli.robot.interface import SENSORS, Flag, Robot, RobotInfo, RobotState, Setpoint
from liftcli.robotconfig import AxisLimits, RobotConfig

if TYPE_CHECKING:
    from liftcli.mechanics.statics import ComfortForces
    from liftcli.mechanics.trajectory import Trajectory
    from liftcli.profiles import Profile


class LinkForces(Protocol):
    @property
    def forces(self) -> tuple[ComfortForces, ...]: ...


class LinkPlan(Protocol):
    """What the link sends the robot (PLAN) and checks its geometry against: a session's
    plan (``liftcli.pipeline.Plan``), named here by what the link reads of it."""

    @property
    def profile(self) -> Profile: ...

    @property
    def robot(self) -> RobotConfig: ...

    @property
    def trajectory(self) -> Trajectory: ...

    @property
    def source(self) -> LinkForces: ...


DEFAULT_BAUD = 921_600
CONNECT_TIMEOUT_S = 2.0
HELLO_RETRY_S = 0.2
REQUEST_RETRY_S = 0.025  # a command without an answer is sent again after this
PLAN_RETRY_S = 0.25  # PLAN: a simulated robot plans the lift before it answers ...
PLAN_PATIENCE_S = 2.0  # ... within this; nothing moves meanwhile
REPLY_WAIT_S = 0.004  # after a frame, wait this long at most for its answer
SLOW_AFTER = 3  # answers in a row later than REPLY_WAIT_S: stop waiting for them ...
PROBE_EVERY = 10  # ... but for every tenth frame
READ_CHUNK = 4096
MIN_RATE_HZ = 20.0  # frames at most 50 ms apart: half the robot's watchdog period
KEEPALIVE_S = 0.5  # a HEARTBEAT this often while the session waits for the operator's go
PRE_LIFT_S = 600.0  # without a session clock: session time runs from -PRE_LIFT_S
GEOMETRY_TOL_M = 0.001  # the robot's ankle and saddle may differ from the host's this much


class FailureKind(StrEnum):
    CONNECTION_LOST = "connection-lost"  # the port itself failed: nothing more is sent
    REFUSED = "refused"  # a SETPOINT answered with a refusal code
    NONSENSE = "nonsense"  # an answer code no sound robot gives once the session runs
    SILENT = "silent"  # no valid state within the watchdog
    BUDGET = "budget"  # more frames lost or corrupt than the link's budget


class LinkFailed(LinkError):
    """The link failed (:meth:`LinkRobot.health`): ``kind`` says how, so that a stop's reason
    says what the robot did (went quiet, or answered what no sound robot answers)."""

    def __init__(self, message: str, kind: FailureKind) -> None:
        super().__init__(message)
        self.kind = kind


class SetpointRefused(LinkFailed):
    """The robot answered a SETPOINT with a refusal (NOT_ENABLED, FAULT_LATCHED, ...): the
    lift is not being carried out; a protective stop follows. ``code`` is the answer code."""

    def __init__(self, message: str, code: int) -> None:
        super().__init__(message, FailureKind.REFUSED)
        self.code = code

    @property
    def code_name(self) -> str:
        """The answer code as the protocol names it (``not-enabled``, ``fault-latched``, ...)."""
        return _ack_name(self.code)


def robot_error_reason(exc: LiftError) -> str:
    """A robot's error once the holder moves, as its protective stop's reason: what the robot
    did (it went quiet, answered what no sound robot answers, or its line lost frames), so
    that a robot that answered is never said to have stopped answering."""
    kind = exc.kind if isinstance(exc, LinkFailed) else None
    if kind is FailureKind.NONSENSE:
        return f"the robot broke the protocol: {exc}"
    if kind is FailureKind.BUDGET:
        return f"the link to the robot loses too many frames: {exc}"
    return f"the robot stopped answering: {exc}"


def parse_port(url: str) -> tuple[str, int | None]:
    """``socket://HOST:PORT`` or a device, optionally ``DEVICE@BAUD`` -> (url, baud or None)."""
    url = url.strip()
    if not url:
        raise InputError(Remedy("link"), " is empty: give a serial device or socket://HOST:PORT")
    if url.startswith(("tcp://", "tcp:")):
        raise InputError(
            Remedy("link", url, "{option} {value}"), ": for TCP write socket://HOST:PORT"
        )
    if "://" in url:
        return url, None
    device, sep, baud = url.rpartition("@")
    if sep and device:
        if not baud.isdigit() or int(baud) <= 0:
            raise InputError(
                Remedy("link", url, "{option} {value}"),
                f": baud rate {baud!r} is not a positive integer",
            )
        return device, int(baud)
    return url, DEFAULT_BAUD


class PortLike(Protocol):
    """What the link uses of a port: a pyserial one (:class:`_Port`) or a simulated one
    (:class:`liftcli.link.virtual.VirtualPort`)."""

    description: str

    def write(self, data: bytes) -> None: ...

    def read(self, timeout_s: float) -> bytes: ...

    def close(self) -> None: ...


class _Port:
    """A pyserial port used without blocking: select on its descriptor, read what is there."""

    def __init__(self, url: str) -> None:
        try:
            import serial
        except ImportError:  # pragma: no cover - a dependency of liftcli
            raise MissingDependencyError("pyserial", "link") from None
        target, baud = parse_port(url)
        kwargs: dict[str, Any] = {"timeout": 0, "write_timeout": 0.5}
        if baud is not None:
            kwargs["baudrate"] = baud
        self.description = target if baud is None else f"{target}@{baud}"
        self._errors: tuple[type[BaseException], ...] = (serial.SerialException, OSError)
        try:
            self._ser = serial.serial_for_url(target, **kwargs)
        except (serial.SerialException, ValueError, OSError) as exc:
            why = str(exc).removeprefix(f"Could not open port {target}: ")
            raise LinkError(f"cannot open {self.description}: {why}") from None
        sock = getattr(self._ser, "_socket", None)
        if sock is not None:
            import socket

            # pyserial's socket:// handler leaves Nagle's algorithm on: a small frame would
            # wait for the previous one's ACK, up to 40 ms on Linux.
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        try:
            self._fd: int | None = self._ser.fileno()
        except Exception:  # a port without a descriptor: poll instead
            self._fd = None

    def write(self, data: bytes) -> None:
        try:
            self._ser.write(data)
        except self._errors as exc:
            raise LinkError(f"connection lost ({exc})") from None

    def read(self, timeout_s: float) -> bytes:
        """What has arrived, waiting up to ``timeout_s`` for the first byte."""
        try:
            if timeout_s > 0:
                if self._fd is not None:
                    select.select([self._fd], [], [], timeout_s)
                else:  # pragma: no cover - ports without a descriptor
                    time.sleep(min(timeout_s, 0.0005))
            data = self._ser.read(READ_CHUNK)
        except self._errors as exc:
            raise LinkError(f"connection lost ({exc})") from None
        return bytes(data)

    def close(self) -> None:
        sock = getattr(self._ser, "_socket", None)
        if sock is not None:
            # pyserial's close() sleeps 0.3 s after a socket "for quick reconnects"; a
            # session ends often in tests and never needs it.
            try:
                sock.close()
            finally:
                self._ser._socket = None
                self._ser.is_open = False
            return
        with contextlib.suppress(*self._errors):  # closing a vanished device
            self._ser.close()


# The sensors a refused TARE's STATE names loaded (protocol 2.1, docs/hardware-link.md §4.7)
_LOADED = (
    (p.StateFlag.CHEST_LOADED, "chest"),
    (p.StateFlag.ARMPIT_LOADED, "armpit"),
    (p.StateFlag.FOOT_X_LOADED, "foot x"),
    (p.StateFlag.FOOT_Y_LOADED, "foot y"),
)


# Plain ints for the per-STATE path (_flags): IntFlag arithmetic goes through enum machinery.
_W_TARED, _W_AT_LIMIT = int(p.StateFlag.TARED), int(p.StateFlag.AT_LIMIT)
_W_POSE_INFEASIBLE = int(p.StateFlag.POSE_INFEASIBLE)
_CONNECTED, _TARED, _AT_LIMIT = int(Flag.CONNECTED), int(Flag.TARED), int(Flag.AT_LIMIT)
_POSE_INFEASIBLE, _ENABLED = int(Flag.POSE_INFEASIBLE), int(Flag.ENABLED)
_STOPPING, _HELD, _FAULT = int(Flag.STOPPING), int(Flag.HELD), int(Flag.FAULT)
_MODE_FLAGS = {p.Mode.ENABLED: _ENABLED, p.Mode.STOPPING: _STOPPING, p.Mode.STOPPED: _HELD}


def _flags(state: p.State) -> int:
    wire = int(state.flags)
    flags = _CONNECTED | _MODE_FLAGS.get(state.mode, 0)
    if wire & _W_TARED:
        flags |= _TARED
    if wire & _W_AT_LIMIT:
        flags |= _AT_LIMIT
    if wire & _W_POSE_INFEASIBLE:
        flags |= _POSE_INFEASIBLE
    if state.fault != p.Fault.NONE:
        flags |= _FAULT
    return flags


def _changed_while_waiting(before: p.State | None, now: p.State) -> str | None:
    """What a state answered during a wait says went wrong since the wait began, or None."""
    if now.fault and (before is None or now.fault != before.fault):
        return f"the robot latched fault {fault_name(now.fault)} (mode {now.mode.name.lower()})"
    if before is not None and now.mode != before.mode:
        return (
            f"the robot went from mode {before.mode.name.lower()} to {now.mode.name.lower()} "
            "on its own"
        )
    return None


def fault_name(code: int) -> str:
    """A fault code as §4.6's fault table names it (``axis-fault``, ``emergency-stop``); one
    not in the table by its number (``code 9``: "the robot reports fault code 9")."""
    try:
        return p.Fault(code).name.lower().replace("_", "-")
    except ValueError:
        return f"code {code}"


def _ack_name(code: int) -> str:
    try:
        return p.Ack(code).name.lower().replace("_", "-")
    except ValueError:
        return f"code {code}"


_SENSOR_BITS = dict(
    zip(SENSORS, (p.Sensor.CHEST, p.Sensor.ARMPIT, p.Sensor.FOOT_X, p.Sensor.FOOT_Y), strict=True)
)


class Reaction(StrEnum):
    """What the host does with an answer code, by the message it answers (§4.6's table)."""

    USED = "used"  # carried out: the state is taken
    CHECKED = "checked"  # carried out: the state must show it (ENABLE: enabled; TARE: TARED)
    REFUSED = "refused"  # the command was not carried out: the session is refused before motion
    STOP = "stop"  # a SETPOINT not carried out: the link fails at once, a protective stop
    LINK_FAILS = "link fails"  # an answer no sound robot gives to that frame
    IGNORED = "ignored"  # DISABLE: its STATE's mode is what the host judges next


# The refusal codes: a command the robot's state machine did not carry out (§4.9).
_REFUSALS = (p.Ack.NOT_ENABLED, p.Ack.FAULT_LATCHED, p.Ack.NOT_ALLOWED, p.Ack.INVALID)
# §4.6, "The host's reaction to every answer code": message -> (OK's reaction, a refusal's);
# NO_SESSION, UNSUPPORTED and a code not in the table fail the link for every message but
# DISABLE, whose every answer but OK is ignored.
_REACTIONS: dict[str, tuple[Reaction, Reaction]] = {
    "HEARTBEAT": (Reaction.USED, Reaction.LINK_FAILS),
    "SETPOINT": (Reaction.USED, Reaction.STOP),
    "ENABLE": (Reaction.CHECKED, Reaction.REFUSED),
    "DISABLE": (Reaction.USED, Reaction.IGNORED),
    "TARE": (Reaction.CHECKED, Reaction.REFUSED),
    "PLAN": (Reaction.USED, Reaction.REFUSED),
    "STOP": (Reaction.USED, Reaction.LINK_FAILS),
}
# Why a refusal code to these is nonsense: the state table (§4.9) answers them OK in every mode.
_ALWAYS_OK = frozenset({"HEARTBEAT", "STOP"})


def host_reaction(message: str, code: int) -> Reaction:
    """The host's reaction to answer ``code`` to a frame of type ``message`` (its name, as
    ``MsgType`` spells it), as §4.6's table gives it. A message the host does not send (or
    whose name it has forgotten) fails the link on every code no robot gives any host frame."""
    ok, refusal = _REACTIONS.get(message, (Reaction.USED, Reaction.IGNORED))
    if code == p.Ack.OK:
        return ok
    if code in _REFUSALS:
        return refusal
    return Reaction.IGNORED if message == "DISABLE" else Reaction.LINK_FAILS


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
    missing = [name for name, bit in _SENSOR_BITS.items() if not ack.sensors & bit]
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


# Judged by the session itself (it names what the monitor needs): not refused by connect().
_LEFT_TO_THE_SESSION = frozenset({"sensors"})


_ACK_CODES = frozenset(int(a) for a in p.Ack)


@dataclass(frozen=True)
class LinkFailure:
    """Why the link failed, once: what it is (``kind``) and the words for it (``text``)."""

    kind: FailureKind
    text: str

    def __str__(self) -> str:
        return self.text


def _nonsense(answered: str, code: int) -> str:
    """An answer no sound robot gives to that frame, named with what it answered."""
    if code not in _ACK_CODES:
        return f"the robot answered {answered} with an unknown code {code}"
    if code == p.Ack.NO_SESSION:
        why = " (the robot lost the session: did it restart?)"
    elif code == p.Ack.UNSUPPORTED:
        why = f" ({answered} is a message of its own protocol, {p.PROTOCOL_MAJOR}.x)"
    elif answered in _ALWAYS_OK:
        why = f" (a robot answers {answered} OK in every mode)"
    else:
        why = ""
    return f"the robot answered {answered} with {_ack_name(code)}{why}"


def _message_name(message: p.Message) -> str:
    return (
        f"type 0x{message.type_code:02x}" if isinstance(message, p.Unknown) else message.TYPE.name
    )


def _t_us(t_s: float) -> int:
    """A session time for ``session_t_us`` (i32, clamped)."""
    if not math.isfinite(t_s):
        raise RobotStateError(f"session time {t_s} is not finite")
    return max(p.T_US_MIN, min(p.T_US_MAX, round(t_s * 1e6)))


_REFUSED_SETPOINT: dict[int, str] = {
    p.Ack.NOT_ENABLED: "the robot is not enabled",
    p.Ack.FAULT_LATCHED: "a fault is latched on the robot",
    p.Ack.NOT_ALLOWED: "not allowed in the robot's state",
    p.Ack.INVALID: "values the robot cannot carry out",
}


def _refusal_words(code: int, fault: int) -> str:
    """Why the robot refused a SETPOINT, with the fault its STATE reports named (§4.6)."""
    if not fault:
        return _REFUSED_SETPOINT[code]
    if code == p.Ack.FAULT_LATCHED:
        return f"fault {fault_name(fault)} is latched on the robot"
    return f"{_REFUSED_SETPOINT[code]}; the robot reports fault {fault_name(fault)}"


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


class LinkRobot(Robot):
    """A robot on the other end of a byte stream, speaking ``docs/hardware-link.md``."""

    def __init__(
        self,
        url: str,
        clock_s: Callable[[], float] | None = None,
        *,
        rate_hz: float = 100.0,
        connect_timeout_s: float = CONNECT_TIMEOUT_S,
        refuse_unfit: bool = True,
        plan: LinkPlan | None = None,
        monotonic: Callable[[], float] = time.monotonic,
        open_port: Callable[[str], PortLike] | None = None,
    ) -> None:
        """``refuse_unfit``: connect() refuses a robot :func:`robot_problems` finds unfit
        (``robot check`` turns it off to report the problems instead). ``plan``: the session's
        lift; connect() refuses a robot whose geometry is not the plan's and sends it the plan
        (PLAN), from which a simulated robot simulates the person. ``monotonic``: the link's
        clock (the wall clock's, or a simulated one's); ``open_port``: how the address becomes
        a port (default: pyserial's); a simulated link (:mod:`liftcli.link.virtual`) gives
        both, and the robot then reports itself simulated (it may run at ``--speed max``)."""
        parse_port(url)  # refuse a malformed address before anything else
        if rate_hz < MIN_RATE_HZ:
            raise InputError(
                Remedy("rate_hz", rate_hz, "{option} {value:g} Hz"),
                " is too slow for the link: the robot's watchdog stops it "
                f"after {p.WATCHDOG_S * 1000:.0f} ms without a frame; use {MIN_RATE_HZ:g} Hz "
                "or more",
            )
        self.url = url
        self.rate_hz = rate_hz
        self.connect_timeout_s = connect_timeout_s
        self.refuse_unfit = refuse_unfit
        self._mono = monotonic
        self._open_port: Callable[[str], PortLike] = open_port or _Port
        self.simulated = open_port is not None
        if clock_s is None:
            # No session clock given (``robot check``, tests): one that never reaches a lift's
            # time zero, as a session's pre-flight (negative session time).
            origin = monotonic() + PRE_LIFT_S
            clock_s = lambda: monotonic() - origin  # noqa: E731
        self._clock_s = clock_s
        self.plan = plan
        self._link_origin = monotonic()  # the link clock (t_us): reset when the port opens
        self._request_id = secrets.randbits(32)  # resent copies of a command share theirs
        self._setpoints_sent = 0
        self._latched_at_connect: int = 0  # the fault the robot held when the session began
        self._acknowledged_fault: int | None = None  # the fault the operator's go named
        self._plan_pending = False  # the session's PLAN, held back while a fault is latched
        self._stop_seq: int | None = None
        self._halted_at = 0  # the seq of the last DISABLE or STOP sent
        self._port: PortLike | None = None
        self._decoder = p.FrameDecoder()
        self._counter = LinkCounter()
        self._tx_seq = 0
        self._outstanding: OrderedDict[int, float] = OrderedDict()  # host seq -> sent at
        self._names: dict[int, str] = {}  # host seq -> message name, while outstanding
        # host seq -> (link clock us, session clock s) when it was sent
        self._stamps: OrderedDict[int, tuple[int, float]] = OrderedDict()
        self._busy = False  # the robot answered our HELLO with BUSY
        self._stale_nonces = 0  # HELLO_ACKs echoing another nonce than ours
        self._watch_from: float | None = None  # the host's watchdog: silent since
        self._last_state_at: float | None = None
        self._hello_ack: p.HelloAck | None = None
        self._info: RobotInfo | None = None
        self._nonce = 0
        self._wire_state: p.State | None = None
        self._state: RobotState | None = None
        self._failure: LinkFailure | None = None
        self._failure_raised = False
        self._refusal: int | None = None  # the code of a refused SETPOINT
        self._refusal_raised = False
        self._missed_in_a_row = 0  # answers that did not come within REPLY_WAIT_S
        self._awaiting: int | None = None  # the frame whose answer we are waiting for
        self._stop_requested = False
        self._rx_prev: tuple[int, int] | None = None
        self._rx_seq: int | None = None  # the robot's seq of the newest STATE taken
        self.late_states = 0  # STATEs older than one taken (reordered on their way): ignored
        self._request_from: int | None = None  # a request's first copy, while it waits
        self._request_answer: p.State | None = None  # the answer to one of its copies
        self._closed = False

    # -- the interface --------------------------------------------------------------------

    def connect(self) -> RobotInfo:
        if self._info is not None:
            return self._info  # connected already: the handshake stands
        if self._closed:
            raise RobotStateError("the link was closed; make a new robot")
        self._port = self._open_port(self.url)
        self._link_origin = self._mono()
        try:
            ack = self._handshake()
            if self.refuse_unfit:
                unfit = [
                    pr.message
                    for pr in robot_problems(ack, self.rate_hz)
                    if pr.code not in _LEFT_TO_THE_SESSION
                ]
                if unfit:
                    raise LinkError(
                        f"{self.url}: the robot is not fit for a lift: {'; '.join(unfit)}"
                    )
            if self.plan is not None:
                mismatch = geometry_mismatch(ack, self.plan.robot)
                if mismatch is not None:
                    raise LinkError(f"{self.url}: ", *mismatch)
            first = self._request(self._heartbeat(), "HEARTBEAT")  # the first state
            self._latched_at_connect = first.fault
            if self.plan is not None and not first.fault:
                self._send_plan(self.plan)
            # With a fault latched the robot takes no plan (§4.10): it goes once the operator's
            # go has cleared the fault, before the TARE (:meth:`_send_pending_plan`).
            self._plan_pending = self.plan is not None and bool(first.fault)
        except BaseException:
            self.close()
            raise
        axes = tuple(
            AxisLimits(name, a.min, a.max, a.max_speed, a.max_accel, unit)
            for name, a, unit in (("x", ack.x, "m"), ("y", ack.y, "m"), ("alpha", ack.alpha, "rad"))
        )
        self._info = RobotInfo(
            kind="link",
            link=self._port.description,
            firmware=ack.firmware,
            axes=(axes[0], axes[1], axes[2]),
            simulated=self.simulated,
            sensors=frozenset(name for name, bit in _SENSOR_BITS.items() if ack.sensors & bit),
            latched_fault=fault_name(self._latched_at_connect) if self._latched_at_connect else "",
        )
        return self._info

    def _send_plan(self, plan: LinkPlan) -> None:
        # The key postures go to a robot of minor 1 or later only: a 2.0 robot gets the 2.0
        # layout it knows (docs/hardware-link.md §11).
        minor = self._hello_ack.minor if self._hello_ack is not None else 0
        msg = p.plan_message(plan, self._next_request(), robot_minor=minor)
        state = self._request(msg, "PLAN", retry_s=PLAN_RETRY_S, patience_s=PLAN_PATIENCE_S)
        if state.ack_result != p.Ack.OK:
            why: str = {
                p.Ack.NOT_ALLOWED: "it takes a plan only disabled, with no fault latched",
                p.Ack.INVALID: "it cannot carry out this plan",
            }.get(p.Ack(state.ack_result) if state.ack_result in _ACK_CODES else p.Ack.OK, "")
            raise LinkError(
                f"{self.url}: the robot refused PLAN, the plan for {plan.profile.id} "
                f"({plan.trajectory.duration_s:g} s lift), with {_ack_name(state.ack_result)}"
                + (f": {why}" if why else "")
                + f" (mode {state.mode.name.lower()}"
                + (f", fault {fault_name(state.fault)})" if state.fault else ")")
            )

    def _send_pending_plan(self) -> None:
        """The PLAN held back at connect() by a latched fault, once the robot is disabled with
        no fault (after the operator's go cleared it): the robot simulates (or logs) the
        session's lift before the TARE and before anything moves."""
        state = self._wire_state
        if (
            self._plan_pending
            and self.plan is not None
            and state is not None
            and state.mode == p.Mode.DISABLED
            and not state.fault
        ):
            self._plan_pending = False
            self._send_plan(self.plan)

    def acknowledge_fault(self) -> None:
        """The operator's go for clearing the fault the robot reports now, the one the question
        named: :meth:`enable` clears that fault and no other (a new one, latched while the
        operator read, refuses the ENABLE), and only once."""
        state = self._wire_state
        self._acknowledged_fault = state.fault if state is not None else None

    def fault_description(self) -> str:
        state = self._wire_state
        return fault_name(state.fault) if state is not None and state.fault else ""

    @contextlib.contextmanager
    def waiting(self) -> Iterator[Callable[[], str | None]]:
        """While a person answers a question outside the session's loop (the clear-fault
        question; the robot disabled, nothing moving): a HEARTBEAT every :data:`KEEPALIVE_S`
        from a thread, so the robot does not close the silent session (the emulator does after
        2 s). Each answer is judged like any other (:meth:`_on_frame`); the block gets a
        function that names the first thing wrong (the link failed, a fault appeared or
        changed, the robot left its mode), so the question is withdrawn at once. Their session
        time is held at the wait's start. The caller touches the robot only after the block."""
        held_us = _t_us(self._clock_s())
        stop = threading.Event()
        problems: list[str] = []
        before = self._wire_state

        def beat() -> None:
            while not stop.wait(KEEPALIVE_S):
                try:
                    state = self._request(p.Heartbeat(held_us), "HEARTBEAT")
                except LiftError as exc:
                    problems.append(str(exc))
                    return
                changed = _changed_while_waiting(before, state)
                if changed:
                    problems.append(changed)
                    return

        def problem() -> str | None:
            if problems:
                return problems[0]
            if self._failure is not None:
                return f"link: {self._failure}"
            return None

        thread = threading.Thread(target=beat, name="liftcli-link-keepalive", daemon=True)
        thread.start()
        try:
            yield problem
        finally:
            stop.set()
            thread.join()

    def _next_request(self) -> int:
        self._request_id = (self._request_id + 1) % p.SEQ_MODULO
        return self._request_id

    def _heartbeat(self) -> p.Heartbeat:
        return p.Heartbeat(_t_us(self._clock_s()))

    def tare(self) -> None:
        # The host tares only while the holder is known to be unloaded: disabled, no fault
        # latched (an earlier lift's person may still be on the holder), and before any
        # setpoint of this session (the approach brings the chest into contact).
        self._require_port()
        state = self._wire_state
        if state is not None and (state.mode != p.Mode.DISABLED or state.fault):
            fault = f", fault {fault_name(state.fault)} latched" if state.fault else ""
            raise LinkError(
                f"{self.url}: not taring: the robot reports mode {state.mode.name.lower()}"
                f"{fault}; the holder may be loaded (a person from an earlier lift), and a tare "
                "under load blinds the force monitor by that load"
            )
        # Where the holder is (clear of the person or not) is the session's judgement: it
        # tares before the approach, or at the standoff after backing off from the chest.
        self._send_pending_plan()
        state = self._request(p.Tare(self._next_request()), "TARE")
        if state.ack_result == p.Ack.NOT_ALLOWED:
            loaded = [name for flag, name in _LOADED if state.flags & flag]  # since 2.1
            raise LinkError(
                f"{self.url}: the robot refused TARE (not-allowed: it tares only disabled, "
                "with no fault latched and every sensor unloaded; it reports mode "
                f"{state.mode.name.lower()}"
                + (f", fault {fault_name(state.fault)}" if state.fault else "")
                + (f", the {' and '.join(loaded)} sensor loaded" if loaded else "")
                + ")"
            )
        if state.ack_result != p.Ack.OK:
            raise LinkError(f"{self.url}: the robot refused TARE ({_ack_name(state.ack_result)})")
        if not state.flags & p.StateFlag.TARED:
            raise LinkError(
                f"{self.url}: the robot answered TARE OK, but the force sensors are not tared "
                "(its STATE's flag TARED is clear)"
            )

    def enable(self) -> None:
        # A HEARTBEAT first: the robot places ENABLE (which carries no session time) on the
        # session clock by the last one it heard, and the runner re-bases that clock just
        # before it enables (from the pre-flight to the approach's start).
        state = self._request(self._heartbeat(), "HEARTBEAT")
        acknowledged, self._acknowledged_fault = self._acknowledged_fault, None
        if state.fault and state.fault != acknowledged:
            # ENABLE clears any latched fault (§4.10): only the operator's go that named this
            # fault may send it, never a go given for the lift, --yes or a check.
            earlier = " from an earlier session" if state.fault == self._latched_at_connect else ""
            raise LinkError(
                f"{self.url}: the robot reports fault {fault_name(state.fault)} latched"
                f"{earlier} (mode {state.mode.name.lower()}); ENABLE would clear it: it needs "
                "the operator's go that names it"
            )
        if state.mode != p.Mode.DISABLED and not state.fault:
            raise LinkError(
                f"{self.url}: not enabling: the robot reports mode {state.mode.name.lower()}, "
                "not disabled"
            )
        self._send_pending_plan()
        state = self._request(p.Enable(self._next_request()), "ENABLE")
        if state.ack_result == p.Ack.FAULT_LATCHED:
            raise LinkError(
                f"{self.url}: the robot refused ENABLE (fault-latched: a protective stop is "
                "still running; wait until the robot holds)"
            )
        if state.ack_result != p.Ack.OK:
            raise LinkError(f"{self.url}: the robot refused ENABLE ({_ack_name(state.ack_result)})")
        if state.mode != p.Mode.ENABLED or state.fault != p.Fault.NONE:
            fault = f", fault {fault_name(state.fault)}" if state.fault else ""
            raise LinkError(
                f"{self.url}: the robot acknowledged ENABLE but reports mode "
                f"{state.mode.name.lower()}{fault}"
            )
        self._stop_requested = False

    def command(self, setpoint: Setpoint) -> None:
        self._require_port()
        if self._lost_connection():
            raise LinkFailed(self.health() or "link: connection lost", FailureKind.CONNECTION_LOST)
        state = self._wire_state
        if (
            self._stop_requested
            or state is None
            or state.mode != p.Mode.ENABLED
            or state.fault != p.Fault.NONE
        ):
            raise RobotStateError("the robot is not enabled: enable() before streaming setpoints")
        values = setpoint.position() + setpoint.velocity()
        if not all(math.isfinite(v) for v in values):
            raise RobotStateError(f"setpoint is not finite: {values}")
        # No wait: the answer (a STATE sampled as the setpoint arrived) is taken in by the next
        # read, whose own HEARTBEAT answer, newer, wins.
        self._send(p.Setpoint(*values, session_t_us=_t_us(self._clock_s())))
        self._setpoints_sent += 1
        self._poll(0.0)
        self._raise_refusal()

    def _raise_refusal(self) -> None:
        if self._refusal is not None and not self._refusal_raised:
            self._refusal_raised = True
            self._failure_raised = True  # the stop that follows still reads the robot
            raise SetpointRefused(f"link: {self._failure}", self._refusal)

    def read_state(self) -> RobotState:
        """The newest state; raises LinkError when the link has failed (see :meth:`health`).

        A lost connection raises on every call: nothing will come. A silent or lossy link
        raises once, when its failure is found; after that the session is stopping, and the
        states that still arrive (or the last one, again) are better than none.
        """
        self._require_port()
        # A STOP is resent every cycle until the robot's state shows the stop: a lost STOP
        # must not leave it holding the last setpoint, enabled.
        state = self._wire_state
        if (
            self._stop_requested
            and state is not None
            and state.mode == p.Mode.ENABLED
            and (self._stop_seq is None or self._stop_seq not in self._outstanding)
        ):
            self._stop_seq = self._send(p.Stop(p.StopCause.SAFETY_LIMIT))
        # A HEARTBEAT asks for a sample now: read_state returns the robot as it is, not as it
        # was when the last setpoint arrived.
        self._await_answer(self._send(self._heartbeat()))
        self._raise_refusal()
        problem = self.health()
        if problem is not None and (self._lost_connection() or not self._failure_raised):
            self._failure_raised = True
            assert self._failure is not None
            raise LinkFailed(problem, self._failure.kind)
        assert self._state is not None  # connect() waited for the first state
        return self._state

    def protective_stop(self) -> None:
        self._stop_requested = True
        if self._port is None:
            return
        # Returns at once (after at most REPLY_WAIT_S): the stop runs on the robot. When the
        # link is gone, the robot's own watchdog stops it within 100 ms.
        self._stop_seq = self._send(p.Stop(p.StopCause.SAFETY_LIMIT))
        self._await_answer(self._stop_seq)

    def disable(self) -> None:
        if self._port is None:
            return
        # On a dead link the robot's watchdog has stopped it already; disabling is moot.
        with contextlib.suppress(LinkError):
            self._request(p.Disable(self._next_request()), "DISABLE")

    def close(self) -> None:
        self._closed = True
        if self._port is not None:
            self._port.close()
            self._port = None

    # -- the link's own view --------------------------------------------------------------

    def health(self) -> str | None:
        """None while the link is sound; else why it is not (a protective stop follows)."""
        if self._port is not None and self._failure is None:
            self._poll(0.0)
        return None if self._failure is None else f"link: {self._failure}"

    def link_stats(self) -> LinkStats:
        return self._counter.snapshot()

    def session_metadata(self) -> dict[str, str]:
        """The link's statistics for the recording's metadata (``link_`` keys)."""
        return self._counter.snapshot().to_metadata()

    @property
    def hello_ack(self) -> p.HelloAck | None:
        """The robot's handshake answer (identity, geometry, sensors) once connected."""
        return self._hello_ack

    @property
    def wire_state(self) -> p.State | None:
        """The latest STATE as it came over the wire (mode and fault code included)."""
        return self._wire_state

    # -- frames ---------------------------------------------------------------------------

    def _require_port(self) -> PortLike:
        if self._closed:
            raise RobotStateError("the link was closed; make a new robot")
        if self._port is None:
            raise RobotStateError("the robot is not connected: connect() first")
        return self._port

    def _send(self, message: p.Message, *, watched: bool = True) -> int:
        """Write one frame, stamped with the session clock (best effort once the connection is
        lost); returns its seq."""
        port = self._require_port()
        self._tx_seq += 1
        seq = self._tx_seq
        if isinstance(message, p.Disable | p.Stop):
            self._halted_at = seq
        t_us = self._link_us()
        self._stamps[seq] = (t_us, self._clock_s())
        while len(self._stamps) > 1024:  # answers lost for good: forget the oldest
            del self._stamps[next(iter(self._stamps))]
        if self._lost_connection():
            return seq
        wire = p.encode(seq, t_us, message)
        now = self._mono()  # before the write: the robot may answer before it returns
        try:
            port.write(wire)
        except LinkError as exc:
            self._fail(FailureKind.CONNECTION_LOST, str(exc))
            return seq
        self._counter.on_sent()
        # HELLO is answered by HELLO_ACK, not a STATE; an unwatched frame (PLAN, which a
        # simulated robot may take a while to answer, while nothing moves) is awaited by its
        # request alone, outside the host's watchdog and the loss count.
        if not isinstance(message, p.Hello):
            self._names[seq] = _message_name(message)  # an answer's code names what it answers
        while len(self._names) > 1024:
            del self._names[next(iter(self._names))]
        if watched and not isinstance(message, p.Hello):
            self._outstanding[seq] = now
            if self._watch_from is None:
                # Silence counts from the last valid state, unless the host itself was quiet
                # for longer than the watchdog period: then from this frame.
                last = self._last_state_at
                recent = last is not None and now - last < p.WATCHDOG_S
                self._watch_from = last if recent and last is not None else now
        return seq

    def _link_us(self) -> int:
        """The link clock (every frame's ``t_us``): microseconds since the port was opened,
        mod 2^32; it never restarts while the connection lasts."""
        return round((self._mono() - self._link_origin) * 1e6) % p.T_US_MODULO

    def _session_s(self, t_us: int) -> float:
        """A robot's link-clock stamp on the session clock (which may be re-based)."""
        age_s = p.t_us_elapsed(t_us, self._link_us()) * 1e-6
        if age_s > p.T_US_MODULO * 0.5e-6:  # a stamp from the future: the robot's clock ran on
            age_s = 0.0
        return self._clock_s() - age_s

    def _sample_time_s(self, answered: int, t_us: int) -> float:
        """A STATE's sample time on the session clock: the answered frame's session time plus
        what the robot's stamp adds to that frame's link-clock stamp."""
        stamp = self._stamps.get(answered)
        for s in [s for s in self._stamps if s <= answered]:
            del self._stamps[s]
        if stamp is None:
            return self._session_s(t_us)
        elapsed_us = p.t_us_elapsed(stamp[0], t_us)
        if elapsed_us >= p.T_US_MODULO // 2:  # a stamp before the frame's: the robot's error
            elapsed_us = 0
        return stamp[1] + elapsed_us * 1e-6

    def _await_answer(self, seq: int) -> None:
        """Wait up to REPLY_WAIT_S after sending for the answer, so that it is timed on arrival.

        On a slow link (SLOW_AFTER answers in a row missed that window) waiting is pointless:
        take what has arrived, and wait again only for every PROBE_EVERY-th frame, to notice
        when the link is fast again. An answer read at a later call is timed then, so a slow
        link's round trip is over-estimated by up to one cycle, never under-estimated.
        """
        sent_at = self._outstanding.get(seq)
        if sent_at is None or (self._slow() and seq % PROBE_EVERY != 0):
            self._poll(0.0)
            return
        deadline = sent_at + REPLY_WAIT_S
        self._awaiting = seq
        try:
            while True:
                self._poll(max(0.0, deadline - self._mono()))
                if seq not in self._outstanding:
                    self._missed_in_a_row = 0
                    return
                if self._failure is not None:
                    return
                if self._mono() >= deadline:
                    self._missed_in_a_row += 1
                    return
        finally:
            self._awaiting = None

    def _slow(self) -> bool:
        return self._missed_in_a_row >= SLOW_AFTER

    def _poll(self, timeout_s: float) -> None:
        """Take in what has arrived (waiting up to ``timeout_s``), then judge the link."""
        port = self._port
        if port is None:
            return
        if not self._lost_connection():
            try:
                data = port.read(timeout_s)
            except LinkError as exc:
                self._fail(FailureKind.CONNECTION_LOST, str(exc))
                data = b""
            if data:
                corrupt_before = self._decoder.corrupt
                frames = self._decoder.feed(data)
                now = self._mono()
                if self._decoder.corrupt > corrupt_before:
                    self._counter.on_corrupt(self._decoder.corrupt - corrupt_before)
                for frame in frames:
                    self._counter.on_received()
                    self._on_frame(frame, now)
        self._judge(self._mono())

    def _on_frame(self, frame: p.Frame, now: float) -> None:
        msg = frame.message
        if isinstance(msg, p.HelloAck):
            if msg.nonce == self._nonce:
                self._hello_ack = msg
            else:
                self._stale_nonces += 1
            return
        if isinstance(msg, p.Busy):
            if msg.nonce == self._nonce and self._hello_ack is None:
                self._busy = True
            return
        if not isinstance(msg, p.State):
            return  # a frame type the host does not expect: counted, ignored
        if self._rx_seq is not None and p.seq_gap(self._rx_seq, frame.seq) >= p.SEQ_MODULO // 2:
            # Sent before a STATE already taken (reordered on its way): nothing in it is newer
            # than what the host has; its host frame was counted unanswered (§8).
            self.late_states += 1
            return
        self._rx_seq = frame.seq
        answered = self._tx_seq - ((self._tx_seq - msg.ack_seq) % p.SEQ_MODULO)
        if self._hello_ack is not None:
            # An answer to a host frame counted unanswered already (a later frame's answer came
            # first: the robot received the two out of order) is still the robot's newest
            # state, but the frame's name went with its count: a SETPOINT's refusal in it is
            # not judged as one (the later frame's answer, and this state's mode and fault,
            # say what the robot does now).
            self._judge_ack(msg, self._names.get(answered, "a frame"), answered)
        if self._request_from is not None and answered >= self._request_from:
            self._request_answer = msg
        sent_at = self._outstanding.pop(answered, None)
        if sent_at is not None:
            # Timed only when we were reading as it came (the frame we wait for), or on a slow
            # link, where any answer's time is an upper bound; else it sat unread a while.
            timed = answered == self._awaiting or self._slow()
            self._counter.on_answered(now - sent_at if timed else None)
        self._names.pop(answered, None)
        lost = [s for s in self._outstanding if s < answered]
        for s in lost:
            del self._outstanding[s]
            self._names.pop(s, None)
        if lost:
            self._counter.on_lost(len(lost))
        self._last_state_at = now
        self._watch_from = now if self._outstanding else None
        self._track_robot_counters(msg)
        self._wire_state = msg
        self._state = RobotState(
            seq=msg.sample_seq,
            t_s=self._sample_time_s(answered, frame.t_us),
            x_m=msg.x_m,
            y_m=msg.y_m,
            alpha_rad=msg.alpha_rad,
            vx_m_s=msg.vx_m_s,
            vy_m_s=msg.vy_m_s,
            valpha_rad_s=msg.valpha_rad_s,
            chest_n=msg.chest_n,
            armpit_n=msg.armpit_n,
            foot_x_n=msg.foot_x_n,
            foot_y_n=msg.foot_y_n,
            flags=_flags(msg),
        )

    def _judge_ack(self, state: p.State, answered: str, seq: int) -> None:
        """An answer code judged as §4.6's table says (:func:`host_reaction`): an answer no
        sound robot gives to that frame fails the link; a refused SETPOINT fails it too (the
        lift is not carried out: a protective stop follows), unless the host sent a DISABLE or
        STOP after it: the robot may have received that first (the two reordered on their way)
        and rightly refused the setpoint behind it. A refused command is its request's to
        judge (:meth:`tare`, :meth:`enable`, :meth:`_send_plan`)."""
        code = state.ack_result
        reaction = host_reaction(answered, code)
        if reaction is Reaction.STOP:
            if seq < self._halted_at:
                return
            if self._refusal is None and self._failure is None:
                self._refusal = code
                self._fail(
                    FailureKind.REFUSED,
                    f"the robot refused SETPOINT {seq} with {_ack_name(code)} "
                    f"({_refusal_words(code, state.fault)})",
                )
        elif reaction is Reaction.LINK_FAILS:
            self._fail(FailureKind.NONSENSE, _nonsense(answered, code))

    def _track_robot_counters(self, msg: p.State) -> None:
        now = (msg.rx_lost, msg.rx_corrupt)
        if self._rx_prev is not None:
            self._counter.robot_rx_lost += (now[0] - self._rx_prev[0]) % 0x10000
            self._counter.robot_rx_corrupt += (now[1] - self._rx_prev[1]) % 0x10000
        else:
            self._counter.robot_rx_lost, self._counter.robot_rx_corrupt = now
        self._rx_prev = now

    def _judge(self, now: float) -> None:
        stale = [s for s, t in self._outstanding.items() if now - t >= p.WATCHDOG_S]
        for s in stale:
            del self._outstanding[s]
            self._names.pop(s, None)
        if stale:
            self._counter.on_lost(len(stale))
        if self._failure is not None:
            return
        if self._watch_from is not None and now - self._watch_from >= p.WATCHDOG_S:
            silent_ms = (now - self._watch_from) * 1e3
            self._fail(FailureKind.SILENT, f"no valid state from the robot for {silent_ms:.0f} ms")
            return
        problem = self._counter.budget_problem()
        if problem is not None:
            self._fail(FailureKind.BUDGET, problem)

    def _fail(self, kind: FailureKind, text: str) -> None:
        if self._failure is None:
            self._failure = LinkFailure(kind, text)

    # -- requests -------------------------------------------------------------------------

    def _handshake(self) -> p.HelloAck:
        self._nonce = secrets.randbits(32)
        hello = p.Hello(rate_hz=max(1, min(0xFFFF, round(self.rate_hz))), nonce=self._nonce)
        deadline = self._mono() + self.connect_timeout_s
        while self._hello_ack is None:
            self._send(hello)
            retry = min(deadline, self._mono() + HELLO_RETRY_S)
            while self._hello_ack is None and self._failure is None and not self._busy:
                left = retry - self._mono()
                if left <= 0:
                    break
                self._poll(left)
            if self._busy:
                raise LinkError(f"{self.url}: the robot is busy with another session")
            if self._failure is not None:
                raise LinkError(f"{self.url}: {self._failure}")
            if self._hello_ack is None and self._mono() >= deadline:
                raise LinkError(
                    f"{self.url}: no answer to the handshake within {self.connect_timeout_s:g} s"
                    + (self._garbled() or " (is a robot on this port, at this baud rate?)")
                )
        ack = self._hello_ack
        if ack.major != p.PROTOCOL_MAJOR:
            raise LinkError(
                f"{self.url}: the robot speaks protocol {ack.major}.{ack.minor}, liftcli "
                f"{p.PROTOCOL_MAJOR}.{p.PROTOCOL_MINOR}"
            )
        return ack

    def _garbled(self) -> str:
        """What came instead of a valid answer, for an error message; empty when nothing did."""
        parts = []
        corrupt = self._decoder.corrupt
        if corrupt:
            last = self._decoder.last_error
            parts.append(
                f"{corrupt} malformed frame{'s' if corrupt > 1 else ''} received"
                + (f", the last: {last}" if last is not None else "")
            )
        if self._stale_nonces:
            n = self._stale_nonces
            parts.append(f"{n} HELLO_ACK{'s' if n > 1 else ''} with another nonce than the HELLO's")
        return f" ({'; '.join(parts)})" if parts else ""

    def _request(
        self,
        message: p.Message,
        name: str,
        *,
        retry_s: float = REQUEST_RETRY_S,
        patience_s: float = p.WATCHDOG_S,
    ) -> p.State:
        """Send a command and wait for its answer, sending it again (commands are idempotent)
        every :data:`REQUEST_RETRY_S` until one attempt is answered or a watchdog period has
        passed without any answer."""
        self._require_port()
        self._request_from, self._request_answer = self._tx_seq + 1, None
        try:
            return self._await_request(message, name, retry_s, patience_s)
        finally:
            self._request_from, self._request_answer = None, None

    def _await_request(
        self, message: p.Message, name: str, retry_s: float, patience_s: float
    ) -> p.State:
        """:meth:`_request`'s loop: the answer is the newest STATE that answers one of the
        request's copies (a STATE answering an earlier frame, reordered, is not its answer)."""
        give_up = self._mono() + patience_s
        while True:
            self._send(message, watched=patience_s <= p.WATCHDOG_S)
            retry = min(give_up, self._mono() + retry_s)
            while self._request_answer is None and self._failure is None:
                left = retry - self._mono()
                if left <= 0:
                    break
                self._poll(left)
            if self._failure is not None:
                garbled = "" if self._lost_connection() else self._garbled()
                raise LinkFailed(f"{self.url}: {self._failure}{garbled}", self._failure.kind)
            if self._request_answer is not None:
                return self._request_answer
            if self._mono() >= give_up:
                raise LinkError(
                    f"{self.url}: the robot did not answer {name} within "
                    f"{patience_s * 1000:.0f} ms{self._garbled()}"
                )

    def _lost_connection(self) -> bool:
        return self._failure is not None and self._failure.kind is FailureKind.CONNECTION_LOST
