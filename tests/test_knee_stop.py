"""The knee's extension stop and the legs' reach (docs/model.md, section 10).

The knee's stop is full extension (:data:`liftcli.mechanics.statics.KNEE_STOP_FLEXION_RAD`);
with the knee on it the hip is as far from the ankle as the legs reach. What decides whether the
feet stay on the pedal near a straight knee is that reach, not the passive statics (which keeps
the feet loaded to within a fraction of a degree of straight), and nothing a knee does at or past
its stop gives the hip more of it. So the verdict's legs margin is a distance inside the reach,
:data:`liftcli.verdict.LEG_REACH_MARGIN_M`, held here with the figures docs/model.md states.
Past the stop the knee carries the stop's moment
(:data:`liftcli.mechanics.statics.KNEE_STOP_STIFFNESS_NM_PER_RAD`), held here too.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from conftest import BUNDLED_PROFILES, EXAMPLES, subject_forces, subject_profile
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

import liftcli.robot.person as person_module
import liftcli.verdict as verdict
from liftcli.cli.app import app
from liftcli.errors import InfeasiblePoseError
from liftcli.forces.envelope import compute_envelope, grid
from liftcli.forces.model import load_model
from liftcli.mechanics.body import Body
from liftcli.mechanics.plausibility import KNEE_FLEXION_RANGE_RAD
from liftcli.mechanics.statics import (
    KNEE_HYPEREXTENSION_LIMIT_RAD,
    KNEE_STOP_FLEXION_RAD,
    KNEE_STOP_STIFFNESS_NM_PER_RAD,
    ComfortForces,
    HolderPose,
    forces_from_holder_pose,
    forward_arrays,
    holder_offset_m,
    holder_pose_from_forces,
    knee_flexion_for_reach_margin_rad,
    knee_stop_moment_nm,
    leg_inverse_kinematics,
    leg_reach_m,
    leg_reach_margin_m,
)
from liftcli.mechanics.trajectory import build_trajectory
from liftcli.robot.person import hand_share_n
from liftcli.robotconfig import load_robot_config
from liftcli.verdict import LEG_REACH_MARGIN_M, ProblemKind, judge

ROBOT = load_robot_config()
DEG = math.pi / 180.0
KNEE = settings(max_examples=60, deadline=None)
heights_m = st.floats(1.2, 2.1)
flexions_rad = st.floats(0.0, math.pi)


def _hip_ankle_distance_m(body: Body, calf_rad: float, thigh_rad: float) -> float:
    """Forward kinematics written out: ankle -> knee -> hip."""
    l1, l2 = body.calf_length_m, body.thigh_length_m
    return math.hypot(
        l1 * math.cos(calf_rad) + l2 * math.cos(thigh_rad),
        l1 * math.sin(calf_rad) + l2 * math.sin(thigh_rad),
    )


# -- the reach margin: its numerics ---------------------------------------------------------------


def test_the_stop_is_full_extension() -> None:
    assert KNEE_STOP_FLEXION_RAD == 0.0
    body = Body(1.61, 45.3)
    assert float(leg_reach_m(body)) == pytest.approx(
        body.calf_length_m + body.thigh_length_m, rel=1e-15
    )
    assert float(leg_reach_margin_m(body, KNEE_STOP_FLEXION_RAD)) == 0.0


@KNEE
@given(height_m=heights_m, calf_rad=st.floats(-math.pi, math.pi), flexion_rad=flexions_rad)
def test_reach_margin_is_the_reach_less_the_hips_distance(
    height_m: float, calf_rad: float, flexion_rad: float
) -> None:
    """Any leg pose: the margin is (l1 + l2) - |hip - ankle|, whichever way the knee bends."""
    body = Body(height_m, 60.0)
    reach = body.calf_length_m + body.thigh_length_m
    for thigh_rad in (calf_rad - flexion_rad, calf_rad + flexion_rad):  # flexed, hyperextended
        want = reach - _hip_ankle_distance_m(body, calf_rad, thigh_rad)
        got = float(leg_reach_margin_m(body, flexion_rad))
        assert got == pytest.approx(want, abs=1e-12 * reach)


@KNEE
@given(height_m=heights_m, flexion_rad=flexions_rad)
def test_past_the_stop_the_hip_is_never_further(height_m: float, flexion_rad: float) -> None:
    """A knee at its stop or past it (hyperextended) never puts the hip further from the ankle
    than the reach: whatever stiffness the stop had, it could not give the legs more length."""
    body = Body(height_m, 60.0)
    past = float(leg_reach_margin_m(body, KNEE_STOP_FLEXION_RAD - flexion_rad))
    assert past >= 0.0
    assert past == pytest.approx(float(leg_reach_margin_m(body, flexion_rad)), rel=1e-12)


@KNEE
@given(height_m=heights_m, a=flexions_rad, b=flexions_rad)
def test_reach_margin_rises_with_flexion_and_is_continuous(
    height_m: float, a: float, b: float
) -> None:
    """Monotone from the stop to a fully bent knee, and Lipschitz with constant min(l1, l2):
    its slope l1 l2 sin(k) / d is the knee's height above the ankle-hip line."""
    body = Body(height_m, 60.0)
    lo, hi = min(a, b), max(a, b)
    m_lo, m_hi = float(leg_reach_margin_m(body, lo)), float(leg_reach_margin_m(body, hi))
    assert m_lo <= m_hi
    slack = 1e-12 * (body.calf_length_m + body.thigh_length_m)
    assert m_hi - m_lo <= min(body.calf_length_m, body.thigh_length_m) * (hi - lo) + slack


@KNEE
@given(height_m=heights_m, flexion_rad=st.floats(0.5 * DEG, 179.0 * DEG))
def test_flexion_for_a_margin_inverts_the_margin(height_m: float, flexion_rad: float) -> None:
    body = Body(height_m, 60.0)
    margin = leg_reach_margin_m(body, flexion_rad)
    assert float(knee_flexion_for_reach_margin_rad(body, margin)) == pytest.approx(
        flexion_rad, abs=1e-6
    )


@KNEE
@given(height_m=heights_m, flexion_rad=st.floats(1e-6, 1e-2))
def test_reach_margin_keeps_its_precision_at_the_stop(height_m: float, flexion_rad: float) -> None:
    """Near the stop the margin is l1 l2 k^2 / (2 (l1 + l2)) to within k^2: no cancellation."""
    body = Body(height_m, 60.0)
    l1, l2 = body.calf_length_m, body.thigh_length_m
    want = l1 * l2 * flexion_rad**2 / (2.0 * (l1 + l2))
    assert float(leg_reach_margin_m(body, flexion_rad)) == pytest.approx(
        want, rel=flexion_rad**2, abs=0.0
    )


def test_the_leg_kinematics_reach_is_the_stops() -> None:
    """The legs' inverse kinematics refuses a hip beyond the reach with the knee on its stop."""
    body = Body(1.61, 45.3)
    off_x, off_y = holder_offset_m(body, 10 * DEG)
    reach = float(leg_reach_m(body))
    for beyond_m, reaches in ((-1e-6, True), (1e-6, False)):
        hip_y = ROBOT.ankle_y_m + reach + beyond_m
        x, y = ROBOT.ankle_x_m + float(off_x), hip_y + float(off_y)
        if reaches:
            leg_inverse_kinematics(body, ROBOT, x, y, 10 * DEG)
        else:
            with pytest.raises(InfeasiblePoseError):
                leg_inverse_kinematics(body, ROBOT, x, y, 10 * DEG)


# -- the evidence: what the passive statics does near the stop -------------------------------------


def _subject3_c1_toward_the_stop(flexion_deg: float) -> ComfortForces:
    """Subject 3's C1 (Table 5) with the hip moved along its line from the ankle until the
    knee flexes ``flexion_deg``, the holder angle and the hands' share kept: the forces."""
    body = Body(1.61, 45.3)
    forces = ComfortForces(259.89, 15.06, 2.05, 78.87)
    pose = holder_pose_from_forces(1.61, 45.3, forces, ROBOT)
    hands = hand_share_n(body, pose.alpha_rad, forces)
    off_x, off_y = holder_offset_m(body, pose.alpha_rad)
    hip = np.array([pose.x_m - off_x, pose.y_m - off_y])
    ankle = np.array([ROBOT.ankle_x_m, ROBOT.ankle_y_m])
    along = (hip - ankle) / np.linalg.norm(hip - ankle)
    dist = float(leg_reach_m(body) - leg_reach_margin_m(body, flexion_deg * DEG))
    moved = ankle + dist * along
    at = HolderPose(float(moved[0] + off_x), float(moved[1] + off_y), pose.alpha_rad)
    return forces_from_holder_pose(1.61, 45.3, at, ROBOT, hand_support_n=hands)


def test_the_passive_feet_keep_their_load_to_within_a_degree_of_the_stop() -> None:
    """Subject 3's C1 (3.7 deg, 0.46 mm inside the reach): the vertical foot force is still
    above 58 N at 1 deg (0.03 mm inside) and 66 N at 1.4 deg, the last knee the mock's person
    had before its stop; it reaches zero only between 0.4 and 0.3 deg, 5 um inside the reach.
    The feet do not unload on the way to the stop: the hip goes beyond the reach."""
    assert _subject3_c1_toward_the_stop(3.7196).foot_y_n == pytest.approx(78.87, abs=0.01)
    assert _subject3_c1_toward_the_stop(1.4).foot_y_n > 66.0
    assert _subject3_c1_toward_the_stop(1.0).foot_y_n > 58.0
    assert (
        _subject3_c1_toward_the_stop(0.4).foot_y_n
        > 0.0
        > (_subject3_c1_toward_the_stop(0.3).foot_y_n)
    )
    body = Body(1.61, 45.3)
    assert float(leg_reach_margin_m(body, 3.7196 * DEG)) == pytest.approx(0.46e-3, abs=0.01e-3)
    assert float(leg_reach_margin_m(body, 0.4 * DEG)) < 6e-6


@KNEE
@given(flexion_deg=st.floats(1.0, 3.7))
def test_the_passive_feet_load_falls_monotonically_toward_the_stop(flexion_deg: float) -> None:
    """Continuous and monotone: no jump in the foot force between 1 and 3.7 deg."""
    here = _subject3_c1_toward_the_stop(flexion_deg).foot_y_n
    nearer = _subject3_c1_toward_the_stop(flexion_deg - 0.01).foot_y_n
    assert 0.0 < nearer < here < nearer + 1.0


# -- the stop's stiffness ------------------------------------------------------------------------


def _riener_edrich_extension_term_nm(flexion_deg: float) -> float:
    """Riener and Edrich (1999)'s extension term of the knee's passive moment, written out."""
    return math.exp(2.220 - 0.150 * flexion_deg)


def test_the_stiffness_and_its_evidence() -> None:
    """180 N m/rad: between the secants over the 10 deg of hyperextension the plausibility
    check allows of Riener and Edrich's extension term (184) and Andersen's ligament model
    (158); the same 10 deg end the human range."""
    assert KNEE_STOP_STIFFNESS_NM_PER_RAD == 180.0
    assert math.degrees(KNEE_HYPEREXTENSION_LIMIT_RAD) == pytest.approx(-10.0)
    assert KNEE_FLEXION_RANGE_RAD[0] == KNEE_HYPEREXTENSION_LIMIT_RAD
    terms = [_riener_edrich_extension_term_nm(k) for k in (0.0, -5.0, -10.0)]
    assert terms == pytest.approx([9.21, 19.5, 41.3], abs=0.05)
    riener = (terms[2] - terms[0]) / (10 * DEG)
    andersen = 6.09 * (math.exp(33.94 * (10 * DEG - 0.13)) - math.exp(33.94 * -0.13)) / (10 * DEG)
    assert riener == pytest.approx(184.0, abs=1.0)
    assert andersen == pytest.approx(158.0, abs=1.0)
    assert andersen < KNEE_STOP_STIFFNESS_NM_PER_RAD < riener
    assert float(knee_stop_moment_nm(-5 * DEG)) == pytest.approx(15.7, abs=0.05)
    assert float(knee_stop_moment_nm(-10 * DEG)) == pytest.approx(31.4, abs=0.05)


@KNEE
@given(a=st.floats(-math.pi, math.pi), b=st.floats(-math.pi, math.pi))
def test_the_stop_moment_is_zero_above_the_stop_monotone_and_continuous_past_it(
    a: float, b: float
) -> None:
    """0 at and above the stop; past it k (stop - flexion): rising as the knee hyperextends,
    and Lipschitz with the stiffness, so it is continuous at the stop, where it is 0."""
    k = KNEE_STOP_STIFFNESS_NM_PER_RAD
    lo, hi = min(a, b), max(a, b)
    m_lo, m_hi = float(knee_stop_moment_nm(lo)), float(knee_stop_moment_nm(hi))
    assert m_lo >= m_hi >= 0.0
    # Lipschitz up to the rounding of the moments themselves (a few ulps of 565 N m at -pi)
    assert m_lo - m_hi <= k * (hi - lo) * (1 + 1e-12) + 4 * math.ulp(m_lo)
    for flexion, moment in ((lo, m_lo), (hi, m_hi)):
        assert (moment == 0.0) == (flexion >= KNEE_STOP_FLEXION_RAD)
        assert moment == pytest.approx(k * max(0.0, KNEE_STOP_FLEXION_RAD - flexion), rel=1e-15)
    assert float(knee_stop_moment_nm(KNEE_STOP_FLEXION_RAD)) == 0.0


@st.composite
def _hyperextended_poses(draw: st.DrawFn) -> tuple[Body, HolderPose, float]:
    """A posture with the knee 0.5-10 deg past its stop: (body, pose with joint angles, k)."""
    body = Body(draw(heights_m), draw(st.floats(30.0, 150.0)))
    calf = draw(st.floats(60 * DEG, 120 * DEG))
    past = draw(st.floats(0.5 * DEG, 10 * DEG))
    thigh = calf + past
    alpha = draw(st.floats(2 * DEG, 80 * DEG))
    l1, l2 = body.calf_length_m, body.thigh_length_m
    hip_x = ROBOT.ankle_x_m + l1 * math.cos(calf) + l2 * math.cos(thigh)
    hip_y = ROBOT.ankle_y_m + l1 * math.sin(calf) + l2 * math.sin(thigh)
    off_x, off_y = holder_offset_m(body, alpha)
    pose = HolderPose(hip_x + float(off_x), hip_y + float(off_y), alpha, calf, thigh)
    return body, pose, -past


def _forces(body: Body, pose: HolderPose, stiffness: float) -> ComfortForces:
    return forces_from_holder_pose(
        body.height_m, body.weight_kg, pose, ROBOT, body=body,
        knee_stop_stiffness_nm_per_rad=stiffness,
    )  # fmt: skip


def _cross(a: np.ndarray, b: np.ndarray) -> float:
    return float(a[0] * b[1] - a[1] * b[0])


@KNEE
@given(case=_hyperextended_poses())
def test_past_the_stop_the_knee_carries_exactly_the_stops_moment(
    case: tuple[Body, HolderPose, float],
) -> None:
    """The calf's balance about the knee, by vectors: the moment of the pedal's reaction (at
    the ankle) and the calf's weight about the knee is -k (stop - flexion), which the stop's
    moment balances; the thigh's about the hip is +k (stop - flexion). With the free hinge
    (stiffness 0) both vanish."""
    body, pose, flexion = case
    assert pose.calf_rad is not None and pose.thigh_rad is not None
    assert pose.knee_flexion_rad == pytest.approx(flexion, abs=1e-12)
    e1 = np.array([math.cos(pose.calf_rad), math.sin(pose.calf_rad)])
    e2 = np.array([math.cos(pose.thigh_rad), math.sin(pose.thigh_rad)])
    ankle = np.array([ROBOT.ankle_x_m, ROBOT.ankle_y_m])
    knee = ankle + body.calf_length_m * e1
    hip = knee + body.thigh_length_m * e2
    g1 = np.array([0.0, -body.calf_weight_n])
    g2 = np.array([0.0, -body.thigh_weight_n])
    for stiffness in (KNEE_STOP_STIFFNESS_NM_PER_RAD, 0.0):
        f = _forces(body, pose, stiffness)
        foot_on_calf = np.array([-f.foot_x_n, f.foot_y_n - body.foot_weight_n])
        calf_on_thigh = foot_on_calf + g1
        calf_nm = _cross(ankle - knee, foot_on_calf) + _cross(-body.calf_com_from_knee_m * e1, g1)
        thigh_nm = _cross(knee - hip, calf_on_thigh) + _cross(-body.thigh_com_from_hip_m * e2, g2)
        stop_nm = stiffness * (KNEE_STOP_FLEXION_RAD - flexion)
        tol_nm = 1e-9 * (body.weight_n * body.height_m + stop_nm)
        assert calf_nm == pytest.approx(-stop_nm, abs=tol_nm)
        assert thigh_nm == pytest.approx(stop_nm, abs=tol_nm)


@KNEE
@given(case=_hyperextended_poses())
def test_the_stop_pushes_the_foot_along_the_leg(case: tuple[Body, HolderPose, float]) -> None:
    """What the stop adds to the pedal's force on the foot, (-Fpx, Fpy), is a push along the
    ankle-hip line of k d (-flexion) / (l1 l2 sin(-flexion)): never less than k d / (l1 l2),
    which it tends to at the stop (725-819 N at heights of 1820-1610 mm). The forces jump by
    that much as a knee crosses the stop, though the moment is continuous there: a straight
    knee is a toggle, whose lever for the stop's moment vanishes."""
    body, pose, flexion = case
    stop = _forces(body, pose, KNEE_STOP_STIFFNESS_NM_PER_RAD)
    free = _forces(body, pose, 0.0)
    l1, l2 = body.calf_length_m, body.thigh_length_m
    assert pose.calf_rad is not None and pose.thigh_rad is not None
    leg = np.array(
        [l1 * math.cos(pose.calf_rad) + l2 * math.cos(pose.thigh_rad),
         l1 * math.sin(pose.calf_rad) + l2 * math.sin(pose.thigh_rad)]
    )  # fmt: skip
    d = float(np.linalg.norm(leg))
    push_n = KNEE_STOP_STIFFNESS_NM_PER_RAD * d * -flexion / (l1 * l2 * math.sin(-flexion))
    added = np.array([-(stop.foot_x_n - free.foot_x_n), stop.foot_y_n - free.foot_y_n])
    np.testing.assert_allclose(added, push_n * leg / d, rtol=1e-9, atol=1e-9 * push_n)
    assert push_n >= KNEE_STOP_STIFFNESS_NM_PER_RAD * d / (l1 * l2)
    assert stop.foot_y_n > free.foot_y_n  # the feet always gain load on the stop


@KNEE
@given(
    height_m=heights_m,
    calf_rad=st.floats(45 * DEG, 135 * DEG),
    flexion_rad=st.floats(0.5 * DEG, 120 * DEG),
    alpha_rad=st.floats(2 * DEG, 80 * DEG),
)
def test_at_and_above_the_stop_nothing_changes(
    height_m: float, calf_rad: float, flexion_rad: float, alpha_rad: float
) -> None:
    """On the flexed branch the forces are the free hinge's to the bit, in the scalar and the
    array forward statics alike (so no plan, verdict, envelope or mock lift changes)."""
    body = Body(height_m, 70.0)
    thigh = calf_rad - flexion_rad
    assume(0.05 < thigh < math.pi - 0.05)
    l1, l2 = body.calf_length_m, body.thigh_length_m
    off_x, off_y = holder_offset_m(body, alpha_rad)
    x = ROBOT.ankle_x_m + l1 * math.cos(calf_rad) + l2 * math.cos(thigh) + float(off_x)
    y = ROBOT.ankle_y_m + l1 * math.sin(calf_rad) + l2 * math.sin(thigh) + float(off_y)
    pose = HolderPose(x, y, alpha_rad, calf_rad, thigh)
    assert _forces(body, pose, KNEE_STOP_STIFFNESS_NM_PER_RAD) == _forces(body, pose, 0.0)
    chest, armpit, fx, fy, knee, feasible = forward_arrays(body, ROBOT, x, y, alpha_rad, 0.0)
    assert float(knee) >= 0.0
    if bool(feasible):
        f = _forces(body, HolderPose(x, y, alpha_rad), 0.0)
        # the two agree to rounding, which a knee near straight amplifies by 1 / sin(flexion)
        assert (float(chest), float(armpit), float(fx), float(fy)) == pytest.approx(
            f.as_tuple(), rel=1e-12 / math.sin(flexion_rad), abs=1e-9
        )


def _subject3_c1_line(flexion_deg: float, lean_deg: float, stiffness: float) -> ComfortForces:
    """Subject 3's C1 with the hip on its line from the ankle turned by ``lean_deg`` (positive
    toward the robot) at the distance of a knee flexed ``flexion_deg`` (negative: past the stop,
    on the hyperextended branch), the holder angle and the hands' share kept."""
    body = Body(1.61, 45.3)
    forces = ComfortForces(259.89, 15.06, 2.05, 78.87)
    pose = holder_pose_from_forces(1.61, 45.3, forces, ROBOT)
    hands = hand_share_n(body, pose.alpha_rad, forces)
    off_x, off_y = holder_offset_m(body, pose.alpha_rad)
    line = math.atan2(pose.y_m - off_y - ROBOT.ankle_y_m, pose.x_m - off_x - ROBOT.ankle_x_m)
    line += lean_deg * DEG
    dist = float(leg_reach_m(body) - leg_reach_margin_m(body, abs(flexion_deg) * DEG))
    x = ROBOT.ankle_x_m + dist * math.cos(line) + float(off_x)
    y = ROBOT.ankle_y_m + dist * math.sin(line) + float(off_y)
    flexed, hyper = leg_inverse_kinematics(body, ROBOT, x, y, pose.alpha_rad)
    calf, thigh = flexed if flexion_deg > 0 else hyper
    at = HolderPose(x, y, pose.alpha_rad, calf, thigh)
    assert at.knee_flexion_rad == pytest.approx(flexion_deg * DEG, abs=1e-9)
    return forces_from_holder_pose(
        1.61, 45.3, at, ROBOT, hand_support_n=hands, knee_stop_stiffness_nm_per_rad=stiffness
    )


def test_what_the_stop_changes_for_subject3_past_it() -> None:
    """docs/model.md section 10's table. Subject 3's C1 line (the leg 0.2 deg off vertical):
    past the stop the free hinge keeps the feet loaded (101 N at 2 deg, 92 N at 5 deg), the stop
    adds its push (920 N, 912 N) and the chest force turns negative (-579 N, -571 N): the
    holder would have to pull the person down onto a knee they straighten. The same line
    leaning 5 deg back, away from the robot: the free hinge unloads the feet (-236 N, -43 N);
    on the stop they keep their load (580 N, 774 N)."""
    k = KNEE_STOP_STIFFNESS_NM_PER_RAD
    figures = {
        (lean, past): (_subject3_c1_line(-past, lean, 0.0), _subject3_c1_line(-past, lean, k))
        for lean in (0.0, -5.0)
        for past in (2.0, 5.0)
    }
    want = {  # (free foot_y, stop foot_y, stop chest)
        (0.0, 2.0): (100.7, 919.8, -579.3),
        (0.0, 5.0): (92.1, 911.6, -571.1),
        (-5.0, 2.0): (-236.2, 580.1, -243.1),
        (-5.0, 5.0): (-42.7, 773.9, -437.6),
    }
    for key, (free, stop) in figures.items():
        assert (free.foot_y_n, stop.foot_y_n, stop.chest_n) == pytest.approx(want[key], abs=0.1)
    # at and above the stop nothing changes: the flexed side of the same lines
    for lean in (0.0, -5.0):
        for flexion in (0.5, 2.0, 5.0):
            assert _subject3_c1_line(flexion, lean, k) == _subject3_c1_line(flexion, lean, 0.0)


# -- the verdict's margin ------------------------------------------------------------------------


def test_the_margin_in_millimetres_and_what_5_deg_was() -> None:
    """3 mm inside the reach; a 5 deg knee margin was only 0.84-0.95 mm over the heights of
    Subject 3 and the cohort (1610-1820 mm), under the mock's 1.66 mm of tracking."""
    assert LEG_REACH_MARGIN_M == 0.003
    five = [float(leg_reach_margin_m(Body(h, 70.0), 5 * DEG)) for h in (1.61, 1.65, 1.82)]
    assert five[0] == pytest.approx(0.84e-3, abs=0.01e-3)
    assert five[-1] == pytest.approx(0.95e-3, abs=0.01e-3)
    needed = [math.degrees(knee_flexion_for_reach_margin_rad(Body(h, 70.0), 0.003))
              for h in (1.61, 1.65, 1.82)]  # fmt: skip
    assert needed == pytest.approx([9.47, 9.35, 8.91], abs=0.01)


def test_subject3_table5_lift_is_refused_for_its_reach() -> None:
    traj = build_trajectory(subject_profile(3), subject_forces(3), ROBOT)
    result = judge(traj, ROBOT)
    assert [p.kind for p in result.problems] == [ProblemKind.LEGS]
    assert result.min_reach_margin_m == pytest.approx(0.463e-3, abs=0.001e-3)
    assert math.degrees(result.min_knee_flexion_rad) == pytest.approx(3.72, abs=0.01)
    assert "the hip only 0.5 mm inside the legs' full reach (a plan needs 3 mm, 9.5 deg" in (
        result.problems[0].message
    )


def test_subjects_1_and_2_clear_the_margin() -> None:
    """Table 5's other two lifts: 12.7 and 7.7 mm inside the reach."""
    margins = []
    for subject in (1, 2):
        traj = build_trajectory(subject_profile(subject), subject_forces(subject), ROBOT)
        result = judge(traj, ROBOT)
        assert result.ok, result.refusal()
        margins.append(result.min_reach_margin_m)
    assert margins == pytest.approx([12.68e-3, 7.75e-3], abs=0.01e-3)


def test_everyone_in_the_training_range_clears_the_margin() -> None:
    """The model's forces over the training range: the least margin, 8.48 mm, is at the grid's
    corner 1650 mm, 83 kg (the 100 x 100 envelope's too, docs/model.md section 9)."""
    model = load_model()
    h, w = grid(model.cohort.height_range_mm, model.cohort.weight_range_kg, 6)
    env = compute_envelope(model, ROBOT, h, w)
    assert env.ok.all()
    i = int(np.argmin(env.min_reach_margin_m))
    assert float(env.min_reach_margin_m[i]) == pytest.approx(8.48e-3, abs=0.01e-3)
    assert (round(env.height_m[i] * 1000), env.weight_kg[i]) == (1650, 83.0)


# -- the mock's tracking toward the reach, which the margin covers ---------------------------------


def _run_measuring(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path, *args: str
) -> tuple[int, list[tuple[float, float, float]]]:
    """A mock session at --speed max, recording per lift sample (t, planned margin, margin
    of the pose the mock's person met)."""
    samples: list[tuple[float, float, float]] = []
    original = person_module.PersonModel._leaning

    def leaning(self: Any, t_s: float, x: float, y: float, a: float, angles: Any) -> Any:
        reach = float(leg_reach_m(self.body))
        for where, pose in (("plan", self.raw_pose(t_s)), ("met", self.uncompensate(t_s, x, y, a))):
            off_x, off_y = holder_offset_m(self.body, pose[2])
            dist = math.hypot(
                pose[0] - float(off_x) - self.robot.ankle_x_m,
                pose[1] - float(off_y) - self.robot.ankle_y_m,
            )
            if where == "plan":
                planned = reach - dist
            else:
                samples.append((t_s, planned, reach - dist))
        return original(self, t_s, x, y, a, angles)

    monkeypatch.setattr(person_module.PersonModel, "_leaning", leaning)
    result = CliRunner().invoke(
        app,
        ["session", "run", *args, "--robot", "mock", "--speed", "max", "--quiet",
         "--profiles-dir", str(BUNDLED_PROFILES), "--out", str(tmp_path / "s.mcap")],
    )  # fmt: skip
    return result.exit_code, samples


def _toward_reach_m(samples: list[tuple[float, float, float]], duration_s: float) -> float:
    """How much nearer the reach than planned the mock's person got, during the motion and
    up to the first sample beyond the reach."""
    worst = 0.0
    for t, planned, met in samples:
        if 0.0 < t <= duration_s:
            worst = max(worst, planned - met)
            if met <= 0.0:
                break
    return worst


def _near_reach(samples: list[tuple[float, float, float]], duration_s: float) -> list[Any]:
    return [s for s in samples if 0.0 < s[0] <= duration_s and s[1] < 0.020]


@pytest.mark.slow
def test_the_margin_covers_the_mocks_tracking_toward_the_reach(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    """With the margin switched off Subject 3's Table 5 lift stops at 13.58 s: the axes' lag,
    with the compensation undone at the current phase, put the hip 1.66 mm nearer the reach than
    the plan's 1.63 mm there, beyond it. 3 mm is 1.8 times that. Subject 1's lift, 12.7 mm
    inside, comes at most 0.61 mm nearer than planned within 20 mm of the reach."""
    forces3 = str(EXAMPLES / "forces" / "subject3.csv")
    monkeypatch.setattr(verdict, "LEG_REACH_MARGIN_M", 0.0)
    code, samples = _run_measuring(monkeypatch, tmp_path, "subject3", "--forces", forces3)
    assert code == 3
    worst = _toward_reach_m(samples, 26.0)
    assert 1.6e-3 < worst < 1.7e-3
    assert 1.8 * worst <= LEG_REACH_MARGIN_M
    beyond = next(s for s in samples if s[0] > 0.0 and s[2] <= 0.0)
    assert beyond[0] == pytest.approx(13.58, abs=0.01)
    monkeypatch.setattr(verdict, "LEG_REACH_MARGIN_M", 0.003)
    forces1 = str(EXAMPLES / "forces" / "subject1.csv")
    code, samples = _run_measuring(monkeypatch, tmp_path / "s1", "subject1", "--forces", forces1)
    assert code == 0
    near = _near_reach(samples, 26.0)
    assert near and max(planned - met for _, planned, met in near) < 0.62e-3


def test_a_plan_with_a_knee_past_its_stop_is_refused() -> None:
    """Measured forces whose statics put the knee a few degrees past its stop (within the -10
    deg that plausibility allows): the stop, not the person, would set the pedal's and the
    chest's forces there, so the verdict refuses the plan before any motion."""
    import dataclasses

    forces = [dataclasses.replace(f, foot_y_n=2.0 * f.foot_y_n) for f in subject_forces(1)]
    traj = build_trajectory(subject_profile(1), forces, ROBOT)
    knees = [math.degrees(k.raw.knee_flexion_rad) for k in traj.keyframes]
    assert not traj.implausible and max(knees) < 0.0 and min(knees) > -10.0
    result = judge(traj, ROBOT)
    assert not result.ok
    past = [p for p in result.problems if "past its stop" in p.message]
    assert len(past) == 1 and past[0].kind is ProblemKind.LEGS
    assert past[0].message.startswith("at C0 the knee would be 4.9 deg past its stop")
    # the plans of Table 5 and the model's own range bend every knee: nothing else is refused
    assert judge(build_trajectory(subject_profile(1), subject_forces(1), ROBOT), ROBOT).ok
