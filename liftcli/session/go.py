"""The operator's go: asked once the approach has verified the contact, with the holder at the
chest and the robot disabled, while the session's loop goes on reading, judging and recording
the robot each cycle; anything wrong withdraws the question."""

from __future__ import annotations

from contextlib import suppress
from dataclasses import dataclass
from typing import TYPE_CHECKING

from liftcli.errors import LiftError, PreflightError
from liftcli.session.cycle import Cycle, Done, Phase
from liftcli.session.request import Answered, GoQuestion, put_question
from liftcli.session.safety import SafetyMonitor, Trip
from liftcli.session.vocabulary import TripCode

if TYPE_CHECKING:
    from liftcli.robot.interface import RobotState
    from liftcli.session.request import GoPrompt
    from liftcli.session.runner import _Loop
    from liftcli.session.signals import Abort

# The operator's go: unanswered after this long, the question expires (the contact it was
# asked about is that old); the wait runs at negative session time, within the lead.
GO_TIMEOUT_S = 120.0


class GoWait:
    """The go's wait, driven by the session's loop (:class:`liftcli.session.runner._Loop`)."""

    def __init__(self, loop: _Loop) -> None:
        self.loop = loop

    def run(self, abort: Abort) -> tuple[str | None, Trip | None]:
        """The operator's go, with the holder at the chest and the robot disabled (its brakes
        hold). The wait is a loop like the lift's, at the session's rate: each cycle reads,
        judges and records the robot (its fault and mode, the contact's forces, staleness, the
        link), and anything wrong withdraws the question. Refused or withdrawn: the reason, and
        nothing more moves. Given: the latest state is judged once more, then ENABLE, and the
        session clock restarts so the lift begins at zero."""
        assert self.loop.ask is not None
        t_asked = self.loop.k * self.loop.period_ns
        self.loop.event(t_asked, "info", "waiting for the operator's go")
        self.loop.rec.flush(t_asked)
        try:
            self.loop.robot.disable()
        except LiftError as exc:
            return None, Trip(TripCode.ROBOT_ERROR, f"the robot would not hold for the go: {exc}")
        self.loop.limits = self.loop.phase_limits.go  # for the display
        try:
            prompt = put_question(self.loop.ask, self._question())
        except KeyboardInterrupt:
            prompt = Answered(False)
        given, why = self._wait(prompt, abort)
        waited = (self.loop.k * self.loop.period_ns - t_asked) * 1e-9
        self.loop.go_wait_s = waited
        if not given:
            return self._not_given(why, abort, waited), None
        return None, self._given(waited)

    def _question(self) -> GoQuestion:
        loop, report = self.loop, self.loop.approach_report
        return GoQuestion(
            "lift",
            loop.plan.profile.id,
            loop.plan.profile.height_mm,
            loop.plan.profile.weight_kg,
            loop.direction,
            loop.duration_s,
            loop.plan.verdict,
            loop.phase_limits.lift,
            contact_chest_n=report.contact_chest_n if report else None,
            expires_s=GO_TIMEOUT_S,
        )

    def _wait(self, prompt: GoPrompt, abort: Abort) -> tuple[bool, str]:
        """The wait's cycles, on the session's one cycle, until the answer or a problem: (the
        go given, why it was withdrawn: "" when it was not)."""
        wait = _Waiting(self.loop, SafetyMonitor(self.loop.phase_limits.go), prompt, abort)
        self.loop.display.paused = True  # the terminal is the question's
        try:
            self.loop.next_slot(self.loop.k * self.loop.period_ns + self.loop.period_ns)
            ended = Cycle(self.loop).drive(wait, abort, end_k=-self.loop.n_lean)
        finally:
            self.loop.display.paused = False
        why = wait.why
        if isinstance(ended, Trip):  # judged unfit: named as the robot reports a fault
            why = self.loop.named(ended.message if ended.code is not TripCode.ROBOT_FAULT else "")
        elif ended is None:  # a late loop skipped past the question's last cycle
            why = wait.expired()
        if why:
            with suppress(Exception):  # the display may be gone: the withdrawal stands
                prompt.withdraw(why)
        return bool(wait.given) and not why, why

    def _not_given(self, why: str, abort: Abort, waited: float) -> str:
        """A refused or withdrawn go: the reason, recorded; nothing is lifted."""
        withdrawn = bool(why) and not abort.reason
        self.loop.go = "withdrawn" if withdrawn else "refused"
        why = why or abort.reason or "not confirmed"
        what = "withdrawn" if withdrawn else "refused"
        reason = (
            f"the operator's go was {what} ({why}) after {waited:.1f} s: nothing was "
            "lifted; the holder rests at the chest, disabled"
        )
        self.loop.event(self.loop.k * self.loop.period_ns, "warning", reason)
        return reason

    def _given(self, waited: float) -> Trip | None:
        """The go given: the clock jumps to the leaning-on phase's start, one period from now,
        and the robot is enabled; or the trip of an ENABLE refused."""
        self.loop.go = "given"
        self.loop.clock.start((self.loop.n_lean + 1) * self.loop.period_ns)
        self.loop.k = -self.loop.n_lean
        try:
            self.loop.robot.enable()
        except LiftError as exc:
            return Trip(TripCode.ROBOT_ERROR, f"the robot would not enable after the go: {exc}")
        self.loop.event(
            self.loop.k * self.loop.period_ns,
            "info",
            f"operator's go given after {waited:.1f} s; the person leans on",
        )
        return None


@dataclass
class _Waiting(Phase):
    """The go's wait's part of the cycle: the robot disabled, its brakes holding, so nothing is
    commanded. Each cycle takes the operator's answer first, then the state is read, judged
    (the go's monitor, the robot ready for ENABLE) and recorded: a go is given only to a robot
    judged since. Anything wrong withdraws the question (``why``)."""

    loop: _Loop
    monitor: SafetyMonitor
    prompt: GoPrompt
    abort: Abort
    given: bool | None = None
    why: str = ""

    def before(self, t_s: float) -> Done | None:
        try:
            self.given = self.prompt.answer()
        except KeyboardInterrupt:
            self.given = False
        if self.abort.reason:
            self.why = self.abort.reason
            return "done"
        return None

    def unread(self, t_ns: int, exc: LiftError) -> Done:
        self.why = f"the link to the robot failed: {str(exc).removeprefix('link: ')}"
        return "done"

    def decide(self, t_ns: int, state: RobotState, fresh: bool) -> Done | None:
        try:
            self.loop.check_ready(state)
        except PreflightError as exc:
            self.why = str(exc)
            return "done"
        if self.loop.k >= -self.loop.n_lean - 1 and self.given is None:
            self.why = self.expired()
            return "done"
        return None if self.given is None else "done"

    @staticmethod
    def expired() -> str:
        return f"no answer within {GO_TIMEOUT_S:g} s"
