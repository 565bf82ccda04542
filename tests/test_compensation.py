"""Compensation (Eq. 12) against the paper's Tables 2 and 3, and what liftcli does beyond them.

Table 2 is written out here again rather than imported, so a typo in compensation.py's copy
fails these tests.
"""

from __future__ import annotations

import math

import pytest
from conftest import SUBJECTS, subject_forces, subject_profile

from liftcli.mechanics import compensation
from liftcli.mechanics.compensation import compensation_at, lambda_at, mu_at, mu_table3_as_printed
from liftcli.mechanics.trajectory import build_trajectory
from liftcli.robotconfig import load_robot_config

# Table 2, as published: time (s) -> (lambda, mu); delta = 21.4 for every posture.
TABLE2 = {0.0: (0.789, 1.275), 5.0: (0.759, 1.375), 10.0: (0.719, 1.45), 18.0: (0.679, 1.25)}
ROBOT = load_robot_config()


@pytest.mark.parametrize("t_s", sorted(TABLE2))
def test_lambda_fit_matches_table2(t_s: float) -> None:
    """Table 3's linear lambda reproduces Table 2 within 0.01 at every tabulated time."""
    assert abs(lambda_at(t_s) - TABLE2[t_s][0]) <= 0.01
    assert lambda_at(t_s) == pytest.approx(-5.8e-3 * t_s + 0.7853, abs=1e-15)


def test_mu_quartic_misprint() -> None:
    """The printed quartic fits Table 2 at 0 and 5 s only; it is off by > 0.5 at 18 s."""
    assert mu_table3_as_printed(0.0) == pytest.approx(TABLE2[0.0][1], abs=0.01)
    assert mu_table3_as_printed(5.0) == pytest.approx(TABLE2[5.0][1], abs=0.01)
    assert abs(mu_table3_as_printed(10.0) - TABLE2[10.0][1]) > 0.05
    assert abs(mu_table3_as_printed(18.0) - TABLE2[18.0][1]) > 0.5
    assert mu_table3_as_printed(26.0) == pytest.approx(4.3, abs=0.05)
    # The coefficients kept in compensation.py are the printed ones.
    t = 7.0
    printed = 2e-5 * t**4 - 0.6e-3 * t**3 + 6.5e-3 * t**2 + 1.7e-3 * t + 1.275
    assert mu_table3_as_printed(t) == pytest.approx(printed, rel=1e-12)


def test_mu_follows_table2() -> None:
    """mu is Table 2 exactly at its times, linear between them, held at 1.25 after 18 s."""
    for t_s, (_, mu) in TABLE2.items():
        assert mu_at(t_s) == mu
    assert mu_at(2.5) == pytest.approx((1.275 + 1.375) / 2, abs=1e-12)
    assert mu_at(14.0) == pytest.approx((1.45 + 1.25) / 2, abs=1e-12)
    for t_s in (18.0, 20.0, 22.5, 26.0):
        assert mu_at(t_s) == 1.25
    lo, hi = min(mu for _, mu in TABLE2.values()), max(mu for _, mu in TABLE2.values())
    for i in range(0, 261):
        assert lo <= mu_at(i / 10) <= hi  # never the quartic's 4.3


def test_delta_in_degrees() -> None:
    """delta = 21.4 deg is added to the statics angle; the result is a plausible 20-60 deg."""
    comp = compensation_at(10.0, 26.0)
    assert comp.delta_deg == pytest.approx(21.4, abs=1e-12)
    assert comp.delta_rad == pytest.approx(math.radians(21.4), abs=1e-15)
    for subject in SUBJECTS:
        traj = build_trajectory(subject_profile(subject), subject_forces(subject), ROBOT)
        for k in traj.keyframes:
            assert k.alpha_rad == pytest.approx(k.raw.alpha_rad + math.radians(21.4), abs=1e-15)
            assert 20.0 <= k.alpha_deg <= 60.0
            # Read as radians, delta would put the holder past a full turn.
            assert k.raw.alpha_deg + math.degrees(21.4) > 360.0


def test_fifth_posture_values() -> None:
    comp = compensation_at(26.0, 26.0)
    assert comp.lambda_ == pytest.approx(0.6345, abs=1e-12)
    assert comp.mu == 1.25
    traj = build_trajectory(subject_profile(3), subject_forces(3), ROBOT)
    last = traj.keyframes[4]
    assert last.t_s == 26.0
    assert last.compensation.lambda_ == pytest.approx(0.6345, abs=1e-12)
    assert last.x_m == pytest.approx(0.6345 * last.raw.x_m, abs=1e-15)
    assert last.y_m == pytest.approx(1.25 * last.raw.y_m, abs=1e-15)


def test_compensation_scales_with_duration() -> None:
    """A 52 s lift applies at 2t the factors a 26 s lift applies at t."""
    for t_s in (0.0, 3.0, 5.0, 10.0, 13.7, 18.0, 26.0):
        assert compensation_at(2 * t_s, 52.0) == compensation_at(t_s, 26.0)
    assert compensation.PAPER_DURATION_S == 26.0
    short = build_trajectory(subject_profile(3), subject_forces(3), ROBOT, 26.0)
    long = build_trajectory(subject_profile(3), subject_forces(3), ROBOT, 52.0)
    for a, b in zip(short.keyframes, long.keyframes, strict=True):
        assert b.t_s == pytest.approx(2 * a.t_s, abs=1e-12)
        assert b.compensation == a.compensation
        assert b.values() == a.values()
    # And the factors do depend on the phase (the test above could not pass by accident).
    assert compensation_at(10.0, 52.0) != compensation_at(10.0, 26.0)
