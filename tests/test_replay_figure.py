"""The 3-D figure: posed by the model's inverse kinematics at the uncompensated pose."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import BUNDLED_PROFILES, SUBJECTS, subject_forces, subject_profile
from hypothesis import given, settings
from hypothesis import strategies as st

from liftcli.body import Body
from liftcli.compensation import compensation_at
from liftcli.errors import InfeasiblePoseError
from liftcli.pipeline import plan
from liftcli.replay.figure import (
    ARROW_M_PER_N,
    FORCE_NEAR_RGB,
    FORCE_OK_RGB,
    FORCE_OVER_RGB,
    FORCE_UNKNOWN_RGB,
    Capsule,
    PlanCompensation,
    TableCompensation,
    build_figure,
    force_colors,
    leg_inverse_kinematics_arrays,
    quaternion_xyzw_about_z,
    trajectory_figure,
    uncompensate,
)
from liftcli.robot.person import PersonModel
from liftcli.robotconfig import RobotConfig, load_robot_config
from liftcli.statics import HolderPose, holder_offset_m, leg_inverse_kinematics, posture_points_m
from liftcli.trajectory import build_trajectory

ROBOT = load_robot_config()
BODY = Body(1.61, 45.3)


def _trajectory(subject: int, duration_s: float = 26.0):  # type: ignore[no-untyped-def]
    return build_trajectory(subject_profile(subject), subject_forces(subject), ROBOT, duration_s)


@pytest.mark.parametrize("duration_s", [26.0, 13.0, 60.0])
def test_table_compensation_inverts_eq12_at_every_phase(duration_s: float) -> None:
    t = np.linspace(0.0, duration_s, 41)
    model = np.column_stack([0.5 + 0.1 * np.sin(t), 0.9 + 0.05 * np.cos(t), 0.1 + 0.01 * t])
    commanded = np.empty_like(model)
    for i, ti in enumerate(t):
        c = compensation_at(float(ti), duration_s)
        commanded[i] = (c.lambda_ * model[i, 0], c.mu * model[i, 1], model[i, 2] + c.delta_rad)
    got = uncompensate(t, commanded, TableCompensation(duration_s))
    np.testing.assert_allclose(got, model, atol=1e-12)


@pytest.mark.parametrize("subject", sorted(SUBJECTS))
@pytest.mark.parametrize("duration_s", [26.0, 40.0])
def test_plan_compensation_is_the_mock_persons(subject: int, duration_s: float) -> None:
    """The figure undoes the compensation exactly as the mock robot's person does, so a replay
    shows the person the mock lifted; at the knots both are Table 2/3's factors."""
    traj = _trajectory(subject, duration_s)
    person = PersonModel(traj, ROBOT)
    t = np.linspace(-1.0, duration_s + 1.0, 97)
    got = np.column_stack(PlanCompensation.of(traj).factors(t))
    want = np.array([person.compensation(float(x)) for x in t])
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)
    for k in traj.keyframes:
        lam, mu, delta = PlanCompensation.of(traj).factors(np.array([k.t_s]))
        assert (lam[0], mu[0]) == pytest.approx((k.compensation.lambda_, k.compensation.mu))
        assert delta[0] == pytest.approx(k.compensation.delta_rad)


@given(
    calf=st.floats(math.radians(40), math.radians(140)),
    knee=st.floats(math.radians(-60), math.radians(60)).filter(lambda k: abs(k) > 1e-3),
    alpha=st.floats(math.radians(-10), math.radians(80)),
)
@settings(max_examples=200, deadline=None)
def test_vectorised_ik_agrees_with_statics(calf: float, knee: float, alpha: float) -> None:
    """Both knee solutions of the array form equal statics.leg_inverse_kinematics'."""
    pts = posture_points_m(BODY, ROBOT, HolderPose(0, 0, alpha, calf, calf - knee))
    hip = np.array(pts["hip"])
    off = np.array(holder_offset_m(BODY, alpha), dtype=float)
    x, y = hip + off
    flexed, hyper = leg_inverse_kinematics(BODY, ROBOT, float(x), float(y), alpha)
    pose = np.array([[x, y, alpha]])
    got_flexed = leg_inverse_kinematics_arrays(BODY, ROBOT, pose)
    got_hyper = leg_inverse_kinematics_arrays(BODY, ROBOT, pose, np.array([hyper[0]]))
    assert got_flexed.reachable[0] and got_hyper.reachable[0]
    np.testing.assert_allclose([got_flexed.calf_rad[0], got_flexed.thigh_rad[0]], flexed, atol=1e-9)
    np.testing.assert_allclose([got_hyper.calf_rad[0], got_hyper.thigh_rad[0]], hyper, atol=1e-9)
    np.testing.assert_allclose(got_flexed.hip_m[0], hip, atol=1e-12)


@pytest.mark.parametrize("subject", sorted(SUBJECTS))
def test_figure_at_the_keyframes_is_the_statics_posture(subject: int) -> None:
    """At each knot the figure's joints are the statics posture's (the hyperextended knees of
    subjects 1 and 2 included: the knee solution follows the statics angles)."""
    traj = _trajectory(subject)
    fig = trajectory_figure(traj, ROBOT, 100.0)
    body = Body(traj.profile.height_m, traj.profile.weight_kg)
    for k in traj.keyframes:
        i = int(np.argmin(np.abs(fig.t_s - k.t_s)))
        assert fig.t_s[i] == pytest.approx(k.t_s)
        pts = posture_points_m(body, ROBOT, k.raw)
        np.testing.assert_allclose(fig.model_pose[i], [k.raw.x_m, k.raw.y_m, k.raw.alpha_rad])
        np.testing.assert_allclose(fig.legs.hip_m[i], pts["hip"], atol=1e-9)
        assert fig.legs.calf_rad[i] == pytest.approx(k.raw.calf_rad, abs=1e-9)
        assert fig.legs.thigh_rad[i] == pytest.approx(k.raw.thigh_rad, abs=1e-9)
        assert fig.legs.reachable[i]
        # and the planned chest force at the posture
        assert fig.chest_force.chest_n[i] == pytest.approx(traj.forces[k.posture].chest_n)


@pytest.mark.parametrize("subject", sorted(SUBJECTS))
def test_the_planned_lift_stays_within_the_legs_reach(subject: int) -> None:
    """With the plan's compensation the uncompensated lift is the raw postures' own
    interpolation: the legs reach the hip in every frame."""
    fig = trajectory_figure(_trajectory(subject), ROBOT, 100.0)
    assert fig.legs.reachable.all() and fig.notes == () and fig.unreachable_spans_s == []


def test_the_planned_demo_lift_stays_within_the_legs_reach() -> None:
    """The bundled demo on the model's own forces, as ``session run demo`` plans it."""
    p = plan("demo", profiles_folder=BUNDLED_PROFILES)
    fig = trajectory_figure(p.trajectory, p.robot, 100.0)
    assert fig.legs.reachable.all() and fig.notes == () and fig.unreachable_spans_s == []


def out_of_reach(
    body: Body, robot: RobotConfig, model_pose: np.ndarray, where: np.ndarray, by_m: float
) -> np.ndarray:
    """``model_pose`` (n, 3) with the hip moved straight away from the ankle, on the frames
    ``where``, to ``by_m`` beyond the legs' full length (the torso's angle kept)."""
    out = np.array(model_pose, dtype=float, copy=True)
    off_x, off_y = holder_offset_m(body, out[:, 2])
    hip = out[:, :2] - np.column_stack([off_x, off_y])
    ankle = np.array([robot.ankle_x_m, robot.ankle_y_m])
    reach = hip - ankle
    dist = np.hypot(reach[:, 0], reach[:, 1])
    far = ankle + reach * ((body.calf_length_m + body.thigh_length_m + by_m) / dist)[:, None]
    out[where, :2] = far[where] + np.column_stack([off_x, off_y])[where]
    return out


def compensate(t_s: np.ndarray, model_pose: np.ndarray, comp: PlanCompensation) -> np.ndarray:
    """Eq. 12 forward at the same lift phase: what the robot would be commanded."""
    lam, mu, delta = comp.factors(t_s)
    return np.column_stack(
        [lam * model_pose[:, 0], mu * model_pose[:, 1], model_pose[:, 2] + delta]
    )


def test_unreachable_poses_draw_straight_legs_toward_the_hip_and_say_so() -> None:
    """Subject 3's planned lift with the hip put 30 mm beyond the legs' reach from 6 to 8 s and
    from 15 to 16 s: those frames are flagged, drawn with straight legs, never NaN."""
    traj = _trajectory(3)
    samples = traj.sample(100.0)
    body = Body(traj.profile.height_m, traj.profile.weight_kg)
    comp = PlanCompensation.of(traj)
    t = samples.t_s
    where = ((t >= 6.0 - 1e-9) & (t <= 8.0 + 1e-9)) | ((t >= 15.0 - 1e-9) & (t <= 16.0 + 1e-9))
    model = out_of_reach(body, ROBOT, uncompensate(t, samples.position, comp), where, 0.030)
    fig = build_figure(body, ROBOT, t, compensate(t, model, comp), comp)
    np.testing.assert_allclose(fig.model_pose, model, atol=1e-12)
    bad = ~fig.legs.reachable
    np.testing.assert_array_equal(bad, where)
    np.testing.assert_allclose(fig.unreachable_spans_s, [(6.0, 8.0), (15.0, 16.0)], atol=1e-9)
    assert fig.notes and "cannot reach" in fig.notes[0] and "t = 6.00 s" in fig.notes[0]
    ankle = np.array([ROBOT.ankle_x_m, ROBOT.ankle_y_m])
    aim = np.arctan2(*(fig.legs.hip_m[bad] - ankle).T[::-1])
    np.testing.assert_allclose(fig.legs.calf_rad[bad], aim, atol=1e-12)
    np.testing.assert_allclose(fig.legs.thigh_rad[bad], aim, atol=1e-12)
    gap = np.hypot(*(fig.legs.hip_m[bad] - ankle).T) - body.calf_length_m - body.thigh_length_m
    np.testing.assert_allclose(gap, 0.030, atol=1e-9)  # the hip where the pose puts it
    for arr in (fig.legs.calf_rad, fig.legs.thigh_rad, fig.legs.hip_m):
        assert np.isfinite(arr).all()
    # the statics refuses the same poses, and accepts the reachable frames beside them
    i = int(np.flatnonzero(bad)[0])
    x, y, a = fig.model_pose[i]
    with pytest.raises(InfeasiblePoseError):
        leg_inverse_kinematics(body, ROBOT, x, y, a)
    leg_inverse_kinematics(body, ROBOT, *fig.model_pose[i - 1])
    # the marker is shown exactly on those frames
    marker = fig.part("person/out_of_reach").motion
    assert marker is not None and marker.visible is not None
    np.testing.assert_array_equal(marker.visible, bad)


def test_table_compensation_alone_puts_subject_3_out_of_reach_between_the_knots() -> None:
    """Why a replay undoes the plan's own compensation: with Table 2/3 alone between the knots,
    Subject 3's hip (knee within 4 deg of straight at C1) leaves the legs' reach by up to about
    a centimetre between C1 and C3; at the knots both compensations agree."""
    traj = _trajectory(3)
    samples = traj.sample(100.0)
    body = Body(traj.profile.height_m, traj.profile.weight_kg)
    fig = build_figure(body, ROBOT, samples.t_s, samples.position, TableCompensation(26.0))
    bad = ~fig.legs.reachable
    assert 0 < bad.sum() < len(bad)
    spans = fig.unreachable_spans_s
    knots = traj.knot_times_s
    assert spans and knots[1] < spans[0][0] < spans[-1][1] < knots[3]
    ankle = np.array([ROBOT.ankle_x_m, ROBOT.ankle_y_m])
    gap = np.hypot(*(fig.legs.hip_m[bad] - ankle).T) - body.calf_length_m - body.thigh_length_m
    assert 0.0 < gap.max() < 0.020
    for k in traj.keyframes:
        i = int(np.argmin(np.abs(fig.t_s - k.t_s)))
        assert fig.legs.reachable[i]
        np.testing.assert_allclose(fig.model_pose[i], [k.raw.x_m, k.raw.y_m, k.raw.alpha_rad])


def test_links_keep_their_lengths_and_join_at_the_joints() -> None:
    traj = _trajectory(3)
    fig = trajectory_figure(traj, ROBOT, 50.0)
    body = Body(traj.profile.height_m, traj.profile.weight_kg)
    calf = fig.part("person/calf")
    thigh = fig.part("person/thigh")
    assert calf.motion is not None and thigh.motion is not None
    knee = calf.motion.origin_m + body.calf_length_m * np.column_stack(
        [np.cos(calf.motion.angle_rad), np.sin(calf.motion.angle_rad)]
    )
    np.testing.assert_allclose(thigh.motion.origin_m, knee, atol=1e-12)
    assert all(
        isinstance(s, Capsule) and s.end_m[0] - s.start_m[0] == pytest.approx(body.calf_length_m)
        for s in calf.shapes
    )
    ok = fig.legs.reachable
    hip = knee + body.thigh_length_m * np.column_stack(
        [np.cos(thigh.motion.angle_rad), np.sin(thigh.motion.angle_rad)]
    )
    np.testing.assert_allclose(hip[ok], fig.legs.hip_m[ok], atol=1e-9)
    torso = fig.part("person/torso").motion
    assert torso is not None
    np.testing.assert_allclose(torso.angle_rad, math.pi - fig.model_pose[:, 2])


def test_chest_force_arrow_is_along_the_normal_and_ends_on_the_chest() -> None:
    t = np.array([0.0, 1.0, 2.0])
    pose = np.array([[0.5, 1.2, math.radians(27.0)]] * 3)
    chest = np.array([100.0, 300.0, np.nan])
    fig = build_figure(
        BODY, ROBOT, t, pose, TableCompensation(26.0), chest_n=chest, chest_limit_n=200.0
    )
    a = fig.chest_force
    alpha = fig.model_pose[:, 2]
    n = np.column_stack([np.sin(alpha), np.cos(alpha), np.zeros(3)])
    np.testing.assert_allclose(a.vector_m[:2], n[:2] * (chest[:2] * ARROW_M_PER_N)[:, None])
    np.testing.assert_array_equal(a.vector_m[2], [0.0, 0.0, 0.0])
    assert tuple(a.rgb[0]) == FORCE_OK_RGB and tuple(a.rgb[1]) == FORCE_OVER_RGB


def test_force_colours_follow_the_limit() -> None:
    c = force_colors(np.array([10.0, 79.9, 80.0, 100.0, 100.1, np.nan]), 100.0)
    assert [tuple(x) for x in c[:5]] == [
        FORCE_OK_RGB,
        FORCE_OK_RGB,
        FORCE_NEAR_RGB,
        FORCE_NEAR_RGB,
        FORCE_OVER_RGB,
    ]
    assert tuple(c[5]) != FORCE_OK_RGB
    assert {tuple(x) for x in force_colors(np.array([1.0, 500.0]), None)} == {FORCE_UNKNOWN_RGB}


def test_frames_without_a_pose_are_dropped() -> None:
    t = np.array([0.0, 0.01, 0.02, np.nan])
    pose = np.array([[0.5, 1.2, 0.4], [np.nan, 1.2, 0.4], [0.5, 1.2, 0.4], [0.5, 1.2, 0.4]])
    fig = build_figure(BODY, ROBOT, t, pose, TableCompensation(26.0))
    np.testing.assert_array_equal(fig.t_s, [0.0, 0.02])
    assert all(p.motion is None or len(p.motion.angle_rad) == 2 for p in fig.parts)
    with pytest.raises(ValueError, match="times"):
        build_figure(BODY, ROBOT, t[:2], pose, TableCompensation(26.0))


def test_quaternions_rotate_about_z() -> None:
    q = quaternion_xyzw_about_z(np.array([0.0, math.pi / 2, math.pi]))
    np.testing.assert_allclose(q[1], [0, 0, math.sqrt(0.5), math.sqrt(0.5)])
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0)
