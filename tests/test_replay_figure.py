"""The 3-D figure: posed by the model's inverse kinematics at the uncompensated pose."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import BUNDLED_PROFILES, SUBJECTS, subject_forces, subject_profile
from hypothesis import given, settings
from hypothesis import strategies as st

from liftcli.errors import InfeasiblePoseError
from liftcli.mechanics.body import Body
from liftcli.mechanics.compensation import TableCompensation, compensation_at, uncompensate
from liftcli.mechanics.statics import (
    HolderPose,
    holder_offset_m,
    leg_inverse_kinematics,
    leg_inverse_kinematics_arrays,
    posture_points_m,
)
from liftcli.mechanics.trajectory import PlanCompensation, build_trajectory
from liftcli.pipeline import plan
from liftcli.replay.figure import (
    ARROW_M_PER_N,
    CALF_RADIUS_RATIO,
    CHEST_DEPTH_RATIO,
    CLOTH_RGB,
    COLUMN_HEIGHT_M,
    COLUMN_WIDTH_M,
    FORCE_NEAR_RGB,
    FORCE_OK_RGB,
    FORCE_OVER_RGB,
    FORCE_UNKNOWN_RGB,
    HEAD_HEIGHT_RATIO,
    NECK_LENGTH_RATIO,
    PEDAL_THICKNESS_M,
    PELVIS_BELOW_HIP_RATIO,
    PERSON_RGB,
    SHIRT_RGB,
    THIGH_RADIUS_RATIO,
    UPPER_ARM_RATIO,
    build_figure,
    chest_arrow_z_m,
    force_colors,
    grip_points_m,
    quaternion_xyzw_about_z,
    seat_top_m,
    shoulder_points_m,
    trajectory_figure,
)
from liftcli.replay.meshcat_view import ARROW_RADIUS_M
from liftcli.replay.scene_types import Ball, Capsule, Figure, Part, Slab
from liftcli.robot.person import PersonModel
from liftcli.robotconfig import RobotConfig, load_robot_config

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


@pytest.mark.slow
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


@pytest.mark.parametrize("given_start", [True, False])
def test_during_the_approach_the_person_sits_still_and_the_holder_comes(given_start: bool) -> None:
    """Before the lift (t < 0) the holder travels from far away to the chest: the person stays
    at the lift's first posture (given, or else the lift's first frame), while the pad and the
    arm follow the holder; from t = 0 the person is at the holder as before."""
    traj = _trajectory(1)
    samples = traj.sample(50.0)
    body = Body(traj.profile.height_m, traj.profile.weight_kg)
    comp = PlanCompensation.of(traj)
    start = samples.position[0]
    before = np.linspace(-3.0, -0.02, 150)
    far = start + np.array([-0.30, -0.25, 0.2])  # the home pose, away from the chest
    approach = far + (start - far) * ((before + 3.0) / 3.0)[:, None] ** 2
    t = np.concatenate([before, samples.t_s])
    pose = np.vstack([approach, samples.position])
    seated = tuple(uncompensate(np.zeros(1), start[None, :], comp)[0])
    fig = build_figure(body, ROBOT, t, pose, comp, start_model_pose=seated if given_start else None)
    lift = fig.t_s >= 0
    hip = fig.legs.hip_m
    np.testing.assert_allclose(hip[~lift], np.broadcast_to(hip[lift][0], hip[~lift].shape))
    np.testing.assert_allclose(fig.model_pose[~lift], np.broadcast_to(seated, (150, 3)), atol=1e-9)
    pad = fig.part("holder/pad").motion
    assert pad is not None
    holder = uncompensate(fig.t_s, fig.commanded_pose, comp)
    np.testing.assert_allclose(pad.origin_m, holder[:, :2])  # the pad goes with the holder
    assert np.hypot(*(pad.origin_m[0] - pad.origin_m[149])) > 0.2  # ... from far away
    np.testing.assert_allclose(fig.model_pose[lift], holder[lift])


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


# ---------------------------------------------------------------------------------------------
# The figure reads as a person: proportions from the model, head, torso, arms, seat.


def world_points(part: Part, local: np.ndarray) -> np.ndarray:
    """Points (k, 3) of a part's frame in the robot frame at every frame: (n, k, 2)."""
    assert part.motion is not None
    m = part.motion
    c, s = np.cos(m.angle_rad)[:, None], np.sin(m.angle_rad)[:, None]
    x = m.origin_m[:, 0][:, None] + local[None, :, 0] * c - local[None, :, 1] * s
    y = m.origin_m[:, 1][:, None] + local[None, :, 0] * s + local[None, :, 1] * c
    return np.stack([x, y], axis=-1)


@pytest.fixture(scope="module")
def demo_figure() -> tuple[Figure, Body]:
    p = plan("demo", profiles_folder=BUNDLED_PROFILES)
    body = Body(p.profile.height_m, p.profile.weight_kg)
    return trajectory_figure(p.trajectory, p.robot, 50.0), body


def test_proportions_come_from_the_model(demo_figure: tuple[Figure, Body]) -> None:
    """The drawn links are the model's l1, l2, l3 (the torso's box runs hip to shoulder, the
    shoulder being statics' top of the torso), the head Drillis and Contini's 0.13 height."""
    fig, body = demo_figure
    torso = fig.part("person/torso")
    trunk = torso.shapes[0]  # the trunk is one box, hip to shoulder
    assert isinstance(trunk, Slab) and trunk.rgb == SHIRT_RGB
    assert not [s for s in torso.shapes[1:] if isinstance(s, Slab) and s.rgb == SHIRT_RGB]
    assert 2 * trunk.half_size_m[0] == pytest.approx(body.torso_length_m)
    assert trunk.centre_m[0] - trunk.half_size_m[0] == pytest.approx(0.0)  # from the hip
    assert 2 * trunk.half_size_m[1] == pytest.approx(CHEST_DEPTH_RATIO * body.height_m)
    assert 2 * trunk.half_size_m[1] > 0.1  # a body, not a rod
    head = max((s for s in torso.shapes if isinstance(s, Ball)), key=lambda b: b.radius_m)
    assert 2 * head.radius_m == pytest.approx(HEAD_HEIGHT_RATIO * body.height_m)
    thighs = [s for s in fig.part("person/thigh").shapes if s.start_m[2] == s.end_m[2]]
    assert thighs
    assert all(s.end_m[0] - s.start_m[0] == pytest.approx(body.thigh_length_m) for s in thighs)
    # the arm's links: Drillis and Contini's upper arm and forearm
    arms = [s for s in torso.shapes if isinstance(s, Capsule) and s.rgb == SHIRT_RGB]
    shoulders = shoulder_points_m(body)
    uppers = [s for s in arms if s.start_m in shoulders and s.end_m not in shoulders]
    assert len(uppers) == 2
    for s in uppers:
        length = np.linalg.norm(np.subtract(s.end_m, s.start_m))
        assert length == pytest.approx(UPPER_ARM_RATIO * body.height_m)


@pytest.mark.parametrize("subject", sorted(SUBJECTS))
def test_head_is_beyond_the_shoulders_and_the_torso_ends_at_the_statics_shoulder(
    subject: int,
) -> None:
    traj = _trajectory(subject)
    fig = trajectory_figure(traj, ROBOT, 50.0)
    body = Body(traj.profile.height_m, traj.profile.weight_kg)
    torso = fig.part("person/torso")
    head = max((s for s in torso.shapes if isinstance(s, Ball)), key=lambda b: b.radius_m)
    head_w = world_points(torso, np.array([head.centre_m[:2]]))[:, 0]
    top_w = world_points(torso, np.array([[body.torso_length_m, 0.0]]))[:, 0]
    for k in traj.keyframes:
        i = int(np.argmin(np.abs(fig.t_s - k.t_s)))
        np.testing.assert_allclose(
            top_w[i], posture_points_m(body, ROBOT, k.raw)["shoulder"], atol=1e-9
        )
    # the head beyond the shoulder along the torso, never below the hip
    u = top_w - fig.legs.hip_m
    assert (np.einsum("ij,ij->i", head_w - top_w, u) > 0).all()
    assert (head_w[:, 1] > fig.legs.hip_m[:, 1]).all()
    # and above the shoulder wherever the torso leans up from the hip
    up = u[:, 1] > 0
    assert up.any() and (head_w[up, 1] > top_w[up, 1]).all()


def test_arms_end_on_the_handles_of_the_holder(demo_figure: tuple[Figure, Body]) -> None:
    """Each hand's middle is on a handle of the pad, in every frame (the holder rides with the
    torso), and the arm starts at the shoulder."""
    fig, body = demo_figure
    torso, pad = fig.part("person/torso"), fig.part("holder/pad")
    hands = [
        s
        for s in torso.shapes
        if isinstance(s, Capsule) and s.rgb == PERSON_RGB and s.start_m[2] != 0.0
    ]
    bars = [s for s in pad.shapes if isinstance(s, Capsule) and s.start_m[1] == s.end_m[1]]
    assert len(bars) == 2 and len(hands) >= 2
    for grip in grip_points_m(body):
        # the hand's middle is the grip (the forearm and half the hand reach it exactly)
        mids = [0.5 * (np.array(h.start_m) + np.array(h.end_m)) for h in hands]
        assert min(np.linalg.norm(m - np.array(grip)) for m in mids) < 1e-9
        bar = min(bars, key=lambda s: abs(s.start_m[2] - grip[2]))
        mid_w = world_points(torso, np.array([grip[:2]]))[:, 0]
        bar_w = world_points(pad, np.array([0.5 * np.add(bar.start_m, bar.end_m)[:2]]))[:, 0]
        np.testing.assert_allclose(mid_w, bar_w, atol=1e-9)
        assert abs(bar.start_m[2] - grip[2]) < 1e-12


def test_the_seat_is_under_the_hip_at_the_start_of_the_lift(
    demo_figure: tuple[Figure, Body],
) -> None:
    fig, body = demo_figure
    seat = fig.part("room/seat")
    assert seat.motion is None  # fixed
    cushion = seat.shapes[0]
    assert isinstance(cushion, Slab)
    top = cushion.centre_m[1] + cushion.half_size_m[1]
    i0 = int(np.argmin(np.abs(fig.t_s)))
    hip_x, hip_y = fig.legs.hip_m[i0]
    assert top == pytest.approx(seat_top_m(body, (hip_x, hip_y)))
    assert top == pytest.approx(hip_y - THIGH_RADIUS_RATIO * body.height_m)
    lo, hi = (
        cushion.centre_m[0] - cushion.half_size_m[0],
        cushion.centre_m[0] + cushion.half_size_m[0],
    )
    assert lo < hip_x < hi
    # the person leaves it: by the end of the lift the hip is well above and in front of it
    assert fig.legs.hip_m[-1, 1] > top + 0.15
    assert fig.legs.hip_m[-1, 0] < lo


def test_a_lowering_ends_on_the_seat() -> None:
    """A lowering runs C4 -> C0: the seat is under the hip where it ends, not where it starts
    (the lift's seat rule with the lift time reversed), and the person starts well above it."""
    p = plan("demo", profiles_folder=BUNDLED_PROFILES, lower=True)
    body = Body(p.profile.height_m, p.profile.weight_kg)
    fig = trajectory_figure(p.trajectory, p.robot, 50.0)
    cushion = fig.part("room/seat").shapes[0]
    assert isinstance(cushion, Slab)
    top = cushion.centre_m[1] + cushion.half_size_m[1]
    hip_x, hip_y = fig.legs.hip_m[-1]
    assert top == pytest.approx(seat_top_m(body, (hip_x, hip_y)))
    assert fig.legs.hip_m[0, 1] > top + 0.15
    # the same seat as the lift's: the lowering puts the person back where the lift took them
    lift = trajectory_figure(plan("demo", profiles_folder=BUNDLED_PROFILES).trajectory, p.robot, 50)
    lift_cushion = lift.part("room/seat").shapes[0]
    assert isinstance(lift_cushion, Slab)
    assert lift_cushion.centre_m == pytest.approx(cushion.centre_m, abs=1e-6)


def test_nothing_drawn_cuts_the_seat_or_the_saddle_at_the_end(
    demo_figure: tuple[Figure, Body],
) -> None:
    """The saddle is behind the thighs at the end (its front edge past the thigh's back
    surface at the saddle's height)."""
    fig, body = demo_figure
    saddle = fig.part("robot/saddle").shapes[0]
    assert isinstance(saddle, Slab)
    front = saddle.centre_m[0] - saddle.half_size_m[0]
    knee = fig.part("person/thigh").motion
    assert knee is not None
    k, a = knee.origin_m[-1], knee.angle_rad[-1]
    y = ROBOT.saddle_height_m
    x_at = k[0] + (y - k[1]) / math.tan(a)
    assert front >= x_at + THIGH_RADIUS_RATIO * body.height_m - 1e-9


def test_chest_gauge_runs_from_the_arrows_point_to_the_limit_on_its_line() -> None:
    """The gauge starts where the arrow meets the pad and runs back along the arrow's line to
    the limit's length; the arrow's tail is on it at the force (short of the red tick under the
    limit, past it over); it is at the arrow's depth, not a separate object."""
    t = np.array([0.0, 1.0, 2.0])
    pose = np.array([[0.5, 1.2, math.radians(27.0)]] * 3)
    chest = np.array([100.0, 300.0, np.nan])
    fig = build_figure(
        BODY, ROBOT, t, pose, TableCompensation(26.0), chest_n=chest, chest_limit_n=200.0
    )
    gauge = fig.part("holder/chest_gauge")
    assert gauge.motion is not None and gauge.motion.visible is not None
    np.testing.assert_array_equal(gauge.motion.visible, [True, True, False])
    rod = gauge.shapes[0]
    assert isinstance(rod, Capsule)
    a = fig.chest_force
    tip = (a.origin_m + a.vector_m)[:2, :2]
    start, end = world_points(gauge, np.array([rod.start_m[:2], rod.end_m[:2]]))[:2].transpose(
        1, 0, 2
    )
    np.testing.assert_allclose(start, tip, atol=1e-12)  # at the arrow's point on the pad
    n = a.vector_m[:2, :2] / np.linalg.norm(a.vector_m[:2, :2], axis=1)[:, None]
    np.testing.assert_allclose(end, tip - 200.0 * ARROW_M_PER_N * n, atol=1e-12)
    assert rod.start_m[2] == rod.end_m[2] == pytest.approx(a.origin_m[0, 2])
    assert rod.radius_m < 0.5 * ARROW_RADIUS_M  # inside the arrow's shaft
    # the tails lie on the rod's line, at the force along it
    tails = a.origin_m[:2, :2]
    along = np.einsum("ij,ij->i", tip - tails, n)
    np.testing.assert_allclose(along, chest[:2] * ARROW_M_PER_N, atol=1e-12)
    off = (tails - tip) - np.einsum("ij,ij->i", tails - tip, n)[:, None] * n
    np.testing.assert_allclose(off, 0.0, atol=1e-12)
    # the red tick at the limit, the amber one at 80 %, on the rod
    ticks = {s.rgb: s for s in gauge.shapes[1:] if isinstance(s, Slab)}
    assert ticks[FORCE_OVER_RGB].centre_m[:2] == pytest.approx((200.0 * ARROW_M_PER_N, 0.0))
    assert ticks[FORCE_NEAR_RGB].centre_m[:2] == pytest.approx((160.0 * ARROW_M_PER_N, 0.0))
    assert along[0] < ticks[FORCE_OVER_RGB].centre_m[0] < along[1]
    # no limit, no gauge (and no floating plate either way)
    bare = build_figure(BODY, ROBOT, t, pose, TableCompensation(26.0), chest_n=chest)
    for path in ("holder/chest_gauge", "holder/chest_limit"):
        with pytest.raises(KeyError):
            bare.part(path)
    with pytest.raises(KeyError):
        fig.part("holder/chest_limit")


def _z_extent(shape: object) -> float:
    if isinstance(shape, Capsule):
        return max(abs(shape.start_m[2]), abs(shape.end_m[2])) + shape.radius_m
    if isinstance(shape, Ball):
        return abs(shape.centre_m[2]) + shape.radius_m
    assert isinstance(shape, Slab)
    return abs(shape.centre_m[2]) + shape.half_size_m[2]


def test_the_chest_arrow_is_in_front_of_the_person_for_the_side_view(
    demo_figure: tuple[Figure, Body],
) -> None:
    """The side view looks from +z: the arrow is nearer to it than any part of the person or
    the holder (no arm hides it), at C0, C2 and C4 alike (it is at one depth)."""
    fig, body = demo_figure
    z = fig.chest_force.origin_m[:, 2]
    assert np.ptp(z) == 0.0
    nearest = max(
        _z_extent(s)
        for p in fig.parts
        if p.path.startswith(("person/", "holder/pad", "holder/commanded"))
        for s in p.shapes
    )
    assert z[0] > nearest + ARROW_RADIUS_M
    assert z[0] == pytest.approx(chest_arrow_z_m(body))


def test_chest_arrows_at_c0_and_c4_differ_visibly(demo_figure: tuple[Figure, Body]) -> None:
    """The demo's planned chest force goes from 198 N (C0) to 229 N (C4): 1.5 mm/N makes that
    47 mm of arrow, and the 200 N tick of a gauge falls between the two tails."""
    fig, _ = demo_figure
    length = np.linalg.norm(fig.chest_force.vector_m, axis=1)
    c0, c4 = length[0], length[-1]
    assert c4 - c0 > 0.04
    assert c0 < 200.0 * ARROW_M_PER_N < c4


def test_the_head_is_the_only_head(demo_figure: tuple[Figure, Body]) -> None:
    """The head is by far the largest round shape of the figure (the pelvis is square-ended,
    its corner rounded by much less), and it is at the torso's top end."""
    fig, body = demo_figure
    torso = fig.part("person/torso")
    head = max((s for s in torso.shapes if isinstance(s, Ball)), key=lambda b: b.radius_m)
    others = [
        s.radius_m
        for p in fig.parts
        for s in p.shapes
        if isinstance(s, Ball | Capsule) and s is not head
    ]
    assert head.radius_m > 1.5 * max(others)
    # the pelvis ends PELVIS_BELOW_HIP_RATIO of the height below the hip, no rounder than the
    # thigh
    low = min(
        (s.centre_m[0] - s.half_size_m[0])
        if isinstance(s, Slab)
        else min(s.start_m[0], s.end_m[0]) - s.radius_m
        for s in torso.shapes
        if isinstance(s, Slab | Capsule)
    )
    assert low == pytest.approx(-PELVIS_BELOW_HIP_RATIO * body.height_m)
    pelvis = [s for s in torso.shapes if s.rgb == CLOTH_RGB]
    assert pelvis and all(
        s.radius_m <= THIGH_RADIUS_RATIO * body.height_m for s in pelvis if isinstance(s, Capsule)
    )
    trunk = torso.shapes[0]
    assert isinstance(trunk, Slab)
    boxes = [s for s in pelvis if isinstance(s, Slab)]
    assert all(s.half_size_m[2] == trunk.half_size_m[2] for s in boxes)  # the trunk's breadth
    assert max(s.centre_m[0] + s.half_size_m[0] for s in boxes) == pytest.approx(0.0)  # joined
    assert head.centre_m[0] > body.torso_length_m


def test_the_robot_arm_reaches_the_pad_on_the_chest(demo_figure: tuple[Figure, Body]) -> None:
    """The arm runs from the column (x = 0) to the holder joint of the pad that sits on the
    chest, in every frame; the commanded pose is only a thin outline, not joined to it."""
    fig, _ = demo_figure
    arm, pad = fig.part("robot/arm"), fig.part("holder/pad")
    assert arm.motion is not None and arm.motion.stretch is not None and pad.motion is not None
    (bar,) = arm.shapes
    assert isinstance(bar, Slab)
    np.testing.assert_array_equal(arm.motion.origin_m[:, 0], 0.0)
    near_end = bar.centre_m[0] - bar.half_size_m[0]
    far_end = (bar.centre_m[0] + bar.half_size_m[0]) * arm.motion.stretch
    assert near_end == 0.0
    np.testing.assert_allclose(far_end, pad.motion.origin_m[:, 0], atol=1e-12)
    np.testing.assert_allclose(arm.motion.origin_m[:, 1], pad.motion.origin_m[:, 1], atol=1e-12)
    np.testing.assert_array_equal(arm.motion.angle_rad, 0.0)
    # the commanded pose: four thin rods outlining the pad, on its far side
    ghost = fig.part("holder/commanded")
    pad_slab = pad.shapes[0]
    assert isinstance(pad_slab, Slab)
    assert len(ghost.shapes) == 4
    assert all(isinstance(s, Capsule) and s.radius_m <= 0.005 for s in ghost.shapes)
    corners = {c for s in ghost.shapes if isinstance(s, Capsule) for c in (s.start_m, s.end_m)}
    (cx, cy, cz), (hx, hy, hz) = pad_slab.centre_m, pad_slab.half_size_m
    assert corners == {(cx + a * hx, cy + b * hy, cz - hz) for a in (-1, 1) for b in (-1, 1)}
    # at C0 the commanded pose is far from the pad: the arm does not go there
    assert ghost.motion is not None
    gap = np.linalg.norm(ghost.motion.origin_m[0] - pad.motion.origin_m[0])
    assert gap > 0.1


def test_the_saddle_stands_on_its_post_on_the_robots_base(
    demo_figure: tuple[Figure, Body],
) -> None:
    """The saddle at the configured height, on a post from the floor to its underside, the post
    on the base that joins the column and the pedal: nothing of the robot floats."""
    fig, _ = demo_figure
    saddle, post = fig.part("robot/saddle").shapes
    assert isinstance(saddle, Slab) and isinstance(post, Slab)
    assert saddle.centre_m[1] + saddle.half_size_m[1] == pytest.approx(ROBOT.saddle_height_m)
    bottom, top = (post.centre_m[1] + s * post.half_size_m[1] for s in (-1, 1))
    assert bottom == pytest.approx(-PEDAL_THICKNESS_M)
    assert top == pytest.approx(saddle.centre_m[1] - saddle.half_size_m[1])
    assert post.centre_m[0] == pytest.approx(saddle.centre_m[0])
    (base,) = fig.part("robot/base").shapes
    (pedal,) = fig.part("robot/pedal").shapes
    assert isinstance(base, Slab) and isinstance(pedal, Slab)
    lo, hi = base.centre_m[0] - base.half_size_m[0], base.centre_m[0] + base.half_size_m[0]
    assert lo <= -COLUMN_WIDTH_M + 1e-12
    assert hi >= post.centre_m[0] + post.half_size_m[0] - 1e-12
    assert lo < pedal.centre_m[0] - pedal.half_size_m[0]
    assert pedal.centre_m[0] + pedal.half_size_m[0] < hi
    assert base.centre_m[1] - base.half_size_m[1] == pytest.approx(-PEDAL_THICKNESS_M)
    # under the buttocks at the end of the lift: the saddle's span holds the pelvis's x at C4
    torso = fig.part("person/torso")
    assert torso.motion is not None
    buttock = world_points(torso, np.array([[0.0, -0.5 * CHEST_DEPTH_RATIO * 1.74]]))[-1, 0]
    assert saddle.centre_m[0] - saddle.half_size_m[0] < buttock[0]
    assert buttock[0] < saddle.centre_m[0] + saddle.half_size_m[0]


def test_bounds_hold_everything_drawn(demo_figure: tuple[Figure, Body]) -> None:
    fig, body = demo_figure
    x0, x1, y0, y1 = fig.bounds_m()
    assert x0 <= -COLUMN_WIDTH_M + 1e-9 and y1 >= COLUMN_HEIGHT_M - 1e-9
    head_top = max(
        float(fig.legs.hip_m[:, 1].max()) + body.torso_length_m, 0.0
    )  # a loose bound: nothing of the person is above hip + torso + head
    assert (
        y1 < head_top + HEAD_HEIGHT_RATIO * body.height_m + NECK_LENGTH_RATIO * body.height_m + 0.3
    )
    assert y0 == pytest.approx(-PEDAL_THICKNESS_M)
    assert x1 > fig.legs.hip_m[0, 0]


@pytest.mark.parametrize("subject", sorted(SUBJECTS))
def test_the_seat_stays_off_the_legs_at_the_start(subject: int) -> None:
    """Whichever way the thigh runs from the hip at C0, the seat's top is under the hip and
    the seat ends short of the shin (never behind the knee it would cut)."""
    traj = _trajectory(subject)
    fig = trajectory_figure(traj, ROBOT, 50.0)
    body = Body(traj.profile.height_m, traj.profile.weight_kg)
    cushion = fig.part("room/seat").shapes[0]
    assert isinstance(cushion, Slab)
    lo, hi = (cushion.centre_m[0] + sign * cushion.half_size_m[0] for sign in (-1, 1))
    hip_x = fig.legs.hip_m[0, 0]
    knee = fig.part("person/thigh").motion
    assert knee is not None
    knee_x = knee.origin_m[0, 0]
    assert lo < hip_x < hi
    if knee_x > hip_x:
        assert hi < knee_x - CALF_RADIUS_RATIO * body.height_m
