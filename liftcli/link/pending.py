"""The host frames waiting for their answer, and the host's watchdog over them
(``docs/hardware-link.md`` §3 and §8).

Every host frame after HELLO is answered by one STATE, in order: a frame is known lost as soon
as a later frame's answer arrives, or once it is a watchdog period old. While frames wait, the
host's watchdog counts the robot's silence from the last valid state.
"""

from __future__ import annotations

from collections import OrderedDict

from liftcli.link import protocol as p
from liftcli.link.stats import LinkCounter

NAMES_KEPT = 1024  # names of host frames never answered: the oldest are forgotten


class PendingFrames:
    """Watched host frames (``seq`` -> when sent) until answered or lost, the name of every
    host frame until its answer (an answer's code names what it answers), and since when the
    robot has been silent while frames wait. Lost frames are counted in ``counter``."""

    def __init__(self, counter: LinkCounter) -> None:
        self._counter = counter
        self._sent_at: OrderedDict[int, float] = OrderedDict()  # host seq -> sent at
        self._names: dict[int, str] = {}  # host seq -> message name, while unanswered
        self._watch_from: float | None = None  # the host's watchdog: silent since
        self._last_state_at: float | None = None

    def __contains__(self, seq: int) -> bool:
        return seq in self._sent_at

    def sent_at(self, seq: int) -> float | None:
        """When watched frame ``seq`` was sent, while it waits for its answer."""
        return self._sent_at.get(seq)

    def name_of(self, seq: int) -> str:
        """The message of host frame ``seq``, as an answer's code names it."""
        return self._names.get(seq, "a frame")

    def sent(self, seq: int, name: str, now: float, *, watched: bool) -> None:
        """Host frame ``seq`` (a ``name``) went out at ``now``. An unwatched frame (PLAN, which
        a simulated robot may take a while to answer, while nothing moves) is awaited by its
        request alone, outside the host's watchdog and the loss count."""
        self._names[seq] = name
        while len(self._names) > NAMES_KEPT:
            del self._names[next(iter(self._names))]
        if watched:
            self._sent_at[seq] = now
            if self._watch_from is None:
                # Silence counts from the last valid state, unless the host itself was quiet
                # for longer than the watchdog period: then from this frame.
                last = self._last_state_at
                recent = last is not None and now - last < p.WATCHDOG_S
                self._watch_from = last if recent and last is not None else now

    def answered(self, seq: int, now: float) -> float | None:
        """A valid state answering host frame ``seq`` arrived at ``now``: the frames before it
        still waiting are lost; returns when ``seq`` was sent (None: it was not watched, or
        counted lost already)."""
        sent_at = self._sent_at.pop(seq, None)
        self._names.pop(seq, None)
        lost = [s for s in self._sent_at if s < seq]
        for s in lost:
            del self._sent_at[s]
            self._names.pop(s, None)
        if lost:
            self._counter.on_lost(len(lost))
        self._last_state_at = now
        self._watch_from = now if self._sent_at else None
        return sent_at

    def expire(self, now: float) -> None:
        """Frames a watchdog period old without an answer are lost."""
        stale = [s for s, t in self._sent_at.items() if now - t >= p.WATCHDOG_S]
        for s in stale:
            del self._sent_at[s]
            self._names.pop(s, None)
        if stale:
            self._counter.on_lost(len(stale))

    def silent_s(self, now: float) -> float | None:
        """How long the robot has been silent while frames wait, once that is a watchdog
        period or more (the host's watchdog trips); else None."""
        watch_from = self._watch_from
        if watch_from is not None and now - watch_from >= p.WATCHDOG_S:
            return now - watch_from
        return None
