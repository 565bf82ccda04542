"""Each phase's monitor limits (liftcli/session/phase_limits.py): what every phase keeps from
the session's own limits, and what it changes, with the reason each change has."""

from __future__ import annotations

import math

import pytest

from liftcli.robotconfig import ApproachLimits
from liftcli.session.phase_limits import PhaseLimits
from liftcli.session.safety import NEGATIVE_TOLERANCE_N, SafetyLimits

SESSION = SafetyLimits(chest_n=350.0, armpit_n=60.0, chest_floor_n=80.0, floor_arm_s=1.5)
AP = ApproachLimits()


@pytest.fixture
def phases() -> PhaseLimits:
    return PhaseLimits.of(SESSION, AP)


def test_every_phase_keeps_the_sessions_tracking_and_staleness(phases: PhaseLimits) -> None:
    for limits in (phases.approach, phases.go, phases.lean, phases.lift, phases.sit_back):
        assert limits.tracking_m == SESSION.tracking_m
        assert limits.tracking_rad == SESSION.tracking_rad
        assert limits.stale_after_s == SESSION.stale_after_s
        assert limits.period_s == SESSION.period_s


def test_before_the_go_the_approachs_force_limits_hold(phases: PhaseLimits) -> None:
    for limits in (phases.approach, phases.go):
        assert (limits.chest_n, limits.armpit_n) == (AP.max_chest_n, AP.max_armpit_n)
    assert phases.approach.chest_floor_n == -NEGATIVE_TOLERANCE_N  # no contact yet
    assert phases.go.chest_floor_n == AP.contact_floor_n  # the contact must hold


def test_with_the_person_on_the_holder_the_lifts_force_limits_hold(phases: PhaseLimits) -> None:
    for limits in (phases.lean, phases.lift, phases.sit_back):
        assert (limits.chest_n, limits.armpit_n) == (SESSION.chest_n, SESSION.armpit_n)
    # leaning on: the contact's floor, not yet the lift's
    assert (phases.lean.chest_floor_n, phases.lean.floor_arm_s) == (AP.contact_floor_n, 0.0)
    # the lift: its own floor, armed from its first sample
    assert (phases.lift.chest_floor_n, phases.lift.floor_arm_s) == (SESSION.chest_floor_n, 0.0)
    assert phases.lift.contact_floor_n == min(AP.contact_floor_n, SESSION.chest_floor_n)
    # sitting back: the chest leaves the holder by design, no floor ever arms
    assert phases.sit_back.chest_floor_n == -NEGATIVE_TOLERANCE_N
    assert phases.sit_back.contact_floor_n == -NEGATIVE_TOLERANCE_N
    assert phases.sit_back.floor_arm_s == math.inf


def test_a_person_resting_on_the_holder_is_watched_in_the_go_as_leaning_on(
    phases: PhaseLimits,
) -> None:
    resting = phases.resting()
    assert resting.go == phases.lean
    assert resting.go.chest_n == SESSION.chest_n  # their whole lean is on the holder
    assert (resting.approach, resting.lean, resting.lift) == (
        phases.approach,
        phases.lean,
        phases.lift,
    )
