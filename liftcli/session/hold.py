"""The phases that hold the holder still while the person shifts their weight: leaning on
before the lift (or the lowering), and sitting back at a lowering's end. The judges are
:mod:`liftcli.session.lean`'s; the cycles are the session loop's."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import TYPE_CHECKING

from liftcli.robot.interface import LEAN_PHASE_S, RobotState, Setpoint
from liftcli.session.cycle import Command, Cycle, Done, Phase
from liftcli.session.lean import LEAN_HOLD_S, LeanJudge, LeanTarget, SitBackTarget
from liftcli.session.safety import SafetyLimits, SafetyMonitor, Trip
from liftcli.session.vocabulary import TripCode

if TYPE_CHECKING:
    from liftcli.session.runner import _Loop
    from liftcli.session.signals import Abort

SETTLE_S = 0.3  # after the last setpoint, the axes' lag settles before the lift is done
LEAN_PHASE = "leaning on"  # the phase's name, in the recording's events and on the display
SIT_BACK_PHASE = "sitting back"  # a lowering's end


class Hold:
    """Leaning on and sitting back, driven by the session's loop
    (:class:`liftcli.session.runner._Loop`)."""

    def __init__(self, loop: _Loop) -> None:
        self.loop = loop

    def lean(self, abort: Abort) -> Trip | None:
        """The person leans on (:mod:`liftcli.session.lean`): the holder holds the start pose,
        enabled, while the chest and foot forces rise to the start's; once they are there the
        clock jumps forward to zero and the lift starts. Past the phase's bound, a stop."""
        judge = LeanJudge(LeanTarget.of(self.loop.person.start_forces))
        t_ns = self.loop.k * self.loop.period_ns
        self._enter(
            LEAN_PHASE,
            t_ns,
            f"leaning on: the holder holds the start pose while the person leans on; the "
            f"{self.loop.what()} starts at {judge.target.describe()}, held "
            f"{LEAN_HOLD_S:g} s, within {LEAN_PHASE_S:g} s",
        )
        x, y, a = self.loop.start.start_pose
        done, trip = self._cycles(
            abort, judge, self.loop.phase_limits.lean, Setpoint(t_ns * 1e-9, x, y, a), end_k=0
        )
        if trip is not None:
            return trip
        if done is None:
            return Trip(TripCode.DID_NOT_LEAN_ON, judge.not_leaned())
        self.loop.lean_s = self._arrived(
            judge, done, "leaned on", f"; the {self.loop.what()} starts"
        )
        self.loop.rec.flush(done[0])
        self.loop.limits = self.loop.phase_limits.lift
        self.loop.clock.start(self.loop.period_ns)  # the lift's session time zero, a period on
        self.loop.k = 0
        return None

    def sit_back(self, abort: Abort) -> Trip | None:
        """A lowering's end (:mod:`liftcli.session.lean`): the holder holds its last pose at
        the seat while the person sits back; done once the chest and foot carry little, or,
        past the bound, with a warning (nothing moves: no stop)."""
        assert self.loop.last_sp is not None
        t_ns = self.loop.k * self.loop.period_ns
        judge = LeanJudge(SitBackTarget.of(self.loop.person.trajectory.forces[-1]), t_ns * 1e-9)
        self._enter(
            SIT_BACK_PHASE,
            t_ns,
            f"sitting back: the holder holds at the seat while the person sits back; done at "
            f"{judge.target.describe()}, held {LEAN_HOLD_S:g} s, within {LEAN_PHASE_S:g} s",
        )
        end = self.loop.last_sp
        hold = Setpoint(end.t_s, end.x_m, end.y_m, end.alpha_rad)
        done, trip = self._cycles(
            abort,
            judge,
            self.loop.phase_limits.sit_back,
            hold,
            end_k=self.loop.k + self.loop.n_lean,
            least_s=SETTLE_S,
        )
        if trip is not None or done is not None:
            if done is not None:
                self.loop.sit_back_s = self._arrived(judge, done, "sat back")
            return trip
        last = judge.last
        seen = f"chest {last.chest_n:.1f} N, foot {last.foot_y_n:.1f} N" if last else "no sample"
        self.loop.event(
            self.loop.k * self.loop.period_ns,
            "warning",
            f"the person has not sat back within {LEAN_PHASE_S:g} s ({seen}): the holder rests "
            "at the seat; help them sit back before it is moved",
        )
        return None

    def _arrived(
        self, judge: LeanJudge, done: tuple[int, RobotState], what: str, then: str = ""
    ) -> float:
        """The person is there: how long it took them, recorded with the forces they reached."""
        t_ns, state = done
        took_s = judge.took_s(t_ns * 1e-9)
        self.loop.event(
            t_ns,
            "info",
            f"{what} in {took_s:.2f} s: chest {state.chest_n:.1f} N, foot {state.foot_y_n:.1f} N"
            + then,
        )
        return took_s

    def _enter(self, phase: str, t_ns: int, what: str) -> None:
        """The phase named (an event when it changes) and what it waits for."""
        if self.loop.phase != phase:
            self.loop.phase = phase
            self.loop.event(t_ns, "info", f"phase: {phase}")
        self.loop.event(t_ns, "info", what)

    def _cycles(
        self,
        abort: Abort,
        judge: LeanJudge,
        limits: SafetyLimits,
        pose: Setpoint,
        *,
        end_k: int,
        least_s: float = 0.0,
    ) -> tuple[tuple[int, RobotState] | None, Trip | None]:
        """The cycles of a phase that holds the holder at ``pose`` (at rest) while the person
        shifts their weight, on the session's one cycle: each cycle the same setpoint, until
        ``judge`` says they are there (at least ``least_s`` in): ((its time, its state), None);
        a trip: (None, the trip); the cycle ``end_k`` reached first: (None, None)."""
        self.loop.limits = limits  # for the display
        held = _Held(SafetyMonitor(limits), judge, pose, self.loop.k * self.loop.period_ns, least_s)
        ended = Cycle(self.loop).drive(held, abort, end_k)
        return held.done, (ended if isinstance(ended, Trip) else None)


@dataclass
class _Held(Phase):
    """A holding phase's part of the cycle: the held pose, until the judge says done."""

    monitor: SafetyMonitor
    judge: LeanJudge
    pose: Setpoint
    begin_ns: int
    least_s: float
    done: tuple[int, RobotState] | None = None

    def decide(self, t_ns: int, state: RobotState, fresh: bool) -> Command | Done:
        t_s = t_ns * 1e-9
        if self.judge.update(t_s, state) and (t_ns - self.begin_ns) * 1e-9 >= self.least_s - 1e-9:
            self.done = (t_ns, state)
            return "done"
        return Command(dataclasses.replace(self.pose, t_s=t_s))
