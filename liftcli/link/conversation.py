"""One host's conversation with the emulated robot, with no I/O of its own.

Bytes in, frames through the link's faults (:mod:`liftcli.link.link_faults`) to the robot's
side of the protocol (:class:`~liftcli.link.endpoint.RobotEndpoint`), answers back through the
faults again; what happened, counted in a :class:`ConnectionReport`. Its drivers give it the
wire: the TCP server and the pty (:mod:`liftcli.link.emulator_server`) on the wall clock, a
simulated link (:class:`liftcli.link.virtual.VirtualLink`) on simulated time.
"""

from __future__ import annotations

import random
from collections.abc import Callable
from dataclasses import dataclass

from liftcli.link import protocol as p
from liftcli.link.endpoint import RobotEndpoint
from liftcli.link.link_faults import ConnectionFaults

TICK_S = 0.002  # the emulator's own cadence for its watchdog and the faults' start times
HANDSHAKE_TIMEOUT_S = 2.0  # a connection without a HELLO by then is closed
IDLE_TIMEOUT_S = 2.0  # a session whose host sent no valid frame for this long is closed


@dataclass
class ConnectionReport:
    peer: str
    session: bool = False  # a HELLO was accepted on this connection
    frames_in: int = 0
    frames_out: int = 0
    dropped_in: int = 0
    dropped_out: int = 0
    corrupted_in: int = 0
    corrupted_out: int = 0
    reordered_in: int = 0
    reordered_out: int = 0
    silenced_out: int = 0
    longest_silence_s: float = 0.0  # the longest wait for a valid frame from the host
    ended: str = ""

    def line(self) -> str:
        if not self.session:
            return f"connection from {self.peer} closed ({self.ended}): {self.frames_in} frames in"
        return (
            f"session from {self.peer} ended ({self.ended}): {self.frames_in} frames in, "
            f"{self.frames_out} out; faults dropped {self.dropped_in} in / {self.dropped_out} "
            f"out, corrupted {self.corrupted_in} in / {self.corrupted_out} out, reordered "
            f"{self.reordered_in} in / {self.reordered_out} out, silenced {self.silenced_out}; "
            f"longest host silence {self.longest_silence_s * 1000:.0f} ms"
        )


def _corrupt(wire: bytes, rng: random.Random) -> bytes:
    """The same frame with one bit of its body flipped: a frame with a bad checksum."""
    body = bytearray(p.cobs_decode(wire[1:-1]))
    i = rng.randrange(len(body))
    body[i] ^= 1 << rng.randrange(8)
    return b"\x00" + p.cobs_encode(bytes(body)) + b"\x00"


class Conversation:
    """One host's conversation with the robot, with no I/O of its own: bytes in (:meth:`feed`),
    answers out through ``send`` (now) or ``later`` (a delay fault's due time), the link's
    faults between, and the connection's timeouts (:meth:`ended`). The TCP server
    (:class:`EmulatorServer`) drives it from a socket on the wall clock; a simulated link
    (:class:`liftcli.link.virtual.VirtualLink`) drives it from a modelled wire on simulated
    time. ``now`` is that driver's monotonic clock (s).

    The link's faults act frame by frame, each way, in this order: ``silence`` (robot to host
    only), ``drop``, ``corrupt``, ``reorder``, then ``delay`` (robot to host only). A reordered
    frame is held back until the next frame in its direction has passed, and follows it at
    once: the two swap places. One frame at a time is held each way (the frame that overtakes
    it is never held itself); a frame held when nothing follows it (the host or the robot falls
    silent, the connection ends) is never delivered. A byte stream never reorders its bytes:
    this stands for whatever between the two ends buffers whole frames (an adapter, a bridge, a
    gateway)."""

    def __init__(
        self,
        endpoint: RobotEndpoint,
        faults: ConnectionFaults,
        report: ConnectionReport,
        *,
        now: Callable[[], float],
        send: Callable[[bytes], None],
        later: Callable[[float, bytes], None],
        claim: Callable[[p.Frame], bool] = lambda frame: True,
        log: Callable[[str], None] = lambda line: None,
        handshake_timeout_s: float = HANDSHAKE_TIMEOUT_S,
        idle_timeout_s: float = IDLE_TIMEOUT_S,
    ) -> None:
        self.endpoint, self.faults, self.report = endpoint, faults, report
        self._now, self._send, self._later, self._claim, self._log = now, send, later, claim, log
        self.handshake_timeout_s = handshake_timeout_s
        self.idle_timeout_s = idle_timeout_s
        self.accepted_at = self.last_valid = now()  # when the host's last frame arrived
        self.decoder = p.FrameDecoder()
        self.announced: set[str] = set()  # the link faults logged as begun
        self._held_in: p.Frame | None = None  # a host frame the reorder fault holds back
        self._held_out: bytes | None = None  # an answer it holds back

    def now(self) -> float:
        """The driver's monotonic clock (s)."""
        return self._now()

    def ended(self) -> str | None:
        """Why the connection ends now, if it does: the host's silence or a disconnect."""
        return self._timed_out() or (self._fault_ends() if self.faults.faults else None)

    def _timed_out(self) -> str | None:
        """Why the connection ends for its host's silence: no HELLO, or no frame for long."""
        now = self._now()
        if not self.report.session and now - self.accepted_at > self.handshake_timeout_s:
            return f"no HELLO within {self.handshake_timeout_s:g} s"
        if self.report.session and now - self.last_valid > self.idle_timeout_s:
            return (
                f"no valid frame from the host for {self.idle_timeout_s:g} s: closed as half-open"
            )
        return None

    def _fault_ends(self) -> str | None:
        """The link's faults that begin now are logged; a disconnect ends the connection."""
        t_s = self.endpoint.session_time_s()
        for kind in ("disconnect", "silence"):
            if self.faults.on(kind, t_s) and kind not in self.announced:
                self.announced.add(kind)
                self._log(f"fault {kind} at t = {t_s:.3f} s")
        return "disconnect fault" if self.faults.on("disconnect", t_s) else None

    def feed(self, data: bytes) -> bool:
        """What the host sent, frame by frame; False when the connection is over."""
        corrupt_before = self.decoder.corrupt
        frames = self.decoder.feed(data)
        self.endpoint.rx_corrupt += self.decoder.corrupt - corrupt_before
        return all(self._on_host_frame(frame) for frame in frames)

    def _on_host_frame(self, frame: p.Frame) -> bool:
        """One frame from the host, through the link's faults, to the robot and its answer
        back; False when the connection is over (BUSY: another session runs)."""
        report, endpoint, faults = self.report, self.endpoint, self.faults
        report.frames_in += 1
        # The host is alive: its frame arrived (a simulated loss is still an arrival: the
        # link's faults must not end the session).
        arrived = self._now()
        if report.session:
            report.longest_silence_s = max(report.longest_silence_s, arrived - self.last_valid)
        self.last_valid = arrived
        t_s = endpoint.session_time_s()
        if faults.happens("drop", t_s):
            report.dropped_in += 1
            return True
        if faults.happens("corrupt", t_s):
            report.corrupted_in += 1
            endpoint.rx_corrupt += 1
            return True
        if self._held_in is None and faults.happens("reorder", t_s):
            report.reordered_in += 1
            self._held_in = frame  # it reaches the robot right after the next frame
            return True
        held, self._held_in = self._held_in, None
        return self._to_robot(frame) and (held is None or self._to_robot(held))

    def _to_robot(self, frame: p.Frame) -> bool:
        """One host frame, past the link's faults, to the robot, and its answer back."""
        report, endpoint, faults = self.report, self.endpoint, self.faults
        t_s = endpoint.session_time_s()
        msg = frame.message
        endpoint.tare_delay_s = faults.delay_s(t_s, "slow-tare")
        if isinstance(msg, p.Hello) and msg.major == p.PROTOCOL_MAJOR and not report.session:
            if not self._claim(frame):
                report.ended = "answered BUSY: another session is running"
                return False
            report.session = True
        answer = endpoint.on_frame(frame)
        note = getattr(endpoint, "note", None)  # why it refused (a test's stand-in has none)
        if note is not None:
            self._log(note)
            endpoint.note = None
        if answer is not None:
            self._send_answer(endpoint.encode(*answer))
        return True

    def _send_answer(self, wire: bytes) -> None:
        """The robot's answer through the link's faults: silenced, dropped, corrupted or
        delayed (``later``)."""
        report, faults = self.report, self.faults
        t_s = self.endpoint.session_time_s()
        if faults.on("silence", t_s):
            report.silenced_out += 1
            return
        if faults.happens("drop", t_s):
            report.dropped_out += 1
            return
        if faults.happens("corrupt", t_s):
            report.corrupted_out += 1
            wire = _corrupt(wire, faults.rng)
        if self._held_out is None and faults.happens("reorder", t_s):
            report.reordered_out += 1
            self._held_out = wire  # it goes out right after the next answer
            return
        held, self._held_out = self._held_out, None
        delay = faults.delay_s(t_s)
        for out in (wire,) if held is None else (wire, held):
            if delay > 0:
                self._later(self._now() + delay, out)
            else:
                self._send(out)
                report.frames_out += 1
