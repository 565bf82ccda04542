"""The 3-D figure of the person on the chest holder, computed from the model; numpy only.

What is drawn (``docs/replay.md`` has the reasons):

* the person's four links, foot, calf, thigh-and-pelvis and torso (with a head, for reading
  only), at the **uncompensated** pose of the lift phase: a holder pose (x, y, alpha) commanded
  or measured at lift time t is mapped back through Eq. 12, x_c = x / lambda(t),
  y_c = y / mu(t), alpha_c = alpha - delta(t) (:func:`uncompensate`), and the legs are posed by
  the model's inverse kinematics (:func:`leg_inverse_kinematics_arrays`, the vectorised form of
  :func:`liftcli.statics.leg_inverse_kinematics`). The compensated pose is what the robot
  drives; the model's person exists only at the uncompensated one (for the paper's
  subjects every commanded pose is far beyond the legs' reach);
* lambda, mu and delta between the knots as the mock robot's person takes them
  (:class:`PlanCompensation`: the plan over the interpolated raw postures), so a replay shows
  the person the mock lifted; Table 2/3 alone (:class:`TableCompensation`) only when the
  keyframes are unknown;
* of the two knee solutions, the one nearest a reference calf angle (the statics postures'
  angles, interpolated in time); the flexed knee when there is none;
* where the hip is out of the legs' reach the legs are drawn straight, from the ankle toward
  the hip, and the frame is flagged ``reachable = False`` (a red marker at the hip): the gap
  between the legs and the hip is visible, nothing is stretched;
* the chest holder's pad on the chest at the model's holder joint, and a ghost of the holder at
  the robot's commanded pose, joined to the lift column by the arm;
* the chest force as an arrow along the holder's normal n = (sin a, cos a), onto the chest, its
  length proportional to the force and its colour set by the force against its limit;
* the pedal, the saddle and the lift column, which do not move.

The figure is planar in the model (the sagittal x-y plane of the robot frame); z is lateral,
used only to draw two legs and give the parts a width. Everything is SI; the adapters
(``rerun_view``, ``meshcat_view``) draw it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from liftcli.body import Body
from liftcli.compensation import (
    DELTA_DEG,
    PAPER_DURATION_S,
    TABLE2_MU,
    TABLE2_TIMES_S,
    lambda_at,
)
from liftcli.robotconfig import RobotConfig
from liftcli.statics import holder_offset_m
from liftcli.trajectory import Trajectory, hermite_eval, pchip_knot_velocities

FloatArray = npt.NDArray[np.float64]
Rgb = tuple[int, int, int]

# Drawing-only proportions: the statics does not use them.
FOOT_LENGTH_RATIO = 0.152  # foot length / height (Drillis and Contini, 1966)
HEEL_BEHIND_ANKLE_FRACTION = 0.2  # of the foot's length, behind the ankle (away from the toes)
LEG_HALF_SPACING_RATIO = 0.05  # legs drawn at z = +-0.05 height
HEAD_RADIUS_RATIO = 0.06
LIMB_RADIUS_RATIO = 0.028
TORSO_RADIUS_RATIO = 0.07
PAD_LENGTH_M = 0.24
PAD_THICKNESS_M = 0.03
PAD_WIDTH_M = 0.34
PEDAL_THICKNESS_M = 0.03
SADDLE_LENGTH_M = 0.30
SADDLE_THICKNESS_M = 0.05
COLUMN_WIDTH_M = 0.10
COLUMN_HEIGHT_M = 1.60
ARROW_M_PER_N = 0.001  # 1 mm of arrow per newton of chest force

# Colours (RGB): skin and cloth for the person, greys for the robot, traffic lights for force.
PERSON_RGB: Rgb = (222, 184, 150)
CLOTH_RGB: Rgb = (70, 110, 170)
HOLDER_RGB: Rgb = (120, 120, 130)
GHOST_RGB: Rgb = (190, 190, 200)
ROBOT_RGB: Rgb = (90, 90, 100)
SADDLE_RGB: Rgb = (150, 100, 60)
UNREACHABLE_RGB: Rgb = (230, 40, 40)
FORCE_OK_RGB: Rgb = (40, 170, 70)
FORCE_NEAR_RGB: Rgb = (240, 170, 20)
FORCE_OVER_RGB: Rgb = (220, 30, 30)
FORCE_UNKNOWN_RGB: Rgb = (60, 120, 220)
NEAR_LIMIT_FRACTION = 0.8  # amber from 80 % of the limit


# ---------------------------------------------------------------------------------------------
# Model: uncompensation and the legs' inverse kinematics, vectorised over frames.


class TableCompensation:
    """Eq. 12's factors from the tables alone: :func:`liftcli.compensation.compensation_at`
    (lambda from Table 3's line, mu interpolated in Table 2, delta = 21.4 deg), vectorised.

    The fallback for a lift whose keyframes are unknown. Between the knots it does not match
    the planned trajectory's own interpolation (for Subject 3's Table 5 lift the hip
    would sit up to about 12 mm beyond the legs' reach between C1 and C3), so
    :class:`PlanCompensation` is used whenever the plan is known.
    """

    def __init__(self, duration_s: float) -> None:
        self.duration_s = duration_s

    def factors(self, t_s: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        d = self.duration_s
        t_paper = np.clip(np.asarray(t_s, dtype=float), 0.0, d) * (PAPER_DURATION_S / d)
        lam = np.asarray(lambda_at(t_paper), dtype=float)  # a line: broadcasts
        mu = np.interp(t_paper, TABLE2_TIMES_S, TABLE2_MU)
        return lam, mu, np.full_like(lam, math.radians(DELTA_DEG))


class PlanCompensation:
    """Eq. 12's factors along a planned lift, as the mock robot's person takes them
    (:meth:`liftcli.robot.person.PersonModel.compensation`): the planned trajectory over the
    Hermite interpolation (PCHIP, rest to rest) of the raw statics postures through the same
    knots, lambda = x_plan / x_raw, mu = y_plan / y_raw, delta = alpha_plan - alpha_raw. At the
    knots these are Table 2/3's values; between them the plan, uncompensated, is the raw
    postures' own interpolation. Where a raw coordinate is within 1 mm of zero (no ratio) the
    knot values are interpolated linearly, as the mock does.
    """

    MIN_RAW_M = 1e-3

    def __init__(
        self,
        knot_t_s: npt.ArrayLike,
        planned: npt.ArrayLike,
        planned_velocity: npt.ArrayLike,
        raw: npt.ArrayLike,
    ) -> None:
        self.knot_t_s = np.asarray(knot_t_s, dtype=float)
        self.planned = np.asarray(planned, dtype=float).reshape(-1, 3)
        self.planned_velocity = np.asarray(planned_velocity, dtype=float).reshape(-1, 3)
        self.raw = np.asarray(raw, dtype=float).reshape(-1, 3)
        self.raw_velocity = pchip_knot_velocities(self.knot_t_s, self.raw)

    @classmethod
    def of(cls, traj: Trajectory) -> PlanCompensation:
        raw = [[k.raw.x_m, k.raw.y_m, k.raw.alpha_rad] for k in traj.keyframes]
        return cls(traj.knot_times_s, traj.knot_values, traj.knot_velocities, raw)

    def factors(self, t_s: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        t = np.clip(np.asarray(t_s, dtype=float), self.knot_t_s[0], self.knot_t_s[-1])
        plan, _, _ = hermite_eval(self.knot_t_s, self.planned, self.planned_velocity, t)
        raw, _, _ = hermite_eval(self.knot_t_s, self.raw, self.raw_velocity, t)
        knot_ratio = self.planned / np.where(self.raw == 0.0, np.nan, self.raw)
        out = []
        for j in (0, 1):
            ok = np.abs(raw[:, j]) > self.MIN_RAW_M
            fallback = np.interp(t, self.knot_t_s, knot_ratio[:, j])
            with np.errstate(divide="ignore", invalid="ignore"):
                out.append(np.where(ok, plan[:, j] / raw[:, j], fallback))
        return out[0], out[1], plan[:, 2] - raw[:, 2]


Compensator = TableCompensation | PlanCompensation


def uncompensate(t_s: FloatArray, pose: FloatArray, compensation: Compensator) -> FloatArray:
    """Holder poses (n, 3: x_m, y_m, alpha_rad) at lift times ``t_s`` back to the model's:
    the inverse of Eq. 12 at the same lift phase, x / lambda, y / mu, alpha - delta; lift
    times outside the lift are clamped to it."""
    lam, mu, delta = compensation.factors(np.asarray(t_s, dtype=float))
    out = np.array(pose, dtype=float, copy=True)
    out[:, 0] /= lam
    out[:, 1] /= mu
    out[:, 2] -= delta
    return out


@dataclass(frozen=True)
class LegSolution:
    calf_rad: FloatArray  # theta1, ankle -> knee
    thigh_rad: FloatArray  # theta2, knee -> hip
    reachable: npt.NDArray[np.bool_]
    hip_m: FloatArray  # (n, 2): where the pose puts the hip


def leg_inverse_kinematics_arrays(
    body: Body,
    robot: RobotConfig,
    pose: FloatArray,
    prefer_calf_rad: FloatArray | None = None,
) -> LegSolution:
    """Both knee solutions for each pose, keeping the one nearest ``prefer_calf_rad``.

    The same geometry as :func:`liftcli.statics.leg_inverse_kinematics` (tests check they
    agree), over arrays and without raising: an unreachable hip gives a straight leg aimed at
    it and ``reachable`` False. Without a preference the flexed knee (toward the robot) is kept.
    """
    x, y, alpha = pose[:, 0], pose[:, 1], pose[:, 2]
    off_x, off_y = holder_offset_m(body, alpha)
    hip_x, hip_y = x - off_x, y - off_y
    dx, dy = hip_x - robot.ankle_x_m, hip_y - robot.ankle_y_m
    dist = np.hypot(dx, dy)
    l1, l2 = body.calf_length_m, body.thigh_length_m
    tol = 1e-12 * (l1 + l2)  # as statics: a straight leg computed back lands a few ulp long
    reachable = (dist <= l1 + l2 + tol) & (dist >= abs(l1 - l2) - tol) & (dist > 0.0)
    psi = np.arctan2(dy, dx)
    with np.errstate(invalid="ignore", divide="ignore"):
        cos_beta = np.clip((l1 * l1 + dist * dist - l2 * l2) / (2 * l1 * dist), -1.0, 1.0)
    beta = np.where(reachable, np.arccos(np.nan_to_num(cos_beta)), 0.0)
    flexed, hyper = psi + beta, psi - beta
    if prefer_calf_rad is None:
        calf = flexed
    else:
        pick_hyper = _angle_gap(hyper, prefer_calf_rad) < _angle_gap(flexed, prefer_calf_rad)
        calf = np.where(pick_hyper, hyper, flexed)
    knee_x = robot.ankle_x_m + l1 * np.cos(calf)
    knee_y = robot.ankle_y_m + l1 * np.sin(calf)
    thigh = np.where(reachable, np.arctan2(hip_y - knee_y, hip_x - knee_x), psi)
    return LegSolution(calf, thigh, reachable, np.column_stack([hip_x, hip_y]))


def _angle_gap(a: FloatArray, b: FloatArray) -> FloatArray:
    return np.abs((a - b + math.pi) % (2 * math.pi) - math.pi)


# ---------------------------------------------------------------------------------------------
# What the adapters draw.


@dataclass(frozen=True)
class Capsule:
    """A rod between two points of its part's frame (m)."""

    start_m: tuple[float, float, float]
    end_m: tuple[float, float, float]
    radius_m: float
    rgb: Rgb


@dataclass(frozen=True)
class Ball:
    centre_m: tuple[float, float, float]
    radius_m: float
    rgb: Rgb


@dataclass(frozen=True)
class Slab:
    """A box: centre and half sizes along the part frame's axes (m)."""

    centre_m: tuple[float, float, float]
    half_size_m: tuple[float, float, float]
    rgb: Rgb


Shape = Capsule | Ball | Slab


@dataclass(frozen=True)
class Motion:
    """A part's frame over time: origin in the sagittal plane and rotation about z.

    ``stretch`` scales the part along its own x axis (the arm's reach); ``visible`` False hides
    it in that frame (the out-of-reach marker).
    """

    origin_m: FloatArray  # (n, 2)
    angle_rad: FloatArray  # (n,)
    stretch: FloatArray | None = None  # (n,)
    visible: npt.NDArray[np.bool_] | None = None  # (n,)


@dataclass(frozen=True)
class Part:
    """A named group of shapes; ``motion`` None means fixed in the robot frame."""

    path: str  # e.g. "person/calf"
    shapes: tuple[Shape, ...]
    motion: Motion | None = None


@dataclass(frozen=True)
class ForceArrow:
    """The chest force on the person: arrow from ``origin_m`` along ``vector_m`` (n, 3 each)."""

    origin_m: FloatArray
    vector_m: FloatArray
    rgb: npt.NDArray[np.uint8]  # (n, 3)
    chest_n: FloatArray  # (n,), NaN where unknown
    limit_n: float | None


@dataclass(frozen=True)
class Figure:
    """Everything the viewers draw, frame by frame, in the robot frame (m, rad)."""

    t_s: FloatArray  # (n,) lift time of each frame
    commanded_pose: FloatArray  # (n, 3) the holder pose given: x_m, y_m, alpha_rad
    model_pose: FloatArray  # (n, 3) where the person is drawn (uncompensated)
    legs: LegSolution
    parts: tuple[Part, ...]
    chest_force: ForceArrow
    notes: tuple[str, ...] = field(default=())

    @property
    def n_frames(self) -> int:
        return len(self.t_s)

    @property
    def unreachable_spans_s(self) -> list[tuple[float, float]]:
        """[start, end] lift times of each run of frames whose hip is out of the legs' reach."""
        return _runs(self.t_s, ~self.legs.reachable)

    def part(self, path: str) -> Part:
        for p in self.parts:
            if p.path == path:
                return p
        raise KeyError(path)


def _runs(t_s: FloatArray, mask: npt.NDArray[np.bool_]) -> list[tuple[float, float]]:
    if not mask.any():
        return []
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(np.int8), [0]])))
    return [
        (float(t_s[a]), float(t_s[b - 1])) for a, b in zip(edges[::2], edges[1::2], strict=True)
    ]


def force_colors(chest_n: FloatArray, limit_n: float | None) -> npt.NDArray[np.uint8]:
    """Green below 80 % of the limit, amber up to it, red above; blue with no limit known."""
    out = np.empty((len(chest_n), 3), dtype=np.uint8)
    if limit_n is None:
        out[:] = FORCE_UNKNOWN_RGB
    else:
        ratio = chest_n / limit_n
        out[:] = FORCE_OK_RGB
        out[ratio >= NEAR_LIMIT_FRACTION] = FORCE_NEAR_RGB
        out[ratio > 1.0] = FORCE_OVER_RGB
    out[~np.isfinite(chest_n)] = GHOST_RGB
    return out


def build_figure(
    body: Body,
    robot: RobotConfig,
    t_s: npt.ArrayLike,
    commanded_pose: npt.ArrayLike,
    compensation: Compensator,
    *,
    chest_n: npt.ArrayLike | None = None,
    chest_limit_n: float | None = None,
    prefer_calf_rad: npt.ArrayLike | None = None,
) -> Figure:
    """The figure for holder poses (n, 3) at lift times ``t_s``, uncompensated by
    ``compensation`` (:class:`PlanCompensation` when the plan is known).

    Frames whose pose is not finite are dropped (a gap in a recording).
    """
    t = np.asarray(t_s, dtype=float)
    cmd = np.asarray(commanded_pose, dtype=float).reshape(-1, 3)
    if len(t) != len(cmd):
        raise ValueError(f"{len(t)} times for {len(cmd)} poses")
    chest = np.full(len(t), np.nan) if chest_n is None else np.asarray(chest_n, dtype=float).copy()
    prefer = None if prefer_calf_rad is None else np.asarray(prefer_calf_rad, dtype=float)
    keep = np.isfinite(t) & np.isfinite(cmd).all(axis=1)
    if not keep.all():
        t, cmd, chest = t[keep], cmd[keep], chest[keep]
        prefer = None if prefer is None else prefer[keep]
    model = uncompensate(t, cmd, compensation)
    legs = leg_inverse_kinematics_arrays(body, robot, model, prefer)
    torso_rad = math.pi - model[:, 2]
    n = len(t)

    h = body.height_m
    limb_r = LIMB_RADIUS_RATIO * h
    half = LEG_HALF_SPACING_RATIO * h
    l1, l2, l3 = body.calf_length_m, body.thigh_length_m, body.torso_length_m
    b2 = body.holder_normal_offset_m
    knee = np.column_stack(
        [robot.ankle_x_m + l1 * np.cos(legs.calf_rad), robot.ankle_y_m + l1 * np.sin(legs.calf_rad)]
    )
    ankle = np.tile([robot.ankle_x_m, robot.ankle_y_m], (n, 1))
    foot_len = FOOT_LENGTH_RATIO * h
    heel_x = robot.ankle_x_m + HEEL_BEHIND_ANKLE_FRACTION * foot_len
    toe_x = heel_x - foot_len
    foot_shapes: list[Shape] = []
    for z in (-half, half):
        ankle3 = (robot.ankle_x_m, robot.ankle_y_m, z)
        foot_shapes += [
            Capsule(ankle3, (heel_x, 0.5 * limb_r, z), 0.7 * limb_r, PERSON_RGB),
            Capsule((heel_x, 0.5 * limb_r, z), (toe_x, 0.5 * limb_r, z), 0.7 * limb_r, PERSON_RGB),
            Capsule((toe_x, 0.5 * limb_r, z), ankle3, 0.7 * limb_r, PERSON_RGB),
        ]

    # Torso frame: x along the torso (hip to head), y = -n, toward the holder. The link line is
    # taken as the chest's surface: the torso's body is drawn behind it (y < 0), the pad in
    # front of it, between the chest (y = 0) and the holder joint (y = b2) it pivots on. The pad
    # spans the chest from below the holder joint to beyond the chest contact.
    joint_along = body.holder_along_torso_from_hip_m
    contact_along = body.chest_contact_from_hip_m
    pad_lo = min(joint_along, contact_along) - 0.5 * PAD_LENGTH_M
    pad_hi = max(joint_along, contact_along) + 0.05
    pad_thick = min(PAD_THICKNESS_M, b2)
    pad = Slab(  # in the holder joint's frame: the joint sits b2 in front of the chest
        (0.5 * (pad_lo + pad_hi) - joint_along, 0.5 * pad_thick - b2, 0.0),
        (0.5 * (pad_hi - pad_lo), 0.5 * pad_thick, 0.5 * PAD_WIDTH_M),
        HOLDER_RGB,
    )
    ghost = Slab(pad.centre_m, pad.half_size_m, GHOST_RGB)

    # Chest force on the person, along n, ending on the pad's face at the chest contact.
    sa, ca = np.sin(model[:, 2]), np.cos(model[:, 2])
    u = np.column_stack([-ca, sa])
    nrm = np.column_stack([sa, ca])
    tip = legs.hip_m + contact_along * u - pad_thick * nrm
    length = np.where(np.isfinite(chest), np.maximum(chest, 0.0) * ARROW_M_PER_N, 0.0)
    vector = nrm * length[:, None]
    arrow = ForceArrow(
        origin_m=_lift3(tip - vector),
        vector_m=_lift3(vector),
        rgb=force_colors(chest, chest_limit_n),
        chest_n=chest,
        limit_n=chest_limit_n,
    )

    # under the buttocks at the end of the lift: from just before the hip, away from the robot
    saddle_x = (legs.hip_m[-1, 0] if n else robot.ankle_x_m) + 0.5 * SADDLE_LENGTH_M - 0.05
    head_r = HEAD_RADIUS_RATIO * h
    torso_r = TORSO_RADIUS_RATIO * h
    parts = (
        Part("person/foot", tuple(foot_shapes)),
        Part(
            "person/calf",
            tuple(Capsule((0, 0, z), (l1, 0, z), limb_r, CLOTH_RGB) for z in (-half, half)),
            Motion(ankle, legs.calf_rad),
        ),
        Part(
            "person/thigh",
            (
                *(Capsule((0, 0, z), (l2, 0, z), 1.2 * limb_r, CLOTH_RGB) for z in (-half, half)),
                Capsule((l2, 0, -half), (l2, 0, half), 1.3 * limb_r, CLOTH_RGB),  # the pelvis
            ),
            Motion(knee, legs.thigh_rad),
        ),
        Part(
            "person/torso",
            (
                Capsule((0, -torso_r, 0), (l3, -torso_r, 0), torso_r, PERSON_RGB),
                Ball((l3 + head_r, -torso_r, 0), head_r, PERSON_RGB),
            ),
            Motion(legs.hip_m, torso_rad),
        ),
        Part(
            "person/out_of_reach",
            (Ball((0, 0, 0), 1.5 * limb_r, UNREACHABLE_RGB),),
            Motion(legs.hip_m, torso_rad, visible=~legs.reachable),
        ),
        Part("holder/pad", (pad,), Motion(model[:, :2], torso_rad)),
        Part("holder/commanded", (ghost,), Motion(cmd[:, :2], math.pi - cmd[:, 2])),
        Part(
            "robot/arm",
            (Slab((0.5, 0.0, 0.0), (0.5, 0.02, 0.04), ROBOT_RGB),),
            Motion(np.column_stack([np.zeros(n), cmd[:, 1]]), np.zeros(n), stretch=cmd[:, 0]),
        ),
        Part(
            "robot/column",
            (
                Slab(
                    (-0.5 * COLUMN_WIDTH_M, 0.5 * COLUMN_HEIGHT_M, 0.0),
                    (0.5 * COLUMN_WIDTH_M, 0.5 * COLUMN_HEIGHT_M, 0.5 * COLUMN_WIDTH_M),
                    ROBOT_RGB,
                ),
            ),
        ),
        Part(
            "robot/pedal",
            (
                Slab(
                    (0.5 * (toe_x - 0.05 + heel_x + 0.05), -0.5 * PEDAL_THICKNESS_M, 0.0),
                    (0.5 * (heel_x - toe_x) + 0.05, 0.5 * PEDAL_THICKNESS_M, half + 0.12),
                    ROBOT_RGB,
                ),
            ),
        ),
        Part(
            "robot/saddle",
            (
                Slab(
                    (saddle_x, robot.saddle_height_m - 0.5 * SADDLE_THICKNESS_M, 0.0),
                    (0.5 * SADDLE_LENGTH_M, 0.5 * SADDLE_THICKNESS_M, half + 0.06),
                    SADDLE_RGB,
                ),
            ),
        ),
    )
    notes = []
    spans = _runs(t, ~legs.reachable)
    if spans:
        total = float((~legs.reachable).sum()) / n * 100.0
        notes.append(
            f"the legs cannot reach the model's hip in {total:.0f} % of the frames "
            f"(first at t = {spans[0][0]:.2f} s); they are drawn straight toward it"
        )
    return Figure(t, cmd, model, legs, parts, arrow, tuple(notes))


def _lift3(xy: FloatArray) -> FloatArray:
    return np.column_stack([xy, np.zeros(len(xy))])


def quaternion_xyzw_about_z(angle_rad: FloatArray) -> FloatArray:
    """Unit quaternions (n, 4; x, y, z, w) of rotations by ``angle_rad`` about +z."""
    half = 0.5 * np.asarray(angle_rad, dtype=float)
    zeros = np.zeros_like(half)
    return np.column_stack([zeros, zeros, np.sin(half), np.cos(half)])


# ---------------------------------------------------------------------------------------------
# A planned trajectory as a figure.


def trajectory_figure(
    traj: Trajectory, robot: RobotConfig, rate_hz: float, chest_limit_n: float | None = None
) -> Figure:
    """The figure of a planned trajectory sampled at ``rate_hz``.

    The knee solution follows the statics postures (their calf angles, interpolated in time);
    the chest force is the planned comfort force, interpolated linearly between the five
    postures (the plan says nothing between them).
    """
    body = Body(traj.profile.height_m, traj.profile.weight_kg)
    samples = traj.sample(rate_hz)
    knot_t = traj.knot_times_s
    calf = np.array([k.raw.calf_rad for k in traj.keyframes], dtype=float)
    chest = np.array([f.chest_n for f in traj.forces], dtype=float)
    return build_figure(
        body,
        robot,
        samples.t_s,
        samples.position,
        PlanCompensation.of(traj),
        chest_n=np.interp(samples.t_s, knot_t, chest),
        chest_limit_n=chest_limit_n,
        prefer_calf_rad=np.interp(samples.t_s, knot_t, np.unwrap(calf)),
    )
