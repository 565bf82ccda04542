"""The approach, run: from where the robot reports the holder to the lift's start pose and
into contact with the chest, cycle by cycle, monitored with the approach's own limits.

The path it plays is :mod:`liftcli.session.approach_path`'s; the loop that drives its cycles
(the session clock, the recording, the display) is the runner's (:mod:`liftcli.session.runner`),
and the cycle (sense, judge, command, record) is the session's one (:mod:`liftcli.session.cycle`).
The approach decides each cycle's setpoint (:meth:`Approach.decide`): along the path until the
chest force holds the preload (:meth:`Approach._search`), or hold at the contact while it
settles, verify it, and draw back to the start pose (:meth:`Approach._settle`). A holder that
began close to the person is tared at the standoff, once the retract has brought it clear of
the chest.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

from liftcli.errors import LiftError
from liftcli.robot.interface import Flag, RobotState, Setpoint
from liftcli.session.approach_path import plan_approach, recentre_s, retract_end_s
from liftcli.session.cycle import Command, Cycle, Done, Phase
from liftcli.session.lean import LeanTarget
from liftcli.session.preflight import check_path
from liftcli.session.result import ApproachReport
from liftcli.session.safety import SafetyMonitor, Trip
from liftcli.session.vocabulary import TripCode

if TYPE_CHECKING:
    from liftcli.pipeline import Plan
    from liftcli.robotconfig import ApproachLimits
    from liftcli.session.approach_path import ApproachPath
    from liftcli.session.preflight_session import Preflight
    from liftcli.session.runner import _Loop
    from liftcli.session.signals import Abort

APPROACH_PHASES = {
    "retract": "approach: backing off from the chest",
    "move": "approach: to the chest",
    "search": "approach: contact search",
    "contact": "approach: in contact",
}
CONTACT_SAMPLES = 3  # fresh samples in a row at the preload: contact (one spike is not)
APPROACH_MARGIN_S = 0.5  # the approach's time budget, beyond its path, settle and verification


def contact_problem(
    state: RobotState,
    start: tuple[float, float, float],
    ap: ApproachLimits,
    tracking_m: float,
    tracking_rad: float,
) -> str | None:
    """Why the settled contact is not the one the lift needs, or None."""
    if abs(state.chest_n - ap.preload_n) > ap.preload_tolerance_n:
        return (
            f"the contact settled at a chest force of {state.chest_n:.1f} N, outside the preload "
            f"{ap.preload_n:g} ± {ap.preload_tolerance_n:g} N"
        )
    for name, measured, wanted, tol, unit, scale in (
        ("x", state.x_m, start[0], tracking_m, "mm", 1000.0),
        ("y", state.y_m, start[1], tracking_m, "mm", 1000.0),
        ("alpha", state.alpha_rad, start[2], tracking_rad, "deg", 180 / math.pi),
    ):
        if abs(measured - wanted) > tol:
            return (
                f"contact came {abs(measured - wanted) * scale:.1f} {unit} from the lift's start "
                f"pose in {name} (tolerance {tol * scale:.1f} {unit}): the person does not sit "
                "where the plan expects"
            )
    return None


@dataclass(frozen=True)
class Start:
    """Where a session's holder begins, from its pre-flight, and how it reaches the lift's
    start pose: along an approach's path into contact, or (a lowering whose person already
    rests on the holder there, ``rest_state``) with no approach at all."""

    from_pose: tuple[float, float, float]
    start_pose: tuple[float, float, float]
    path: ApproachPath | None  # None: no approach (the person rests on the holder)
    rest_state: RobotState | None  # the pre-flight's state of a person resting on the holder
    tare_pending: bool  # the tare waits for the approach's retract (the holder began close)
    kept_zero: bool  # the robot's zero from an earlier tare in this power cycle is kept
    from_tared: bool

    @classmethod
    def of(cls, pre: Preflight, plan: Plan) -> Start:
        """The start from the pre-flight's findings; a path the robot cannot follow is a failed
        pre-flight (:func:`liftcli.session.preflight.check_path`)."""
        start, _, _ = plan.trajectory.evaluate(0.0)
        start_pose = (float(start[0]), float(start[1]), float(start[2]))
        from_pose = pre.state.position()
        path = None
        if not pre.resting:
            path = plan_approach(from_pose, start_pose, plan.robot.approach, pre.info.axes)
            check_path(path, pre.info)
        return cls(
            from_pose,
            start_pose,
            path,
            pre.state if pre.resting else None,
            pre.tare_pending,
            pre.kept_zero,
            pre.state.has(Flag.TARED),
        )

    @property
    def resting(self) -> bool:
        return self.rest_state is not None

    def budget_s(self, ap: ApproachLimits, rate_hz: float) -> float:
        """The approach's time budget: its path, the settle at the contact, the recentring,
        the contact's verification, and a margin; none with no approach."""
        if self.path is None:
            return 0.0
        verify_s = (CONTACT_SAMPLES + 1) / rate_hz
        return self.path.duration_s + ap.settle_s + recentre_s(ap) + verify_s + APPROACH_MARGIN_S


_ApproachStep = tuple[tuple[float, float, float], tuple[float, float, float], str]
"""One approach cycle's setpoint: pose, velocity, and the phase it belongs to."""


@dataclass
class Approach(Phase):
    """The approach's state machine, one object per approach, driven by the session's loop
    (:class:`liftcli.session.runner._Loop`): what its cycles share (the path and its limits,
    how far it got) and its decision each cycle (search or settle)."""

    loop: _Loop
    path: ApproachPath
    ap: ApproachLimits
    monitor: SafetyMonitor
    t_begin_ns: int
    tracking_m: float  # the lift's tracking limits: the contact must be the lift's start
    tracking_rad: float
    streak: int = 0  # fresh samples at the preload in the contact search
    contact_ns: int | None = None
    done_ns: int | None = None  # when the contact was verified
    hold: list[float] = dataclasses.field(default_factory=list)
    peak: float = 0.0
    contact_n: float | None = None
    error_m: float | None = None
    tare_at_s: float | None = None  # the tare waits for the retract: when it ends
    at_start: int = 0  # fresh samples in contact at the start pose, after drawing back
    at_start_seq: int | None = None
    verified: bool = False  # the contact holds at the start pose: the lift may start

    @classmethod
    def start(cls, loop: _Loop) -> Approach:
        """The approach from the loop's current cycle, on the start's path."""
        assert loop.start.path is not None  # an approach with no path is from_rest
        a = cls(
            loop=loop,
            path=loop.start.path,
            ap=loop.plan.robot.approach,
            monitor=SafetyMonitor(loop.phase_limits.approach),
            t_begin_ns=loop.k * loop.period_ns,
            tracking_m=loop.limits.tracking_m,
            tracking_rad=loop.limits.tracking_rad,
        )
        if loop.start.tare_pending:
            a.tare_at_s = retract_end_s(loop.start.path)
            if not loop.start.from_tared:  # untared sensors read their bias until the tare
                a.monitor = SafetyMonitor(
                    dataclasses.replace(loop.phase_limits.approach, negative_tolerance_n=math.inf)
                )
        return a

    def run(self, abort: Abort) -> Trip | None:
        """From where the holder is to the start pose, into contact: the path's legs, then a
        hold at the contact while it settles, then back to the start pose at contact speed.
        Monitored with the approach's own limits. On the simulated robot (or with the go given
        in advance) it holds at the start pose until the leaning-on phase (-LEAN_PHASE_S); with
        a go to ask, it ends as soon as the contact is verified."""
        if self.loop.start.kept_zero:
            kept_zero_event(self.loop, self.t_begin_ns)
        self.loop.limits = self.loop.phase_limits.approach  # for the display
        ended = Cycle(self.loop).drive(self, abort, end_k=-self.loop.n_lean)
        if isinstance(ended, Trip):
            return self._tripped(ended, self.loop.k * self.loop.period_ns)
        self.loop.limits = self.loop.phase_limits.lift
        if not self.verified:  # the budget covers the whole path: only a late loop gets here
            return self._tripped(
                Trip(
                    TripCode.APPROACH_NO_CONTACT, "the approach did not settle in contact in time"
                ),
                self.loop.k * self.loop.period_ns,
            )
        return None

    def _report(self, outcome: TripCode | Literal["contact"], t_ns: int) -> None:
        self.loop.approach_report = ApproachReport(
            self.loop.start.from_pose,
            (t_ns - self.t_begin_ns) * 1e-9,
            self.contact_n,
            self.error_m,
            self.peak,
            outcome,
        )

    def _tripped(self, trip: Trip | None, t_ns: int) -> Trip:
        """The approach's stop: a force over its limit is the approach's own code, anything
        else says it happened during the approach. The peak counts the reading the monitor
        stopped on: the phase decided nothing on it, so it is not yet in :attr:`peak`."""
        assert trip is not None
        state = self.loop.state
        if state is not None and math.isfinite(state.chest_n):
            self.peak = max(self.peak, state.chest_n)
        if trip.code in (TripCode.CHEST_FORCE, TripCode.ARMPIT_FORCE):
            trip = Trip(
                TripCode.APPROACH_FORCE, f"excessive force during the approach: {trip.message}"
            )
        elif not trip.code.startswith("approach-"):
            trip = Trip(trip.code, f"during the approach: {trip.message}")
        self._report(trip.code, t_ns)
        return trip

    def decide(self, t_ns: int, state: RobotState, fresh: bool) -> Command | Trip | Done:
        """The cycle's setpoint: the tare at the standoff when it is due, then along the path
        until the contact (:meth:`_search`), or at the contact (:meth:`_settle`)."""
        self.peak = max(self.peak, state.chest_n)
        if self.tare_at_s is not None and (t_ns - self.t_begin_ns) * 1e-9 >= self.tare_at_s:
            trip = self._tare_at_standoff(t_ns)
            if trip is not None:
                return trip
        step: _ApproachStep | Trip | None
        if self.contact_ns is None:
            step = self._search(state, t_ns, fresh)
        else:
            step = self._settle(state, t_ns)
        if step is None:
            return "done"  # at the start pose: the go is next
        if isinstance(step, Trip):
            return step
        pos, vel, label = step
        return Command(Setpoint(t_ns * 1e-9, *pos, *vel), label)

    def _search(self, state: RobotState, t_ns: int, fresh: bool) -> _ApproachStep | Trip:
        """Along the path until the chest force holds the preload for CONTACT_SAMPLES fresh
        samples of the contact search; a contact before the search, or none by its end, trips."""
        ap, start = self.ap, self.path.start_pose
        rel_s = (t_ns - self.t_begin_ns) * 1e-9
        pos, vel, leg = self.path.at(rel_s)
        label = APPROACH_PHASES[leg.kind]
        if leg.kind == "move" and state.chest_n > ap.preload_n + ap.preload_tolerance_n:
            return Trip(
                TripCode.APPROACH_EARLY_CONTACT,
                f"the chest force reached {state.chest_n:.1f} N before the contact "
                f"search, {abs(state.x_m - start[0]) * 1000:.0f} mm before the "
                "lift's start pose: the person sits closer to the robot than the "
                "plan expects",
            )
        if fresh:
            at_preload = leg.kind == "search" and state.chest_n >= ap.preload_n
            self.streak = self.streak + 1 if at_preload else 0
        if self.streak >= CONTACT_SAMPLES:
            self.contact_ns = t_ns
            last_sp = self.loop.last_sp
            self.hold = list(last_sp.position() if last_sp else pos)
            self.loop.event(
                t_ns,
                "info",
                f"contact: chest {state.chest_n:.1f} N, "
                f"{(state.x_m - start[0]) * 1000:+.1f} mm from the start pose in x, "
                f"{rel_s:.2f} s into the approach",
            )
            return (
                (self.hold[0], self.hold[1], self.hold[2]),
                (0.0, 0.0, 0.0),
                APPROACH_PHASES["contact"],
            )
        if rel_s >= self.path.duration_s:
            return Trip(
                TripCode.APPROACH_NO_CONTACT,
                f"contact never came: the holder went "
                f"{ap.overtravel_m * 1000:.0f} mm past the lift's start pose and "
                f"the chest force stayed at {state.chest_n:.1f} N (preload "
                f"{ap.preload_n:g} N); is the person seated in front of the robot?",
            )
        return (pos[0], pos[1], pos[2]), (vel[0], vel[1], vel[2]), label

    def _settle(self, state: RobotState, t_ns: int) -> _ApproachStep | Trip | None:
        """Hold at the contact while it settles, verify it, then back to the start pose at
        contact speed (None: there, and the go is next)."""
        ap, start = self.ap, self.path.start_pose
        vel = (0.0, 0.0, 0.0)
        assert self.contact_ns is not None
        if self.done_ns is None and (t_ns - self.contact_ns) * 1e-9 >= ap.settle_s - 1e-9:
            bad = contact_problem(state, start, ap, self.tracking_m, self.tracking_rad)
            self.contact_n = state.chest_n
            self.error_m = state.x_m - start[0]
            if bad is not None:
                return Trip(TripCode.APPROACH_CONTACT, bad)
            self.done_ns = t_ns
            self._report("contact", t_ns)
            self.loop.event(
                t_ns,
                "info",
                f"approach done in {(t_ns - self.t_begin_ns) * 1e-9:.2f} s: chest "
                f"{state.chest_n:.1f} N (preload {ap.preload_n:g} "
                f"± {ap.preload_tolerance_n:g} N)",
            )
        if self.done_ns is not None:
            if state.chest_n < ap.contact_floor_n:
                where = "at the start pose" if self.verified else "drawing back to the start pose"
                return Trip(
                    TripCode.APPROACH_CONTACT,
                    f"contact lost {where}: the chest force fell to {state.chest_n:.1f} N, "
                    f"below the contact's floor {ap.contact_floor_n:g} N, with the holder "
                    f"{(state.x_m - start[0]) * 1000:+.1f} mm from the start pose in x: the "
                    "person sits further back than the plan expects, or leaned away",
                )
            # Back to the start pose at contact speed: the lift's first setpoint.
            step = ap.contact_speed_m_s * self.loop.period_ns * 1e-9
            gap = start[0] - self.hold[0]
            move = max(-step, min(step, gap))
            self.hold = [self.hold[0] + move, start[1], start[2]]
            vel = (move / (self.loop.period_ns * 1e-9), 0.0, 0.0)
            if move == 0.0 and not self.verified and self._contact_at_start(state, t_ns):
                self.verified = True
            if self.verified and self.loop.ask is not None:
                return None
        return (self.hold[0], self.hold[1], self.hold[2]), vel, APPROACH_PHASES["contact"]

    def _contact_at_start(self, state: RobotState, t_ns: int) -> bool:
        """The contact verified again where the lift starts, after drawing back to it: the
        chest force within the preload's band for CONTACT_SAMPLES fresh samples, the holder
        at the start pose (the contact point may lie up to the overtravel past it)."""
        ap, start = self.ap, self.path.start_pose
        fresh = state.seq != self.at_start_seq
        self.at_start_seq = state.seq
        in_band = abs(state.chest_n - ap.preload_n) <= ap.preload_tolerance_n
        at_pose = abs(state.x_m - start[0]) <= self.tracking_m
        if not fresh:
            return False
        self.at_start = self.at_start + 1 if in_band and at_pose else 0
        if self.at_start < CONTACT_SAMPLES:
            return False
        self.loop.event(
            t_ns,
            "info",
            f"contact verified at the start pose: chest {state.chest_n:.1f} N, "
            f"{(state.x_m - start[0]) * 1000:+.1f} mm in x",
        )
        return True

    def _tare_at_standoff(self, t_ns: int) -> Trip | None:
        """The tare held back by the pre-flight (the holder began close to the person), now that
        the retract has brought the holder to the standoff, clear of the chest: hold, disable,
        tare, enable again, on with the approach."""
        self.tare_at_s = None
        try:
            self.loop.robot.disable()
            self.loop.robot.tare()
            state = self.loop.robot.read_state()
            if not state.has(Flag.TARED):
                return Trip(TripCode.ROBOT_ERROR, "the force sensors are not tared")
            self.loop.check_ready(state)
            self.loop.robot.enable()
        except LiftError as exc:
            return Trip(TripCode.ROBOT_ERROR, f"the tare at the standoff failed: {exc}")
        self.monitor = SafetyMonitor(
            self.loop.phase_limits.approach
        )  # the readings jumped by the old tare
        self.loop.event(
            t_ns,
            "info",
            "tared at the standoff, clear of the chest (the holder began close to the person)",
        )
        return None


def from_rest(loop: _Loop) -> Trip | None:
    """A lowering whose person rests on the holder at its start pose: no approach (backing
    off would take away what they lean on), the robot's zero kept. The approach's report
    is the contact the holder already had; the go (if asked) and leaning on follow."""
    state = loop.start.rest_state
    assert state is not None  # a start at rest
    t_ns = loop.k * loop.period_ns
    kept_zero_event(loop, t_ns)
    target = LeanTarget.of(loop.person.start_forces)
    loop.event(
        t_ns,
        "info",
        f"no approach: the person rests on the holder at the {loop.what()}'s start pose "
        f"(chest {state.chest_n:.1f} N, foot {state.foot_y_n:.1f} N; leaning on is "
        f"{target.describe()}), {(state.x_m - loop.start.start_pose[0]) * 1000:+.1f} mm from it "
        "in x: nothing backs off",
    )
    loop.approach_report = ApproachReport(
        loop.start.from_pose,
        0.0,
        state.chest_n,
        state.x_m - loop.start.start_pose[0],
        state.chest_n,
        "contact",
    )
    loop.limits = loop.phase_limits.lift
    return None


def kept_zero_event(loop: _Loop, t_ns: int) -> None:
    loop.event(
        t_ns,
        "info",
        "kept the robot's zero from its earlier tare in this power cycle, not tared "
        "again: the holder began close to the person, who may rest on it",
    )
