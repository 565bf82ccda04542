"""``--robot link --port URL``: the robot interface over the wire protocol.

The port is anything pyserial's ``serial_for_url`` opens: a serial device (``/dev/ttyUSB0``,
optionally ``/dev/ttyUSB0@921600`` for another baud rate) or ``socket://HOST:PORT`` for a robot
(or ``liftcli robot emulate``) on TCP (:mod:`liftcli.link.port`).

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
import threading
import time
from collections.abc import Callable, Iterator
from typing import TYPE_CHECKING, Protocol

from liftcli.errors import InputError, LiftError, Remedy, RobotStateError
from liftcli.link import protocol as p
from liftcli.link.answers import (
    FailureKind,
    LinkFailed,
    LinkFailure,
    Reaction,
    SetpointRefused,
    fault_name,
    host_reaction,
    robot_error_reason,
)
from liftcli.link.channel import REPLY_WAIT_S, FrameChannel
from liftcli.link.commands import Commander
from liftcli.link.fitness import GEOMETRY_TOL_M, RobotProblem, geometry_mismatch, robot_problems
from liftcli.link.handshake import (
    PlanDelivery,
    refuse_other_geometry,
    refuse_unfit,
    robot_info,
    say_hello,
)
from liftcli.link.linkclock import session_t_us
from liftcli.link.port import DEFAULT_BAUD, PortLike, SerialPort, parse_port
from liftcli.link.stats import LinkStats
from liftcli.robot.interface import Robot, RobotInfo, RobotState, Setpoint
from liftcli.robotconfig import RobotConfig

if TYPE_CHECKING:
    from liftcli.mechanics.statics import ComfortForces
    from liftcli.mechanics.trajectory import Trajectory
    from liftcli.profiles import Profile

# What other modules import from here, wherever it is written now.
__all__ = [
    "CONNECT_TIMEOUT_S",
    "DEFAULT_BAUD",
    "GEOMETRY_TOL_M",
    "KEEPALIVE_S",
    "MIN_RATE_HZ",
    "PRE_LIFT_S",
    "REPLY_WAIT_S",
    "FailureKind",
    "LinkFailed",
    "LinkFailure",
    "LinkPlan",
    "LinkRobot",
    "PortLike",
    "Reaction",
    "RobotProblem",
    "SetpointRefused",
    "fault_name",
    "geometry_mismatch",
    "host_reaction",
    "parse_port",
    "robot_error_reason",
    "robot_problems",
]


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


CONNECT_TIMEOUT_S = 2.0
MIN_RATE_HZ = 20.0  # frames at most 50 ms apart: half the robot's watchdog period
KEEPALIVE_S = 0.5  # a HEARTBEAT this often while the session waits for the operator's go
PRE_LIFT_S = 600.0  # without a session clock: session time runs from -PRE_LIFT_S


def _pre_lift_clock(monotonic: Callable[[], float]) -> Callable[[], float]:
    """No session clock given (``robot check``, tests): one that never reaches a lift's time
    zero, as a session's pre-flight (negative session time)."""
    origin = monotonic() + PRE_LIFT_S
    return lambda: monotonic() - origin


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


class LinkRobot(Robot):
    """A robot on the other end of a byte stream, speaking ``docs/hardware-link.md``.

    The robot interface over three collaborators: the frame channel
    (:class:`~liftcli.link.channel.FrameChannel`: frames, answers, the watchdog, the loss
    budget, the newest state), the session's opening (:mod:`liftcli.link.handshake`: HELLO, the
    robot's fitness, PLAN) and the commands (:class:`~liftcli.link.commands.Commander`)."""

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
        self.plan = plan
        self._open_port: Callable[[str], PortLike] = open_port or SerialPort
        self.simulated = open_port is not None
        session_clock = clock_s if clock_s is not None else _pre_lift_clock(monotonic)
        self._channel = FrameChannel(url, monotonic, session_clock)
        self._plans = PlanDelivery(self._channel, plan)
        self._commands = Commander(self._channel, self._plans)
        self._info: RobotInfo | None = None
        self._failure_raised = False
        self._refusal_raised = False

    # -- the interface --------------------------------------------------------------------

    def connect(self) -> RobotInfo:
        if self._info is not None:
            return self._info  # connected already: the handshake stands
        channel = self._channel
        if channel.closed:
            raise RobotStateError("the link was closed; make a new robot")
        channel.open(self._open_port(self.url))
        try:
            ack = say_hello(channel, self.rate_hz, self.connect_timeout_s)
            if self.refuse_unfit:
                refuse_unfit(self.url, ack, self.rate_hz)
            if self.plan is not None:
                refuse_other_geometry(self.url, ack, self.plan)
            first = channel.request(channel.heartbeat(), "HEARTBEAT")  # the first state
            self._commands.latched_at_connect = first.fault
            self._plans.at_connect(first.fault)
        except BaseException:
            self.close()
            raise
        assert channel.port is not None
        self._info = robot_info(
            ack, channel.port.description, simulated=self.simulated, latched_fault=first.fault
        )
        return self._info

    def acknowledge_fault(self) -> None:
        """The operator's go for clearing the fault the robot reports now, the one the question
        named: :meth:`enable` clears that fault and no other (a new one, latched while the
        operator read, refuses the ENABLE), and only once."""
        self._commands.acknowledge_fault()

    def fault_description(self) -> str:
        state = self._channel.states.wire
        return fault_name(state.fault) if state is not None and state.fault else ""

    @contextlib.contextmanager
    def waiting(self) -> Iterator[Callable[[], str | None]]:
        """While a person answers a question outside the session's loop (the clear-fault
        question; the robot disabled, nothing moving): a HEARTBEAT every :data:`KEEPALIVE_S`
        from a thread, so the robot does not close the silent session (the emulator does after
        2 s). Each answer is judged like any other (the frame channel's); the block gets a
        function that names the first thing wrong (the link failed, a fault appeared or
        changed, the robot left its mode), so the question is withdrawn at once. Their session
        time is held at the wait's start. The caller touches the robot only after the block."""
        channel = self._channel
        held_us = session_t_us(channel.clock.clock_s())
        stop = threading.Event()
        problems: list[str] = []
        before = channel.states.wire

        def beat() -> None:
            while not stop.wait(KEEPALIVE_S):
                try:
                    state = channel.request(p.Heartbeat(held_us), "HEARTBEAT")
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
            if channel.failure is not None:
                return f"link: {channel.failure}"
            return None

        thread = threading.Thread(target=beat, name="liftcli-link-keepalive", daemon=True)
        thread.start()
        try:
            yield problem
        finally:
            stop.set()
            thread.join()

    def tare(self) -> None:
        self._commands.tare()

    def enable(self) -> None:
        self._commands.enable()

    def command(self, setpoint: Setpoint) -> None:
        self._commands.setpoint(setpoint)
        self._raise_refusal()

    def _raise_refusal(self) -> None:
        """A refused SETPOINT, raised once (:class:`SetpointRefused`), by the command or the
        read that finds it."""
        channel = self._channel
        if channel.refusal is not None and not self._refusal_raised:
            self._refusal_raised = True
            self._failure_raised = True  # the stop that follows still reads the robot
            raise SetpointRefused(f"link: {channel.failure}", channel.refusal)

    def read_state(self) -> RobotState:
        """The newest state; raises LinkError when the link has failed (see :meth:`health`).

        A lost connection raises on every call: nothing will come. A silent or lossy link
        raises once, when its failure is found; after that the session is stopping, and the
        states that still arrive (or the last one, again) are better than none.
        """
        channel = self._channel
        channel.require_port()
        self._commands.resend_stop()
        # A HEARTBEAT asks for a sample now: read_state returns the robot as it is, not as it
        # was when the last setpoint arrived.
        channel.await_answer(channel.send(channel.heartbeat()))
        self._raise_refusal()
        problem = self.health()
        if problem is not None and (channel.lost_connection() or not self._failure_raised):
            self._failure_raised = True
            assert channel.failure is not None
            raise LinkFailed(problem, channel.failure.kind)
        state = channel.states.state
        assert state is not None  # connect() waited for the first state
        return state

    def protective_stop(self) -> None:
        self._commands.stop()

    def disable(self) -> None:
        self._commands.disable()

    def close(self) -> None:
        self._channel.close()

    # -- the link's own view --------------------------------------------------------------

    def health(self) -> str | None:
        """None while the link is sound; else why it is not (a protective stop follows)."""
        return self._channel.health()

    def link_stats(self) -> LinkStats:
        return self._channel.counter.snapshot()

    def session_metadata(self) -> dict[str, str]:
        """The link's statistics for the recording's metadata (``link_`` keys)."""
        return self._channel.counter.snapshot().to_metadata()

    @property
    def hello_ack(self) -> p.HelloAck | None:
        """The robot's handshake answer (identity, geometry, sensors) once connected."""
        return self._channel.hello.ack

    @property
    def wire_state(self) -> p.State | None:
        """The latest STATE as it came over the wire (mode and fault code included)."""
        return self._channel.states.wire

    @property
    def late_states(self) -> int:
        """STATEs older than one taken (reordered on their way): ignored."""
        return self._channel.states.late
