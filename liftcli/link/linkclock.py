"""The link's two clocks (``docs/hardware-link.md`` §3, protocol 2.0): the link clock, every
frame's ``t_us`` (microseconds since the port opened, monotonic for the connection), and the
session clock the runner gives (and re-bases at the lift's start), which travels in HEARTBEAT
and SETPOINT (``session_t_us``). A STATE's sample time is put back on the session clock through
the stamps of the host frame it answers.

Both come from outside: ``monotonic`` is the wall clock's, or a simulated line's
(:mod:`liftcli.link.virtual`), so that the link runs in simulated time at ``--speed max``.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from collections.abc import Callable

from liftcli.errors import RobotStateError
from liftcli.link import protocol as p

STAMPS_KEPT = 1024  # host frames whose answers are lost for good: the oldest are forgotten


def session_t_us(t_s: float) -> int:
    """A session time for ``session_t_us`` (i32, clamped)."""
    if not math.isfinite(t_s):
        raise RobotStateError(f"session time {t_s} is not finite")
    return max(p.T_US_MIN, min(p.T_US_MAX, round(t_s * 1e6)))


class LinkClock:
    """The link clock, the session clock, and each host frame's stamps on both."""

    def __init__(self, monotonic: Callable[[], float], clock_s: Callable[[], float]) -> None:
        self._mono = monotonic
        self.clock_s = clock_s
        self._origin = monotonic()  # the link clock's zero: reset when the port opens
        # host seq -> (link clock us, session clock s) when it was sent
        self._stamps: OrderedDict[int, tuple[int, float]] = OrderedDict()

    def restart(self) -> None:
        """The port has just opened: the link clock starts from zero."""
        self._origin = self._mono()

    def link_us(self) -> int:
        """The link clock (every frame's ``t_us``): microseconds since the port was opened,
        mod 2^32; it never restarts while the connection lasts."""
        return round((self._mono() - self._origin) * 1e6) % p.T_US_MODULO

    def session_us(self) -> int:
        """The session clock now, as ``session_t_us``."""
        return session_t_us(self.clock_s())

    def stamp(self, seq: int) -> int:
        """Host frame ``seq`` is being sent: its link-clock stamp (its ``t_us``), kept with the
        session time, for the sample time of the STATE that answers it."""
        t_us = self.link_us()
        self._stamps[seq] = (t_us, self.clock_s())
        while len(self._stamps) > STAMPS_KEPT:
            del self._stamps[next(iter(self._stamps))]
        return t_us

    def session_s(self, t_us: int) -> float:
        """A robot's link-clock stamp on the session clock (which may be re-based)."""
        age_s = p.t_us_elapsed(t_us, self.link_us()) * 1e-6
        if age_s > p.T_US_MODULO * 0.5e-6:  # a stamp from the future: the robot's clock ran on
            age_s = 0.0
        return self.clock_s() - age_s

    def sample_time_s(self, answered: int, t_us: int) -> float:
        """A STATE's sample time on the session clock: the answered frame's session time plus
        what the robot's stamp adds to that frame's link-clock stamp."""
        stamp = self._stamps.get(answered)
        for s in [s for s in self._stamps if s <= answered]:
            del self._stamps[s]
        if stamp is None:
            return self.session_s(t_us)
        elapsed_us = p.t_us_elapsed(stamp[0], t_us)
        if elapsed_us >= p.T_US_MODULO // 2:  # a stamp before the frame's: the robot's error
            elapsed_us = 0
        return stamp[1] + elapsed_us * 1e-6
