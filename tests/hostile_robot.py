"""A hostile robot for tests: ``docs/hardware-link.md`` over TCP, programmable to misbehave.

Behind the misbehaviour is an honest robot, the emulator's :class:`RobotEndpoint` on the mock's
physics, so that a session gets as far as the misbehaviour lets it (the holder starts at the
lift's start pose and follows the setpoints). Every answer the honest robot would give passes
through ``rewrite(request, answer)``, which returns what to send instead:

* a message (the answer itself, or a doctored copy: ``dataclasses.replace`` it);
* ``bytes``: sent as they are (garbage, or a frame encoded by hand);
* ``None``: nothing (the robot stops answering, the connection stays open).

``accept_only`` makes a robot that accepts the connection and then never reads or writes
(a half-open robot); ``close_after_answers`` closes the connection after so many answers.

The robot serves connections one after the other on a daemon thread and records the types of
the host frames it received (``received``), so that a test can tell that nothing moved: no
ENABLE and no SETPOINT ever reached it.
"""

from __future__ import annotations

import dataclasses
import select
import socket
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

from liftcli.link import protocol as p
from liftcli.link.emulator import RobotEndpoint, mock_endpoint_factory

Rewrite = Callable[[p.Frame, p.Message], p.Message | bytes | None]


def honest(request: p.Frame, answer: p.Message) -> p.Message | bytes | None:
    return answer


def type_of(msg: p.Message) -> int:
    return msg.type_code if isinstance(msg, p.Unknown) else int(msg.TYPE)


class HostileRobot:
    def __init__(
        self,
        plan: Any,
        rewrite: Rewrite = honest,
        *,
        accept_only: bool = False,
        close_after_answers: int | None = None,
    ) -> None:
        self._make_endpoint: Callable[[], RobotEndpoint] = mock_endpoint_factory(plan)
        self.rewrite = rewrite
        self.accept_only = accept_only
        self.close_after_answers = close_after_answers
        self.received: list[int] = []  # type codes of the host frames, in order
        self.errors: list[BaseException] = []  # raised by a rewrite: a bug in the test
        self._sock = socket.create_server(("127.0.0.1", 0))
        self.port = self._sock.getsockname()[1]
        self._stop = threading.Event()
        self._held: list[socket.socket] = []
        self._thread = threading.Thread(target=self._serve, name="hostile-robot", daemon=True)
        self._thread.start()

    @property
    def url(self) -> str:
        return f"socket://127.0.0.1:{self.port}"

    def got(self, kind: p.MsgType) -> bool:
        return int(kind) in self.received

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)
        for conn in self._held:
            conn.close()
        self._sock.close()

    def _serve(self) -> None:
        while not self._stop.is_set():
            ready, _, _ = select.select([self._sock], [], [], 0.02)
            if not ready:
                continue
            conn, _ = self._sock.accept()
            if self.accept_only:
                self._held.append(conn)  # never read, never written, never closed
                continue
            try:
                self._session(conn)
            except OSError:
                pass  # the host went away
            except BaseException as exc:  # pragma: no cover - a broken rewrite
                self.errors.append(exc)
            finally:
                conn.close()

    def _session(self, conn: socket.socket) -> None:
        endpoint = self._make_endpoint()
        decoder = p.FrameDecoder()
        answers = 0
        try:
            while not self._stop.is_set():
                looked_s = time.monotonic()  # the host's silence is known up to here
                ready, _, _ = select.select([conn], [], [], 0.002)
                endpoint.tick(looked_s)
                if not ready:
                    continue
                data = conn.recv(65536)
                if not data:
                    return
                for frame in decoder.feed(data):
                    msg = frame.message
                    self.received.append(type_of(msg))
                    answer = endpoint.on_frame(frame)
                    if answer is None:
                        continue
                    message, t_us = answer
                    out = self.rewrite(frame, message)
                    if out is None:
                        continue
                    conn.sendall(out if isinstance(out, bytes) else endpoint.encode(out, t_us))
                    answers += 1
                    if self.close_after_answers is not None and answers >= self.close_after_answers:
                        return
        finally:
            endpoint.close()


@contextmanager
def hostile_robot(plan: Any, rewrite: Rewrite = honest, **kwargs: Any) -> Iterator[HostileRobot]:
    robot = HostileRobot(plan, rewrite, **kwargs)
    try:
        yield robot
    finally:
        robot.close()
    assert not robot.errors, robot.errors


# --- misbehaviours: rewrites for the common cases ---------------------------------------------


def on_hello_ack(**changes: Any) -> Rewrite:
    """HELLO_ACK with these fields changed (``sensors=p.Sensor(0)``, ``watchdog_ms=0``...)."""

    def rewrite(request: p.Frame, answer: p.Message) -> p.Message | bytes | None:
        if isinstance(answer, p.HelloAck):
            return dataclasses.replace(answer, **changes)
        return answer

    return rewrite


def on_answer_to(kind: p.MsgType, after_s: float = -1e9, **changes: Any) -> Rewrite:
    """The STATE answering ``kind`` frames (from session time ``after_s`` on) with these
    fields changed (``ack_result=77``, ``chest_n=-500.0``...)."""

    def rewrite(request: p.Frame, answer: p.Message) -> p.Message | bytes | None:
        if (
            isinstance(answer, p.State)
            and type_of(request.message) == kind
            and _session_s(request) >= after_s
        ):
            return dataclasses.replace(answer, **changes)
        return answer

    return rewrite


def _session_s(request: p.Frame) -> float:
    """A host frame's session time: HEARTBEAT and SETPOINT carry it (t_us is the link clock)."""
    msg = request.message
    if isinstance(msg, p.Heartbeat | p.Setpoint):
        return msg.session_t_us * 1e-6
    return -1e9


def on_every_state(after_s: float = -1e9, **changes: Any) -> Rewrite:
    """Every STATE (answering a frame from session time ``after_s`` on: ``after_s=0.5`` is
    during the lift, after the approach) with these fields changed (``chest_n=0.0``)."""

    def rewrite(request: p.Frame, answer: p.Message) -> p.Message | bytes | None:
        if isinstance(answer, p.State) and _session_s(request) >= after_s:
            return dataclasses.replace(answer, **changes)
        return answer

    return rewrite


def garbage(request: p.Frame, answer: p.Message) -> p.Message | bytes | None:
    """Line noise instead of every answer: random-looking bytes between delimiters."""
    return b"\x00" + bytes((request.seq * 37 + i * 11) % 255 + 1 for i in range(40)) + b"\x00"


def raw_hello_ack_with(field: str, value: float) -> Rewrite:
    """A HELLO_ACK whose float ``field`` (HelloAck.FLOAT_FIELDS) is ``value`` (NaN, inf), with a
    valid checksum: a frame only its content makes malformed."""
    import struct

    index = p.HelloAck.FLOAT_FIELDS.index(field)
    offset = 52 + 4 * index  # the floats start at offset 52 of the payload

    def rewrite(request: p.Frame, answer: p.Message) -> p.Message | bytes | None:
        if not isinstance(answer, p.HelloAck):
            return answer
        payload = bytearray(answer.pack())
        payload[offset : offset + 4] = struct.pack("<f", value)
        body = p.HEADER.pack(int(p.MsgType.HELLO_ACK), 1, request.t_us) + bytes(payload)
        body += p.CRC.pack(p.crc32(body))
        return b"\x00" + p.cobs_encode(body) + b"\x00"

    return rewrite


def stop_answering_after(kind: p.MsgType) -> Rewrite:
    """Honest until the first ``kind`` frame; silent from then on (the connection stays)."""
    silent = threading.Event()

    def rewrite(request: p.Frame, answer: p.Message) -> p.Message | bytes | None:
        if type_of(request.message) == kind:
            silent.set()
        return None if silent.is_set() else answer

    return rewrite


def wait_until(predicate: Callable[[], bool], timeout_s: float = 5.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.005)
    return True


def kill_a_lift(url: str, make: Any) -> None:
    """A host that enabled the robot and vanished: the robot stops itself, WATCHDOG latched
    (as after a `session run` killed mid-lift). ``make``: the emulator's endpoint factory."""
    from liftcli.link.client import LinkRobot

    robot = LinkRobot(url)
    robot.connect()
    robot.enable()
    robot.close()  # no STOP, no DISABLE
    deadline = time.monotonic() + 2.0
    while make.machine.fault != p.Fault.WATCHDOG and time.monotonic() < deadline:
        time.sleep(0.01)  # the emulator ends the session on its own thread
    assert make.machine.fault == p.Fault.WATCHDOG
