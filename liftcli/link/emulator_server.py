"""Serving the emulator: over TCP (:class:`EmulatorServer`, and :class:`BackgroundEmulator`
from a daemon thread), or on a pseudo-terminal pair (:class:`PtyEmulator`).

Each drives one :class:`~liftcli.link.conversation.Conversation` a connection on the wall
clock: it waits for the host's bytes (at most :data:`~liftcli.link.conversation.TICK_S`, the
robot's watchdog and a delay fault's answers fall due meanwhile), feeds them in, and sends
what falls due.
"""

from __future__ import annotations

import contextlib
import functools
import math
import os
import random
import select
import socket
import threading
import time
from collections.abc import Callable
from typing import Self

from liftcli.errors import LinkError
from liftcli.link import protocol as p
from liftcli.link.conversation import (
    HANDSHAKE_TIMEOUT_S,
    IDLE_TIMEOUT_S,
    TICK_S,
    ConnectionReport,
    Conversation,
)
from liftcli.link.endpoint import RobotEndpoint
from liftcli.link.link_faults import ConnectionFaults, LinkFault

BUSY_GRACE_S = 0.1  # how long a HELLO waits for the last session to end before BUSY
BUSY_LINGER_S = 0.5  # after BUSY: how long to drain the refused host's frames before closing
MAX_CONNECTIONS = 16  # open at once; one more closes the oldest that has no session


def _ended(conn: socket.socket) -> bool:
    """Has the peer closed this connection (end of stream waiting to be read)? Never blocks."""
    try:
        readable, _, _ = select.select([conn], [], [], 0)
        if not readable:
            return False  # nothing to read: open and quiet
        # Readable, so this returns at once (a socket with a timeout polls before it reads).
        return conn.recv(1, socket.MSG_PEEK) == b""
    except TimeoutError:  # its own thread read the bytes in between
        return False
    except (OSError, ValueError):
        return True  # reset, or closed already


def _faults(faults: tuple[LinkFault, ...], seed: int, number: int) -> ConnectionFaults:
    """The link faults of connection ``number``, on a random stream of its own."""
    return ConnectionFaults(faults, random.Random(seed * 1_000_003 + number))


class _Delayed:
    """The answers a delay fault holds back, with when each falls due (monotonic s)."""

    def __init__(self) -> None:
        self.due: list[tuple[float, bytes]] = []

    def later(self, due: float, wire: bytes) -> None:
        self.due.append((due, wire))

    def wait_s(self) -> float:
        """How long to wait for the host: a tick, or less when an answer falls due sooner."""
        if not self.due:
            return TICK_S
        return max(0.0, min(TICK_S, self.due[0][0] - time.monotonic()))

    def flush(self, send: Callable[[bytes], None], report: ConnectionReport) -> None:
        """Send the answers that have fallen due."""
        now = time.monotonic()
        while self.due and self.due[0][0] <= now:
            send(self.due.pop(0)[1])
            report.frames_out += 1


def _converse(
    c: Conversation,
    delayed: _Delayed,
    stopping: threading.Event,
    receive: Callable[[float], bool],
    send: Callable[[bytes], None],
) -> None:
    """Drive ``c`` on the wall clock until its connection ends or ``stopping`` is set.
    ``receive(wait_s)`` waits up to that long for the host's bytes and feeds them to ``c``;
    False when the connection is over."""
    while not stopping.is_set():
        ended = c.ended()
        if ended:
            c.report.ended = ended
            return
        # The host's silence is known only up to when the wire was last looked at: a thread
        # the machine held up between an empty look and the watchdog's judgement would find
        # the host silent while its frames wait unread (a pty transfer stopped so, beside
        # CPU-bound processes, with no real-time priority to be had).
        looked_s = c.now()
        if not receive(delayed.wait_s()):
            return
        c.endpoint.tick(looked_s)
        delayed.flush(send, c.report)
    c.report.ended = "the emulator is stopping"


class EmulatorServer:
    """Listens on TCP; serves one session at a time, and cannot be held by an idle peer.

    Every connection gets its own thread, so a connection that says nothing holds nobody up.
    The first connection whose HELLO is accepted owns the session (the simulated robot) until
    it closes; a HELLO on another connection meanwhile is answered BUSY and that connection
    closed. A connection without a HELLO after :data:`HANDSHAKE_TIMEOUT_S`, or a session whose
    host sent no valid frame for :data:`IDLE_TIMEOUT_S` (a host gone without closing: a
    half-open connection), is closed. At most :data:`MAX_CONNECTIONS` are open at once: a new
    one beyond that closes the oldest that has no session yet, so that a flood of idle
    connections cannot lock a host out either.
    """

    def __init__(
        self,
        make_endpoint: Callable[[], RobotEndpoint],
        host: str = "127.0.0.1",
        port: int = 0,
        *,
        faults: tuple[LinkFault, ...] = (),
        seed: int = 0,
        log: Callable[[str], None] | None = None,
        handshake_timeout_s: float = HANDSHAKE_TIMEOUT_S,
        idle_timeout_s: float = IDLE_TIMEOUT_S,
    ) -> None:
        self._make_endpoint = make_endpoint
        self.faults = faults
        self.seed = seed
        self.handshake_timeout_s = handshake_timeout_s
        self.idle_timeout_s = idle_timeout_s
        self._log = log or (lambda line: None)
        try:
            self._sock = socket.create_server((host, port), backlog=MAX_CONNECTIONS)
        except OSError as exc:
            raise LinkError(f"cannot listen on {host}:{port}: {exc.strerror or exc}") from None
        self.host, self.port = self._sock.getsockname()[:2]
        self.connections = 0  # accepted so far
        self.sessions = 0  # of which had a HELLO accepted
        self.reports: list[ConnectionReport] = []
        self._owner: int | None = None  # the connection whose session runs
        self._cond = threading.Condition()
        self._threads: list[threading.Thread] = []
        self._open: dict[int, tuple[socket.socket, ConnectionReport]] = {}  # by number

    @property
    def url(self) -> str:
        return f"tcp://{self.host}:{self.port}"

    def serve_forever(self, stop: threading.Event | None = None) -> None:
        stop = stop or threading.Event()
        halt = threading.Event()  # tells the connections' threads to finish
        try:
            while not stop.is_set():
                ready, _, _ = select.select([self._sock], [], [], 0.05)
                self._threads = [t for t in self._threads if t.is_alive()]
                if not ready:
                    continue
                try:
                    conn, peer = self._sock.accept()
                except OSError:  # the peer gave up between select and accept
                    continue
                self.connections += 1
                number = self.connections
                report = ConnectionReport(f"{peer[0]}:{peer[1]}")
                with self._cond:
                    if len(self._open) >= MAX_CONNECTIONS:
                        self._evict_oldest_idle()
                    self._open[number] = (conn, report)
                thread = threading.Thread(
                    target=self._connection,
                    args=(conn, report, number, halt),
                    name=f"liftcli-emulator-{number}",
                    daemon=True,
                )
                self._threads.append(thread)
                thread.start()
        finally:
            halt.set()
            for thread in self._threads:
                thread.join(timeout=5.0)
            self._sock.close()

    def close(self) -> None:
        self._sock.close()

    # -- one connection -----------------------------------------------------------------

    def _connection(
        self, conn: socket.socket, report: ConnectionReport, number: int, halt: threading.Event
    ) -> None:
        try:
            self._serve(conn, report, number, halt)
        finally:
            self._release(number)
            conn.close()
        with self._cond:
            self._open.pop(number, None)
            self.reports.append(report)
        self._log(report.line())

    def _evict_oldest_idle(self) -> None:
        """Make room (the caller holds the lock): shut the oldest connection without a session
        down; its thread sees the end of the stream at once and closes it."""
        for number, (conn, report) in sorted(self._open.items()):
            if not report.session and not report.ended:
                report.ended = f"closed to make room: {MAX_CONNECTIONS} connections were open"
                with contextlib.suppress(OSError):
                    conn.shutdown(socket.SHUT_RDWR)
                del self._open[number]
                return

    def _claim(self, number: int) -> bool:
        """Take the session for this connection; False while another one holds it.

        A host that closed its connection and at once opens the next (a check, then a session)
        must not be told BUSY by its own last session: when the owner's connection has ended
        (or its thread is finishing), wait up to BUSY_GRACE_S for the owner's thread to let
        go (it polls every TICK_S). An owner whose connection is open gets no such wait: BUSY
        goes out at once."""
        deadline = time.monotonic() + BUSY_GRACE_S
        with self._cond:
            while self._owner not in (None, number):
                owner = self._open.get(self._owner)
                left = deadline - time.monotonic()
                if left <= 0 or (owner is not None and not _ended(owner[0])):
                    return False
                self._cond.wait(left)
            self._owner = number
            return True

    def _release(self, number: int) -> None:
        with self._cond:
            if self._owner == number:
                self._owner = None
                self._cond.notify_all()

    def _refuse_busy(self, conn: socket.socket, endpoint: RobotEndpoint, frame: p.Frame) -> None:
        """Answer BUSY, then close gracefully: send FIN and read what the host still sends, so
        that closing does not reset the connection (a reset can discard the answer)."""
        assert isinstance(frame.message, p.Hello)
        conn.sendall(endpoint.encode(p.Busy(frame.message.nonce), frame.t_us))
        conn.shutdown(socket.SHUT_WR)
        deadline = time.monotonic() + BUSY_LINGER_S
        while (left := deadline - time.monotonic()) > 0:
            ready, _, _ = select.select([conn], [], [], left)
            if ready and not conn.recv(65536):
                return

    def _serve(
        self, conn: socket.socket, report: ConnectionReport, number: int, halt: threading.Event
    ) -> None:
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        conn.settimeout(1.0)  # a host that stops reading must not hang the emulator in a send
        delayed = _Delayed()
        c = self._conversation(conn, report, number, delayed)

        def receive(wait_s: float) -> bool:
            ready, _, _ = select.select([conn], [], [], wait_s)
            return not ready or self._receive(conn, c)

        try:
            _converse(c, delayed, halt, receive, conn.sendall)
        except OSError as exc:
            report.ended = f"connection error: {exc.strerror or exc}"
        finally:
            c.endpoint.close()

    def _conversation(
        self, conn: socket.socket, report: ConnectionReport, number: int, delayed: _Delayed
    ) -> Conversation:
        """Connection ``number``'s conversation: its session claimed at its HELLO (BUSY while
        another runs), its delayed answers held in ``delayed``."""
        endpoint = self._make_endpoint()

        def claim(frame: p.Frame) -> bool:
            if not self._claim(number):
                self._refuse_busy(conn, endpoint, frame)
                return False
            with self._cond:
                self.sessions += 1
                count = self.sessions
            self._log(f"session {count} from {report.peer}")
            return True

        return Conversation(
            endpoint,
            _faults(self.faults, self.seed, number),
            report,
            now=time.monotonic,
            send=conn.sendall,
            later=delayed.later,
            claim=claim,
            log=self._log,
            handshake_timeout_s=self.handshake_timeout_s,
            idle_timeout_s=self.idle_timeout_s,
        )

    @staticmethod
    def _receive(conn: socket.socket, c: Conversation) -> bool:
        """What the host sent; False when the connection is over."""
        data = conn.recv(65536)
        if not data:
            c.report.ended = c.report.ended or "the host closed the connection"
            return False
        return c.feed(data)


class _DaemonEmulator:
    """An emulator run from a daemon thread until :meth:`close` (a context manager).

    The thread runs under SCHED_FIFO where the OS allows it, as ``robot emulate`` does
    (:func:`liftcli.session.clock.realtime_priority`, at the host loop's priority; its
    connections' threads inherit the policy): a robot's firmware has a processor of its own.
    Here the emulator also shares the interpreter's lock with a host loop under SCHED_FIFO in
    the same process, and an ordinary thread holding the lock is preempted by the machine's
    other processes while the loop waits. Beside four CPU-bound processes that held the loop
    past the robot's 100 ms watchdog (1 pty transfer in 7 stopped)."""

    def _start(self, target: Callable[[threading.Event], None], name: str) -> None:
        from liftcli.session.clock import realtime_priority

        self._stop = threading.Event()

        def run(stop: threading.Event) -> None:
            with realtime_priority() as policy:
                self.policy = policy
                target(stop)

        self.policy = ""
        self._thread = threading.Thread(target=run, args=(self._stop,), name=name, daemon=True)
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        if self._thread is not threading.current_thread():
            self._thread.join(timeout=5.0)
        self._released()

    def _released(self) -> None:
        """What the emulator holds beyond its thread, let go after the thread ends."""

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class BackgroundEmulator(_DaemonEmulator):
    """An emulator serving on loopback from a daemon thread: for tests, benchmarks and demos.

    ``with BackgroundEmulator(factory) as emu: LinkRobot(emu.socket_url)``.
    """

    def __init__(
        self,
        make_endpoint: Callable[[], RobotEndpoint],
        *,
        faults: tuple[LinkFault, ...] = (),
        seed: int = 0,
        log: Callable[[str], None] | None = None,
        handshake_timeout_s: float = HANDSHAKE_TIMEOUT_S,
        idle_timeout_s: float = IDLE_TIMEOUT_S,
    ) -> None:
        self.server = EmulatorServer(
            make_endpoint,
            "127.0.0.1",
            0,
            faults=faults,
            seed=seed,
            log=log,
            handshake_timeout_s=handshake_timeout_s,
            idle_timeout_s=idle_timeout_s,
        )
        self._start(self.server.serve_forever, "liftcli-emulator")

    @property
    def socket_url(self) -> str:
        return f"socket://127.0.0.1:{self.server.port}"


class PtyEmulator(_DaemonEmulator):
    """The emulator on a pseudo-terminal pair: the host opens :attr:`device` as a serial port
    (pyserial, any baud: a pty carries bytes as fast as they are written), the robot's side
    reads and writes the pair's other end. One host at a time, as on a serial line; the same
    :class:`Conversation` as over TCP, on the wall clock, from a daemon thread. A host that
    closes the device and opens it again starts a new conversation with the same robot.

    ``with PtyEmulator(factory) as emu: LinkRobot(emu.device)``."""

    def __init__(
        self,
        make_endpoint: Callable[[], RobotEndpoint],
        *,
        faults: tuple[LinkFault, ...] = (),
        seed: int = 0,
        log: Callable[[str], None] | None = None,
    ) -> None:
        import termios
        import tty

        self._make_endpoint = make_endpoint
        self._faults = faults
        self._seed = seed
        self._log = log or (lambda line: None)
        self._primary, secondary = os.openpty()
        tty.setraw(secondary)  # bytes as they are: no echo, no line discipline
        attrs = termios.tcgetattr(secondary)
        attrs[3] &= ~termios.ECHO
        termios.tcsetattr(secondary, termios.TCSANOW, attrs)
        self.device = os.ttyname(secondary)
        self._secondary = secondary  # kept open: the pair lives while the emulator does
        self.reports: list[ConnectionReport] = []
        self._start(self._run, "liftcli-emulator-pty")

    def _run(self, stop: threading.Event) -> None:
        number = 0
        while not stop.is_set():
            number += 1
            report = ConnectionReport(self.device)
            delayed = _Delayed()
            c = Conversation(
                self._make_endpoint(),
                _faults(self._faults, self._seed, number),
                report,
                now=time.monotonic,
                send=self._write,
                later=delayed.later,
                log=self._log,
                handshake_timeout_s=math.inf,  # a serial line waits for its host
            )
            try:
                _converse(c, delayed, self._stop, functools.partial(self._receive, c), self._write)
            finally:
                c.endpoint.close()
                self.reports.append(report)
                self._log(report.line())

    def _write(self, wire: bytes) -> None:
        os.write(self._primary, wire)

    def _receive(self, c: Conversation, wait_s: float) -> bool:
        """What the host wrote to the device within ``wait_s``; False when the connection is
        over (the host closed the device in a session, or a BUSY)."""
        ready, _, _ = select.select([self._primary], [], [], wait_s)
        if not ready:
            return True
        try:
            data = os.read(self._primary, 65536)
        except OSError:  # the host closed the device (EIO until it opens it again)
            data = b""
        if not data:
            if c.report.session:
                c.report.ended = "the host closed the device"
                return False
            time.sleep(TICK_S)
            return True
        return c.feed(data)

    def _released(self) -> None:
        for fd in (self._primary, self._secondary):
            with contextlib.suppress(OSError):
                os.close(fd)
