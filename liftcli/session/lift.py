"""The lift (or the lowering) itself, from session time zero: each cycle the controller's
setpoint for its time, monitored with the lift's limits, the phase between the keyframes named
as it changes."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from liftcli.session.cycle import Command, Cycle, Phase
from liftcli.session.hold import SETTLE_S, SIT_BACK_PHASE
from liftcli.session.safety import Trip

if TYPE_CHECKING:
    from liftcli.robot.interface import RobotState
    from liftcli.session.runner import _Loop
    from liftcli.session.signals import Abort

PHASES = (
    "beginning of lifting (C0-C1)",
    "rising (C1-C2)",
    "falling (C2-C3)",
    "putting on the saddle (C3-C4)",
)
LOWER_PHASES = (  # the reverse process: the same moments, the other way
    "lifting off the saddle (C4-C3)",
    "rising (C3-C2)",
    "lowering (C2-C1)",
    "putting down on the seat (C1-C0)",
)


def phase_at(t_s: float, knots: list[float], direction: str = "lift") -> str:
    names = LOWER_PHASES if direction == "lower" else PHASES
    if t_s >= knots[-1]:
        # a lowering's end is the person's sitting back (_sit_back)
        return SIT_BACK_PHASE if direction == "lower" else "settling at the end of the lift"
    for i in range(len(knots) - 1):
        if t_s < knots[i + 1]:
            return names[min(i, len(names) - 1)]
    return names[-1]


class Lift(Phase):
    """The lift's cycles, on the session's one cycle (:class:`liftcli.session.cycle.Cycle`),
    driven by the session's loop (:class:`liftcli.session.runner._Loop`): each cycle the
    controller's setpoint for its time, the phase named by the keyframes."""

    def __init__(self, loop: _Loop) -> None:
        self.loop = loop
        self.monitor = loop.monitor
        self.knots = [float(t) for t in loop.plan.trajectory.knot_times_s]
        self.io_faults = [f for f in loop.faults if f.kind == "io-error"]
        self.n_settle = math.ceil(SETTLE_S * loop.req.rate_hz)

    def run(self, abort: Abort) -> Trip | None:
        # A lowering's settling is its sitting back (_sit_back), watched without a floor.
        total = self.loop.n_lift + (0 if self.loop.direction == "lower" else self.n_settle)
        ended = Cycle(self.loop).drive(self, abort, end_k=total)
        return ended if isinstance(ended, Trip) else None

    def before(self, t_s: float) -> None:
        """The recorder's injected failure (``io-error``), at its moment."""
        for f in self.io_faults:
            if f.active(t_s) and not self.loop.rec.failure_injected:
                self.loop.rec.inject_failure()

    def decide(self, t_ns: int, state: RobotState, fresh: bool) -> Command:
        t_s = t_ns * 1e-9
        step = self.loop.controller.step(min(t_s, self.loop.duration_s), state)
        return Command(step.setpoint, phase_at(t_s, self.knots, self.loop.direction), step)
