"""The care-receiver the mock robot lifts: the four-link model, played forward along a lift.

The mock must produce forces for the holder pose it actually reaches, not echo its command, so
it solves the forward statics (``liftcli.mechanics.statics.forces_from_holder_pose``) of the same
human
model the trajectory came from. Two things sit between the robot's pose and that model:

* **Compensation.** The trajectory's keyframes are compensated poses (Eq. 12:
  x_r = lambda x_c, y_r = mu y_c, alpha_r = alpha_c + delta); the compensation stands for what
  the four-link model leaves out (the grip of the hands, joint torques). The person therefore
  follows the model in *uncompensated* coordinates, and the mock undoes the compensation at the
  current lift phase before the statics: x_c = x / lambda(t), y_c = y / mu(t),
  alpha_c = alpha - delta(t). Between the knots lambda, mu and delta are taken as the ratio
  (difference, for alpha) of the planned trajectory to the Hermite interpolation of the raw
  statics postures through the same knots; at the knots that is exactly Table 2/3's value.
  Evaluating Table 3's lambda(t) and the interpolated mu(t) directly between knots instead
  makes y(t) / mu(t) bulge: for Subject 3's Table 5 lift the hip would then sit up to about
  12 mm beyond the legs' reach between C1 and C3, on the planned lift itself.
* **The hands' share.** Table 5's forces carry only part of the modelled weight (0.904 G)
  vertically; the rest is the hands on the handles, which the sensors do not see. At each knot
  the hands carry ``0.904 G - (Fpy + Fc cos a + Fa sin a)`` of the predicted forces; between
  knots it is interpolated linearly in time.

Where the legs cannot reach the pose (the hip beyond the legs' length, a straight knee) the
forward statics has no solution; the person then hangs from the holder with the feet unloaded
(foot forces 0, chest and armpit carrying the rest) and :attr:`LoadSample.feasible` is False,
which the robot reports as ``POSE_INFEASIBLE`` for the safety monitor. The pads push and never
pull (:func:`pushed_only`): where the statics asks the chest cushion, the armpit pad or the
pedal to pull, it carries nothing.

**Before the lift** (session time t < 0: the approach, ``docs/sessions.md``) the person sits on
the seat, upright, and the holder is not yet carrying any of them: no force on any sensor while
the holder is away from the chest (the model puts none of the seated person's weight on the
pedal: a robot tares only unloaded, docs/hardware-link.md §4.4, so their feet come onto it
with the lean). The
chest's surface lies in front of the lift's start pose along x by ``preload / stiffness``; a
holder within :data:`CONTACT_WINDOW_M` (y) and :data:`CONTACT_WINDOW_RAD` (alpha) of the start
pose that goes past it pushes with ``CONTACT_STIFFNESS_N_M`` times the penetration (chest and
foam together), so the approach's preload is met at the start pose itself. The armpit and foot
sensors see the same share of the start posture's forces as the chest force is of its own.

**Leaning on, in their own time.** Asked to lean on (session time
:data:`~liftcli.robot.interface.LEAN_PHASE_S` before the lift, the session's "leaning on"
phase), the person shifts their weight from the seat onto the holder and the pedal over their
own lean-in time ``lean_in_s`` (0.5-4 s for most people; ``math.inf``: one who never leans on).
The share they have shifted, :func:`lean_share`, rises as a half cosine, so the forces are
continuous and their rate is bounded (at most ``pi / 2 / lean_in_s`` of the difference per
second): every force is ``seated + share * (leaning - seated)``, where *leaning* is the
forward statics of the pose (at the start pose, the plan's C0 forces; for a lowering, C4's).
The seat carries what the holder, the pedal and the hands do not (:attr:`LoadSample.seat_n`,
modelled: no sensor reads it), so its share falls as the holder's rises. A lift that starts
before the shift is done (the session starts it once the forces are within its band) carries
on with the same share rising: the statics of the lift, less what the person still leaves on
the seat.

**Sitting back.** A lowering is the reverse: at its end (lift time ``duration_s``, the holder
at the seat) the person sits back over the same lean-in time, the share falling as a half
cosine from 1 to 0 (:meth:`PersonModel.sat_back_share`), so the seat takes the weight again and
the holder, the pedal and the hands let it go.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from liftcli.errors import InfeasiblePoseError, InputError, Remedy
from liftcli.mechanics.body import Body
from liftcli.mechanics.statics import (
    ComfortForces,
    HolderPose,
    leg_statics,
)
from liftcli.mechanics.trajectory import Trajectory, pchip_knot_velocities
from liftcli.robotconfig import RobotConfig

_MIN_RAW_M = 1e-3  # below this a raw coordinate cannot carry a ratio; fall back to Table 2/3
CONTACT_STIFFNESS_N_M = 1500.0  # a seated chest and the holder's foam, pushed together
CONTACT_WINDOW_M = 0.06  # the holder meets the chest only this close to the start pose in y
CONTACT_WINDOW_RAD = math.radians(15.0)  # ... and in alpha
LEAN_IN_S = 1.5  # a person's default lean-in time: how long they take to shift onto the holder


LEAN_IN_RANGE_S = (0.1, 60.0)  # what --lean-in takes, besides "never"


def parse_lean_in(text: str) -> float:
    """``--lean-in``: seconds, or ``never`` (``math.inf``: a person who never leans on)."""
    if text.strip().lower() == "never":
        return math.inf
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    lo, hi = LEAN_IN_RANGE_S
    if not (lo <= value <= hi):
        raise InputError(
            Remedy("lean_in", repr(text), "{option} {value}"),
            f": a lean-in time is seconds from {lo:g} to {hi:g}, or never",
        )
    return value


def lean_share(lean_s: float, lean_in_s: float) -> float:
    """The share of their weight a person has shifted onto the holder ``lean_s`` after being
    asked to lean on, with lean-in time ``lean_in_s``: 0 before, a half cosine up to 1."""
    if lean_s <= 0.0 or not math.isfinite(lean_in_s):
        return 0.0
    if lean_s >= lean_in_s:
        return 1.0
    return 0.5 - 0.5 * math.cos(math.pi * lean_s / lean_in_s)


class ScalarHermite:
    """A piecewise cubic Hermite evaluated one time at a time, in plain Python.

    ``liftcli.mechanics.trajectory.hermite_eval`` broadcasts over arrays; on a scalar its numpy
    overhead
    is about 150 us, which a 100 Hz loop that evaluates several curves per cycle cannot afford.
    Same knots, values and velocities, same clamping to the knot range; the tests hold the two
    to 1e-12.
    """

    def __init__(self, t_knots: ArrayLike, values: ArrayLike, velocities: ArrayLike) -> None:
        self.t = [float(v) for v in np.asarray(t_knots, dtype=float)]
        y = np.asarray(values, dtype=float)
        dy = np.asarray(velocities, dtype=float)
        self.dims = y.shape[1]
        self._coeffs: list[list[tuple[float, float, float, float]]] = []
        for i in range(len(self.t) - 1):
            h = self.t[i + 1] - self.t[i]
            seg = []
            for j in range(self.dims):
                y0, y1, m0, m1 = y[i, j], y[i + 1, j], dy[i, j] * h, dy[i + 1, j] * h
                # p(s) = a + b s + c s^2 + d s^3 on s in [0, 1]
                seg.append(
                    (
                        float(y0),
                        float(m0),
                        float(-3 * y0 - 2 * m0 + 3 * y1 - m1),
                        float(2 * y0 + m0 - 2 * y1 + m1),
                    )
                )
            self._coeffs.append(seg)

    def __call__(self, t_s: float) -> tuple[list[float], list[float], list[float]]:
        """Position, velocity, acceleration at ``t_s`` (clamped to the knots)."""
        knots = self.t
        t = min(max(t_s, knots[0]), knots[-1])
        i = min(max(bisect.bisect_right(knots, t) - 1, 0), len(knots) - 2)
        h = knots[i + 1] - knots[i]
        s = (t - knots[i]) / h
        pos, vel, acc = [], [], []
        for a, b, c, d in self._coeffs[i]:
            pos.append(a + s * (b + s * (c + s * d)))
            vel.append((b + s * (2 * c + 3 * d * s)) / h)
            acc.append((2 * c + 6 * d * s) / (h * h))
        return pos, vel, acc

    def position(self, t_s: float) -> list[float]:
        """Position only: the mock's hot path."""
        knots = self.t
        t = min(max(t_s, knots[0]), knots[-1])
        i = min(max(bisect.bisect_right(knots, t) - 1, 0), len(knots) - 2)
        s = (t - knots[i]) / (knots[i + 1] - knots[i])
        return [a + s * (b + s * (c + s * d)) for a, b, c, d in self._coeffs[i]]


def interp(t: float, xs: list[float], ys: list[float]) -> float:
    """``np.interp`` for one point, without numpy's per-call overhead."""
    if t <= xs[0]:
        return ys[0]
    if t >= xs[-1]:
        return ys[-1]
    i = bisect.bisect_right(xs, t) - 1
    w = (t - xs[i]) / (xs[i + 1] - xs[i])
    return ys[i] + w * (ys[i + 1] - ys[i])


@dataclass(frozen=True)
class LoadSample:
    """The person's forces for one holder pose, and the leg configuration that produced them."""

    forces: ComfortForces
    calf_rad: float | None
    thigh_rad: float | None
    feasible: bool
    seat_n: float = 0.0  # what the seat carries (modelled): the weight the others leave over


class PersonModel:
    """One care-receiver along one planned lift (the trajectory fixes the compensation)."""

    def __init__(
        self,
        trajectory: Trajectory,
        robot: RobotConfig,
        *,
        hand_support_scale: float = 1.0,
        chest_offset_m: float = 0.0,
        lean_in_s: float = LEAN_IN_S,
    ) -> None:
        """``chest_offset_m``: how much further from the robot than the plan expects the
        person sits (negative: closer), for the approach's faults; ``lean_in_s``: how long
        they take to lean on (``math.inf``: never)."""
        if not (lean_in_s > 0.0):
            raise ValueError(f"a lean-in time is positive, not {lean_in_s}")
        self.lean_in_s = lean_in_s
        self.trajectory = trajectory
        self.robot = robot
        self.hand_support_scale = hand_support_scale
        profile = trajectory.profile
        self.body = Body(profile.height_m, profile.weight_kg)
        t_knots = trajectory.knot_times_s
        self._knots = [float(t) for t in t_knots]
        raw = np.array([[k.raw.x_m, k.raw.y_m, k.raw.alpha_rad] for k in trajectory.keyframes])
        self._raw = ScalarHermite(t_knots, raw, pchip_knot_velocities(t_knots, raw))
        self.planned = ScalarHermite(t_knots, trajectory.knot_values, trajectory.knot_velocities)
        self._comp_knots = [
            [k.compensation.lambda_ for k in trajectory.keyframes],
            [k.compensation.mu for k in trajectory.keyframes],
        ]
        self.hand_support_knots_n = [
            hand_support_scale * hand_share_n(self.body, k.raw.alpha_rad, f)
            for k, f in zip(trajectory.keyframes, trajectory.forces, strict=True)
        ]
        chest = np.array([[f.chest_n] for f in trajectory.forces])
        self._chest = ScalarHermite(t_knots, chest, pchip_knot_velocities(t_knots, chest))
        first = trajectory.keyframes[0].raw
        self.start_angles = (first.calf_rad, first.thigh_rad)
        start = self.planned.position(0.0)
        self.start_pose = (start[0], start[1], start[2])
        self.start_forces = trajectory.forces[0]
        preload = robot.approach.preload_n
        self.chest_offset_m = chest_offset_m
        self.chest_surface_x_m = start[0] - preload / CONTACT_STIFFNESS_N_M + chest_offset_m

    def sat_back_share(self, t_s: float) -> float:
        """The share of their weight still on the holder as they sit back: 1 but at the end of
        a lowering, where it falls to 0 over the lean-in time (a lift's person stays on)."""
        if self.trajectory.direction != "lower" or t_s < self.duration_s:
            return 1.0
        if not math.isfinite(self.lean_in_s):
            return 1.0  # nobody who never leaned on got this far
        return 1.0 - lean_share(t_s - self.duration_s, self.lean_in_s)

    def touches(self, x_m: float, y_m: float, alpha_rad: float) -> bool:
        """Whether the holder at this pose touches the seated person's chest."""
        _, y0, a0 = self.start_pose
        return (
            x_m > self.chest_surface_x_m
            and abs(y_m - y0) <= CONTACT_WINDOW_M
            and abs(alpha_rad - a0) <= CONTACT_WINDOW_RAD
        )

    def seated_load(self, x_m: float, y_m: float, alpha_rad: float) -> LoadSample:
        """The forces before the lift: nothing until the holder reaches the chest, then a
        contact force rising with the penetration (see the module's docstring)."""
        depth = x_m - self.chest_surface_x_m
        if not self.touches(x_m, y_m, alpha_rad):
            return LoadSample(ComfortForces(0.0, 0.0, 0.0, 0.0), *self.start_angles, True)
        chest = CONTACT_STIFFNESS_N_M * depth
        f0 = self.start_forces
        share = chest / f0.chest_n if f0.chest_n > 0 else 0.0
        forces = ComfortForces(chest, share * f0.armpit_n, share * f0.foot_x_n, share * f0.foot_y_n)
        return LoadSample(forces, *self.start_angles, True)

    @property
    def duration_s(self) -> float:
        return self.trajectory.duration_s

    def phase_s(self, t_s: float) -> float:
        return min(max(t_s, 0.0), self.duration_s)

    def raw_pose(self, t_s: float) -> tuple[float, float, float]:
        """The uncompensated (statics) pose the plan passes through at ``t_s``."""
        pos = self._raw.position(self.phase_s(t_s))
        return (pos[0], pos[1], pos[2])

    def compensation(self, t_s: float) -> tuple[float, float, float]:
        """(lambda, mu, delta_rad) at lift time ``t_s``: planned over raw, equal to Table 2/3
        at the knots."""
        t = self.phase_s(t_s)
        planned = self.planned.position(t)
        raw = self.raw_pose(t)
        if abs(raw[0]) > _MIN_RAW_M:
            lam = planned[0] / raw[0]
        else:
            lam = interp(t, self._knots, self._comp_knots[0])
        if abs(raw[1]) > _MIN_RAW_M:
            mu = planned[1] / raw[1]
        else:
            mu = interp(t, self._knots, self._comp_knots[1])
        return (lam, mu, planned[2] - raw[2])

    def uncompensate(
        self, t_s: float, x_m: float, y_m: float, alpha_rad: float
    ) -> tuple[float, float, float]:
        lam, mu, delta = self.compensation(t_s)
        return x_m / lam, y_m / mu, alpha_rad - delta

    def hand_support_n(self, t_s: float) -> float:
        return interp(self.phase_s(t_s), self._knots, self.hand_support_knots_n)

    def predicted_chest_n(self, t_s: float) -> float:
        """The comfort chest force of the plan at ``t_s`` (PCHIP through the five knots)."""
        return self._chest.position(self.phase_s(t_s))[0]

    def load(
        self,
        t_s: float,
        x_m: float,
        y_m: float,
        alpha_rad: float,
        angles: tuple[float | None, float | None] = (None, None),
        share: float | None = None,
    ) -> LoadSample:
        """Forces on the person with the holder joint at (x, y, alpha) in robot coordinates.

        ``angles`` (calf, thigh) picks the knee branch: pass the previous sample's. ``share``:
        how much of their weight the person has shifted onto the holder (:func:`lean_share`);
        by default none before the lift (``t_s < 0``: :meth:`seated_load`) and all of it in
        the lift. In between the forces are ``seated + share * (leaning - seated)``, with the
        forward statics of the pose (at lift time 0 before the lift) as *leaning*.
        """
        if share is None:
            share = 0.0 if t_s < 0.0 else 1.0
        if t_s < 0.0 and not self.touches(x_m, y_m, alpha_rad):
            share = 0.0  # nobody leans on a holder that is not at their chest
        if share <= 0.0:
            return self._seated(self.seated_load(x_m, y_m, alpha_rad), t_s)
        leaning = self._leaning(max(t_s, 0.0), x_m, y_m, alpha_rad, angles)
        if share >= 1.0:
            return leaning
        seated = self.seated_load(x_m, y_m, alpha_rad).forces
        f = leaning.forces
        forces = ComfortForces(
            *(
                s + share * (v - s)
                for s, v in zip(
                    (seated.chest_n, seated.armpit_n, seated.foot_x_n, seated.foot_y_n),
                    (f.chest_n, f.armpit_n, f.foot_x_n, f.foot_y_n),
                    strict=True,
                )
            )
        )
        return LoadSample(
            forces,
            leaning.calf_rad,
            leaning.thigh_rad,
            leaning.feasible,
            self._seat_n(t_s, forces, share),
        )

    def _seated(self, sample: LoadSample, t_s: float) -> LoadSample:
        return LoadSample(
            sample.forces,
            sample.calf_rad,
            sample.thigh_rad,
            sample.feasible,
            self._seat_n(t_s, sample.forces, 0.0),
        )

    def _seat_n(self, t_s: float, forces: ComfortForces, share: float) -> float:
        """The seat's modelled share: the weight the holder, the pedal and the hands (which
        take theirs as the person leans on) leave over."""
        a = self.start_pose[2] if t_s < 0.0 else self.raw_pose(t_s)[2]
        carried = forces.foot_y_n + forces.chest_n * math.cos(a) + forces.armpit_n * math.sin(a)
        hands = share * self.hand_support_n(max(t_s, 0.0))
        return max(0.0, self.body.modelled_weight_n - hands - carried)

    def _leaning(
        self,
        t_s: float,
        x_m: float,
        y_m: float,
        alpha_rad: float,
        angles: tuple[float | None, float | None],
    ) -> LoadSample:
        """The forward statics at lift time ``t_s``: the person's whole lean on the holder."""
        xc, yc, ac = self.uncompensate(t_s, x_m, y_m, alpha_rad)
        hands = self.hand_support_n(t_s)
        pose = HolderPose(xc, yc, ac, angles[0], angles[1])
        try:
            forces, calf, thigh = leg_statics(self.body, self.robot, pose, hand_support_n=hands)
        except InfeasiblePoseError:
            carried = self.body.modelled_weight_n - hands
            forces = ComfortForces(carried * math.cos(ac), carried * math.sin(ac), 0.0, 0.0)
            return LoadSample(forces, angles[0], angles[1], feasible=False)
        return LoadSample(pushed_only(forces), calf, thigh, feasible=True)

    def chest_gain_n_per_rad(self, t_s: float, step_rad: float = math.radians(0.5)) -> float:
        """d(chest force)/d(alpha) at the planned pose: the sign and size a compliant
        controller needs. NaN where the legs cannot follow either perturbed pose."""
        planned, _, _ = self.planned(self.phase_s(t_s))
        ref = self._nearest_knot_angles(t_s)
        lo = self.load(t_s, planned[0], planned[1], planned[2] - step_rad, ref)
        hi = self.load(t_s, planned[0], planned[1], planned[2] + step_rad, ref)
        if not (lo.feasible and hi.feasible):
            return math.nan
        return (hi.forces.chest_n - lo.forces.chest_n) / (2 * step_rad)

    def _nearest_knot_angles(self, t_s: float) -> tuple[float | None, float | None]:
        t = self.phase_s(t_s)
        i = min(range(len(self._knots)), key=lambda j: abs(self._knots[j] - t))
        k = self.trajectory.keyframes[i].raw
        return (k.calf_rad, k.thigh_rad)


def pushed_only(forces: ComfortForces) -> ComfortForces:
    """What the pads carry of the statics' contact forces: the chest cushion, the armpit pad
    and the pedal push and never pull, so where the statics asks one of them to pull it
    carries nothing. The four-link model has no unilateral contacts: tilted off its plan (a
    compliant controller's alpha offset), its armpit force goes below zero for a tall, light
    person (-4 N at 2.7 s into p1820_58's lift, 1820 mm and 58 kg), where the arm would in fact
    lift off the pad; the sensors read 0, not a force no pad can carry (which the monitor
    would take for a broken sensor). The pedal's friction (foot x) has both signs, and none
    with no foot on the pedal."""
    if forces.chest_n >= 0.0 and forces.armpit_n >= 0.0 and forces.foot_y_n >= 0.0:
        return forces
    foot_y_n = max(forces.foot_y_n, 0.0)
    return ComfortForces(
        max(forces.chest_n, 0.0), max(forces.armpit_n, 0.0),
        forces.foot_x_n if forces.foot_y_n >= 0.0 else 0.0, foot_y_n,
    )  # fmt: skip


def hand_share_n(body: Body, alpha_rad: float, forces: ComfortForces) -> float:
    """What the hands carry when the measured forces hold ``forces`` at raw angle ``alpha``."""
    carried = (
        forces.foot_y_n
        + forces.chest_n * math.cos(alpha_rad)
        + forces.armpit_n * math.sin(alpha_rad)
    )
    return body.modelled_weight_n - carried
