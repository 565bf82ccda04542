"""Keyframes, Hermite interpolation and robot limits (liftcli.mechanics.trajectory).

trajectory.py evaluates the Hermite basis with numpy (scipy.interpolate is too slow to import
for ``trajectory generate``); scipy is the reference here.
"""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import numpy as np
import pytest
from conftest import subject_forces, subject_profile
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from scipy.interpolate import CubicHermiteSpline, PchipInterpolator

from liftcli.errors import LimitViolationError
from liftcli.mechanics.trajectory import (
    Trajectory,
    build_trajectory,
    generate,
    hermite_eval,
    knot_times_s,
    limit_violations,
    pchip_knot_velocities,
)
from liftcli.robotconfig import AXES, load_robot_config

ROBOT = load_robot_config()
PROPERTY = settings(max_examples=200, deadline=None)


@pytest.fixture(scope="module")
def demo_trajectory() -> Trajectory:
    """Subject 3's 26 s lift (the demo profile's body), default robot."""
    return build_trajectory(subject_profile(3), subject_forces(3), ROBOT)


@st.composite
def knots(draw: st.DrawFn, min_size: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """Random knot times (strictly increasing) and values (n, 3), flat runs included."""
    n = draw(st.integers(min_size, 8))
    gaps = draw(hnp.arrays(float, n - 1, elements=st.floats(0.05, 20.0)))
    t0 = draw(st.floats(0.0, 10.0))
    t = t0 + np.concatenate([[0.0], np.cumsum(gaps)])
    # Values on a nanometre grid: differences are 0 or physical, never subnormal.
    value = st.one_of(st.floats(-2.0, 2.0).map(lambda v: round(v, 9)), st.sampled_from([0.0, 1.0]))
    y = draw(hnp.arrays(float, (n, 3), elements=value))
    return t, y


def _dense(t: np.ndarray, per_segment: int = 50) -> np.ndarray:
    parts = [np.linspace(a, b, per_segment, endpoint=False) for a, b in itertools.pairwise(t)]
    return np.concatenate([*parts, t[-1:]])


# ---------------------------------------------------------------------------------------------
# Against scipy.


def _assert_matches_scipy(t: np.ndarray, y: np.ndarray, dy: np.ndarray) -> None:
    ref = CubicHermiteSpline(t, y, dy, axis=0)
    ts = _dense(t)
    pos, vel, acc = hermite_eval(t, y, dy, ts)
    scale = 1.0 + float(np.max(np.abs(y)))
    h_min = float(np.min(np.diff(t)))
    np.testing.assert_allclose(pos, ref(ts), rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(vel, ref(ts, 1), rtol=0, atol=1e-12 * scale / h_min)
    np.testing.assert_allclose(acc, ref(ts, 2), rtol=0, atol=1e-12 * scale / h_min**2)


def test_hermite_matches_scipy(demo_trajectory: Trajectory) -> None:
    """trajectory.evaluate equals scipy's CubicHermiteSpline on the same knot data."""
    tr = demo_trajectory
    ref = CubicHermiteSpline(tr.knot_times_s, tr.knot_values, tr.knot_velocities, axis=0)
    ts = np.linspace(0.0, tr.duration_s, 2601)
    pos, vel, acc = tr.evaluate(ts)
    np.testing.assert_allclose(pos, ref(ts), rtol=0, atol=1e-12)
    np.testing.assert_allclose(vel, ref(ts, 1), rtol=0, atol=1e-12)
    np.testing.assert_allclose(acc, ref(ts, 2), rtol=0, atol=1e-12)
    _assert_matches_scipy(tr.knot_times_s, tr.knot_values, tr.knot_velocities)


@pytest.mark.slow
@PROPERTY
@given(data=knots(), velocities=st.data())
def test_hermite_matches_scipy_random_knots(
    data: tuple[np.ndarray, np.ndarray], velocities: st.DataObject
) -> None:
    t, y = data
    dy = velocities.draw(hnp.arrays(float, y.shape, elements=st.floats(-1.0, 1.0)))
    _assert_matches_scipy(t, y, dy)


@pytest.mark.slow
@PROPERTY
@given(data=knots(min_size=3))
def test_knot_velocities_match_scipy_pchip_interior(data: tuple[np.ndarray, np.ndarray]) -> None:
    """Interior knot velocities are scipy's PCHIP derivatives; the two ends are exactly 0."""
    t, y = data
    d = pchip_knot_velocities(t, y)
    ref = PchipInterpolator(t, y, axis=0).derivative()(t[1:-1])
    np.testing.assert_allclose(d[1:-1], ref, rtol=1e-12, atol=1e-12)
    assert np.all(d[0] == 0.0)
    assert np.all(d[-1] == 0.0)


def test_knot_velocities_match_scipy_pchip_interior_table5(demo_trajectory: Trajectory) -> None:
    tr = demo_trajectory
    ref = PchipInterpolator(tr.knot_times_s, tr.knot_values, axis=0).derivative()
    np.testing.assert_allclose(
        tr.knot_velocities[1:-1], ref(tr.knot_times_s[1:-1]), rtol=1e-12, atol=1e-15
    )
    assert np.all(tr.knot_velocities[[0, -1]] == 0.0)
    assert np.any(tr.knot_velocities[1:-1] != 0.0)  # the interior is not trivially at rest


# ---------------------------------------------------------------------------------------------
# Properties of the interpolation (random keyframes, PCHIP knot velocities as liftcli uses).


@pytest.mark.slow
@PROPERTY
@given(data=knots())
def test_passes_through_keyframes(data: tuple[np.ndarray, np.ndarray]) -> None:
    t, y = data
    pos, _, _ = hermite_eval(t, y, pchip_knot_velocities(t, y), t)
    np.testing.assert_allclose(pos, y, rtol=0, atol=1e-12)


@pytest.mark.slow
@PROPERTY
@given(data=knots())
def test_rest_to_rest(data: tuple[np.ndarray, np.ndarray]) -> None:
    t, y = data
    _, vel, _ = hermite_eval(t, y, pchip_knot_velocities(t, y), np.array([t[0], t[-1]]))
    assert np.all(np.abs(vel) <= 1e-12)


@pytest.mark.slow
@PROPERTY
@given(data=knots(min_size=3))
def test_velocity_continuous_at_knots(data: tuple[np.ndarray, np.ndarray]) -> None:
    """At each interior knot the velocity just left of it equals the velocity at it."""
    t, y = data
    d = pchip_knot_velocities(t, y)
    inner = t[1:-1]
    _, v_right, _ = hermite_eval(t, y, d, inner)
    _, v_left, _ = hermite_eval(t, y, d, np.nextafter(inner, -np.inf))
    np.testing.assert_allclose(v_left, v_right, rtol=0, atol=1e-9)
    np.testing.assert_allclose(v_right, d[1:-1], rtol=0, atol=1e-12)


@pytest.mark.slow
@PROPERTY
@given(data=knots())
def test_no_overshoot_between_keyframes(data: tuple[np.ndarray, np.ndarray]) -> None:
    """Dense samples of each segment stay between that segment's two keyframe values."""
    t, y = data
    d = pchip_knot_velocities(t, y)
    for i in range(len(t) - 1):
        ts = np.linspace(t[i], t[i + 1], 201)
        pos, _, _ = hermite_eval(t, y, d, ts)
        lo = np.minimum(y[i], y[i + 1]) - 1e-12
        hi = np.maximum(y[i], y[i + 1]) + 1e-12
        assert np.all(pos >= lo) and np.all(pos <= hi), i


def test_properties_hold_on_the_table5_lifts() -> None:
    for subject in (1, 2, 3):
        tr = build_trajectory(subject_profile(subject), subject_forces(subject), ROBOT)
        pos, vel, _ = tr.evaluate(tr.knot_times_s)
        np.testing.assert_allclose(pos, tr.knot_values, rtol=0, atol=1e-12)
        assert np.all(vel[[0, -1]] == 0.0)
        for i in range(4):
            seg, _, _ = tr.evaluate(np.linspace(tr.knot_times_s[i], tr.knot_times_s[i + 1], 301))
            lo = np.minimum(tr.knot_values[i], tr.knot_values[i + 1]) - 1e-12
            hi = np.maximum(tr.knot_values[i], tr.knot_values[i + 1]) + 1e-12
            assert np.all((seg >= lo) & (seg <= hi))


# ---------------------------------------------------------------------------------------------
# Knot times and the sample grid.


@pytest.mark.parametrize("duration_s", [26.0, 13.0, 52.0, 30.0, 5.0, 600.0])
def test_knot_times_scale_with_duration(duration_s: float) -> None:
    want = [t * duration_s / 26.0 for t in (0.0, 5.0, 10.0, 18.0, 26.0)]
    np.testing.assert_allclose(knot_times_s(duration_s), want, rtol=1e-15, atol=0)
    assert knot_times_s(duration_s)[-1] == duration_s
    tr = build_trajectory(subject_profile(3), subject_forces(3), ROBOT, duration_s)
    np.testing.assert_allclose(tr.knot_times_s, want, rtol=1e-15, atol=0)
    assert tr.duration_s == duration_s


@pytest.mark.parametrize(
    ("duration_s", "rate_hz", "count"),
    [
        (26.0, 100.0, 2601),
        (26.0, 10.0, 261),
        (26.0, 1.0, 27),
        (52.0, 50.0, 2601),
        (26.0, 1000.0, 26001),
    ],
)
def test_sample_grid(duration_s: float, rate_hz: float, count: int) -> None:
    tr, samples = generate(subject_profile(3), subject_forces(3), ROBOT, duration_s, rate_hz)
    assert samples.t_s.shape == (count,)
    assert samples.position.shape == (count, 3)
    assert samples.velocity.shape == (count, 3)
    assert samples.t_s[0] == 0.0
    assert samples.t_s[-1] == duration_s
    np.testing.assert_allclose(np.diff(samples.t_s), 1.0 / rate_hz, rtol=1e-9)
    pos, vel, _ = tr.evaluate(samples.t_s)
    np.testing.assert_array_equal(samples.position, pos)
    np.testing.assert_array_equal(samples.velocity, vel)


def test_sample_grid_keeps_the_rate_when_periods_do_not_divide_the_lift() -> None:
    """26 s at 3.3 Hz: samples every 1/3.3 s, then one last sample at 26 s (at rest)."""
    _, samples = generate(subject_profile(3), subject_forces(3), ROBOT, 26.0, 3.3)
    steps = np.diff(samples.t_s)
    np.testing.assert_allclose(steps[:-1], 1.0 / 3.3, rtol=1e-9)
    assert 0 < steps[-1] < 1.0 / 3.3
    assert samples.t_s[-1] == 26.0
    np.testing.assert_allclose(samples.velocity[-1], 0.0, atol=1e-12)


# ---------------------------------------------------------------------------------------------
# Robot limits.


def _dense_extremes(tr: Trajectory) -> tuple[np.ndarray, np.ndarray]:
    """Max |velocity| and |acceleration| per axis, sampled at 1 kHz."""
    ts = np.linspace(0.0, tr.duration_s, int(tr.duration_s * 1000) + 1)
    _, vel, acc = tr.evaluate(ts)
    return np.max(np.abs(vel), axis=0), np.max(np.abs(acc), axis=0)


def _tiny_limits_config(path: Path) -> Path:
    path.write_text(
        "\n".join(
            f"[axes.{axis}]\n{speed} = 1e-9\n{accel} = 1e-9\n"
            for axis, speed, accel in (
                ("x", "max_speed_m_s", "max_accel_m_s2"),
                ("y", "max_speed_m_s", "max_accel_m_s2"),
                ("alpha", "max_speed_deg_s", "max_accel_deg_s2"),
            )
        ),
        encoding="utf-8",
    )
    return path


def test_limit_violation_names_axis_time_value_limit(
    tmp_path: Path, demo_trajectory: Trajectory
) -> None:
    tr = demo_trajectory
    assert limit_violations(tr, ROBOT) == []  # the demo lift fits the default robot
    max_speed, max_accel = _dense_extremes(tr)

    # A robot whose y axis is half as fast as this lift needs.
    limit_mm_s = round(max_speed[1] * 1000 / 2, 1)
    config = tmp_path / "slow_y.toml"
    config.write_text(f"[axes.y]\nmax_speed_m_s = {limit_mm_s / 1000}\n", encoding="utf-8")
    slow = load_robot_config(config)
    with pytest.raises(LimitViolationError) as info:
        generate(tr.profile, tr.forces, slow)
    message = str(info.value)
    (v,) = [v for v in limit_violations(tr, slow) if v.axis == "y"]
    assert v.quantity == "speed"
    assert message.startswith("axis y: speed ")
    assert f"{v.value * 1000:.1f} mm/s" in message
    assert f"at t = {v.t_s:.2f} s" in message
    assert f"limit {limit_mm_s:.1f} mm/s" in message
    assert 0.0 < v.t_s < tr.duration_s

    # Exact checks against 1 kHz sampling: every axis, speed and acceleration.
    tiny = load_robot_config(_tiny_limits_config(tmp_path / "tiny.toml"))
    found = {(v.axis, v.quantity): v for v in limit_violations(tr, tiny)}
    for j, axis in enumerate(AXES):
        for quantity, sampled in (("speed", max_speed[j]), ("acceleration", max_accel[j])):
            v = found[(axis, quantity)]
            assert sampled <= v.value * (1 + 1e-12), (axis, quantity)
            assert sampled >= 0.99 * v.value, (axis, quantity)
            _, vel, acc = tr.evaluate(np.array([v.t_s]))
            at_reported = abs((vel if quantity == "speed" else acc)[0, j])
            assert at_reported == pytest.approx(v.value, rel=1e-9)

    # An axis range: x may not reach the lift's furthest keyframe.
    x_max = float(np.max(tr.knot_values[:, 0]))
    k = int(np.argmax(tr.knot_values[:, 0]))
    config = tmp_path / "short_x.toml"
    config.write_text(f"[axes.x]\nmax_m = {x_max - 0.01}\n", encoding="utf-8")
    with pytest.raises(LimitViolationError, match=r"^axis x: position ") as info:
        generate(tr.profile, tr.forces, load_robot_config(config))
    assert f"{x_max * 1000:.1f} mm at t = {tr.knot_times_s[k]:.2f} s" in str(info.value)
    assert f"limit {(x_max - 0.01) * 1000:.1f} mm" in str(info.value)


def test_limit_violation_alpha_in_degrees(tmp_path: Path, demo_trajectory: Trajectory) -> None:
    tr = demo_trajectory
    _, max_accel = _dense_extremes(tr)
    limit_deg = math.degrees(max_accel[2]) / 3
    config = tmp_path / "stiff_alpha.toml"
    config.write_text(f"[axes.alpha]\nmax_accel_deg_s2 = {limit_deg}\n", encoding="utf-8")
    with pytest.raises(LimitViolationError, match=r"^axis alpha: acceleration ") as info:
        generate(tr.profile, tr.forces, load_robot_config(config))
    assert f"limit {limit_deg:.1f} deg/s^2" in str(info.value)
