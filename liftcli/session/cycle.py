"""The session's cycle, written once: sense, judge, command, record (:class:`Cycle`). Every
phase of a session runs on it (the approach, the operator's go, leaning on, the lift, sitting
back, the protective stop) and supplies only what differs (:class:`Phase`): its monitor, a hook
before sensing, what a state that cannot be read means, and its decision each cycle; the cycle
never asks which phase it runs, nor which clock drives it.

Also here: a robot error turned into the words and trips the session stops on."""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

from liftcli.errors import LiftError
from liftcli.link.client import LinkFailed, SetpointRefused, robot_error_reason
from liftcli.session.safety import SafetyMonitor, Trip
from liftcli.session.vocabulary import TripCode

if TYPE_CHECKING:
    from liftcli.robot.interface import RobotState, Setpoint
    from liftcli.session.controller import ControlStep
    from liftcli.session.runner import _Loop
    from liftcli.session.signals import Abort

Done = Literal["done"]
"""A phase's decision that it is over: no command this cycle, on to the next phase."""


@dataclass(frozen=True)
class Command:
    """A phase's decision for one cycle: the setpoint to give, the phase's name (an event when
    it changes; None: named by the phase itself), and the controller's step behind it."""

    setpoint: Setpoint
    label: str | None = None
    step: ControlStep | None = None


class Phase:
    """What a phase gives the cycle. The defaults are those of a phase that moves the holder;
    a phase in which the robot holds by itself (the go's wait, disabled; a protective stop)
    overrides what differs."""

    monitor: SafetyMonitor | None
    """The judge of each state read; None: recorded, not judged (a protective stop under way:
    nothing a judge found could change what the robot is already doing)."""

    def before(self, t_s: float) -> Done | None:
        """Before sensing (an injected fault's moment, the operator's answer); ``"done"`` ends
        the phase there, with nothing read."""
        return None

    def unread(self, t_ns: int, exc: LiftError) -> Trip | Done:
        """A state that could not be read. Once the holder moves, a protective stop: named by
        the robot's answer code when it refused an earlier cycle's setpoint, else by what the
        link did."""
        if isinstance(exc, SetpointRefused):
            return refused(exc)
        return Trip(TripCode.ROBOT_ERROR, robot_error_reason(exc))

    def decide(self, t_ns: int, state: RobotState, fresh: bool) -> Command | Trip | Done | None:
        """The cycle's decision on a state judged safe: a setpoint to give, a trip, the phase's
        end, or None: nothing to command this cycle (the robot holds by itself), on to the
        next."""
        raise NotImplementedError


class Cycle:
    """One phase's cycles, on the session's loop (:class:`liftcli.session.runner._Loop`)."""

    def __init__(self, loop: _Loop) -> None:
        self.loop = loop
        self.prev_start: int | None = None

    def drive(self, phase: Phase, abort: Abort, end_k: int | None = None) -> Trip | Done | None:
        """The phase's cycles until the cycle ``end_k`` (None: until the phase ends): the trip
        or ``"done"`` that ended it sooner, else None."""
        while end_k is None or self.loop.k < end_k:
            ended = self.run(phase, abort)
            if ended is not None:
                return ended
        return None

    def run(self, phase: Phase, abort: Abort) -> Trip | Done | None:
        """One cycle at the loop's slot: None when it ran through to the next slot."""
        t_ns = self.loop.k * self.loop.period_ns
        self.prev_start = self.loop.wait(t_ns, self.prev_start)
        work_start = time.perf_counter_ns()
        if phase.before(t_ns * 1e-9) is not None:
            return "done"
        state = self._sense_and_judge(phase, abort, t_ns)
        if isinstance(state, (Trip, str)):  # a trip, or the phase's end
            return state
        decision = phase.decide(t_ns, state, self.loop.fresh)
        if isinstance(decision, Command):
            trip = self._command(decision, t_ns)
            if trip is not None:
                return trip
        elif decision is not None:
            return decision
        self._record(t_ns, state, decision, work_start)
        return None

    def _sense_and_judge(self, phase: Phase, abort: Abort, t_ns: int) -> RobotState | Trip | Done:
        """The robot's state, read, recorded and checked by the phase's monitor; or the trip
        (or the end) the phase makes of it."""
        loop = self.loop
        try:
            state = loop.read(t_ns)
        except LiftError as exc:  # a refused setpoint's answer, a failing link
            return phase.unread(t_ns, exc)
        monitor = phase.monitor
        if monitor is None:
            return state
        trip = monitor.check(
            state,
            loop.last_sp,
            abort=abort.reason,
            io_error=loop.rec.failure,
            now_s=loop.clock.now_ns() * 1e-9,
        )
        for w in monitor.warnings:
            loop.event(t_ns, "warning", w)
        return state if trip is None else trip

    def _command(self, decision: Command, t_ns: int) -> Trip | None:
        """The phase's setpoint, given to the robot and recorded (its phase named when it
        changes); or the trip of a setpoint not given."""
        loop = self.loop
        if decision.label is not None and decision.label != loop.phase:
            loop.phase = decision.label
            loop.event(t_ns, "info", f"phase: {decision.label}")
        sp, step = decision.setpoint, decision.step
        try:
            loop.robot.command(sp)
        except SetpointRefused as exc:
            return refused(exc)
        except LiftError as exc:
            return Trip(TripCode.ROBOT_ERROR, command_failed(exc))
        if step is None:
            loop.rec.setpoint(t_ns, sp, 0.0, 0.0)
        else:
            loop.rec.setpoint(t_ns, sp, step.alpha_offset_rad, step.predicted_chest_n)
        loop.last_sp = sp
        return None

    def _record(
        self, t_ns: int, state: RobotState, decision: Command | None, work_start: int
    ) -> None:
        """The cycle's end: the recording flushed when due, the display, the work time of a
        cycle that commanded (the loop's statistics are the commanding cycles'), on to the
        next slot."""
        loop = self.loop
        loop.rec.maybe_flush(t_ns)
        next_deadline = t_ns + loop.period_ns
        step = decision.step if decision is not None else None
        loop.display.show(t_ns * 1e-9, state, step, next_deadline)
        if decision is not None:
            loop.work.append(time.perf_counter_ns() - work_start)
        loop.next_slot(next_deadline)


def command_failed(exc: LiftError) -> str:
    """A SETPOINT that could not be given: refused by the robot itself (not enabled), or a link
    that failed on the way (named as the link's failure, never as a refusal)."""
    if isinstance(exc, LinkFailed):
        return robot_error_reason(exc)
    return f"the robot refused a setpoint: {exc}"


def refused(exc: SetpointRefused) -> Trip:
    """A SETPOINT the robot answered with a refusal: it is not carrying out the lift (its own
    state machine says why), so a protective stop, named by the answer code."""
    why = str(exc).removeprefix("link: ")
    return Trip(TripCode.ROBOT_REFUSED, f"the robot is not carrying out the setpoints: {why}")
