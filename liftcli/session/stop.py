"""The session's stops: the protective stop (the robot decelerates along its path, recorded
until it holds) and the emergency one (an exception escaped the loop: stop the robot, wait for
it to hold, close the recording)."""

from __future__ import annotations

from contextlib import suppress
from dataclasses import dataclass
from typing import TYPE_CHECKING

from liftcli.errors import LiftError
from liftcli.robot.interface import Flag
from liftcli.session.cycle import Cycle, Done, Phase
from liftcli.session.vocabulary import Outcome

if TYPE_CHECKING:
    from liftcli.robot.interface import RobotState
    from liftcli.robotconfig import RobotConfig
    from liftcli.session.runner import _Loop
    from liftcli.session.safety import Trip
    from liftcli.session.signals import Abort

HOLD_S = 0.5  # after a protective stop: hold, still recording, before closing
STOP_MARGIN_S = 0.2


def stop_bound_s(robot: RobotConfig) -> float:
    """The worst-case time a protective stop takes: the slowest axis's stop from full speed at
    90% of its acceleration limit, and a margin."""
    worst = max(a.max_speed / (0.9 * a.max_accel) for a in (robot.x, robot.y, robot.alpha))
    return worst + STOP_MARGIN_S


class Stop:
    """A stop, run by the session's loop (:class:`liftcli.session.runner._Loop`)."""

    def __init__(self, loop: _Loop) -> None:
        self.loop = loop

    def protective(self, trip: Trip, abort: Abort) -> None:
        """Protective stop: the robot decelerates along its path; its cycles, on the session's
        one cycle (:class:`liftcli.session.cycle.Cycle`), record until it holds."""
        t_ns = self.loop.k * self.loop.period_ns
        try:
            self.loop.robot.protective_stop()
        except LiftError as exc:
            self.loop.event(t_ns, "error", f"could not send the protective stop: {exc}")
        self.loop.event(t_ns, "error", f"protective stop: {trip.message}")
        self.loop.display.stopping = True
        self.loop.next_slot(t_ns + self.loop.period_ns)
        Cycle(self.loop).drive(_Stopping(self.loop, t_ns), abort)

    def emergency(self, why: str) -> None:
        """An exception escaped the loop: stop the robot, wait for it to hold, close the file.
        Not on the session's cycle: whatever escaped may have broken the loop's own state or
        the recorder, so nothing here records or judges; it only stops and waits.

        Nothing here raises a robot or I/O error, so the caller re-raises the *first* error and
        ``run`` still disables and closes the robot. A link that fails during the wait cannot
        confirm the hold; the wait then runs its full bound, the worst-case stop time, measured
        on the session clock (simulated time advances here as the loop's waits would)."""
        try:
            with suppress(LiftError, OSError):
                self.loop.robot.protective_stop()
            period_s = self.loop.period_ns * 1e-9
            deadline_ns = self.loop.clock.now_ns() + round((self.loop.stop_bound_s + HOLD_S) * 1e9)
            while self.loop.clock.now_ns() < deadline_ns:
                self.loop.clock.sleep_s(period_s)
                try:
                    held = self.loop.robot.read_state().has(Flag.HELD)
                except (LiftError, OSError):
                    continue
                if held:
                    break
        finally:
            with suppress(Exception):
                self.loop.rec.finish({"outcome": Outcome.ERROR.value, "reason": why})


@dataclass
class _Stopping(Phase):
    """A protective stop's part of the cycle: every state recorded, none judged (the robot is
    stopping already), until it has held at rest for ``HOLD_S``; or, with no state that
    confirms the hold, until the worst-case stop time has passed."""

    loop: _Loop
    t_stop_ns: int
    monitor: None = None
    held_since_ns: int | None = None

    def unread(self, t_ns: int, exc: LiftError) -> Done:
        self.loop.event(t_ns, "error", f"no state from the robot during the stop: {exc}")
        return "done"

    def decide(self, t_ns: int, state: RobotState, fresh: bool) -> Done | None:
        elapsed_s = (t_ns - self.t_stop_ns) * 1e-9
        if state.has(Flag.HELD):
            if self.held_since_ns is None:
                self.held_since_ns = t_ns
                self.loop.event(t_ns, "info", f"held at rest {elapsed_s:.2f} s after the stop")
            return "done" if (t_ns - self.held_since_ns) * 1e-9 >= HOLD_S else None
        if elapsed_s >= self.loop.stop_bound_s + HOLD_S:
            self.loop.event(
                t_ns,
                "warning",
                "the robot's state did not confirm the hold (stale sensors); waited the "
                f"worst-case stop time {self.loop.stop_bound_s:.2f} s",
            )
            return "done"
        return None
