"""The safety monitor: every reason to stop trips, in order, and nothing else does; limits
derived from the predicted comfort forces; the compliant controller stays in its bounds."""

from __future__ import annotations

import copy
import dataclasses
import functools
import math
from pathlib import Path

import pytest
from conftest import demo_plan
from hypothesis import given, settings
from hypothesis import strategies as st

from liftcli.errors import InputError
from liftcli.mechanics.statics import ComfortForces
from liftcli.robot.interface import Flag, RobotState, Setpoint
from liftcli.robot.person import PersonModel
from liftcli.session.controller import ALPHA_OFFSET_BOUND_RAD, OFFSET_RATE_RAD_S, Controller
from liftcli.session.safety import (
    ARMPIT_LIMIT_MARGIN_N,
    STALE_AFTER_S,
    SafetyLimits,
    SafetyMonitor,
    default_limits,
)
from liftcli.session.vocabulary import TripCode

LIMITS = SafetyLimits(chest_n=400.0, armpit_n=50.0)
SP = Setpoint(1.0, 0.5, 1.2, 0.45)
OK_FLAGS = int(Flag.CONNECTED | Flag.TARED | Flag.ENABLED)


@functools.cache
def compliant() -> Controller:
    """The compliant controller of the demo's lift, built once (the tables are shared)."""
    demo = demo_plan()
    return Controller(PersonModel(demo.trajectory, demo.robot), "compliant")


def state(seq: int = 1, **changes: float) -> RobotState:
    base = RobotState(
        seq=seq,
        t_s=1.0,
        x_m=0.5,
        y_m=1.2,
        alpha_rad=0.45,
        vx_m_s=0.0,
        vy_m_s=0.0,
        valpha_rad_s=0.0,
        chest_n=260.0,
        armpit_n=15.0,
        foot_x_n=5.0,
        foot_y_n=80.0,
        flags=OK_FLAGS,
    )
    return dataclasses.replace(base, **changes)  # type: ignore[arg-type]


def test_a_healthy_sample_passes() -> None:
    assert SafetyMonitor(LIMITS).check(state(), SP) is None


@pytest.mark.parametrize(
    ("changes", "code"),
    [
        ({"chest_n": 401.0}, "chest-force"),
        ({"chest_n": math.nan}, "sensor-fault"),
        ({"armpit_n": 50.5}, "armpit-force"),
        ({"x_m": 0.5 + 0.016}, "tracking-error"),
        ({"y_m": 1.2 - 0.016}, "tracking-error"),
        ({"alpha_rad": 0.45 + math.radians(2.1)}, "tracking-error"),
        ({"flags": OK_FLAGS | int(Flag.FAULT)}, "robot-fault"),
        ({"flags": OK_FLAGS | int(Flag.POSE_INFEASIBLE)}, "pose-infeasible"),
    ],
)
def test_each_limit_trips_with_its_reason(changes: dict[str, float], code: str) -> None:
    trip = SafetyMonitor(LIMITS).check(state(**changes), SP)
    assert trip is not None and trip.code == code


@pytest.mark.parametrize("field", ["chest_n", "armpit_n", "foot_x_n", "foot_y_n"])
@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
def test_a_force_that_is_not_a_number_is_a_sensor_fault_never_above_a_limit(
    field: str, value: float
) -> None:
    trip = SafetyMonitor(LIMITS).check(state(**{field: value}), SP)
    assert trip is not None and trip.code is TripCode.SENSOR_FAULT
    assert "is not a number" in trip.message and "limit" not in trip.message
    # The force check on its own says the same (never "chest force nan N is above its limit").
    if field in ("chest_n", "armpit_n"):
        alone = SafetyMonitor(LIMITS)._forces(state(**{field: value}), 1.0)
        assert alone is not None and alone.code is TripCode.SENSOR_FAULT
        assert "limit" not in alone.message


@pytest.mark.parametrize(
    "changes",
    [
        {"chest_n": 399.0},
        {"armpit_n": 49.0},
        {"x_m": 0.514},
        {"alpha_rad": 0.45 + math.radians(1.9)},
    ],
)
def test_just_inside_the_limits_does_not_trip(changes: dict[str, float]) -> None:
    assert SafetyMonitor(LIMITS).check(state(**changes), SP) is None


def test_stale_data_is_decided_by_time_not_by_cycles() -> None:
    """No fresh sample for STALE_AFTER_S of the host's time trips; a late loop that reads the
    same sample again a moment later does not (cycles are not time)."""
    monitor = SafetyMonitor(LIMITS)
    assert monitor.check(state(seq=5), SP, now_s=0.0) is None
    # Ten quick re-reads of the same sample, all within the bound: a late loop catching up.
    for k in range(10):
        assert monitor.check(state(seq=5), SP, now_s=0.001 * k) is None
    assert monitor.check(state(seq=5), SP, now_s=STALE_AFTER_S - 0.001) is None
    trip = monitor.check(state(seq=5), SP, now_s=STALE_AFTER_S)
    assert trip is not None and trip.code == "stale-sensors"
    assert "50 ms" in trip.message
    # A fresh sample in between restarts the clock.
    monitor = SafetyMonitor(LIMITS)
    for seq, t in ((1, 0.0), (1, 0.04), (2, 0.045), (2, 0.09)):
        assert monitor.check(state(seq=seq), SP, now_s=t) is None


def test_stale_bound_is_at_least_two_and_a_half_periods_at_slow_rates() -> None:
    assert LIMITS.for_rate(100.0).stale_after_s == pytest.approx(STALE_AFTER_S)
    assert LIMITS.for_rate(20.0).stale_after_s == pytest.approx(0.125)


def test_abort_and_io_error_come_first() -> None:
    bad = state(chest_n=900.0)
    trip = SafetyMonitor(LIMITS).check(bad, SP, abort="SIGTERM", io_error="disk full")
    assert trip is not None and trip.code == "operator-abort" and "SIGTERM" in trip.message
    trip = SafetyMonitor(LIMITS).check(bad, SP, io_error="disk full")
    assert trip is not None and trip.code == "io-error" and "disk full" in trip.message


def test_a_force_near_its_limit_warns_once() -> None:
    monitor = SafetyMonitor(LIMITS)
    assert monitor.check(state(chest_n=330.0), SP) is None
    assert len(monitor.warnings) == 1 and "chest" in monitor.warnings[0]
    monitor.check(state(seq=2, chest_n=340.0), SP)
    assert monitor.warnings == []


def test_default_limits_come_from_the_predicted_comfort_forces() -> None:
    forces = demo_plan().trajectory.forces
    limits = default_limits(forces)
    assert limits.chest_n == pytest.approx(1.5 * max(f.chest_n for f in forces))
    max_armpit = max(f.armpit_n for f in forces)
    assert limits.armpit_n == pytest.approx(max_armpit + ARMPIT_LIMIT_MARGIN_N)
    assert limits.chest_floor_n == pytest.approx(0.5 * min(f.chest_n for f in forces))
    big = (ComfortForces(300.0, 100.0, 5.0, 80.0),) * 5
    assert default_limits(big).armpit_n == pytest.approx(150.0)  # the factor wins


def test_overridden_limits_must_clear_the_plan() -> None:
    forces = demo_plan().trajectory.forces
    assert default_limits(forces, chest_n=500.0).chest_n == 500.0
    with pytest.raises(InputError, match="not above the largest predicted"):
        default_limits(forces, chest_n=200.0)
    with pytest.raises(InputError, match="positive"):
        default_limits(forces, armpit_n=-1.0)


# -- the compliant controller --------------------------------------------------------------------


@settings(max_examples=25, deadline=None)
@given(st.lists(st.floats(-400.0, 400.0), min_size=5, max_size=60))
def test_compliant_offset_stays_bounded_and_rate_limited(errors: list[float]) -> None:
    demo = demo_plan()
    person = PersonModel(demo.trajectory, demo.robot)
    ctl = copy.copy(compliant())  # the tables are shared, the state is the copy's own
    previous = 0.0
    for k, err in enumerate(errors):
        t = 3.0 + 0.01 * k
        step = ctl.step(t, state(seq=k, chest_n=person.predicted_chest_n(t) + err))
        assert abs(step.alpha_offset_rad) <= ALPHA_OFFSET_BOUND_RAD + 1e-12
        lo, hi = ctl.offset_range_rad(t)
        assert lo - 1e-12 <= step.alpha_offset_rad <= hi + 1e-12
        assert abs(step.alpha_offset_rad - previous) <= OFFSET_RATE_RAD_S * 0.01 + 1e-12
        ref, _, _ = demo.trajectory.evaluate(t)
        assert step.setpoint.alpha_rad == pytest.approx(ref[2] + step.alpha_offset_rad)
        previous = step.alpha_offset_rad


def test_compliant_offset_pushes_the_chest_force_toward_the_prediction() -> None:
    demo = demo_plan()
    person = PersonModel(demo.trajectory, demo.robot)
    for sign in (+1.0, -1.0):
        ctl = Controller(person, "compliant")
        for k in range(300):
            t = 15.0 + 0.01 * k  # late in the lift both directions are open
            step = ctl.step(t, state(seq=k, chest_n=person.predicted_chest_n(t) + sign * 30.0))
        # The model's slope says which way the angle moves the force; the offset goes the
        # way that reduces the error.
        assert sign * step.alpha_offset_rad * ctl.slope_n_per_rad(t) < 0


def test_position_control_follows_the_reference_exactly() -> None:
    demo = demo_plan()
    ctl = Controller(PersonModel(demo.trajectory, demo.robot), "position")
    for t in (0.0, 4.2, 13.0, 26.0):
        step = ctl.step(t, state(chest_n=999.0))
        pos, _vel, _ = demo.trajectory.evaluate(t)
        assert step.setpoint.position() == pytest.approx(tuple(pos))
        assert step.alpha_offset_rad == 0.0
    assert ctl.step(26.0, None).setpoint.velocity() == (0.0, 0.0, 0.0)


@given(st.floats(-300, 600), st.floats(-100, 200), st.floats(-200, 200), st.floats(-300, 600))
def test_the_mocks_pads_push_and_never_pull(
    chest_n: float, armpit_n: float, foot_x_n: float, foot_y_n: float
) -> None:
    from liftcli.robot.person import pushed_only

    given_forces = ComfortForces(chest_n, armpit_n, foot_x_n, foot_y_n)
    carried = pushed_only(given_forces)
    assert carried.chest_n == max(chest_n, 0.0) and carried.armpit_n == max(armpit_n, 0.0)
    assert carried.foot_y_n == max(foot_y_n, 0.0)
    # the pedal's friction has both signs, and none once the foot leaves the pedal
    assert carried.foot_x_n == (foot_x_n if foot_y_n >= 0.0 else 0.0)
    if min(chest_n, armpit_n, foot_y_n) >= 0.0:
        assert carried is given_forces


@pytest.mark.slow  # two whole sessions
@pytest.mark.parametrize("lower", [False, True], ids=["lift", "lowering"])
def test_a_tall_light_person_is_lifted_and_lowered_under_compliant_control(
    lower: bool, tmp_path: Path
) -> None:
    """1820 mm and 58 kg, a corner of the force model's range, with its own forces: the
    compliant controller's alpha offset tilts the holder where the four-link statics asks the
    armpit pad to pull (-4 N). Before the pads pushed only, the lift stopped at 2.71 s on
    "armpit force reads -5.4 N: a force sensor cannot pull (broken sensor ...)", and the
    lowering at about 23.2 s; 4 of 24 random in-range people were stopped that way."""
    from liftcli.profiles import make_profile, save_profile
    from liftcli.session.request import SessionRequest
    from liftcli.session.runner import run_session

    save_profile(make_profile("tall", 1820, 58), tmp_path)
    result = run_session(
        SessionRequest("tall", profiles_folder=tmp_path, speed="max", control="compliant",
                       lower=lower, seed=0, out=tmp_path / "s.mcap")
    )  # fmt: skip
    assert result.outcome == "completed", result.reason


def _lift_chest_error_rms(mode: str, hand_support_scale: float) -> float:
    demo = demo_plan()
    import numpy as np

    from liftcli.robot.mock import MockRobot
    from liftcli.session.clock import SimulatedClock

    planner = PersonModel(demo.trajectory, demo.robot)
    person = PersonModel(demo.trajectory, demo.robot, hand_support_scale=hand_support_scale)
    clock = SimulatedClock()
    robot = MockRobot(demo.robot, person, clock.now_s)
    robot.connect()
    robot.tare()
    robot.enable()
    ctl = Controller(planner, mode)
    errors = []
    for k in range(2601):
        t = k * 0.01
        clock.wait_until_ns(k * 10_000_000)
        st = robot.read_state()
        assert not st.has(Flag.POSE_INFEASIBLE)
        errors.append(st.chest_n - planner.predicted_chest_n(t))
        robot.command(ctl.step(t, st).setpoint)
    return float(np.sqrt(np.mean(np.square(errors))))


@pytest.mark.slow
@pytest.mark.parametrize("hand_support_scale", [0.5, 1.5])
def test_compliant_control_brings_the_chest_force_closer_to_the_prediction(
    hand_support_scale: float,
) -> None:
    """A care-receiver whose hands carry half (or 1.5 x) the modelled share loads the chest
    about 28 N more (less) than predicted. Measured RMS chest errors, position -> compliant:
    0.5 x: 28.5 -> 24.4 N; 1.5 x: 26.5 -> 22.7 N (5 deg of correction against a slope of
    about 1 N/deg late in the lift, and no lowering where the knee is nearly straight)."""
    position = _lift_chest_error_rms("position", hand_support_scale)
    compliant = _lift_chest_error_rms("compliant", hand_support_scale)
    assert compliant < 0.92 * position
