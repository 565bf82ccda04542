"""The "leaning on" phase: between the operator's go and the lift, the person shifts their
weight onto the holder in their own time, and the lift waits for them.

The holder holds the lift's start pose in position control (no compliance: the person leans on
a holder that does not give way, as they would on a handrail) while the robot is enabled. The
phase runs on the session clock from ``-LEAN_PHASE_S`` (:mod:`liftcli.robot.interface`); it
ends when the chest and the vertical foot force have both been within :data:`LEAN_BAND` of the
plan's start forces (C0's; a lowering's C4's), or within :data:`LEAN_BAND_MIN_N` of them where
that is wider, on every fresh sample for :data:`LEAN_HOLD_S`. Then the clock jumps forward to
session time zero and the lift begins, with the lift's chest floor armed from its first
sample. Past the phase's bound (``LEAN_PHASE_S``: twice the slowest lean-in, 4 s, that the
sweeps draw) the session makes a protective stop, and nothing has been lifted.

A lowering ends the same way in reverse, **sitting back** (:class:`SitBackTarget`): at its
end, the holder at the seat, it holds the last pose while the person sits back onto the seat,
until the chest and the vertical foot force have both fallen to at most :data:`LEAN_BAND` of
the lowering's last keyframe forces (or :data:`LEAN_BAND_MIN_N`), held :data:`LEAN_HOLD_S`,
within ``LEAN_PHASE_S``. The chest floor is off then: the chest leaves the holder by design.
A person still on the holder past the bound is no stop (nothing moves; the holder rests at
the seat): the session completes with a warning that says so.

During the phase the monitor keeps the lift's force limits (the person's whole lean may exceed
the approach's limits) and the contact's floor: a chest that falls off the holder is a stop at
once, as in the go's wait. This module only judges the forces; the runner owns the cycle.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Self

from liftcli.mechanics.statics import ComfortForces
from liftcli.robot.interface import LEAN_PHASE_S, RobotState

LEAN_BAND = 0.15  # of each start force: "leaned on" within this share of the plan's force
LEAN_BAND_MIN_N = 10.0  # ... or within this many newtons, where that is wider
LEAN_HOLD_S = 0.5  # and held there on every fresh sample for this long


@dataclass(frozen=True)
class _Target:
    """A keyframe's chest and vertical foot forces, and the band about each."""

    chest_n: float
    foot_y_n: float

    @classmethod
    def of(cls, forces: ComfortForces) -> Self:
        return cls(forces.chest_n, forces.foot_y_n)

    def band_n(self, force_n: float) -> float:
        return max(LEAN_BAND * abs(force_n), LEAN_BAND_MIN_N)


@dataclass(frozen=True)
class LeanTarget(_Target):
    """What "leaned on" means for one lift: the start's chest and vertical foot forces."""

    def within(self, state: RobotState) -> bool:
        return abs(state.chest_n - self.chest_n) <= self.band_n(self.chest_n) and abs(
            state.foot_y_n - self.foot_y_n
        ) <= self.band_n(self.foot_y_n)

    def describe(self) -> str:
        return (
            f"chest {self.chest_n:.0f} ± {self.band_n(self.chest_n):.0f} N and foot "
            f"{self.foot_y_n:.0f} ± {self.band_n(self.foot_y_n):.0f} N"
        )


@dataclass(frozen=True)
class SitBackTarget(_Target):
    """What "sat back" means at a lowering's end: the holder and the pedal carry at most the
    band of the lowering's last keyframe forces."""

    def within(self, state: RobotState) -> bool:
        return state.chest_n <= self.band_n(self.chest_n) and state.foot_y_n <= self.band_n(
            self.foot_y_n
        )

    def describe(self) -> str:
        return (
            f"chest at most {self.band_n(self.chest_n):.0f} N and foot at most "
            f"{self.band_n(self.foot_y_n):.0f} N"
        )


class LeanJudge:
    """Whether the person has leaned on (or sat back), one sample at a time (session time in
    seconds)."""

    def __init__(self, target: LeanTarget | SitBackTarget, begin_s: float = -LEAN_PHASE_S) -> None:
        self.target = target
        self.begin_s = begin_s
        self.since_s: float | None = None  # in the band, fresh sample after fresh sample, since
        self.last_seq: int | None = None
        self.last: RobotState | None = None

    def update(self, t_s: float, state: RobotState) -> bool:
        """Take the cycle's sample: True once the person has leaned on (held in the band for
        LEAN_HOLD_S). A sample that is not fresh neither counts nor resets."""
        self.last = state
        if state.seq == self.last_seq:
            return False
        self.last_seq = state.seq
        if not self.target.within(state):
            self.since_s = None
            return False
        if self.since_s is None:
            self.since_s = t_s
        return t_s - self.since_s >= LEAN_HOLD_S - 1e-9

    def took_s(self, t_s: float) -> float:
        return t_s - self.begin_s

    def not_leaned(self) -> str:
        """Why the phase ended without the lift: the person did not lean on in time."""
        t = self.target
        seen = (
            f"chest {self.last.chest_n:.1f} N, foot {self.last.foot_y_n:.1f} N"
            if self.last is not None
            else "no sample"
        )
        return (
            f"the person did not lean on within {LEAN_PHASE_S:g} s ({seen}; leaning on is "
            f"{t.describe()}): nothing was lifted; the holder rests at the chest"
        )
