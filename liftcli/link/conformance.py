"""``liftcli robot conformance``: a robot checked against ``docs/hardware-link.md``, clause by
clause (the document's §13 lists them).

The sequence is for a firmware team: it talks to the robot frame by frame (not through the
session's client), provokes every answer code a sound robot gives, times the watchdog and
makes a protective stop. Run it with **nobody on the holder** and the holder free to hold
its pose: it enables the drives but commands only the pose the robot reports (no motion), and
it tares (which a robot refuses when loaded). Each clause passes or fails on its own; a clause
that cannot run because an earlier one failed fails too, saying so.

Timing is judged on the host's own time stamps (when it sent a frame, when the answer arrived),
never on how long a sleep took: a silence meant to stay under the watchdog period that turned
out longer on a loaded host is measured again, not failed.
"""

from __future__ import annotations

import secrets
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from liftcli.errors import LiftError, LinkError
from liftcli.link import protocol as p
from liftcli.link.client import _Port, robot_problems

ANSWER_WAIT_S = 0.1  # an answer is due within 2 ms; a loaded host gets 100 ms
TARE_WAIT_S = 0.2  # a TARE is answered within 50 ms
SHORT_SILENCE_S = 0.05  # the robot must still be enabled after this
LONG_SILENCE_S = 0.15  # and stopped (WATCHDOG) after this
STOP_BOUND_S = 5.0  # a protective stop from rest or slow motion comes to rest by then
VECTOR_HELLO_NONCE = 0x12345678  # the document's HELLO vector


@dataclass(frozen=True)
class Clause:
    name: str
    ok: bool
    detail: str

    def to_dict(self) -> dict[str, object]:
        return {"clause": self.name, "ok": self.ok, "detail": self.detail}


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
            "passed": sum(c.ok for c in self.clauses),
            "failed": len(self.failed()),
            "clauses": [c.to_dict() for c in self.clauses],
        }


PRE_LIFT_S = 600.0  # conformance's session clock runs this far before a lift's time zero


class _Wire:
    """Frames to and from the robot, one at a time, stamped on a link clock of its own."""

    def __init__(self, url: str) -> None:
        self.port = _Port(url)
        self.decoder = p.FrameDecoder()
        self.seq = 0
        self.origin = time.monotonic()
        self.last_sent_at = self.origin
        self.backlog: list[p.Frame] = []

    def link_us(self) -> int:
        return round((time.monotonic() - self.origin) * 1e6) % p.T_US_MODULO

    def session_us(self) -> int:
        # Before any lift, as a session's pre-flight: negative session time (the robot's
        # person, if it simulates one, is seated and not yet on the holder).
        return round((time.monotonic() - self.origin - PRE_LIFT_S) * 1e6)

    def write(self, raw: bytes) -> None:
        self.port.write(raw)
        self.last_sent_at = time.monotonic()

    def send(self, message: p.Message, seq: int | None = None) -> int:
        self.seq = self.seq + 1 if seq is None else seq
        self.write(p.encode(self.seq, self.link_us(), message))
        return self.seq

    def frames(self, timeout_s: float) -> list[p.Frame]:
        got = self.backlog
        self.backlog = []
        deadline = time.monotonic() + timeout_s
        while not got:
            left = deadline - time.monotonic()
            if left <= 0:
                break
            got += self.decoder.feed(self.port.read(left))
        return got

    def answer(self, seq: int, timeout_s: float = ANSWER_WAIT_S) -> p.Frame | None:
        """The frame answering host frame ``seq`` (earlier answers are dropped)."""
        deadline = time.monotonic() + timeout_s
        while True:
            left = deadline - time.monotonic()
            got = self.frames(max(0.0, left))
            for i, frame in enumerate(got):
                msg = frame.message
                if (isinstance(msg, p.State) and msg.ack_seq == seq) or isinstance(
                    msg, p.HelloAck | p.Busy
                ):
                    self.backlog = got[i + 1 :]
                    return frame
            if time.monotonic() >= deadline:
                return None

    def ask(self, message: p.Message, timeout_s: float = ANSWER_WAIT_S) -> p.State | None:
        frame = self.answer(self.send(message), timeout_s)
        if frame is None or not isinstance(frame.message, p.State):
            return None
        return frame.message

    def heartbeat(self) -> p.State | None:
        return self.ask(p.Heartbeat(self.session_us()))

    def close(self) -> None:
        self.port.close()


def _describe(state: p.State | None) -> str:
    if state is None:
        return "no answer"
    ack = p.Ack(state.ack_result).name if state.ack_result in set(p.Ack) else state.ack_result
    fault = p.Fault(state.fault).name if state.fault in set(p.Fault) else state.fault
    return f"answered {ack}, mode {state.mode.name}, fault {fault}"


def run_conformance(url: str, rate_hz: float = 100.0) -> ConformanceReport:
    """Every clause of §13 against the robot on ``url``; the report says which held."""
    report = ConformanceReport(url)
    run = _Run(url, rate_hz, report)
    try:
        for section in SECTIONS:
            section(run)
    except _Abort:
        pass
    except LiftError as exc:
        report.clauses.append(Clause("link", False, str(exc)))
    finally:
        run.wire.close()
    return report


class _Run:
    """One conformance run: the wire it speaks on, the report it fills, what clauses share."""

    def __init__(self, url: str, rate_hz: float, report: ConformanceReport) -> None:
        self.url = url
        self.rate_hz = rate_hz
        self.report = report
        self.wire = _Wire(url)
        self.request = secrets.randbits(31)  # the commands' request ids count up from here
        self.hold = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)  # a setpoint at the reported pose, at rest

    def add(self, name: str, ok: bool, detail: str) -> None:
        self.report.clauses.append(Clause(name, ok, detail))

    def expect(
        self, name: str, state: p.State | None, ack: p.Ack, what: str, **want: object
    ) -> bool:
        """A clause that holds when ``state`` answers ``ack`` with the fields in ``want``
        (a tuple: any of its values)."""
        ok = state is not None and state.ack_result == ack
        if ok and state is not None:
            ok = all(
                getattr(state, k) in (v if isinstance(v, tuple) else (v,)) for k, v in want.items()
            )
        expected = (
            ""
            if ok
            else f" (expected {ack.name}" + "".join(f", {k} {v}" for k, v in want.items()) + ")"
        )
        self.add(name, ok, f"{what}: {_describe(state)}{expected}")
        return ok

    def setpoint(self) -> p.State | None:
        return self.wire.ask(p.Setpoint(*self.hold, session_t_us=self.wire.session_us()))


def _no_session(run: _Run) -> None:
    """1. Before a session: every frame but HELLO is answered NO_SESSION."""
    run.expect("no-session", run.wire.heartbeat(), p.Ack.NO_SESSION, "HEARTBEAT before HELLO")


def _vectors(run: _Run) -> None:
    """2. Framing: the document's HELLO vector, after line noise, one byte at a time."""
    wire = run.wire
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
        "the document's HELLO vector after noise, byte by byte: "
        + ("HELLO_ACK with its nonce" if vec_ok else f"got {type(ack).__name__}"),
    )


def _handshake(run: _Run) -> None:
    """3. The handshake of this session (the rest depends on it)."""
    nonce = secrets.randbits(32)
    seq = run.wire.send(p.Hello(rate_hz=round(run.rate_hz), nonce=nonce))
    frame = run.wire.answer(seq, 4 * ANSWER_WAIT_S)
    hello = frame.message if frame is not None else None
    if not isinstance(hello, p.HelloAck):
        run.add("handshake", False, f"no HELLO_ACK (got {type(hello).__name__})")
        raise _Abort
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
    if hello.major != p.PROTOCOL_MAJOR:
        raise _Abort


def _one_answer_each(run: _Run) -> None:
    """4. One answer per frame, in order."""
    wire = run.wire
    seqs = [wire.send(p.Heartbeat(wire.session_us())) for _ in range(10)]
    acked: list[int] = []
    deadline = time.monotonic() + 4 * ANSWER_WAIT_S
    while len(acked) < 10 and time.monotonic() < deadline:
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


def _commands(run: _Run) -> None:
    """SETPOINT, an unknown frame, TARE (and its copy) and ENABLE, each in its mode."""
    state = run.wire.heartbeat()
    if state is None:
        raise _Abort
    run.hold = (state.x_m, state.y_m, state.alpha_rad, 0.0, 0.0, 0.0)
    wire, request = run.wire, run.request
    run.expect("setpoint-disabled", run.setpoint(), p.Ack.NOT_ENABLED, "SETPOINT while DISABLED")
    run.expect(
        "unsupported",
        wire.ask(p.Unknown(0x7E, b"")),
        p.Ack.UNSUPPORTED,
        "a frame of unknown type 0x7E",
    )
    tare = p.Tare(request)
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
    run.expect(
        "enable",
        wire.ask(p.Enable(request + 1)),
        p.Ack.OK,
        "ENABLE",
        mode=p.Mode.ENABLED,
        fault=p.Fault.NONE,
    )
    run.expect(
        "tare-enabled",
        wire.ask(p.Tare(request + 2), TARE_WAIT_S),
        p.Ack.NOT_ALLOWED,
        "TARE while ENABLED",
    )
    run.expect(
        "setpoint",
        run.setpoint(),
        p.Ack.OK,
        "SETPOINT at the reported pose while ENABLED",
        mode=p.Mode.ENABLED,
    )


def _watchdog_holds(run: _Run) -> None:
    """6a. The watchdog: fed, it holds; silent for less than 100 ms, it holds."""
    wire = run.wire
    fed_until = time.monotonic() + 0.3
    fed_ok = True
    while time.monotonic() < fed_until:
        s = wire.heartbeat()
        fed_ok = fed_ok and s is not None and s.mode == p.Mode.ENABLED
        time.sleep(0.02)
    run.add(
        "watchdog-fed",
        fed_ok,
        "HEARTBEATs every 20 ms for 300 ms: " + ("stayed ENABLED" if fed_ok else "left ENABLED"),
    )
    short: tuple[float, p.State | None] | None = None
    for _ in range(5):
        start = wire.last_sent_at
        time.sleep(SHORT_SILENCE_S)
        gap = time.monotonic() - start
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
    time.sleep(LONG_SILENCE_S)
    gap = time.monotonic() - start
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
    """7a. Out of the latched fault: DISABLE, no TARE, ENABLE clears it."""
    wire, request = run.wire, run.request
    _until_held(wire)
    run.expect(
        "disable-stopped",
        wire.ask(p.Disable(request + 3)),
        p.Ack.OK,
        "DISABLE while STOPPED",
        mode=p.Mode.STOPPED,
    )
    run.expect(
        "tare-latched",
        wire.ask(p.Tare(request + 4), TARE_WAIT_S),
        p.Ack.NOT_ALLOWED,
        "TARE with a fault latched",
    )
    run.expect(
        "enable-clears",
        wire.ask(p.Enable(request + 5)),
        p.Ack.OK,
        "ENABLE while STOPPED clears the fault",
        mode=p.Mode.ENABLED,
        fault=p.Fault.NONE,
    )


def _stop(run: _Run) -> None:
    """7b. A STOP: it holds, and ENABLE and DISABLE work after it."""
    wire, request = run.wire, run.request
    run.expect(
        "stop",
        wire.ask(p.Stop(p.StopCause.OPERATOR)),
        p.Ack.OK,
        "STOP while ENABLED",
        mode=(p.Mode.STOPPING, p.Mode.STOPPED),
        fault=p.Fault.HOST_STOP,
    )
    held = _until_held(wire)
    run.add(
        "stop-holds",
        held is not None,
        "after STOP: " + ("STOPPED, at rest" if held is not None else "not STOPPED within 5 s"),
    )
    run.expect(
        "enable-after-stop",
        wire.ask(p.Enable(request + 6)),
        p.Ack.OK,
        "ENABLE",
        mode=p.Mode.ENABLED,
    )
    run.expect(
        "disable",
        wire.ask(p.Disable(request + 7)),
        p.Ack.OK,
        "DISABLE while ENABLED",
        mode=p.Mode.DISABLED,
    )


def _new_connection(run: _Run) -> None:
    """8. A new connection has no session: a STOP is answered NO_SESSION, and carried out."""
    run.wire.close()
    run.wire = wire = _Wire(run.url)
    run.expect(
        "stop-before-hello",
        wire.ask(p.Stop(p.StopCause.OTHER)),
        p.Ack.NO_SESSION,
        "STOP before HELLO (TCP: on a new connection)",
        mode=p.Mode.STOPPED,
    )
    # Not a clause: clear the stop conformance made itself (a HOST_STOP latched on a robot
    # nobody is on), so that a session after it finds no fault latched by "an earlier lift".
    if _until_held(wire) is not None:
        seq = wire.send(p.Hello(rate_hz=round(run.rate_hz), nonce=secrets.randbits(32)))
        if isinstance(getattr(wire.answer(seq, 4 * ANSWER_WAIT_S), "message", None), p.HelloAck):
            wire.ask(p.Enable(run.request + 8))
            wire.ask(p.Disable(run.request + 9))


# The clauses in the order they run: each section leaves the robot where the next begins.
SECTIONS: tuple[Callable[[_Run], None], ...] = (
    _no_session,
    _vectors,
    _handshake,
    _one_answer_each,
    _corrupt_dropped,
    _commands,
    _watchdog_holds,
    _watchdog_stops,
    _clearing_the_fault,
    _stop,
    _new_connection,
)


class _Abort(Exception):
    """A clause failed that the rest depend on."""


def _until_held(wire: _Wire) -> p.State | None:
    deadline = time.monotonic() + STOP_BOUND_S
    while time.monotonic() < deadline:
        s = wire.heartbeat()
        if s is not None and s.mode == p.Mode.STOPPED:
            return s
        time.sleep(0.02)
    return None


def conformance_error(report: ConformanceReport) -> LinkError:
    names = ", ".join(c.name for c in report.failed())
    return LinkError(
        f"{report.port}: robot conformance failed: {len(report.failed())} of "
        f"{len(report.clauses)} clauses ({names})"
    )
