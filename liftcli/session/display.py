"""What the session's observer (the CLI's live display) is shown, and when: at most every
``DISPLAY_INTERVAL_S``, and only when the cycle has room left for a tick."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from liftcli.robot.interface import LEAN_PHASE_S
from liftcli.session.hold import LEAN_PHASE
from liftcli.session.lean import LEAN_BAND, LEAN_HOLD_S, LeanTarget
from liftcli.session.result import Snapshot
from liftcli.session.vocabulary import ControlMode

if TYPE_CHECKING:
    from liftcli.robot.interface import RobotState
    from liftcli.session.controller import ControlStep
    from liftcli.session.runner import _Loop

DISPLAY_INTERVAL_S = 0.1
DISPLAY_BUDGET_S = 0.004  # only render when at least this much of the cycle is left
DISPLAY_MAX_SHARE = 0.6  # ... and never ask for more than this share of a period


class Display:
    """The display's side of the session's loop (:class:`liftcli.session.runner._Loop`)."""

    def __init__(self, loop: _Loop) -> None:
        self.loop = loop
        self.stopping = False  # a protective stop under way: shown as such
        self.paused = False  # the operator's go is asked: the terminal is the question's
        self.last_s = -math.inf  # the session time last shown
        self.failed = False  # the display's failure is recorded (once)

    def show(
        self,
        t_s: float,
        state: RobotState,
        step: ControlStep | None,
        deadline_ns: int,
    ) -> None:
        if self.paused or t_s - self.last_s < DISPLAY_INTERVAL_S - 1e-9:
            return
        # Twice what a tick costs, but never more than DISPLAY_MAX_SHARE of a period: a
        # budget above the cycle's room would silence the display for good after one slow
        # render (the cost estimate only updates when a tick runs).
        budget_s = min(
            max(DISPLAY_BUDGET_S, 2.0 * self.loop.obs.render_cost_s),
            DISPLAY_MAX_SHARE * self.loop.period_ns * 1e-9,
        )
        if not self.loop.clock.has_room(deadline_ns, budget_s * 1e9):
            return
        self.last_s = t_s
        self._tick(
            Snapshot(
                t_s=t_s,
                duration_s=self.loop.duration_s,
                phase=self.loop.phase,
                state=state,
                limits=self.loop.limits,
                predicted_chest_n=step.predicted_chest_n if step else math.nan,
                # the compliant correction, under compliant control only (none: nan)
                alpha_offset_rad=(
                    step.alpha_offset_rad
                    if step and self.loop.req.control == ControlMode.COMPLIANT
                    else math.nan
                ),
                stopping=self.stopping,
                note=self._lean_note(t_s, state) if self.loop.phase == LEAN_PHASE else "",
            )
        )

    def _lean_note(self, t_s: float, state: RobotState) -> str:
        target = LeanTarget.of(self.loop.person.start_forces)
        return (
            f"leaning on: chest {state.chest_n:.0f} of {target.chest_n:.0f} N, foot "
            f"{state.foot_y_n:.0f} of {target.foot_y_n:.0f} N; the {self.loop.what()} starts "
            f"within {LEAN_BAND:.0%} held {LEAN_HOLD_S:g} s ({-t_s:.1f} of {LEAN_PHASE_S:g} s left "
            "to lean on)"
        )

    def _tick(self, snapshot: Snapshot) -> None:
        self.loop.obs.tick(snapshot)
        self.note_failure(round(snapshot.t_s * 1e9))

    def note_failure(self, t_ns: int) -> None:
        """A display that failed (the observer says why) is recorded once, as a warning; the
        session goes on without it."""
        failure = getattr(self.loop.obs, "failure", None)
        if failure and not self.failed:
            self.failed = True
            self.loop.rec.event(t_ns, "warning", failure)
