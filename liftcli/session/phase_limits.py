"""Each phase's monitor limits, derived from the session's own (:class:`SafetyLimits`, the
lift's) and the approach's (:class:`liftcli.robotconfig.ApproachLimits`): what a phase watches
for differs with what the person and the holder are doing in it."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

from liftcli.session.safety import NEGATIVE_TOLERANCE_N, SafetyLimits

if TYPE_CHECKING:
    from liftcli.robotconfig import ApproachLimits


@dataclass(frozen=True)
class PhaseLimits:
    """The monitor's limits in each phase of a session."""

    approach: SafetyLimits
    """No contact yet: the approach's force limits, no floor beyond the readings check."""
    go: SafetyLimits
    """The go's wait: the holder at the start pose in contact, the robot disabled. Watched as
    the approach's contact: its force limits, the contact's floor, no fault."""
    lean: SafetyLimits
    """Leaning on: the lift's force limits (the person's whole lean is on the holder) and the
    contact's floor (a chest that falls off the holder is a stop), not yet the lift's."""
    lift: SafetyLimits
    """The lift: its chest floor armed from its first sample (leaning on ended with the chest
    near the start posture's force, far above the floor)."""
    sit_back: SafetyLimits
    """Sitting back at a lowering's end: the lift's force limits, no floor (the chest leaves
    the holder by design)."""

    @classmethod
    def of(cls, limits: SafetyLimits, ap: ApproachLimits) -> PhaseLimits:
        lean = dataclasses.replace(limits, chest_floor_n=ap.contact_floor_n, floor_arm_s=0.0)
        return cls(
            approach=dataclasses.replace(
                limits,
                chest_n=ap.max_chest_n,
                armpit_n=ap.max_armpit_n,
                chest_floor_n=-NEGATIVE_TOLERANCE_N,  # no contact yet: the readings check rules
                floor_arm_s=0.0,
            ),
            go=dataclasses.replace(lean, chest_n=ap.max_chest_n, armpit_n=ap.max_armpit_n),
            lean=lean,
            lift=dataclasses.replace(
                limits,
                floor_arm_s=0.0,
                contact_floor_n=min(ap.contact_floor_n, limits.chest_floor_n),
            ),
            sit_back=dataclasses.replace(
                limits,
                chest_floor_n=-NEGATIVE_TOLERANCE_N,
                contact_floor_n=-NEGATIVE_TOLERANCE_N,
                floor_arm_s=math.inf,
            ),
        )

    def resting(self) -> PhaseLimits:
        """A lowering whose person rests on the holder: the go's wait watches them as leaning
        on does (their whole lean on the holder)."""
        return dataclasses.replace(self, go=self.lean)
