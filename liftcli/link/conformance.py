"""``liftcli robot conformance``: a robot checked against ``docs/hardware-link.md``, clause by
clause (the document's §13 lists them).

The sequence is for a firmware team: it talks to the robot frame by frame (not through the
session's client), provokes every answer code a sound robot gives, sends the PLAN a session
sends, moves the holder a little and back, times the watchdog and makes a protective stop,
says HELLO while the holder moves and commands the stop that follows, and (on a line with
connections: TCP, or the simulated line) opens a second connection to be told BUSY and waits
out the robot's 2 s handshake and idle timeouts.
Run it with **nobody on the holder** and the holder free to move a centimetre from where it
is: it tares (which a robot refuses when loaded) and enables the drives. Each clause passes
or fails on its own; a clause that cannot run because an earlier one failed fails too, saying
so; a clause the line cannot carry (a second connection on a serial line) is skipped, saying
why.

It never clears a fault it did not latch itself. ENABLE clears whatever fault is latched
(§4.4), and a fault latched before conformance began is an earlier lift's, whose person may
still be on the holder: conformance refuses to start on one (:class:`ConformanceRefused`), and
it sends ENABLE only over no fault or over the one its own clause just provoked.

Timing is judged on the host's own time stamps (when it sent a frame, when the answer arrived),
never on how long a sleep took: a silence meant to stay under the watchdog period that turned
out longer on a loaded host is measured again, not failed.

Time and the port are given (issue 20, one clock): :func:`run_conformance` reads the time from
``monotonic``, waits with ``sleep`` and opens its ports with ``open_port``; unless told, the
wall clock and pyserial. :class:`EmulatorLine` gives all three for the emulator's robot on a
simulated serial line in simulated time (``--port sim://emulator``): the same clauses in one
process, with no socket and no wall clock, and the same report every run.
"""

from __future__ import annotations

import dataclasses
import math
import secrets
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, cast

from liftcli.errors import LiftError, LinkError
from liftcli.link import protocol as p
from liftcli.link.client import LinkPlan, PortLike, fault_name, robot_problems
from liftcli.link.emulator import LinkFault, RobotEndpoint, mock_endpoint_factory
from liftcli.link.port import SerialPort
from liftcli.link.protocol import plan_message
from liftcli.link.virtual import VIRTUAL_URL, VirtualLink, Wire
from liftcli.simtime import SimTime

if TYPE_CHECKING:
    from liftcli.mechanics.statics import ComfortForces
    from liftcli.mechanics.trajectory import Trajectory
    from liftcli.pipeline import Plan
    from liftcli.profiles import Profile
    from liftcli.robotconfig import RobotConfig

ANSWER_WAIT_S = 0.1  # an answer is due within 2 ms; a loaded host gets 100 ms
TARE_WAIT_S = 0.2  # a TARE is answered within 50 ms
PLAN_WAIT_S = 1.0  # a PLAN within 1 s (a simulated robot plans the lift first)
SHORT_SILENCE_S = 0.05  # the robot must still be enabled after this
LONG_SILENCE_S = 0.15  # and stopped (WATCHDOG) after this
STOP_BOUND_S = 5.0  # a protective stop from rest or slow motion comes to rest by then
VECTOR_HELLO_NONCE = 0x12345678  # the document's HELLO vector
BUSY_CLOSE_S = 1.0  # after BUSY the robot closes that connection (it may drain it a moment)
TIMEOUT_EARLY_S = 1.5  # §1's 2 s timeouts: a connection closed before this was closed early,
TIMEOUT_LATE_S = 2.5  # and one still open after this was not closed
TIMEOUT_POLL_S = 0.05  # how often the connections are looked at meanwhile
INVALID_HEIGHT_M = 3.0  # the plan-invalid clause's person: beyond every profile's 1.2-2.1 m

# The motion clause: each axis moves this far (at most a quarter of its reported range: x back
# toward the column, y and alpha toward the middle of their ranges) and back, along a cosine at
# no more than half the axis's reported speed and acceleration, each way in MOVE_S_RANGE.
MOVE_M = 0.01
MOVE_RAD = math.radians(1.0)
MOVE_LIMIT_FRACTION = 0.5
MOVE_S_RANGE = (0.3, 2.0)
TRACKING_FRACTION = 0.5  # while moving, the pose within half the move of the setpoint
ARRIVED_FRACTION = 0.2  # after it, within a fifth of the move of the target ...
REST_FRACTION = 0.1  # ... with every speed under a tenth of the move's peak speed ...
SETTLE_S = 0.5  # ... within this of the last moving setpoint (3 states in a row)
VELOCITY_FRACTION = 0.5  # the reported speed reaches half the commanded peak, same sign
STOPPED_WATCH_S = 0.3  # after STOP, SETPOINTs toward the move's target for this long

# The PLAN conformance sends, as a session would for this person (the bundled demo profile's
# figures: the middle of the force model's training cohort), on the shipped model's forces,
# the default robot configuration and the paper's duration.
REFERENCE_PROFILE = ("conformance", 1.74, 70.0)  # id, height_m, weight_kg
REFERENCE_DURATION_S = 26.0


@dataclass(frozen=True)
class Clause:
    """One clause's verdict. A skipped clause (the line cannot carry it) fails nothing: it is
    ``ok``, and its detail says why it did not run."""

    name: str
    ok: bool
    detail: str
    skipped: bool = False

    def to_dict(self) -> dict[str, object]:
        return {"clause": self.name, "ok": self.ok, "skipped": self.skipped, "detail": self.detail}


@dataclass
class ConformanceReport:
    port: str
    clauses: list[Clause] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return all(c.ok for c in self.clauses)

    def failed(self) -> list[Clause]:
        return [c for c in self.clauses if not c.ok]

    def to_dict(self) -> dict[str, object]:
        return {
            "port": self.port,
            "protocol": f"{p.PROTOCOL_MAJOR}.{p.PROTOCOL_MINOR}",
            "ok": self.ok,
            "passed": sum(c.ok and not c.skipped for c in self.clauses),
            "failed": len(self.failed()),
            "skipped": sum(c.skipped for c in self.clauses),
            "clauses": [c.to_dict() for c in self.clauses],
        }


class ConformanceRefused(LinkError):
    """The robot held a fault when conformance began: nothing was run (exit 2, one line)."""

    def __init__(self, url: str, state: p.State) -> None:
        super().__init__(
            f"{url}: robot conformance not started: the robot reports fault "
            f"{fault_name(state.fault)} latched before it began (mode {state.mode.name.lower()});"
            " a person of an earlier lift may still be on the holder, and conformance never "
            "clears a fault it did not latch. Check that no one is on the holder and clear it "
            "with the operator's go in an interactive `liftcli session run`, then run "
            "conformance again"
        )


PRE_LIFT_S = 600.0  # conformance's session clock runs this far before a lift's time zero

Pose = tuple[float, float, float]  # x_m, y_m, alpha_rad (or their rates, or offsets)


class _Wire:
    """Frames to and from the robot, one at a time, stamped on a link clock of its own (read
    from ``monotonic``)."""

    def __init__(self, port: PortLike, monotonic: Callable[[], float]) -> None:
        self.port = port
        self.now = monotonic
        self.decoder = p.FrameDecoder()
        self.seq = 0
        self.origin = self.now()
        self.last_sent_at = self.origin
        self.backlog: list[p.Frame] = []

    def link_us(self) -> int:
        return round((self.now() - self.origin) * 1e6) % p.T_US_MODULO

    def session_us(self) -> int:
        # Before any lift, as a session's pre-flight: negative session time (the robot's
        # person, if it simulates one, is seated and not yet on the holder).
        return round((self.now() - self.origin - PRE_LIFT_S) * 1e6)

    def write(self, raw: bytes) -> None:
        self.port.write(raw)
        self.last_sent_at = self.now()

    def send(self, message: p.Message, seq: int | None = None) -> int:
        self.seq = self.seq + 1 if seq is None else seq
        self.write(p.encode(self.seq, self.link_us(), message))
        return self.seq

    def frames(self, timeout_s: float) -> list[p.Frame]:
        got = self.backlog
        self.backlog = []
        deadline = self.now() + timeout_s
        while not got:
            left = deadline - self.now()
            if left <= 0:
                break
            got += self.decoder.feed(self.port.read(left))
        return got

    def answer(self, seq: int, timeout_s: float = ANSWER_WAIT_S) -> p.Frame | None:
        """The frame answering host frame ``seq`` (earlier answers are dropped)."""
        deadline = self.now() + timeout_s
        while True:
            left = deadline - self.now()
            got = self.frames(max(0.0, left))
            for i, frame in enumerate(got):
                msg = frame.message
                if (isinstance(msg, p.State) and msg.ack_seq == seq) or isinstance(
                    msg, p.HelloAck | p.Busy
                ):
                    self.backlog = got[i + 1 :]
                    return frame
            if self.now() >= deadline:
                return None

    def ask(self, message: p.Message, timeout_s: float = ANSWER_WAIT_S) -> p.State | None:
        frame = self.answer(self.send(message), timeout_s)
        if frame is None or not isinstance(frame.message, p.State):
            return None
        return frame.message

    def say_hello(self, rate_hz: float, nonce: int) -> p.Message | None:
        """HELLO at ``rate_hz`` with ``nonce``; the message answering it (None: none came)."""
        frame = self.answer(
            self.send(p.Hello(rate_hz=round(rate_hz), nonce=nonce)), 4 * ANSWER_WAIT_S
        )
        return frame.message if frame is not None else None

    def heartbeat(self) -> p.State | None:
        return self.ask(p.Heartbeat(self.session_us()))

    def setpoint(self, pose: Pose, velocity: Pose = (0.0, 0.0, 0.0)) -> p.State | None:
        return self.ask(p.Setpoint(*pose, *velocity, session_t_us=self.session_us()))

    def closed(self) -> bool:
        """Has the robot closed this connection? Never waits; what arrived is kept."""
        try:
            self.backlog += self.decoder.feed(self.port.read(0.0))
        except LinkError:
            return True
        return False

    def close(self) -> None:
        self.port.close()


def _pose(state: p.State) -> Pose:
    return (state.x_m, state.y_m, state.alpha_rad)


def _velocity(state: p.State) -> Pose:
    return (state.vx_m_s, state.vy_m_s, state.valpha_rad_s)


def _wanted(value: object) -> str:
    """A field's wanted value(s) as the report names them: ``mode DISABLED``, ``mode STOPPING
    or STOPPED`` (not the enums' numbers)."""
    values = value if isinstance(value, tuple) else (value,)
    return " or ".join(getattr(v, "name", str(v)) for v in values)


def _describe(state: p.State | None) -> str:
    if state is None:
        return "no answer"
    ack = p.Ack(state.ack_result).name if state.ack_result in set(p.Ack) else state.ack_result
    fault = p.Fault(state.fault).name if state.fault in set(p.Fault) else state.fault
    return f"answered {ack}, mode {state.mode.name}, fault {fault}"


def _shifted(pose: Pose, by: Pose) -> Pose:
    """``pose`` moved by ``by``, axis by axis."""
    return (pose[0] + by[0], pose[1] + by[1], pose[2] + by[2])


def _not_run(run: _Run, names: tuple[str, ...], why: str) -> None:
    """The clauses ``names`` failed, unrun, for the same reason ``why``."""
    for name in names:
        run.add(name, False, why)


def run_conformance(
    url: str,
    rate_hz: float = 100.0,
    *,
    open_port: Callable[[str], PortLike] | None = None,
    monotonic: Callable[[], float] = time.monotonic,
    sleep: Callable[[float], None] = time.sleep,
) -> ConformanceReport:
    """Every clause of §13 against the robot on ``url``; the report says which held.

    ``open_port`` makes ``url`` a port (default: pyserial's; it is called again for the last
    clause's new connection); every time read and every wait (the clauses' timeouts, the
    pacing of the setpoints, the watchdog's silences) go through ``monotonic`` and ``sleep``.
    :class:`EmulatorLine` gives all three in simulated time.

    Raises :class:`ConformanceRefused` (and runs nothing past the handshake) when the robot
    holds a fault latched before it began."""
    report = ConformanceReport(url)
    run = _Run(url, rate_hz, report, open_port or SerialPort, monotonic, sleep)
    try:
        for section in SECTIONS:
            section(run)
    except _Abort:
        pass
    except ConformanceRefused:
        raise
    except LiftError as exc:
        report.clauses.append(Clause("link", False, str(exc)))
    finally:
        run.leave()
    return report


class _Run:
    """One conformance run: the wire it speaks on, the report it fills, what clauses share."""

    def __init__(
        self,
        url: str,
        rate_hz: float,
        report: ConformanceReport,
        open_port: Callable[[str], PortLike],
        monotonic: Callable[[], float],
        sleep: Callable[[float], None],
    ) -> None:
        self.url = url
        self.rate_hz = rate_hz
        self.report = report
        self.open_port = open_port
        self.now = monotonic
        self.sleep = sleep
        # TCP (and the simulated line) has connections: a second one, and ones the robot closes
        # (§1); a serial line has none.
        self.connections = _has_connections(url)
        self.wire = self.connect()
        self._request = secrets.randbits(31)  # the commands' request ids count up from here
        self.hold: Pose = (0.0, 0.0, 0.0)  # a setpoint at the reported pose, at rest
        self.hello: p.HelloAck | None = None
        self.last_enable = 0  # the request of the last ENABLE carried out (its copy is resent)
        self.last_disable = 0  # and of the last DISABLE

    @property
    def robot_minor(self) -> int:
        """The robot's minor version (its HELLO_ACK's; ours before one): a 2.0 robot is sent
        the 2.0 PLAN, as a session sends it (§11)."""
        return self.hello.minor if self.hello is not None else p.PROTOCOL_MINOR

    def connect(self) -> _Wire:
        """A new connection to the robot, on the run's clock."""
        return _Wire(self.open_port(self.url), self.now)

    def new_request(self) -> int:
        """The request id of a command meant once (its copies carry the same one, §4.4)."""
        self._request = (self._request + 1) % p.SEQ_MODULO
        return self._request

    def plan(self, plan: LinkPlan) -> p.PlanMsg:
        """``plan``'s PLAN as a session sends it to this robot (its minor version's layout), as
        a new request."""
        return plan_message(plan, self.new_request(), robot_minor=self.robot_minor)

    def add(self, name: str, ok: bool, detail: str) -> None:
        self.report.clauses.append(Clause(name, ok, detail))

    def skip(self, name: str, why: str) -> None:
        self.report.clauses.append(Clause(name, True, f"skipped: {why}", skipped=True))

    def expect(
        self,
        name: str,
        state: p.State | None,
        ack: p.Ack | tuple[p.Ack, ...],
        what: str,
        **want: object,
    ) -> bool:
        """A clause that holds when ``state`` answers ``ack`` (a tuple: any of them) with the
        fields in ``want`` (a tuple: any of its values)."""
        acks = ack if isinstance(ack, tuple) else (ack,)
        ok = state is not None and state.ack_result in acks
        if ok and state is not None:
            ok = all(
                getattr(state, k) in (v if isinstance(v, tuple) else (v,)) for k, v in want.items()
            )
        expected = (
            ""
            if ok
            else f" (expected {_wanted(ack)}"
            + "".join(f", {k} {_wanted(v)}" for k, v in want.items())
            + ")"
        )
        self.add(name, ok, f"{what}: {_describe(state)}{expected}")
        return ok

    def setpoint(self) -> p.State | None:
        return self.wire.setpoint(self.hold)

    def send_enable(self, name: str, request: int, what: str, own: p.Fault) -> p.State | None:
        """ENABLE, sent only when the robot reports no fault or ``own``, the one conformance's
        own clause provoked; its answer. ENABLE clears whatever is latched, and a fault
        conformance did not latch may be an earlier lift's, with its person on the holder:
        over one the clause ``name`` fails unsent, and the run ends there."""
        before = self.wire.heartbeat()
        if before is None or before.fault not in (p.Fault.NONE, own):
            why = (
                "no answer to the HEARTBEAT before it"
                if before is None
                else f"the robot reports fault {fault_name(before.fault)} latched, which "
                "conformance did not latch, and ENABLE would clear it (the person of an "
                "earlier lift may be on the holder; clear it with the operator's go in an "
                "interactive `liftcli session run`)"
            )
            self.add(name, False, f"{what}: not sent: {why}")
            raise _Abort
        state = self.wire.ask(p.Enable(request))
        if state is not None and state.ack_result == p.Ack.OK:
            self.last_enable = request
        return state

    def enable(self, name: str, what: str, own: p.Fault, **want: object) -> None:
        """The clause ``name``: a guarded ENABLE (:meth:`send_enable`) answered OK with
        ``want``."""
        state = self.send_enable(name, self.new_request(), what, own)
        self.expect(name, state, p.Ack.OK, what, **want)

    def disable(self) -> p.State | None:
        request = self.new_request()
        state = self.wire.ask(p.Disable(request))
        if state is not None and state.ack_result == p.Ack.OK:
            self.last_disable = request
        return state

    def leave(self) -> None:
        """On every way out: a robot left ENABLED is disabled (its watchdog would stop it and
        latch WATCHDOG for the next host), and the port is closed."""
        try:
            state = self.wire.heartbeat()
            if state is not None and state.mode == p.Mode.ENABLED:
                self.wire.ask(p.Disable(self.new_request()))
        except (LiftError, OSError):
            pass  # the link is gone: the robot's watchdog stops it
        finally:
            self.wire.close()


def _has_connections(url: str) -> bool:
    """Does the host open connections on ``url`` (TCP, or the simulated line of
    :class:`EmulatorLine`), rather than a serial line's port?"""
    return url.strip().startswith(("socket://", VIRTUAL_URL))


def _no_session(run: _Run) -> None:
    """1. Before a session: every frame but HELLO is answered NO_SESSION."""
    run.expect("no-session", run.wire.heartbeat(), p.Ack.NO_SESSION, "HEARTBEAT before HELLO")


def _vectors(run: _Run) -> None:
    """2. Framing: the document's HELLO vector, after line noise, one byte at a time. The
    vector is seq 1, and §3 numbers a sender's frames from 1 after it opened the port: it is
    the first frame of a connection of its own (no-session's HEARTBEAT was the last one's 1)."""
    run.wire.close()
    run.wire = wire = run.connect()
    vector = p.encode(1, 0, p.Hello(rate_hz=100, nonce=VECTOR_HELLO_NONCE))
    for b in b"\x13\x37\xff" + vector:
        wire.write(bytes([b]))
    wire.seq = 1
    frame = wire.answer(1, 4 * ANSWER_WAIT_S)
    ack = frame.message if frame is not None else None
    vec_ok = isinstance(ack, p.HelloAck) and ack.nonce == VECTOR_HELLO_NONCE
    run.add(
        "vectors",
        vec_ok,
        "the document's HELLO vector after noise, byte by byte, the connection's first frame: "
        + ("HELLO_ACK with its nonce" if vec_ok else f"got {type(ack).__name__}"),
    )


def _handshake(run: _Run) -> None:
    """3. The handshake of this session (the rest depends on it)."""
    nonce = secrets.randbits(32)
    hello = run.wire.say_hello(run.rate_hz, nonce)
    if not isinstance(hello, p.HelloAck):
        run.add("handshake", False, f"no HELLO_ACK (got {type(hello).__name__})")
        raise _Abort
    run.hello = hello
    problems = [pr.message for pr in robot_problems(hello, run.rate_hz)]
    if hello.major != p.PROTOCOL_MAJOR:
        problems.insert(0, f"protocol {hello.major}.{hello.minor}, not {p.PROTOCOL_MAJOR}.x")
    if hello.nonce != nonce:
        problems.insert(0, "the nonce is not echoed")
    run.add(
        "handshake",
        not problems,
        "; ".join(problems)
        or f"protocol {hello.major}.{hello.minor}, watchdog "
        f"{hello.watchdog_ms} ms, up to {hello.max_rate_hz} Hz, all four sensors",
    )
    if problems:
        # The rest depends on it (docs/hardware-link.md §13): a robot judged unfit here is not
        # sent PLAN, TARE or ENABLE (it had been enabled and moved with an empty axis range).
        raise _Abort


def _no_fault_latched(run: _Run) -> None:
    """Not a clause: the session's first STATE. A fault latched before conformance began is
    an earlier lift's (its person may be on the holder), and the clauses ahead would clear it
    (ENABLE): conformance refuses to start. Nothing before this changed the robot: a HEARTBEAT
    and two HELLOs (which stop a robot that was moving, as every new session does)."""
    state = run.wire.heartbeat()
    if state is not None and state.fault:
        raise ConformanceRefused(run.url, state)


def _one_answer_each(run: _Run) -> None:
    """4. One answer per frame, in order."""
    wire = run.wire
    seqs = [wire.send(p.Heartbeat(wire.session_us())) for _ in range(10)]
    acked: list[int] = []
    deadline = run.now() + 4 * ANSWER_WAIT_S
    while len(acked) < 10 and run.now() < deadline:
        acked += [f.message.ack_seq for f in wire.frames(0.02) if isinstance(f.message, p.State)]
    run.add(
        "one-answer-each",
        acked == seqs,
        f"10 HEARTBEATs, {len(acked)} STATEs" + ("" if acked == seqs else f": {acked}"),
    )


def _corrupt_dropped(run: _Run) -> None:
    """5. A corrupt frame is dropped, counted and not answered."""
    wire = run.wire
    before = wire.heartbeat()
    body = bytearray(p.cobs_decode(p.encode(wire.seq + 1, wire.link_us(), p.Heartbeat())[1:-1]))
    body[-1] ^= 0x40
    wire.write(b"\x00" + p.cobs_encode(bytes(body)) + b"\x00")
    wire.seq += 1
    silent = wire.answer(wire.seq, 0.05) is None
    after = wire.heartbeat()
    counted = (
        before is not None
        and after is not None
        and ((after.rx_corrupt - before.rx_corrupt) % 0x10000 == 1)
    )
    run.add(
        "corrupt-dropped",
        silent and counted,
        f"a HEARTBEAT with a bad CRC: {'no answer' if silent else 'answered'}, "
        f"rx_corrupt {'+1' if counted else 'not +1'}",
    )


def _busy(run: _Run) -> None:
    """§1, §4.8: a HELLO on a second connection while this session runs is answered BUSY with
    its nonce, and the robot closes that connection; nothing of this session changes."""
    if not run.connections:
        run.skip(
            "busy",
            f"{run.url} is a serial line: one host, no second connection to refuse (§1)",
        )
        return
    before = run.wire.heartbeat()
    nonce = secrets.randbits(32)
    try:
        other = run.connect()
    except LinkError as exc:
        run.add("busy", False, f"a second connection could not be opened: {exc}")
        return
    answer, closed = _hello_elsewhere(run, other, nonce)
    after = run.wire.heartbeat()
    busy = isinstance(answer, p.Busy) and answer.nonce == nonce
    kept = (
        before is not None
        and after is not None
        and after.ack_result == p.Ack.OK
        and (after.mode, after.fault) == (before.mode, before.fault)
    )
    problems = [] if busy else ["expected BUSY"]
    if not closed:
        problems.append(f"the robot did not close that connection within {BUSY_CLOSE_S:g} s")
    if not kept:
        problems.append(
            f"this session changed: before {_describe(before)}, after {_describe(after)}"
        )
    run.add(
        "busy",
        not problems,
        f"a HELLO on a second connection: {_told(answer, busy)}"
        + (", that connection closed" if closed else "")
        + f"; this session's HEARTBEAT after: {_describe(after)}"
        + (f" ({'; '.join(problems)})" if problems else ""),
    )


def _hello_elsewhere(run: _Run, other: _Wire, nonce: int) -> tuple[p.Message | None, bool]:
    """HELLO with ``nonce`` on the second connection ``other``: its answer, and whether the
    robot closed that connection within :data:`BUSY_CLOSE_S`. ``other`` is closed after."""
    answer: p.Message | None = None
    closed = False
    try:
        answer = other.say_hello(run.rate_hz, nonce)
        deadline = run.now() + BUSY_CLOSE_S
        while not (closed := other.closed()) and run.now() < deadline:
            run.sleep(TIMEOUT_POLL_S / 5)
    except LinkError:
        closed = True  # closed before its answer was read: the answer is judged as it came
    finally:
        other.close()
    return answer, closed


def _told(answer: p.Message | None, busy: bool) -> str:
    """What the HELLO on a second connection was answered, as the busy clause says it
    (``busy``: BUSY with the HELLO's nonce)."""
    if busy:
        return "BUSY with its nonce"
    if answer is None:
        return "no answer"
    other = " with another nonce" if isinstance(answer, p.Busy) else ""
    return type(answer).__name__ + other


def _commands(run: _Run) -> None:
    """SETPOINT, an unknown frame, PLAN (one it cannot carry out, then a session's), TARE (and
    its copy) and ENABLE, each in its mode, and TARE and PLAN while ENABLED."""
    state = run.wire.heartbeat()
    if state is None:
        raise _Abort
    run.hold = _pose(state)
    run.expect("setpoint-disabled", run.setpoint(), p.Ack.NOT_ENABLED, "SETPOINT while DISABLED")
    run.expect(
        "unsupported",
        run.wire.ask(p.Unknown(0x7E, b"")),
        p.Ack.UNSUPPORTED,
        "a frame of unknown type 0x7E",
    )
    plan = reference_plan()
    _commands_disabled(run, plan)
    run.enable("enable", "ENABLE", own=p.Fault.NONE, mode=p.Mode.ENABLED, fault=p.Fault.NONE)
    _commands_enabled(run, plan)


def _commands_disabled(run: _Run, plan: LinkPlan) -> None:
    """While DISABLED: a PLAN for a person no robot can lift, the session's ``plan``, a TARE
    and the same TARE again."""
    wire, profile = run.wire, plan.profile
    impossible = dataclasses.replace(run.plan(plan), height_m=INVALID_HEIGHT_M)
    run.expect(
        "plan-invalid",
        wire.ask(impossible, PLAN_WAIT_S),
        (p.Ack.INVALID, p.Ack.OK),
        f"a PLAN for a person of {INVALID_HEIGHT_M:g} m while DISABLED (a simulated robot cannot "
        "simulate one: INVALID; a robot that ignores PLAN may answer OK, §4.10)",
        mode=p.Mode.DISABLED,
    )
    run.expect(
        "plan",
        wire.ask(run.plan(plan), PLAN_WAIT_S),
        p.Ack.OK,
        f"a session's PLAN ({profile.height_m:g} m, {profile.weight_kg:g} kg, "
        f"{plan.trajectory.duration_s:g} s lift) while DISABLED",
        mode=p.Mode.DISABLED,
    )
    tare = p.Tare(run.new_request())
    run.expect(
        "tare",
        wire.ask(tare, TARE_WAIT_S),
        p.Ack.OK,
        "TARE while DISABLED, unloaded",
        mode=p.Mode.DISABLED,
    )
    run.expect(
        "tare-copy",
        wire.ask(tare, TARE_WAIT_S),
        p.Ack.OK,
        "the same TARE again (same request): answered, not carried out again",
    )


def _commands_enabled(run: _Run, plan: LinkPlan) -> None:
    """While ENABLED: TARE and the session's ``plan`` refused, a SETPOINT at the pose taken."""
    run.expect(
        "tare-enabled",
        run.wire.ask(p.Tare(run.new_request()), TARE_WAIT_S),
        p.Ack.NOT_ALLOWED,
        "TARE while ENABLED",
    )
    run.expect(
        "plan-enabled",
        run.wire.ask(run.plan(plan), PLAN_WAIT_S),
        p.Ack.NOT_ALLOWED,
        "the session's PLAN again (a new request) while ENABLED",
        mode=p.Mode.ENABLED,
    )
    run.expect(
        "setpoint",
        run.setpoint(),
        p.Ack.OK,
        "SETPOINT at the reported pose while ENABLED",
        mode=p.Mode.ENABLED,
    )


# -- motion ---------------------------------------------------------------------------------

_AXES = ("x", "y", "alpha")


def _shown(axis: int, value: float) -> str:
    """An axis value in the units a reader thinks in: mm, or degrees for alpha."""
    return f"{math.degrees(value):+.2f} deg" if axis == 2 else f"{value * 1000:+.1f} mm"


@dataclass(frozen=True)
class _Move:
    """A short move of the holder by ``offset`` (per axis) along a cosine, over ``duration_s``."""

    offset: Pose
    duration_s: float

    def at(self, t_s: float) -> tuple[Pose, Pose]:
        """(offset travelled, velocity) at ``t_s`` into the move."""
        u = min(max(t_s / self.duration_s, 0.0), 1.0)
        s = 0.5 * (1.0 - math.cos(math.pi * u))
        ds = 0.5 * math.pi / self.duration_s * math.sin(math.pi * u)
        x, y, a = self.offset
        return (x * s, y * s, a * s), (x * ds, y * ds, a * ds)

    def along(self, start: Pose, t_s: float) -> tuple[Pose, Pose]:
        """(setpoint, velocity) at ``t_s`` into the move from ``start``."""
        travelled, velocity = self.at(t_s)
        return _shifted(start, travelled), velocity

    def reverse(self) -> _Move:
        x, y, a = self.offset
        return _Move((-x, -y, -a), self.duration_s)

    def peak_speed(self, axis: int) -> float:
        return abs(self.offset[axis]) * 0.5 * math.pi / self.duration_s


def _ticks(run: _Run, n: int) -> Iterator[int]:
    """1 to ``n``, each at its period of the link rate from the first (the pacing of a stream
    of setpoints); a tick already late is not waited for."""
    period = 1.0 / run.rate_hz
    origin = run.now()
    for k in range(1, n + 1):
        delay = origin + k * period - run.now()
        if delay > 0:
            run.sleep(delay)
        yield k


def _plan_move(hello: p.HelloAck, pose: Pose) -> _Move | None:
    """A move from ``pose`` within every axis's reported range (x back toward the column, y
    and alpha toward the middle of theirs), within half each axis's reported speed and
    acceleration; None when the reported limits allow none."""
    infos = (hello.x, hello.y, hello.alpha)
    if not all(math.isfinite(a.max_speed + a.max_accel + a.min + a.max) for a in infos):
        return None
    nominal = []
    for i, (a, now) in enumerate(zip(infos, pose, strict=True)):
        size = min(MOVE_RAD if i == 2 else MOVE_M, max(0.0, a.max - a.min) / 4)
        if i == 0:  # x: back toward the column, away from where a person would sit
            nominal.append(-size if now - size >= a.min else size)
        else:
            nominal.append(size if now <= (a.min + a.max) / 2 else -size)
    speeds = [max(0.0, a.max_speed) * MOVE_LIMIT_FRACTION for a in infos]
    accels = [max(0.0, a.max_accel) * MOVE_LIMIT_FRACTION for a in infos]
    # A cosine over T peaks at speed d pi / 2T and acceleration d pi^2 / 2T^2.
    needed = [
        max(math.pi * abs(d) / (2 * v), math.pi * math.sqrt(abs(d) / (2 * acc)))
        for d, v, acc in zip(nominal, speeds, accels, strict=True)
        if v > 0 and acc > 0
    ]
    low, high = MOVE_S_RANGE
    duration = min(max([low, *needed]), high)
    offset = []
    for d, v, acc in zip(nominal, speeds, accels, strict=True):
        # A robot too slow for the nominal move within the longest time moves less.
        most = min(2 * v * duration / math.pi, 2 * acc * duration**2 / math.pi**2)
        offset.append(math.copysign(min(abs(d), most), d))
    if any(abs(d) < 1e-6 for d in offset):
        return None
    return _Move((offset[0], offset[1], offset[2]), duration)


@dataclass
class _Leg:
    """What one leg of the motion clause saw, per axis."""

    tracking: list[float] = field(default_factory=lambda: [0.0] * 3)  # worst |pose - setpoint|
    peak_speed: list[float] = field(default_factory=lambda: [0.0] * 3)  # fastest, the move's way
    settled_after_s: float | None = None  # at the target and at rest this long after the move
    problems: list[str] = field(default_factory=list)

    def saw(self, move: _Move, setpoint: Pose, state: p.State, moving: bool) -> None:
        """The state answering ``setpoint``: its distance from it (while ``moving``, not once
        the move ended) and its speed the move's way."""
        pose, speed = _pose(state), _velocity(state)
        for i in range(3):
            if moving:
                self.tracking[i] = max(self.tracking[i], abs(pose[i] - setpoint[i]))
            if move.offset[i] * speed[i] > 0 and abs(speed[i]) > abs(self.peak_speed[i]):
                self.peak_speed[i] = speed[i]

    def judge(self, move: _Move, end: Pose, last: p.State | None) -> None:
        """The leg's problems once streamed (``last``: its last state): not settled at ``end``,
        an axis that did not follow its setpoints, a reported velocity that stayed short of the
        commanded one."""
        if self.settled_after_s is None and last is not None:
            pose, speed = _pose(last), _velocity(last)
            off = ", ".join(
                f"{name} {_shown(i, pose[i] - end[i])} off at {_shown(i, speed[i])}/s"
                for i, name in enumerate(_AXES)
            )
            self.problems.append(
                f"not at the target and at rest {SETTLE_S:g} s after the move: {off}"
            )
        for i, name in enumerate(_AXES):
            if self.tracking[i] > TRACKING_FRACTION * abs(move.offset[i]):
                self.problems.append(
                    f"{name} did not follow: {_shown(i, self.tracking[i]).lstrip('+')} from the "
                    f"setpoint while moving {_shown(i, move.offset[i])}"
                )
            if abs(self.peak_speed[i]) < VELOCITY_FRACTION * move.peak_speed(i):
                self.problems.append(
                    f"{name}'s reported velocity peaked at {_shown(i, self.peak_speed[i])}/s, "
                    f"commanded {_shown(i, math.copysign(move.peak_speed(i), move.offset[i]))}/s"
                )


def _at_rest(move: _Move, end: Pose, state: p.State) -> bool:
    """Is the holder at the move's ``end`` (within :data:`ARRIVED_FRACTION` of the move) and at
    rest (every speed under :data:`REST_FRACTION` of the move's peak)?"""
    pose, speed = _pose(state), _velocity(state)
    return all(
        abs(pose[i] - end[i]) <= ARRIVED_FRACTION * abs(move.offset[i])
        and abs(speed[i]) <= REST_FRACTION * move.peak_speed(i)
        for i in range(3)
    )


def _stream_leg(run: _Run, start: Pose, move: _Move) -> _Leg:
    """Setpoints at the link rate from ``start`` along ``move``, then at its end until the
    holder is there and at rest (3 states in a row); every one must be answered OK."""
    leg = _Leg()
    period = 1.0 / run.rate_hz
    n_move = math.ceil(move.duration_s * run.rate_hz)
    n_total = n_move + math.ceil(SETTLE_S * run.rate_hz)
    end = _shifted(start, move.offset)
    at_rest_in_a_row = 0
    last: p.State | None = None
    for k in _ticks(run, n_total):
        setpoint, velocity = move.along(start, k * period)
        last = run.wire.setpoint(setpoint, velocity)
        if last is None or last.ack_result != p.Ack.OK or last.mode != p.Mode.ENABLED:
            leg.problems.append(f"SETPOINT {k} of the move {_describe(last)}")
            return leg
        leg.saw(move, setpoint, last, moving=k <= n_move)
        if k < n_move:
            continue
        at_rest_in_a_row = at_rest_in_a_row + 1 if _at_rest(move, end, last) else 0
        if at_rest_in_a_row >= 3:
            leg.settled_after_s = (k - n_move) * period
            break
    leg.judge(move, end, last)
    return leg


def _motion(run: _Run) -> None:
    """Motion: the holder follows setpoints streamed at the link rate, a short move of every
    axis and back (:func:`_plan_move`), and comes to rest at each end."""
    hello = run.hello
    state = run.wire.heartbeat()
    if hello is None or state is None or state.mode != p.Mode.ENABLED:
        run.add("motion", False, f"not run: the robot is not ENABLED ({_describe(state)})")
        return
    start = _pose(state)
    move = _plan_move(hello, start)
    if move is None:
        run.add("motion", False, "not run: the robot's reported axis limits allow no motion")
        return
    out = _stream_leg(run, start, move)
    back = _stream_leg(run, _shifted(start, move.offset), move.reverse())
    run.hold = start
    problems = [f"out: {pr}" for pr in out.problems] + [f"back: {pr}" for pr in back.problems]
    moved = ", ".join(f"{name} {_shown(i, move.offset[i])}" for i, name in enumerate(_AXES))
    what = f"{moved} and back, {move.duration_s:.2f} s each way, setpoints at {run.rate_hz:g} Hz"
    if problems:
        run.add("motion", False, f"{what}: " + "; ".join(problems))
        return
    worst = [max(a, b) for a, b in zip(out.tracking, back.tracking, strict=True)]
    settled = max(out.settled_after_s or 0.0, back.settled_after_s or 0.0)
    run.add(
        "motion",
        True,
        f"{what}: followed within "
        + ", ".join(_shown(i, worst[i]).lstrip("+") for i in range(3))
        + f"; at the target and at rest within {settled:.2f} s of each leg's end",
    )


# -- the watchdog, a latched fault, a stop ----------------------------------------------------


def _watchdog_holds(run: _Run) -> None:
    """6a. The watchdog: fed, it holds; silent for less than 100 ms, it holds."""
    wire = run.wire
    fed_until = run.now() + 0.3
    fed_ok = True
    while run.now() < fed_until:
        s = wire.heartbeat()
        fed_ok = fed_ok and s is not None and s.mode == p.Mode.ENABLED
        run.sleep(0.02)
    run.add(
        "watchdog-fed",
        fed_ok,
        "HEARTBEATs every 20 ms for 300 ms: " + ("stayed ENABLED" if fed_ok else "left ENABLED"),
    )
    short: tuple[float, p.State | None] | None = None
    for _ in range(5):
        start = wire.last_sent_at
        run.sleep(SHORT_SILENCE_S)
        gap = run.now() - start
        s = wire.heartbeat()
        if gap < p.WATCHDOG_S * 0.9:
            short = (gap, s)
            break
    if short is None:
        run.add("watchdog-not-early", False, "could not keep a silence under 90 ms")
        return
    gap, s = short
    ok = s is not None and s.mode == p.Mode.ENABLED and s.fault == p.Fault.NONE
    run.add("watchdog-not-early", ok, f"after {gap * 1000:.0f} ms of silence: " + _describe(s))


def _watchdog_stops(run: _Run) -> None:
    """6b. Silent for longer than the watchdog: it stops, and latches the fault."""
    start = run.wire.last_sent_at
    run.sleep(LONG_SILENCE_S)
    gap = run.now() - start
    s = run.wire.heartbeat()
    ok = (
        s is not None
        and s.fault == p.Fault.WATCHDOG
        and s.mode in (p.Mode.STOPPING, p.Mode.STOPPED)
    )
    run.add("watchdog", ok, f"after {gap * 1000:.0f} ms of silence: {_describe(s)}")
    run.expect(
        "setpoint-latched", run.setpoint(), p.Ack.FAULT_LATCHED, "SETPOINT with a fault latched"
    )


def _clearing_the_fault(run: _Run) -> None:
    """7a. Out of the latched fault: DISABLE, no TARE, no PLAN, ENABLE clears it (the WATCHDOG
    the previous clause latched, and no other)."""
    wire = run.wire
    _until_held(run)
    run.expect(
        "disable-stopped",
        run.disable(),
        p.Ack.OK,
        "DISABLE while STOPPED",
        mode=p.Mode.STOPPED,
    )
    run.expect(
        "tare-latched",
        wire.ask(p.Tare(run.new_request()), TARE_WAIT_S),
        p.Ack.NOT_ALLOWED,
        "TARE with a fault latched",
    )
    run.expect(
        "plan-latched",
        wire.ask(run.plan(reference_plan()), PLAN_WAIT_S),
        p.Ack.NOT_ALLOWED,
        "the session's PLAN again (a new request) with a fault latched",
    )
    run.enable(
        "enable-clears",
        "ENABLE while STOPPED clears the fault",
        own=p.Fault.WATCHDOG,
        mode=p.Mode.ENABLED,
        fault=p.Fault.NONE,
    )


def _stop(run: _Run) -> None:
    """7b. A STOP: it holds, refuses setpoints and does not move on them, and ENABLE and
    DISABLE work after it."""
    run.expect(
        "stop",
        run.wire.ask(p.Stop(p.StopCause.OPERATOR)),
        p.Ack.OK,
        "STOP while ENABLED",
        mode=(p.Mode.STOPPING, p.Mode.STOPPED),
        fault=p.Fault.HOST_STOP,
    )
    held = _until_held(run)
    run.add(
        "stop-holds",
        held is not None,
        "after STOP: " + ("STOPPED, at rest" if held is not None else "not STOPPED within 5 s"),
    )
    _setpoint_after_stop(run, held)
    run.enable("enable-after-stop", "ENABLE", own=p.Fault.HOST_STOP, mode=p.Mode.ENABLED)
    run.expect(
        "disable",
        run.disable(),
        p.Ack.OK,
        "DISABLE while ENABLED",
        mode=p.Mode.DISABLED,
    )


def _setpoint_after_stop(run: _Run, held: p.State | None) -> None:
    """SETPOINTs toward a pose a centimetre away, streamed at the link rate after the STOP, as
    a host that missed it would: each refused (FAULT_LATCHED), the holder still where it held."""
    hello = run.hello
    if held is None or hello is None:
        run.add("setpoint-after-stop", False, "not run: the robot did not hold after STOP")
        return
    start = _pose(held)
    move = _plan_move(hello, start)
    offset = move.offset if move is not None else (MOVE_M, MOVE_M, MOVE_RAD)
    target = _shifted(start, offset)
    what = (
        "SETPOINTs toward "
        + ", ".join(f"{name} {_shown(i, offset[i])}" for i, name in enumerate(_AXES))
        + f" for {STOPPED_WATCH_S:g} s after STOP"
    )
    drift = [0.0, 0.0, 0.0]
    for k in _ticks(run, math.ceil(STOPPED_WATCH_S * run.rate_hz)):
        s = run.wire.setpoint(target)
        if (
            s is None
            or s.ack_result != p.Ack.FAULT_LATCHED
            or s.mode != p.Mode.STOPPED
            or s.fault == p.Fault.NONE
        ):
            run.add(
                "setpoint-after-stop",
                False,
                f"{what}: SETPOINT {k} {_describe(s)} (expected FAULT_LATCHED, mode STOPPED)",
            )
            return
        drift = [max(d, abs(m - h)) for d, m, h in zip(drift, _pose(s), start, strict=True)]
    moved = [
        f"{name} moved {_shown(i, drift[i]).lstrip('+')}"
        for i, name in enumerate(_AXES)
        if drift[i] > ARRIVED_FRACTION * abs(offset[i])
    ]
    run.add(
        "setpoint-after-stop",
        not moved,
        f"{what}: "
        + ("; ".join(moved) + " toward them" if moved else "each FAULT_LATCHED, the holder held"),
    )


def _copies(run: _Run) -> None:
    """§4.4: a copy of a command (its `request` again) is answered and not carried out again:
    the last ENABLE's copy leaves a DISABLED robot DISABLED, the last DISABLE's an ENABLED
    robot ENABLED."""
    wire = run.wire
    copy = run.last_enable
    run.expect(
        "enable-copy",
        wire.ask(p.Enable(copy)),
        p.Ack.OK,
        "a copy of enable-after-stop's ENABLE (same request) while DISABLED: answered, not "
        "carried out again",
        mode=p.Mode.DISABLED,
    )
    copy = run.last_disable
    what = (
        "a copy of disable's DISABLE (same request) while ENABLED: answered, not carried out again"
    )
    if _ensure_enabled(run, "disable-copy", what) is None:
        return
    run.expect("disable-copy", wire.ask(p.Disable(copy)), p.Ack.OK, what, mode=p.Mode.ENABLED)


def _ensure_enabled(run: _Run, name: str, what: str) -> p.State | None:
    """The robot ENABLED, for the clause ``name``: as it is, or enabled from DISABLED with no
    fault latched (a guarded ENABLE). None, with the clause failed saying why, when not."""
    state = run.wire.heartbeat()
    if state is not None and state.mode == p.Mode.DISABLED and not state.fault:
        state = run.send_enable(name, run.new_request(), what, p.Fault.NONE)
        if state is not None and state.ack_result != p.Ack.OK:
            run.add(name, False, f"{what}: not run: ENABLE before it {_describe(state)}")
            return None
    if state is None or state.mode != p.Mode.ENABLED:
        run.add(name, False, f"{what}: not run: the robot is not ENABLED ({_describe(state)})")
        return None
    return state


_STOPPING_CLAUSES = ("hello-while-moving", "enable-stopping", "disable-stopping")


def _hello_while_moving(run: _Run) -> None:
    """§4.1, §4.9: a HELLO while the holder moves is answered HELLO_ACK, and the robot makes
    a protective stop (HOST_STOP) first; during that stop (STOPPING) ENABLE is refused
    (FAULT_LATCHED) and DISABLE is answered OK and cuts nothing short: the stop goes on to
    STOPPED, the fault stays latched (§4.4)."""
    state = _ensure_enabled(run, "hello-while-moving", "HELLO while moving")
    if state is None or run.hello is None:
        _not_run(run, _STOPPING_CLAUSES[1:], "not run: hello-while-moving did not run")
        return
    move = _plan_move(run.hello, _pose(state))
    if move is None:
        why = "not run: the robot's reported axis limits allow no motion"
        _not_run(run, _STOPPING_CLAUSES, why)
        return
    moving = _to_the_middle(run, state, move)
    if isinstance(moving, str):
        _not_run(run, _STOPPING_CLAUSES, moving)
        return
    after = _hello_stops(run, moving)
    if after is None or after.mode != p.Mode.STOPPING or after.fault != p.Fault.HOST_STOP:
        why = (
            "not run: the robot was not STOPPING with HOST_STOP after the HELLO "
            f"({_describe(after)})"
        )
        _not_run(run, _STOPPING_CLAUSES[1:], why)
        return
    refused = run.wire.ask(p.Enable(run.new_request()))
    run.expect(
        "enable-stopping",
        refused,
        p.Ack.FAULT_LATCHED,
        "ENABLE while STOPPING",
        mode=(p.Mode.STOPPING, p.Mode.STOPPED),
        fault=p.Fault.HOST_STOP,
    )
    if refused is None or refused.mode != p.Mode.STOPPING:
        run.add(
            "disable-stopping",
            False,
            f"not run: the robot was no longer STOPPING after the ENABLE ({_describe(refused)})",
        )
        return
    _disable_stopping(run)


def _to_the_middle(run: _Run, state: p.State, move: _Move) -> p.State | str:
    """Setpoints along the motion clause's ``move`` from ``state``'s pose to its middle, where
    it is fastest: the last state, or why the clauses of a HELLO while moving cannot run."""
    start, period = _pose(state), 1.0 / run.rate_hz
    last: p.State | None = state
    for k in _ticks(run, math.ceil(move.duration_s * run.rate_hz / 2)):
        last = run.wire.setpoint(*move.along(start, k * period))
        if last is None or last.ack_result != p.Ack.OK or last.mode != p.Mode.ENABLED:
            return f"not run: SETPOINT {k} of the move {_describe(last)}"
    assert last is not None
    return last


def _hello_stops(run: _Run, moving: p.State) -> p.State | None:
    """The clause hello-while-moving, the holder moving as ``moving`` says: HELLO, answered
    HELLO_ACK with its nonce, and the HEARTBEAT after it, which must find the robot stopping
    (HOST_STOP). That HEARTBEAT's state."""
    speed = _velocity(moving)
    moving_at = ", ".join(f"{name} {_shown(i, speed[i])}/s" for i, name in enumerate(_AXES))
    nonce = secrets.randbits(32)
    ack = run.wire.say_hello(run.rate_hz, nonce)
    acked = isinstance(ack, p.HelloAck) and ack.nonce == nonce
    after = run.wire.heartbeat()
    stopped = (
        after is not None
        and after.fault == p.Fault.HOST_STOP
        and after.mode in (p.Mode.STOPPING, p.Mode.STOPPED)
    )
    run.add(
        "hello-while-moving",
        acked and stopped,
        f"HELLO while moving at {moving_at}: "
        + ("HELLO_ACK with its nonce" if acked else f"got {type(ack).__name__}")
        + f"; then HEARTBEAT {_describe(after)}"
        + ("" if stopped else " (expected fault HOST_STOP, mode STOPPING or STOPPED)"),
    )
    return after


def _disable_stopping(run: _Run) -> None:
    """The clause disable-stopping, the robot STOPPING with HOST_STOP: DISABLE answered OK, and
    the stop carried on to STOPPED with HOST_STOP still latched."""
    answer = run.wire.ask(p.Disable(run.new_request()))
    answered = (
        answer is not None
        and answer.ack_result == p.Ack.OK
        and answer.mode in (p.Mode.STOPPING, p.Mode.STOPPED)
        and answer.fault == p.Fault.HOST_STOP
    )
    held = _until_held(run)
    kept = held is not None and held.fault == p.Fault.HOST_STOP
    run.add(
        "disable-stopping",
        answered and kept,
        f"DISABLE while STOPPING: {_describe(answer)}"
        + ("" if answered else " (expected OK, mode STOPPING or STOPPED, fault HOST_STOP)")
        + "; then "
        + (
            "STOPPED, HOST_STOP still latched"
            if kept
            else "not STOPPED within 5 s"
            if held is None
            else f"STOPPED with fault {fault_name(held.fault)} (expected HOST_STOP)"
        ),
    )


def _clear_own_stop(run: _Run) -> None:
    """Not a clause: the robot DISABLED with no fault, for the clauses after (stop-before-hello
    must find it not stopped): from ENABLED by DISABLE, from STOPPED by ENABLE and DISABLE only
    over the HOST_STOP conformance latched itself (a holder nobody is on; any other fault is
    not conformance's, and stays)."""
    state = run.wire.heartbeat()
    if state is not None and state.mode == p.Mode.STOPPED and state.fault == p.Fault.HOST_STOP:
        run.wire.ask(p.Enable(run.new_request()))
        state = run.wire.heartbeat()
    if state is not None and state.mode == p.Mode.ENABLED:
        run.disable()


def _timeouts(run: _Run) -> None:
    """§1, §7 (TCP): the robot closes a session whose host fell silent for 2 s (a half-open
    connection: ``idle-timeout``) and a connection with no HELLO 2 s after it opened
    (``handshake-timeout``), neither before 1.5 s; both are waited out at once."""
    names = ("idle-timeout", "handshake-timeout")
    if not run.connections:
        for name in names:
            run.skip(name, f"{run.url} is a serial line: no connection for the robot to close (§1)")
        return
    session = run.wire
    fresh = run.connect()
    watched = {
        "idle-timeout": (session, session.last_sent_at, "this session silent"),
        "handshake-timeout": (fresh, fresh.origin, "a new connection without HELLO"),
    }
    closed: dict[str, float] = {}
    deadline = max(since for _, since, _ in watched.values()) + TIMEOUT_LATE_S
    try:
        while len(closed) < len(watched) and run.now() < deadline:
            run.sleep(TIMEOUT_POLL_S)
            for name, (wire, since, _) in watched.items():
                if name not in closed and wire.closed():
                    closed[name] = run.now() - since
    finally:
        fresh.close()
    for name, (_, _, what) in watched.items():
        after = closed.get(name)
        ok = after is not None and TIMEOUT_EARLY_S <= after <= TIMEOUT_LATE_S
        run.add(
            name,
            ok,
            f"{what}: "
            + (
                f"closed by the robot after {after:.2f} s"
                if after is not None
                else f"still open after {TIMEOUT_LATE_S:g} s"
            )
            + (
                ""
                if ok
                else f" (expected closed after 2 s, between {TIMEOUT_EARLY_S:g} and "
                f"{TIMEOUT_LATE_S:g} s)"
            ),
        )


def _new_connection(run: _Run) -> None:
    """8. A new connection has no session: a STOP is answered NO_SESSION, and carried out. Then
    conformance clears that stop itself (``left-disabled``, §13)."""
    run.wire.close()
    run.wire = wire = run.connect()
    before = wire.heartbeat()  # NO_SESSION; its mode tells whether the STOP has a stop to make
    what = "STOP before HELLO (TCP: on a new connection)"
    if before is not None and before.mode == p.Mode.STOPPED:
        run.add(
            "stop-before-hello",
            False,
            f"{what}: not judged: the robot was STOPPED before it ({_describe(before)})",
        )
    else:
        run.expect(
            "stop-before-hello",
            wire.ask(p.Stop(p.StopCause.OTHER)),
            p.Ack.NO_SESSION,
            what,
            mode=p.Mode.STOPPED,
            fault=p.Fault.HOST_STOP,
        )
    _left_disabled(run)


def _left_disabled(run: _Run) -> None:
    """§13: the robot left DISABLED with no fault latched. The stop of stop-before-hello is
    conformance's own (a HOST_STOP on a holder nobody is on): it clears it, in a session of
    this connection, so that a session after it finds no fault latched "by an earlier lift";
    any other fault is not conformance's, and stays."""
    wire = run.wire
    held = wire.heartbeat()
    if held is not None and held.mode == p.Mode.STOPPING:  # (from rest it is STOPPED at once)
        held = _until_held(run)
    ack = wire.say_hello(run.rate_hz, secrets.randbits(32))
    if not isinstance(ack, p.HelloAck):
        busy = (
            " (BUSY: an earlier session still holds the robot)" if isinstance(ack, p.Busy) else ""
        )
        run.add(
            "left-disabled",
            False,
            f"not cleared: HELLO on the new connection got {type(ack).__name__}{busy}; the robot "
            f"is left {_describe(held)}",
        )
        return
    _clear_own_stop(run)
    state = wire.heartbeat()
    ok = state is not None and state.mode == p.Mode.DISABLED and state.fault == p.Fault.NONE
    run.add(
        "left-disabled",
        ok,
        "HELLO on the new connection, then ENABLE and DISABLE over a HOST_STOP of "
        "conformance's: the robot left "
        + (
            "DISABLED, no fault"
            if ok
            else f"{_describe(state)} (expected mode DISABLED, fault NONE)"
        ),
    )


# The clauses in the order they run: each section leaves the robot where the next begins.
SECTIONS: tuple[Callable[[_Run], None], ...] = (
    _no_session,
    _vectors,
    _handshake,
    _no_fault_latched,
    _one_answer_each,
    _corrupt_dropped,
    _busy,
    _commands,
    _motion,
    _watchdog_holds,
    _watchdog_stops,
    _clearing_the_fault,
    _stop,
    _copies,
    _hello_while_moving,
    _clear_own_stop,
    _timeouts,
    _new_connection,
)


class _Abort(Exception):
    """A clause failed that the rest depend on."""


def _until_held(run: _Run) -> p.State | None:
    deadline = run.now() + STOP_BOUND_S
    while run.now() < deadline:
        s = run.wire.heartbeat()
        if s is not None and s.mode == p.Mode.STOPPED:
            return s
        run.sleep(0.02)
    return None


@dataclass(frozen=True)
class _Forces:
    forces: tuple[ComfortForces, ...]


@dataclass(frozen=True)
class _ReferencePlan:
    """A session's plan, as much of it as its PLAN says (:class:`~liftcli.link.client.LinkPlan`)."""

    profile: Profile
    robot: RobotConfig
    trajectory: Trajectory
    source: _Forces


def reference_plan() -> LinkPlan:
    """The plan whose PLAN conformance sends: a session's for :data:`REFERENCE_PROFILE` on
    the shipped force model's forces, the default robot configuration and the paper's duration
    (no profile file needed: the firmware team runs it anywhere)."""
    from liftcli.forces.model import load_model, predict
    from liftcli.mechanics.trajectory import build_trajectory
    from liftcli.profiles import Profile
    from liftcli.robotconfig import load_robot_config

    name, height_m, weight_kg = REFERENCE_PROFILE
    profile = Profile(name, height_m, weight_kg)
    forces = predict(load_model(None), height_m, weight_kg).forces
    robot = load_robot_config(None)
    trajectory = build_trajectory(profile, forces, robot, REFERENCE_DURATION_S)
    return _ReferencePlan(profile, robot, trajectory, _Forces(forces))


def conformance_error(report: ConformanceReport) -> LinkError:
    names = ", ".join(c.name for c in report.failed())
    return LinkError(
        f"{report.port}: robot conformance failed: {len(report.failed())} of "
        f"{len(report.clauses)} clauses ({names})"
    )


# -- in simulated time ------------------------------------------------------------------------

MakeEndpoint = Callable[..., RobotEndpoint]  # (monotonic=, sleep=) -> RobotEndpoint


class EmulatorLine:
    """The emulator's robot on a simulated serial line, in simulated time (issue 20): the
    ``open_port``, ``monotonic`` and ``sleep`` of :func:`run_conformance` and
    :func:`liftcli.link.check.check_robot` for ``--port sim://emulator``, and for tests.

    Each :meth:`open_port` is a new connection, a :class:`~liftcli.link.virtual.VirtualLink`
    (``links``), to an endpoint of ``make``: one robot (an
    :class:`~liftcli.link.emulator.EndpointFactory`'s machine), which outlives its connections
    as a real one does. As on TCP (§1) one session runs at a time: a HELLO on another
    connection meanwhile is answered BUSY and that connection closed; a connection without a
    HELLO, or a session silent, for 2 s is closed. All of them live on ``sim``:
    :meth:`monotonic` reads it, :meth:`sleep` lets it pass, running what falls due meanwhile
    (frames arrive, the robot's watchdog ticks, the connections time out).
    Nothing reads the wall clock: the same ``make``, faults and seed give the same run.

    ``make`` defaults to the emulator's mock robot, powered up at home with nobody on the
    holder, simulating :func:`reference_plan` until a PLAN arrives (no profile file needed);
    ``faults`` are the emulator's link faults (``robot emulate --fault``), seeded by ``seed``.
    """

    def __init__(
        self,
        make: MakeEndpoint | None = None,
        *,
        faults: tuple[LinkFault, ...] = (),
        seed: int = 0,
        sim: SimTime | None = None,
        wire: Wire | None = None,
        log: Callable[[str], None] | None = None,
    ) -> None:
        if make is None:
            # The mock uses a plan's trajectory and robot configuration, which the reference
            # plan has; it is not a pipeline Plan (no verdict, no file behind it).
            make = mock_endpoint_factory(cast("Plan", reference_plan()), seed=seed)
        self.make = make
        self.faults = faults
        self.seed = seed
        self.sim = sim if sim is not None else SimTime()
        self.wire = wire
        self.log = log
        self.links: list[VirtualLink] = []

    def open_port(self, url: str) -> PortLike:
        endpoint = self.make(monotonic=self.sim.now_s, sleep=lambda seconds: None)
        link = _LineConnection(
            self, endpoint, wire=self.wire, faults=self.faults, seed=self.seed, log=self.log
        )
        self.links.append(link)
        return link.port

    def session_owner(self) -> VirtualLink | None:
        """The open connection whose session runs, if one does."""
        return next((link for link in self.links if link.open and link.report.session), None)

    def monotonic(self) -> float:
        return self.sim.now_s()

    def sleep(self, seconds: float) -> None:
        if seconds > 0:
            self.sim.advance_s(seconds)


class _LineConnection(VirtualLink):
    """A connection of an :class:`EmulatorLine`: the emulator's :class:`Conversation` (with its
    2 s timeouts) on a simulated line, and the TCP server's one rule across the line's
    connections: while another connection's session runs, a HELLO is answered BUSY and this
    connection closed (docs/hardware-link.md §1, §4.8)."""

    def __init__(self, line: EmulatorLine, endpoint: RobotEndpoint, **kwargs: Any) -> None:
        self._line = line
        # The line's connections share one robot, as the TCP server's do.
        super().__init__(line.sim, endpoint, claim=self._claim, **kwargs)

    def _claim(self, frame: p.Frame) -> bool:
        owner = self._line.session_owner()
        if owner is None or owner is self:
            return True
        assert isinstance(frame.message, p.Hello)
        # The conversation then ends this connection: the host reads BUSY, then the close.
        self._robot_sends(self.endpoint.encode(p.Busy(frame.message.nonce), frame.t_us))
        return False
