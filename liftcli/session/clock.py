"""Session clocks: real time with sleep-then-spin pacing, or simulated time (``--speed max``).

Both count session time from an origin (the start of the lift; negative before it) and pace
the loop with :meth:`wait_until_ns`. The control loop is the same code on either clock.

Real-time pacing sleeps until :data:`SPIN_MARGIN_NS` before the deadline (``time.sleep``
wakes up to a millisecond or so late on a loaded machine) and spins on ``perf_counter_ns``
for the rest, which puts the wake-up within microseconds of the deadline.
"""

from __future__ import annotations

import contextlib
import os
import time
from collections.abc import Iterator
from contextlib import contextmanager

from liftcli.simtime import SimTime

SPIN_MARGIN_NS = 2_000_000
# Before start() session time runs from -PRESTART_NS: the pre-flight (handshake, tare) happens
# at negative session time, before the approach and the lift, as every robot sees it. Within
# the link's +-2147 s of t_us.
PRESTART_NS = 600_000_000_000
RT_PRIORITY = 10  # low among real-time priorities: above every normal process, below the kernel's


class RealtimeClock:
    simulated = False

    def __init__(self) -> None:
        self._origin_ns = time.perf_counter_ns() + PRESTART_NS

    def start(self, lead_ns: int = 0) -> int:
        """Session time zero is ``lead_ns`` from now (so the first deadline is not already
        late); returns the origin (perf_counter ns)."""
        self._origin_ns = time.perf_counter_ns() + lead_ns
        return self._origin_ns

    def now_ns(self) -> int:
        return time.perf_counter_ns() - self._origin_ns

    def now_s(self) -> float:
        return self.now_ns() * 1e-9

    def wait_until_ns(self, deadline_ns: int) -> None:
        target = deadline_ns + self._origin_ns
        remaining = target - time.perf_counter_ns()
        if remaining > SPIN_MARGIN_NS:
            time.sleep((remaining - SPIN_MARGIN_NS) * 1e-9)
        while time.perf_counter_ns() < target:
            pass


class SimulatedClock:
    """Time moves only when the loop waits: a 26 s lift runs as fast as the code allows.

    The time is a :class:`liftcli.simtime.SimTime`'s, shared with whatever else lives on it (a
    simulated link: its frames arrive as events, and waiting runs them). Session time is that
    monotonic time plus an offset, which :meth:`start` re-bases as the real clock's origin is.
    """

    simulated = True

    def __init__(self, sim: SimTime | None = None) -> None:
        self.sim = sim if sim is not None else SimTime()
        self._offset_ns = -PRESTART_NS - self.sim.now_ns()

    def start(self, lead_ns: int = 0) -> int:
        self._offset_ns = -lead_ns - self.sim.now_ns()
        return 0

    def now_ns(self) -> int:
        return self.sim.now_ns() + self._offset_ns

    def now_s(self) -> float:
        return self.now_ns() * 1e-9

    def wait_until_ns(self, deadline_ns: int) -> None:
        self.sim.run_until_ns(deadline_ns - self._offset_ns)

    def advance_s(self, seconds: float) -> None:
        self.sim.advance_s(seconds)


@contextmanager
def realtime_priority() -> Iterator[str]:
    """Run the block under SCHED_FIFO if the OS allows it; yields the policy in effect.

    On a shared machine an ordinary process is preempted for milliseconds at a time, which
    no pacing can hide; a real-time policy removes that. Where the process may not have it
    (no privilege, not Linux) the loop runs as before and the recording says so. The spin
    phase is bounded by SPIN_MARGIN_NS per cycle, and the kernel's real-time throttling
    keeps a runaway loop from taking a whole core.
    """
    if not hasattr(os, "sched_setscheduler"):
        yield "default (no sched_setscheduler on this platform)"
        return
    try:
        previous = os.sched_getscheduler(0), os.sched_getparam(0)
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(RT_PRIORITY))
    except OSError as exc:
        yield f"SCHED_OTHER (SCHED_FIFO refused: {exc.strerror})"
        return
    try:
        yield f"SCHED_FIFO priority {RT_PRIORITY}"
    finally:
        with contextlib.suppress(OSError):  # restoring a policy we held does not fail
            os.sched_setscheduler(0, previous[0], previous[1])


@contextmanager
def memory_locked() -> Iterator[str]:
    """Lock the process's pages in RAM for the block (``mlockall(MCL_CURRENT)``), where the OS
    grants it; yields what is in effect, for the recording.

    A page fault on a swapped-out page costs milliseconds inside a control cycle. Only the
    pages mapped now are locked (not MCL_FUTURE): a lock on every future allocation could make
    an allocation fail mid-lift where the locked-memory limit is small.
    """
    import ctypes
    import ctypes.util

    name = ctypes.util.find_library("c")
    if os.name != "posix" or not name:
        yield "not locked (no mlockall on this platform)"
        return
    libc = ctypes.CDLL(name, use_errno=True)
    mcl_current = 1
    # Locking costs time in proportion to what the process has mapped (2.7 s for 3 GB of a
    # process that loaded the rerun SDK): the session locks before it connects a robot, and
    # unlocks after it has let go of it, never while a robot waits on the line.
    began = time.perf_counter()
    if libc.mlockall(mcl_current) != 0:
        err = ctypes.get_errno()
        yield f"not locked (mlockall refused: {os.strerror(err)})"
        return
    took_s = time.perf_counter() - began
    try:
        yield f"locked (mlockall MCL_CURRENT, {took_s * 1000:.0f} ms)"
    finally:
        libc.munlockall()
