"""The host's frames as the robot tracks them: their numbers and the host's session clock.

Each frame's seq tells a late frame (reordered on its way: older than the newest received) and
the frames lost before it (docs/hardware-link.md §3). HEARTBEAT and SETPOINT carry the session
time (``session_t_us``); other frames are placed on it by their link-clock stamp, counted from
the last frame that was placed. While the robot answers a frame it lives at that frame's time
exactly, so the simulated robot's samples sit on the host's time grid; between frames the
clock runs on from the last one.
"""

from __future__ import annotations

from collections.abc import Callable

from liftcli.link import protocol as p


class HostFrames:
    """One connection's host frames: seq, session time and link-clock stamps, on
    ``monotonic`` (s)."""

    def __init__(self, monotonic: Callable[[], float]) -> None:
        self._mono = monotonic
        self._last_seq: int | None = None  # the newest host frame received (its seq)
        self._ref: tuple[float, int, float] | None = None  # (session s, t_us, mono s)
        self._frame_t_s: float | None = None  # the session time of the frame being answered
        self._frame_link_us = 0  # the link-clock stamp of the frame being answered

    def late(self, frame: p.Frame) -> bool:
        """A frame older than the newest host frame received (reordered on its way): it moves
        nothing back (docs/hardware-link.md §3). A HELLO is never late: a host that opened the
        port again numbers its frames from 1 again, beginning with a HELLO."""
        if self._last_seq is None or isinstance(frame.message, p.Hello):
            return False
        return p.seq_gap(self._last_seq, frame.seq) >= p.SEQ_MODULO // 2

    def lost_before(self, frame: p.Frame) -> int:
        """How many frames were lost before ``frame``, which is not late and is now the newest
        (none after a restarted host's frame 1). A late frame was counted missing when the
        frame after it came; it stays counted."""
        last, self._last_seq = self._last_seq, frame.seq
        if last is None:
            return 0
        gap = p.seq_gap(last, frame.seq)
        return gap if gap < p.SEQ_MODULO // 2 else 0

    def session_time_s(self) -> float | None:
        """The session time now: the answered frame's while it is answered, else the last
        frame's run on; None before the first frame."""
        if self._frame_t_s is not None:
            return self._frame_t_s
        if self._ref is None:
            return None
        session_s, _, at = self._ref
        return session_s + (self._mono() - at)

    def clock_s(self) -> float:
        """:meth:`session_time_s` for the robot's clock: the earliest a host can send before
        the first frame."""
        t = self.session_time_s()
        return p.T_US_MIN * 1e-6 if t is None else t

    def answering(self, frame: p.Frame, now: float, late: bool) -> None:
        """``frame`` arrived at ``now`` and is answered: the robot lives at its time until
        :meth:`answered`. A ``late`` frame (older than one already received) moves nothing
        back: the robot stays at the newest frame's time, run on to now."""
        if late and self._ref is not None:
            session_s, t_us, at = self._ref
            self._frame_t_s = session_s + (now - at)
            self._frame_link_us = (t_us + round((now - at) * 1e6)) % p.T_US_MODULO
        else:
            self._frame_t_s = self._place(frame, now)
            self._frame_link_us = frame.t_us

    def answered(self) -> None:
        """The frame is answered: the clock runs on from it."""
        self._frame_t_s = None

    def t_us(self) -> int:
        """This answer's link-clock stamp: when its sample was taken, the host frame's stamp
        plus the time since the frame arrived; the emulated robot samples at the frame's
        arrival (it answers in no simulated time), so that is the frame's stamp exactly."""
        return self._frame_link_us % p.T_US_MODULO

    def _place(self, frame: p.Frame, now: float) -> float:
        msg = frame.message
        if isinstance(msg, p.Heartbeat | p.Setpoint):
            t_s = msg.session_t_us * 1e-6
        elif self._ref is not None:
            session_s, t_us, _ = self._ref
            elapsed_us = p.t_us_elapsed(t_us, frame.t_us)
            if elapsed_us >= p.T_US_MODULO // 2:  # the link clock went back: a restarted host
                elapsed_us = 0
            t_s = session_s + elapsed_us * 1e-6
        else:
            # Before the host's session clock is known (HELLO): the earliest session time a
            # host can send, long before any lift's time zero. (At 0 the simulated person
            # would lean onto the holder as at a lift's start, and a TARE find it loaded.)
            t_s = p.T_US_MIN * 1e-6
        self._ref = (t_s, frame.t_us, now)
        return t_s
