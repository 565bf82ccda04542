"""``liftcli session run``: plan, pre-flight, the approach, the operator's go, a fixed-rate
control loop, the stop, the record.

A session has up to four phases on one session clock: the **approach** (negative session time:
the holder from where the robot reports it to the lift's start pose and into contact with the
chest, :mod:`liftcli.session.approach`), the **operator's go** (on a real robot), **leaning
on** (from ``-LEAN_PHASE_S``: the holder holds the start pose while the person shifts their
weight onto it, :mod:`liftcli.session.lean`), and the **lift** (or the lowering, ``--lower``)
from session time zero. Every phase runs the same cycle, each with its own monitor limits. A
lowering whose person already rests on the holder at its start pose (a lift on this robot left
them there: :func:`liftcli.session.preflight.judge_lowering_start`) has no approach: it keeps
the robot's zero and goes to the go and leaning on at once, backing off from nobody.

One cycle, at session time t_k = k / rate:

1. read the robot's state; 2. the safety monitor checks it (and the operator's abort, and the
recorder's health); 3. record it; 4. on a trip, protective stop; else the controller's setpoint
for t_k goes to the robot and into the recording; 5. flush the recording when due; 6. let the
observer (the CLI's display) see the cycle; 7. wait for the next deadline.

The loop is the same on both clocks: in real time it is paced by sleep-then-spin on
``perf_counter_ns``; at ``--speed max`` the simulated clock jumps to each deadline. Whatever
ends the loop, the ``finally`` clauses stop the robot, wait for it to hold, disable it and close
the recording: a session never leaves a moving robot behind.

This module holds the loop (:class:`_Loop`: the clock, the cycle's shared steps, the order of
the phases) and nothing else. The cycle itself (sense, judge, command, record) is written once,
:class:`liftcli.session.cycle.Cycle`, and every phase runs on it, supplying only what differs
(its monitor, what it does before sensing and with a state it cannot read, its decision each
cycle). The phases it drives: :mod:`~liftcli.session.approach`,
:mod:`~liftcli.session.go`, :mod:`~liftcli.session.hold` (leaning on, sitting back),
:mod:`~liftcli.session.lift`, :mod:`~liftcli.session.stop`; the request, its checks and the
operator's question: :mod:`~liftcli.session.request`; the pre-flight:
:mod:`~liftcli.session.preflight_session`; the result: :mod:`~liftcli.session.result` and
:mod:`~liftcli.session.end`; the recording's metadata: :mod:`~liftcli.session.metadata`; each
phase's monitor limits: :mod:`~liftcli.session.phase_limits`; the operator's abort:
:mod:`~liftcli.session.signals`; the display: :mod:`~liftcli.session.display`.
"""

from __future__ import annotations

import math
import secrets
from collections.abc import Callable
from contextlib import ExitStack, suppress
from datetime import UTC, datetime
from typing import TYPE_CHECKING

from liftcli.errors import InputError, LiftError, PreflightError, Remedy, Spell
from liftcli.robot.interface import LEAN_PHASE_S, Robot, RobotState, Setpoint
from liftcli.session.approach import Approach, Start, from_rest
from liftcli.session.clock import RealtimeClock, SessionClock, SimulatedClock
from liftcli.session.controller import Controller
from liftcli.session.display import Display
from liftcli.session.end import finish
from liftcli.session.go import GO_TIMEOUT_S, GoWait
from liftcli.session.hold import Hold
from liftcli.session.lift import Lift
from liftcli.session.metadata import go_policy, start_metadata
from liftcli.session.phase_limits import PhaseLimits
from liftcli.session.preflight import check_ready
from liftcli.session.preflight_session import judge_plan, preflight
from liftcli.session.request import (
    Confirm,
    SessionRequest,
    check_request,
    session_path,
    typed,
)
from liftcli.session.result import (
    ApproachReport,
    GuardedObserver,
    NullObserver,
    Observer,
    SessionResult,
)
from liftcli.session.safety import SafetyLimits, SafetyMonitor, Trip
from liftcli.session.signals import Abort, operator_abort
from liftcli.session.stop import Stop, stop_bound_s
from liftcli.session.vocabulary import Speed, TripCode

if TYPE_CHECKING:
    from liftcli.pipeline import Plan
    from liftcli.recording.writer import SessionRecorder
    from liftcli.robot.factory import RobotRequest
    from liftcli.robot.faults import Fault


def run_session(
    req: SessionRequest,
    observer: Observer | None = None,
    *,
    on_robot: Callable[[Robot], None] | None = None,
    confirm: Confirm | None = None,
    spell: Spell | None = None,
    clock: SessionClock | None = None,
) -> SessionResult:
    """The whole ``session run`` job. Bad input and failed pre-flight raise before any motion
    (nothing recorded); once the robot may move, the outcome is returned, never raised.

    ``confirm`` asks the operator (:class:`GoQuestion`; True: go). A real robot's lift needs it
    or ``req.assume_go`` (``--yes``); the simulated robot asks no one. ``spell`` names the
    overrides in what is recorded (the CLI's flags; None: the core's words). ``clock``: the
    session's clock (default: a simulated one at ``--speed max``, else the real one), given by
    a caller that schedules on it (``liftcli.session.simulate``)."""
    from liftcli.pipeline import plan_request

    obs: Observer = GuardedObserver(observer) if observer else NullObserver()
    req = typed(req)
    faults = check_request(req)
    from liftcli.robot.factory import GO_KINDS

    needs_go = req.robot_kind in GO_KINDS and not req.assume_go
    if needs_go and confirm is None:
        raise InputError(
            f"a lift on the {req.robot_kind} robot needs the operator's go after the approach: "
            "run it from a terminal, or give the go in advance",
            Remedy("assume_go", text=" with {option}", plain=""),
        )
    ask: Confirm = confirm or (lambda question: False)
    plan = plan_request(req, rate_hz=req.rate_hz, lower=req.lower)
    limits, warnings = judge_plan(req, plan, spell)
    go = go_policy(req, spell)
    if clock is None:
        clock = _clock_for(req.speed)
    elif clock.kind != ("simulated" if req.speed is Speed.MAX else "realtime"):
        raise InputError(f"a {clock.kind} clock at speed {req.speed}")
    # Memory is locked before the robot is connected and unlocked after it is let go: the
    # lock's time grows with what the process has mapped, and a robot must never wait on it.
    with clock.memory_locked() as memory:
        return _connected_session(
            req, plan, limits, warnings, go, clock, faults, obs, ask, needs_go, memory, on_robot
        )


def _clock_for(speed: Speed) -> SessionClock:
    """The session clock's driver for a speed: simulated time at ``max``, else real time."""
    return SimulatedClock() if speed is Speed.MAX else RealtimeClock()


def _connected_session(
    req: SessionRequest,
    plan: Plan,
    limits: SafetyLimits,
    warnings: list[str],
    go: str,
    clock: SessionClock,
    faults: tuple[Fault, ...],
    obs: Observer,
    ask: Confirm,
    needs_go: bool,
    memory: str,
    on_robot: Callable[[Robot], None] | None,
) -> SessionResult:
    """The session from the robot's creation to its result (the memory lock held around it)."""
    from liftcli.recording.writer import SessionRecorder
    from liftcli.replay.foxglove_view import scene_from_recording
    from liftcli.robot.factory import make_robot

    robot = make_robot(_robot_request(req, plan, clock, faults))
    # From here to the loop's own guard nothing may leave a connected robot or a header-only
    # recording behind, whatever is raised (an error, Ctrl-C): close the robot, drop the file.
    recorder: SessionRecorder | None = None
    try:
        if on_robot is not None:
            on_robot(robot)
        pre = preflight(robot, plan, req, limits, ask)
        start = Start.of(pre, plan)  # a path the robot cannot follow: refused, no file
        started = datetime.now(UTC)
        session_id = secrets.token_hex(4)
        recorder = SessionRecorder(
            session_path(req, started, session_id), scene=scene_from_recording
        )
        metadata = start_metadata(req, plan, pre.info, limits, faults, session_id, started, go)
        loop = _Loop(req, plan, robot, recorder, clock, limits, faults, obs, go)
        loop.prepare(start, ask if needs_go else None)
    except BaseException:
        if recorder is not None:
            recorder.discard()
        robot.close()
        raise
    return loop.run({**metadata, "memory_lock": memory}, warnings)


def _robot_request(
    req: SessionRequest, plan: Plan, clock: SessionClock, faults: tuple[Fault, ...]
) -> RobotRequest:
    """The robot the session asks for: its kind, the plan it runs, its clock and faults."""
    from liftcli.robot.factory import RobotRequest

    return RobotRequest(
        req.robot_kind,
        plan.trajectory,
        plan.robot,
        plan.rate_hz,
        clock.now_s,
        faults,
        req.seed,
        req.link,
        lift=plan,
        sim=clock.sim,
        link_faults=req.link_faults,
        lean_in_s=req.lean_in_s,
    )


class _Loop:
    """The cycles of one session, from enable to the end of the recording."""

    def __init__(
        self,
        req: SessionRequest,
        plan: Plan,
        robot: Robot,
        recorder: SessionRecorder,
        clock: SessionClock,
        limits: SafetyLimits,
        faults: tuple[Fault, ...],
        observer: Observer,
        go: str,
    ) -> None:
        from liftcli.robot.person import PersonModel

        self.req = req
        self.plan = plan
        self.faults = faults
        self.robot: Robot = robot
        self.rec = recorder
        self.clock = clock
        self.limits: SafetyLimits = limits
        self.obs: Observer = observer
        self.person = PersonModel(plan.trajectory, plan.robot)
        self.controller = Controller(self.person, req.control)
        self.period_ns = round(1e9 / req.rate_hz)
        self.duration_s = plan.trajectory.duration_s
        self.n_lift = round(self.duration_s * req.rate_hz) + 1
        self.periods: list[int] = []
        self.work: list[int] = []
        self.overruns = 0
        self.k = 0
        self.last_seq: int | None = None
        self.state: RobotState | None = None  # the last state read: what the phase's trip judged
        self.fresh = False  # the last state read is a new sample
        self.phase = ""
        self.direction = plan.trajectory.direction
        self.phase_limits = PhaseLimits.of(limits, plan.robot.approach)
        self.monitor = SafetyMonitor(self.phase_limits.lift)
        self.n_lean = math.ceil(LEAN_PHASE_S * req.rate_hz)
        self.lean_s: float | None = None  # how long the person took to lean on
        self.sit_back_s: float | None = None  # how long the person took to sit back
        self.ask: Confirm | None = None
        self.go_wait_s: float | None = None
        self.disabled = False  # at the session's end (a go wait's DISABLE is not the end)
        self.approach_report: ApproachReport | None = None
        self.go = go
        self.ended_in = "approach"
        self.last_sp: Setpoint | None = None
        self.stop_bound_s = stop_bound_s(plan.robot)
        self.display = Display(self)

    def prepare(self, start: Start, ask: Confirm | None) -> None:
        """Where the holder starts (:class:`liftcli.session.approach.Start`) and the time
        budget of what comes before the lift: the approach (and the go wait, when a go is
        asked) runs at negative session time and the lift starts at zero."""
        self.start = start
        if start.resting:
            self.phase_limits = self.phase_limits.resting()
        budget_s = start.budget_s(self.plan.robot.approach, self.req.rate_hz)
        if ask is not None:
            budget_s += GO_TIMEOUT_S
        self.n_approach = math.ceil(budget_s * self.req.rate_hz) + self.n_lean
        self.ask = ask

    # -- helpers ------------------------------------------------------------------------

    def event(self, t_ns: int, level: str, text: str) -> None:
        self.rec.event(t_ns, level, text)
        self.obs.event(t_ns * 1e-9, level, text)
        self.display.note_failure(t_ns)

    def read(self, t_ns: int) -> RobotState:
        state = self.robot.read_state()
        fresh = state.seq != self.last_seq
        self.last_seq = state.seq
        self.fresh = fresh
        self.state = state
        self.rec.state(t_ns, state, fresh)
        return state

    def wait(self, deadline_ns: int, prev_start: int | None) -> int:
        self.clock.wait_until_ns(deadline_ns)
        start = self.clock.now_ns()
        if prev_start is not None:
            self.periods.append(start - prev_start)
        return start

    # -- the session ----------------------------------------------------------------------

    def run(self, metadata: dict[str, str], warnings: list[str]) -> SessionResult:
        trip: Trip | None = None
        stopped_at: float | None = None
        go_refused: str | None = None
        # The scheduler before ENABLE (the memory is locked already, before the robot was
        # connected): nothing slow may fall between ENABLE and the first setpoint (the
        # link's watchdog is 100 ms).
        stack = ExitStack()
        abort = stack.enter_context(operator_abort())
        policy = stack.enter_context(self.clock.priority())
        lead_ns = (self.n_approach + 1) * self.period_ns
        # Out of the pre-flight's time (negative, long before the approach) before ENABLE: an
        # enabled robot must not see its clock jump across it.
        self.clock.start(lead_ns)
        self._enable(stack)
        try:
            with stack:
                self._begin(lead_ns, {**metadata, "scheduler": policy})
                for w in warnings:
                    self.event(self.k * self.period_ns, "warning", w)
                self._start_event()
                go_refused, trip = self._phases(abort)
                if go_refused is None and trip is not None:
                    if trip.code is TripCode.ROBOT_FAULT:  # named as the robot reports it
                        msg = trip.message.replace("the robot reports a fault", self.named(""))
                        trip = Trip(trip.code, msg)
                    stopped_at = self.k * self.period_ns * 1e-9
                    Stop(self).protective(trip, abort)
                elif go_refused is None:
                    self.event(self.k * self.period_ns, "info", f"{self.what()} complete")
                # Disabled before the stack restores signals and the scheduler: nothing that
                # follows the last cycle happens while the robot's watchdog waits for a frame.
                self._disable_quietly()
        except BaseException as exc:
            # A bug or an interrupt we could not turn into a flag: stop the robot anyway.
            Stop(self).emergency(f"{type(exc).__name__}: {exc}")
            raise
        finally:
            try:
                self._disable_quietly()
            finally:
                self.robot.close()
        return finish(self, trip, stopped_at, go_refused, warnings)

    def _disable_quietly(self) -> None:
        if self.disabled:
            return
        with suppress(LiftError, OSError):  # a dead link: the robot's own stop already ran
            self.robot.disable()
        self.disabled = True

    def what(self) -> str:
        return "lowering" if self.direction == "lower" else "lift"

    def _enable(self, stack: ExitStack) -> None:
        try:
            self.check_ready(self.robot.read_state())
            self.robot.enable()
        except LiftError as exc:
            # Nothing has moved and nothing is recorded yet: a refused ENABLE is a failed
            # pre-flight (exit 2, no file), not a session that ended in an error.
            stack.close()
            self.rec.discard()
            self.robot.close()
            raise PreflightError(f"the robot would not enable: {exc}") from None
        except BaseException:
            stack.close()
            raise

    def _begin(self, lead_ns: int, metadata: dict[str, str]) -> None:
        """The clock at the approach's start, one period from now (the lift at session time
        zero), and the recording's header."""
        self.controller.step(0.0, None)  # first-use costs before the clock starts
        self.clock.start(lead_ns)
        self.k = -self.n_approach
        self.rec.begin(self.clock.wall_ns_at_start(lead_ns), metadata)

    def _start_event(self) -> None:
        self.event(
            self.k * self.period_ns,
            "info",
            f"start: profile {self.plan.profile.id}, "
            f"{self.duration_s:g} s {self.what()} at {self.req.rate_hz:g} Hz, "
            f"{self.req.control} control, {self.req.speed} speed; "
            f"forces: {self.plan.source.shown}",
        )

    def _phases(self, abort: Abort) -> tuple[str | None, Trip | None]:
        """The approach, the operator's go if one is asked, the lift: (the go's refusal, the
        trip), None each when it did not happen."""
        refused: str | None = None
        with self.clock.collector_held():
            trip = from_rest(self) if self.start.resting else self._approach(abort)
            if trip is None and self.ask is not None:
                self.ended_in = "go"
                refused, trip = GoWait(self).run(abort)
            if trip is None and refused is None:
                self.ended_in = "lean"
                trip = Hold(self).lean(abort)
            if trip is None and refused is None:
                self.ended_in = "lift"
                trip = Lift(self).run(abort)
            if trip is None and refused is None and self.direction == "lower":
                trip = Hold(self).sit_back(abort)
        return refused, (None if refused is not None else trip)

    def _approach(self, abort: Abort) -> Trip | None:
        """The approach (:class:`liftcli.session.approach.Approach`), driven by this loop."""
        return Approach.start(self).run(abort)

    def named(self, message: str) -> str:
        """A trip's message, with the robot's fault named when it reports one."""
        fault = self.robot.fault_description()
        if fault:
            return f"the robot reports fault {fault}" + (f"; {message}" if message else "")
        return message or "the robot reports a fault"

    def check_ready(self, state: RobotState) -> None:
        """Before any ENABLE: the robot reports no fault and is disabled. ENABLE clears a
        latched fault; only the operator's go that named it may (the pre-flight)."""
        check_ready(state, self.robot.fault_description())

    def next_slot(self, next_deadline: int) -> None:
        """On to the next cycle; after an overrun, skip the slots already missed rather than
        bursting through them (a burst would send setpoints faster than their times)."""
        now = self.clock.now_ns()
        if now > next_deadline:
            self.overruns += 1
            self.k = now // self.period_ns + 1
        else:
            self.k += 1
