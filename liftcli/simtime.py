"""Simulated time: one monotonic clock that moves only when someone waits, and the events due
on it (issue 20, "one clock").

A session at ``--speed max`` runs on a :class:`liftcli.session.clock.SimulatedClock`, which
keeps its time here. A simulated link (:mod:`liftcli.link.virtual`) puts its bytes on the same
clock: a frame written now arrives when the wire has carried it, as an event, and whoever waits
for it (the link client reading its port, the session loop waiting for its next cycle) runs
the events due until then. One thread, no wall clock, the same order every run: a seeded
session is repeatable to the byte. The shape is TigerBeetle's VOPR and FoundationDB's
simulation: a deterministic scheduler ticking a simulated clock.

Time is kept in integer nanoseconds, so that no float rounding makes two runs differ.
"""

from __future__ import annotations

import heapq
from collections.abc import Callable


class SimTime:
    """Monotonic simulated time (ns from 0) with events scheduled on it."""

    def __init__(self) -> None:
        self._now_ns = 0
        self._events: list[tuple[int, int, Callable[[], None]]] = []
        self._count = 0  # ties keep their scheduling order
        self._running = False

    def now_ns(self) -> int:
        return self._now_ns

    def now_s(self) -> float:
        return self._now_ns * 1e-9

    def at_ns(self, when_ns: int, action: Callable[[], None]) -> None:
        """Run ``action`` when time reaches ``when_ns`` (at once, at the next wait, if past)."""
        self._count += 1
        heapq.heappush(self._events, (max(when_ns, self._now_ns), self._count, action))

    def after_s(self, seconds: float, action: Callable[[], None]) -> None:
        self.at_ns(self._now_ns + round(seconds * 1e9), action)

    def next_ns(self) -> int | None:
        return self._events[0][0] if self._events else None

    def run_until_ns(self, until_ns: int, done: Callable[[], bool] | None = None) -> bool:
        """Run the events due up to ``until_ns`` in time order, then stand at ``until_ns``;
        with ``done``, stop at the first event after which it holds (time stands there).
        Returns whether ``done`` held (False without one). Events scheduled while running
        run too, when due. An event that waits itself (re-entry) is refused: an event is
        an instant."""
        if self._running:
            raise RuntimeError("a simulated-time event waited: events must not wait")
        self._running = True
        try:
            if done is not None and done():
                return True
            while self._events and self._events[0][0] <= until_ns:
                when, _, action = heapq.heappop(self._events)
                self._now_ns = max(self._now_ns, when)
                action()
                if done is not None and done():
                    return True
            self._now_ns = max(self._now_ns, until_ns)
            return False
        finally:
            self._running = False

    def advance_s(self, seconds: float) -> None:
        self.run_until_ns(self._now_ns + round(seconds * 1e9))
