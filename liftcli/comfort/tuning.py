"""Personal tuning: the person's rated lifts propose the forces of their next lift
(``docs/comfort.md``, "The tuning method").

The unknown is, for each part (chest, armpit) and each phase (C0-C1 ... C3-C4), the factor
``c`` by which the person's comfortable force differs from what the force model's lift puts on
them there, as a fraction (``-0.1``: 10 % less). Each rated lift was made with known forces, so
what it put on them in that cell is known too (``x``, the felt factor: the mean force over the
phase along the lift's planned path, by the forward statics of the mock's person, over the same
along the model's, minus one; :class:`Reckoner`), and its answer says whether ``c`` lies below
``x`` (less), above it (more) or within the person's indifference band (a phase not named). The
answers are noisy, coarse, sometimes wrong and often partial, so every answer is a likelihood,
not a constraint (:func:`answer_likelihood`), and the posterior over ``c`` on a grid is the
product over the whole history: the probabilistic bisection of Horstein (1963) and Waeber,
Frazier and Henderson (2013), which is also the QUEST staircase of psychophysics (Watson and
Pelli, 1983). Each cell the latest lift named is aimed at the felt factor on the asked side most
likely to be rated right (:func:`aim`); a wrong answer is outvoted by the rest of the history
instead of steering the next lift.

A phase spans two keyframes, adjacent phases share one, and the armpit felt in a phase moves
with the chest forces too: the keyframes' change is solved for (:func:`solve_step`), the one
that comes nearest the named cells' aims while the cells not named are felt as before, by the
felt factors' measured sensitivity to the keyframes, within the step bound (:data:`STEP_BOUND`
of the model's force per keyframe) and the range. The foot forces are kept: they alone set the
legs' posture (``liftcli.mechanics.statics``), so the knees and the feet on the pedal do not
move; the chest and armpit forces set the holder's angle, and the hands carry what the sensed
forces do not. A proposal is built, judged by :func:`liftcli.verdict.judge` (the lift and the
lowering) and checked against the robot's ceilings; a step the verdict would refuse is halved
until it is accepted, and at worst nothing changes.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from liftcli.comfort.phases import PHASES
from liftcli.comfort.records import Entry, Rating, Tuning
from liftcli.errors import InputError, LiftError
from liftcli.mechanics.compensation import PAPER_DURATION_S
from liftcli.mechanics.statics import FORCE_FIELDS, ComfortForces
from liftcli.mechanics.trajectory import DEFAULT_RATE_HZ
from liftcli.series import Series, phase_spans_s, phase_stats

if TYPE_CHECKING:
    from liftcli.mechanics.trajectory import Trajectory
    from liftcli.profiles import Profile
    from liftcli.robotconfig import RobotConfig
    from liftcli.verdict import Verdict

PARTS = ("chest", "armpit")
PART_FIELDS = {"chest": "chest_n", "armpit": "armpit_n"}

STEP_BOUND = 0.15  # the most a keyframe force moves in one proposal, as a share of the model's
MIN_STEP = 0.0125  # a named cell moves at least this much (less would not be felt)
FACTOR_RANGE = (-0.5, 0.5)  # the tuned forces stay within +-50 % of the model's
HALVINGS = 4  # a refused step is halved at most this often, then nothing changes
# The answer model (docs/comfort.md): what a person says when their comfortable force lies
# below, within or above the band around the force they felt.
BAND = 0.05  # the indifference band assumed, a share of the force
BAND_EDGE = 0.015  # how sharply the band ends (logistic width)
WRONG = 0.10  # the chance an answer names the wrong direction
SLIP = 0.03  # the chance a phase within the band is named anyway, each way
UNNAMED = 0.25  # the chance a phase that was off is left unnamed
PRIOR_RANGE = 0.3  # the prior: the person's comfort within +-30 % of the model's, flat
GRID = np.linspace(-PRIOR_RANGE, PRIOR_RANGE, 241)  # every 0.25 %
AIM_SLACK = 0.02  # aims this close to the likeliest right one count as as good
# From the phases' aims to the keyframes (docs/comfort.md, "From phases to keyframes").
STAY_WEIGHT = 10.0  # a phase not named, against one named: how much keeping it as felt counts
SMOOTHING = 0.01  # the ridge on the keyframes' change
REFINE = 3  # how often the step is corrected by its own felt forces
SENSITIVITY_STEP = 0.02  # the keyframe factors' nudge the sensitivity is measured with
RECKON_RATE_HZ = 25.0  # the rate the felt forces are reckoned at along the planned path

STEP_BOUND_TEXT = (
    f"each keyframe's chest and armpit force moves by at most {STEP_BOUND:.1%} of the model's "
    f"per rated lift and stays within {FACTOR_RANGE[1]:.0%} of it; the foot forces are kept; "
    f"a step the verdict would refuse is halved, at most {HALVINGS} times, else nothing changes"
)


@dataclass(frozen=True)
class Cell:
    """One part in one phase: what the history says and what the proposal does."""

    part: str  # "chest" or "armpit"
    phase: str  # PHASES
    answer: str  # the latest lift's: "less", "more" or "right"
    factor_before: float  # felt on the current forces, against the model's lift (-0.1: 10 % below)
    estimate: float  # the posterior median of the person's comfortable factor
    factor_after: float  # felt on the proposal's (its aim, when nothing changes)
    answers: int  # how many rated lifts named this cell


@dataclass(frozen=True)
class Proposal:
    """The forces of the person's next lift, and what they rest on."""

    profile_id: str
    before: tuple[ComfortForces, ...]  # C0..C4
    after: tuple[ComfortForces, ...]
    started_from: str  # "model:<id>" or "personal:<seq>"
    used: tuple[Entry, ...]  # the rating entries the estimate rests on
    holder_shift_m: tuple[float, ...]  # per keyframe: how far the chest holder's pose moves
    verdict: Verdict  # on the proposed lift (the current one when nothing changes)
    changed: bool
    step_bound: str
    cells: tuple[Cell, ...] = ()
    holder_turn_rad: tuple[float, ...] = ()  # per keyframe: how far the holder's angle turns
    largest_shift_m: float = 0.0  # along the whole lift
    largest_shift_t_s: float = 0.0
    scale: float = 1.0  # the share of the full step kept (halved when refused)
    notes: tuple[str, ...] = field(default=())  # why a cell or the step was held back
    model_forces: tuple[ComfortForces, ...] = ()

    @property
    def rated_lifts(self) -> int:
        return len(self.used)

    def tuning(self) -> Tuning:
        """The record :meth:`ComfortLog.accept_tuning` stores."""
        return Tuning(
            forces=self.after,
            started_from=self.started_from,
            ratings=tuple(e.seq for e in self.used),
            recordings=tuple(_rating(e).recording.sha256 for e in self.used),
            step_bound=self.step_bound,
        )

    def to_dict(self, spell: Any = None) -> dict[str, Any]:
        def forces(fs: tuple[ComfortForces, ...]) -> list[dict[str, float]]:
            return [
                {
                    "posture": i,
                    "chest_n": f.chest_n,
                    "armpit_n": f.armpit_n,
                    "foot_x_n": f.foot_x_n,
                    "foot_y_n": f.foot_y_n,
                }
                for i, f in enumerate(fs)
            ]

        return {
            "profile_id": self.profile_id,
            "changed": self.changed,
            "started_from": self.started_from,
            "ratings_used": [e.seq for e in self.used],
            "recordings_used": [_rating(e).recording.sha256 for e in self.used],
            "step_bound": self.step_bound,
            "step_scale": self.scale,
            "before": forces(self.before),
            "after": forces(self.after),
            "holder_shift_mm": [round(s * 1000, 3) for s in self.holder_shift_m],
            "holder_turn_deg": [round(math.degrees(a), 4) for a in self.holder_turn_rad],
            "largest_shift_mm": round(self.largest_shift_m * 1000, 3),
            "largest_shift_t_s": self.largest_shift_t_s,
            "cells": [
                {
                    "part": c.part,
                    "phase": c.phase,
                    "answer": c.answer,
                    "answers": c.answers,
                    "factor_before": round(c.factor_before, 5),
                    "estimate": round(c.estimate, 5),
                    "factor_after": round(c.factor_after, 5),
                }
                for c in self.cells
            ],
            "notes": list(self.notes),
            "verdict": self.verdict.to_dict(spell),
        }


def _rating(entry: Entry) -> Rating:
    assert isinstance(entry.body, Rating)
    return entry.body


# ---------------------------------------------------------------------------------------------
# What a lift puts on the person, phase by phase.


@dataclass(frozen=True)
class PhaseForces:
    """The mean chest and armpit force over each of the four phases (N)."""

    chest_n: tuple[float, ...]
    armpit_n: tuple[float, ...]

    def of(self, part: str) -> tuple[float, ...]:
        return self.chest_n if part == "chest" else self.armpit_n


def path_forces(
    trajectory: Trajectory, robot: RobotConfig, rate_hz: float = DEFAULT_RATE_HZ
) -> PhaseForces:
    """The mean chest and armpit force over each phase along a planned lift, by the forward
    statics of the mock's person at the planned poses (no lag, no sensor noise): what the
    person is expected to feel, which between keyframes is whatever the path's interpolation
    gives (``docs/comfort.md``)."""
    from liftcli.robot.person import PersonModel

    person = PersonModel(trajectory, robot)
    samples = trajectory.sample(rate_hz)
    chest, armpit = [], []
    angles: tuple[float | None, float | None] = person.start_angles
    for t, pose in zip(samples.t_s, samples.position, strict=True):
        load = person.load(float(t), float(pose[0]), float(pose[1]), float(pose[2]), angles)
        angles = (load.calf_rad, load.thigh_rad)
        chest.append(load.forces.chest_n)
        armpit.append(load.forces.armpit_n)
    series = Series(samples.t_s, {"chest_n": np.asarray(chest), "armpit_n": np.asarray(armpit)})
    spans = phase_spans_s(0.0, trajectory.duration_s, trajectory.direction)
    by_phase = {s.phase: s.stats for s in phase_stats(series, spans)}
    return PhaseForces(
        tuple(by_phase[p]["chest_n"].mean for p in PHASES),
        tuple(by_phase[p]["armpit_n"].mean for p in PHASES),
    )


def keyframe_factors(
    forces: tuple[ComfortForces, ...], model: tuple[ComfortForces, ...]
) -> np.ndarray:
    """The ten keyframe factors, force / model force - 1: the chest's C0..C4, then the
    armpit's."""
    return np.array(
        [
            getattr(f, PART_FIELDS[part]) / getattr(m, PART_FIELDS[part]) - 1.0
            for part in PARTS
            for f, m in zip(forces, model, strict=True)
        ]
    )


def with_factors(
    forces: tuple[ComfortForces, ...], model: tuple[ComfortForces, ...], factors: np.ndarray
) -> tuple[ComfortForces, ...]:
    """``forces`` with their chest and armpit forces set to the model's times one plus
    ``factors`` (as :func:`keyframe_factors` orders them); the foot forces kept."""
    n = len(forces)
    out = []
    for k, (f, m) in enumerate(zip(forces, model, strict=True)):
        values = dict(zip(FORCE_FIELDS, f.as_tuple(), strict=True))
        for j, name in enumerate(PART_FIELDS.values()):
            factor = float(factors[j * n + k])
            if factor != getattr(f, name) / getattr(m, name) - 1.0:
                values[name] = getattr(m, name) * (1.0 + factor)
        out.append(ComfortForces(**values))
    return tuple(out)


class Reckoner:
    """What lifts on given forces put on one person, against what the model's lift puts there:
    per part and phase, the felt factor ``path force / the model's path force - 1`` (the
    forward statics at :data:`RECKON_RATE_HZ`), and how it moves with the keyframe factors."""

    def __init__(
        self,
        profile: Profile,
        model: tuple[ComfortForces, ...],
        robot: RobotConfig,
        duration_s: float,
    ) -> None:
        self.profile, self.model, self.robot, self.duration_s = profile, model, robot, duration_s
        self._seen: dict[tuple[ComfortForces, ...], np.ndarray] = {}
        self.model_path = self._path(model)

    def _path(self, forces: tuple[ComfortForces, ...]) -> np.ndarray:
        traj = _trajectory(self.profile, forces, self.robot, self.duration_s)
        along = path_forces(traj, self.robot, RECKON_RATE_HZ)
        return np.array([along.of(part) for part in PARTS])

    def felt(self, forces: tuple[ComfortForces, ...]) -> np.ndarray:
        """(2, 4): per part (chest, armpit) and phase, the felt factor of a lift on
        ``forces``. A LiftError when no lift can be built on them."""
        if forces not in self._seen:
            self._seen[forces] = self._path(forces) / self.model_path - 1.0
        return self._seen[forces]

    def sensitivity(self, forces: tuple[ComfortForces, ...]) -> np.ndarray:
        """(8, 10): how the eight felt factors (chest's phases, then the armpit's) move per unit
        of the ten keyframe factors, around ``forces`` (forward differences; a keyframe whose
        nudge builds no lift counts as the mean of its phases' two keyframes)."""
        base = self.felt(forces).ravel()
        now = keyframe_factors(forces, self.model)
        n = len(forces)
        out = np.zeros((2 * len(PHASES), 2 * n))
        for j in range(2 * n):
            nudged = now.copy()
            nudged[j] += SENSITIVITY_STEP
            try:
                moved = self.felt(with_factors(forces, self.model, nudged)).ravel()
                out[:, j] = (moved - base) / SENSITIVITY_STEP
            except LiftError:
                part, k = divmod(j, n)
                for p in (k - 1, k):
                    if 0 <= p < len(PHASES):
                        out[part * len(PHASES) + p, j] = 0.5
        return out


# ---------------------------------------------------------------------------------------------
# The estimate.


def answer_likelihood(answer: int, felt: float, grid: np.ndarray = GRID) -> np.ndarray:
    """P(answer | the comfortable factor is ``grid``) for a lift felt at factor ``felt``.

    ``answer``: -1 less, 0 right (or not named), +1 more. With ``d = (1 + felt) / (1 + c) - 1``
    the share by which the felt force exceeds the comfortable one, the person wants less when
    ``d`` lies above the band and more below it; they say so with probability
    1 - WRONG - UNNAMED, leave it unnamed with UNNAMED and say the opposite with WRONG. Within
    the band they leave it unnamed, but for a slip (SLIP each way).
    """
    d = (1.0 + felt) / (1.0 + grid) - 1.0
    wants_less = 1.0 / (1.0 + np.exp(-(d - BAND) / BAND_EDGE))
    wants_more = 1.0 / (1.0 + np.exp(-(-d - BAND) / BAND_EDGE))
    within = np.clip(1.0 - wants_less - wants_more, 0.0, 1.0)
    said = 1.0 - WRONG - UNNAMED
    if answer < 0:
        return np.asarray(wants_less * said + wants_more * WRONG + within * SLIP)
    if answer > 0:
        return np.asarray(wants_more * said + wants_less * WRONG + within * SLIP)
    return np.asarray((wants_less + wants_more) * UNNAMED + within * (1.0 - 2 * SLIP))


def posterior(history: list[tuple[int, float]]) -> np.ndarray:
    """The comfortable factor's posterior on ``GRID`` (normalised): a flat prior times every
    answer's likelihood (``history``: (answer, felt factor) pairs)."""
    log_p = np.zeros_like(GRID)
    for answer, felt in history:
        log_p += np.log(answer_likelihood(answer, felt) + 1e-300)
    p = np.exp(log_p - log_p.max())
    return np.asarray(p / p.sum())


def posterior_median(history: list[tuple[int, float]]) -> float:
    """The median of :func:`posterior`."""
    cdf = np.cumsum(posterior(history))
    return float(np.interp(0.5, cdf, GRID))


def chance_right(p: np.ndarray, grid: np.ndarray = GRID) -> np.ndarray:
    """For a lift felt at each factor of ``grid``: the chance, under the posterior ``p``, that
    the comfortable factor lies within the band around it (the phase would be right)."""
    d = (1.0 + grid[:, None]) / (1.0 + grid[None, :]) - 1.0  # felt x (rows) against c (cols)
    within = 1.0 / (1.0 + np.exp(-(d + BAND) / BAND_EDGE)) - 1.0 / (
        1.0 + np.exp(-(d - BAND) / BAND_EDGE)
    )
    return np.asarray(within @ p)


def aim(history: list[tuple[int, float]], now: float, direction: int) -> tuple[float, float]:
    """(estimate, where to go) for a cell whose latest answer asks ``direction`` (-1 less, +1
    more) at the felt factor ``now``: the posterior median, and the felt factor on the asked
    side most likely to be right (nearest the median among those within 2 % of the best).
    ``now`` itself when the history places the comfortable factor on the other side."""
    p = posterior(history)
    median = float(np.interp(0.5, np.cumsum(p), GRID))
    side = (GRID - now) * direction >= MIN_STEP
    if not side.any() or float(p[(GRID - now) * direction > 0].sum()) < 0.5:
        return median, now
    right = chance_right(p)
    best = float(right[side].max())
    near = side & (right >= best - AIM_SLACK)
    return median, float(GRID[near][np.argmin(np.abs(GRID[near] - median))])


def _answer(rating: Rating, part: str, phase: str) -> int:
    wants = (rating.chest if part == "chest" else rating.armpit).get(phase)
    return {"less": -1, "more": 1}.get(wants or "", 0)


def solve_step(
    sensitivity: np.ndarray,
    wanted: np.ndarray,
    weight: np.ndarray,
    low: np.ndarray,
    high: np.ndarray,
) -> np.ndarray:
    """The keyframe factors' change within [low, high] whose felt change, by ``sensitivity``,
    comes nearest ``wanted`` in the ``weight``-ed squares, plus a small ridge (SMOOTHING) that
    keeps keyframes no phase needs where they are: coordinate descent on a convex quadratic."""
    q = sensitivity.T @ (weight[:, None] * sensitivity) + SMOOTHING * np.eye(len(low))
    g = sensitivity.T @ (weight * wanted)
    x = np.clip(np.zeros(len(low)), low, high)
    for _ in range(400):
        before = x.copy()
        for j in range(len(x)):
            if q[j, j] <= 0.0:
                continue
            x[j] = min(max((g[j] - q[j] @ x + q[j, j] * x[j]) / q[j, j], low[j]), high[j])
        if float(np.abs(x - before).max()) < 1e-7:
            break
    return x


# ---------------------------------------------------------------------------------------------
# Which forces each rated lift was made with.


def _utc(text: str) -> datetime | None:
    try:
        stamp = datetime.fromisoformat(text)
    except ValueError:
        return None
    return stamp if stamp.tzinfo is not None else None


def _forces_of_lift(
    entry: Entry, tunings: list[Entry], model: tuple[ComfortForces, ...]
) -> tuple[ComfortForces, ...] | None:
    """The forces the rated lift was planned with: what its recording says
    (``forces_origin``, when the reference carries it), else the personal forces in force when
    it started (the latest tuning accepted before it started and before it was rated), else
    the model's. None: a forces
    file's, which the log does not hold."""
    ref = _rating(entry).recording
    origin = str(getattr(ref, "forces_origin", "") or "")
    if origin.startswith("file:"):
        return None
    if origin.startswith("personal:"):
        seq = origin.split(":", 1)[1]
        for t in tunings:
            if str(t.seq) == seq:
                assert isinstance(t.body, Tuning)
                return t.body.forces
        return None
    if origin.startswith("model:"):
        return model
    started = _utc(ref.started_utc)
    in_force = None
    for t in tunings:
        at = _utc(t.at_utc)
        # A lift rated before a tuning was accepted was not made with it; one that started
        # before it was accepted neither (the clocks' resolution is a second).
        before = t.seq < entry.seq and (at is None or started is None or at <= started)
        if before:
            in_force = t
    if in_force is None:
        return model
    assert isinstance(in_force.body, Tuning)
    return in_force.body.forces


def _lift_order(entry: Entry) -> tuple[datetime, int]:
    started = _utc(_rating(entry).recording.started_utc)
    return (started or datetime.fromisoformat("1970-01-01T00:00:00+00:00"), entry.seq)


# ---------------------------------------------------------------------------------------------
# The proposal.


def propose(
    profile_id: str,
    *,
    profiles_folder: Path | None = None,
    robot_config: Path | None = None,
    model_path: Path | None = None,
    duration_s: float = PAPER_DURATION_S,
) -> Proposal:
    """The forces of the person's next lift from their current ratings (lifts and lowerings:
    a rating names phases by their keyframes, so a lowering's ``C3-C4``, its first part, is the
    lift's ``C3-C4``). Nothing rated, or the latest lift right everywhere: no change."""
    basis = _Basis.load(profile_id, profiles_folder, robot_config, model_path, duration_s)
    if not basis.history:
        return basis.unchanged("no rated lifts: nothing to tune")
    latest = _rating(basis.history[-1][0])
    if basis.history[-1][1] != basis.current:
        # Each proposal rests on a lift made with the forces it changes: accepting twice on
        # the same answers would take two steps for one lift.
        return basis.unchanged(
            f"the latest rated lift (rating {basis.history[-1][0].seq}) was not made with the "
            f"current forces ({basis.started_from}): nothing to tune until a lift on them is "
            "rated"
        )
    reckoner = Reckoner(basis.profile, basis.model, basis.robot, basis.duration_s)
    cells, step = _plan(reckoner, basis.history, basis.current, latest, basis.notes)
    if latest.right_everywhere():
        return basis.unchanged("the latest lift was rated right everywhere: no change", cells)
    if not np.any(step):
        return basis.unchanged("no named phase could move: no change", cells)
    return _step_down(basis, reckoner, cells, step)


@dataclass
class _Basis:
    """What a proposal rests on: the person, the robot and the lift's duration; the model's
    forces and the current ones (and where those came from); the rated lifts, in the order
    they started, each with the forces it was made with; the current forces' lift; and the
    notes so far."""

    profile: Profile
    robot: RobotConfig
    duration_s: float
    model: tuple[ComfortForces, ...]
    current: tuple[ComfortForces, ...]
    started_from: str
    history: list[tuple[Entry, tuple[ComfortForces, ...]]]
    notes: list[str]
    before: Trajectory

    @classmethod
    def load(
        cls,
        profile_id: str,
        profiles_folder: Path | None,
        robot_config: Path | None,
        model_path: Path | None,
        duration_s: float,
    ) -> _Basis:
        """The basis of ``profile_id``'s proposal, from their profile and comfort log."""
        from liftcli.comfort.records import ComfortLog
        from liftcli.pipeline import resolve_forces
        from liftcli.profiles import load_profile, profiles_dir
        from liftcli.robotconfig import load_robot_config

        profile = load_profile(profile_id, profiles_dir(profiles_folder))
        robot = load_robot_config(robot_config)
        model_source = resolve_forces(profile, None, model_path, model_forces=True)
        model = model_source.forces
        log = ComfortLog(profiles_folder, profile.id)
        tunings = [e for e in log.entries() if e.kind == "tuning"]
        personal = log.personal_forces()
        if personal is not None:
            assert isinstance(personal.body, Tuning)
            current, started_from = personal.body.forces, f"personal:{personal.seq}"
        else:
            current, started_from = model, model_source.origin
        notes: list[str] = []
        history: list[tuple[Entry, tuple[ComfortForces, ...]]] = []
        for entry in sorted(log.ratings(), key=_lift_order):
            forces = _forces_of_lift(entry, tunings, model)
            if forces is None:
                notes.append(
                    f"rating {entry.seq} is of a lift on a forces file, which the log does not "
                    "hold: not used"
                )
                continue
            history.append((entry, forces))
        before = _trajectory(profile, current, robot, duration_s)
        return cls(profile, robot, duration_s, model, current, started_from, history, notes, before)

    @property
    def used(self) -> tuple[Entry, ...]:
        """The rating entries the estimate rests on."""
        return tuple(e for e, _ in self.history)

    def unchanged(self, reason: str, cells: tuple[Cell, ...] = ()) -> Proposal:
        """The proposal to keep the current forces, for ``reason`` (the last note)."""
        verdict = _verdict(self.before, self.robot)
        n = len(self.current)
        return Proposal(
            self.profile.id, self.current, self.current, self.started_from, self.used,
            (0.0,) * n, verdict, False, STEP_BOUND_TEXT, cells, (0.0,) * n, 0.0, 0.0, 0.0,
            (*self.notes, reason), self.model,
        )  # fmt: skip

    def changed(
        self,
        after: tuple[ComfortForces, ...],
        traj: Trajectory,
        verdict: Verdict,
        cells: tuple[Cell, ...],
        scale: float,
    ) -> Proposal:
        """The proposal of the forces ``after`` (their lift ``traj``, judged ``verdict``), made
        with ``scale`` of the full step."""
        shift, turn, largest, at = _shifts(self.before, traj)
        return Proposal(
            self.profile.id, self.current, after, self.started_from, self.used, shift, verdict,
            True, STEP_BOUND_TEXT, cells, turn, largest, at, scale, tuple(self.notes),
            self.model,
        )  # fmt: skip


def _step_down(
    basis: _Basis, reckoner: Reckoner, cells: tuple[Cell, ...], step: np.ndarray
) -> Proposal:
    """The proposal of the keyframe factors' change ``step``, or of half of it when the verdict
    would refuse that, and so on :data:`HALVINGS` times; at worst, no change."""
    for halving in range(HALVINGS + 1):
        scale = 0.5**halving
        after = _apply(basis.current, basis.model, step, scale)
        refusal, traj, verdict = _judged(basis.profile, after, basis.robot, basis.duration_s)
        if refusal is None and traj is not None and verdict is not None:
            if halving:
                basis.notes.append(f"the full step was refused, so {scale:.0%} of it is proposed")
            felt = reckoner.felt(after)
            felt_after = tuple(
                dataclasses.replace(
                    c, factor_after=float(felt[PARTS.index(c.part), PHASES.index(c.phase)])
                )
                for c in cells
            )
            return basis.changed(after, traj, verdict, felt_after, scale)
        basis.notes.append(f"a step of {scale:.0%} would be refused: {refusal}")
    why = f"every step down to {0.5**HALVINGS:.0%} would be refused: no change"
    return basis.unchanged(why, cells)


def _plan(
    reckoner: Reckoner,
    history: list[tuple[Entry, tuple[ComfortForces, ...]]],
    current: tuple[ComfortForces, ...],
    latest: Rating,
    notes: list[str],
) -> tuple[tuple[Cell, ...], np.ndarray]:
    """Each cell's estimate and aim, and the keyframe factors' change that comes nearest the
    aims of the cells the latest lift named while keeping the others where they were felt."""
    felt = [reckoner.felt(forces) for _e, forces in history]
    now = reckoner.felt(current)
    wanted = np.zeros(len(PARTS) * len(PHASES))
    weight = np.full(len(wanted), STAY_WEIGHT)
    cells = []
    for pi, part in enumerate(PARTS):
        for i, phase in enumerate(PHASES):
            answers = [
                (_answer(_rating(e), part, phase), float(f[pi, i]))
                for (e, _), f in zip(history, felt, strict=True)
            ]
            direction = _answer(latest, part, phase)
            cell, moves = _cell(part, phase, answers, direction, float(now[pi, i]), notes)
            if moves:
                wanted[pi * len(PHASES) + i] = cell.factor_after - cell.factor_before
                weight[pi * len(PHASES) + i] = 1.0
            cells.append(cell)
    if not np.any(wanted):
        return tuple(cells), np.zeros(len(current) * len(PARTS))
    return tuple(cells), _solve(reckoner, current, now, wanted, weight)


def _cell(
    part: str,
    phase: str,
    answers: list[tuple[int, float]],
    direction: int,
    now: float,
    notes: list[str],
) -> tuple[Cell, bool]:
    """The cell ``part`` in ``phase``, felt at ``now`` on the current forces, from its
    ``answers`` ((answer, felt factor) per rated lift) and the latest lift's ``direction``:
    its estimate and aim, and whether the step is to move it there (a cell not named stays
    where it is felt; one named that the history says to leave gets a note)."""
    if direction == 0:
        estimate, target, moves = posterior_median(answers), now, False
    else:
        estimate, target = aim(answers, now, direction)
        moves = target != now
        asked = "less" if direction < 0 else "more"
        if moves:
            target = now + direction * min(abs(target - now), STEP_BOUND)
        elif not ((GRID - now) * direction >= MIN_STEP).any():
            # No answer can move it: the cell is felt at the end of the range searched.
            notes.append(
                f"{part} {phase}: the latest lift asked for {asked}, but it is felt at "
                f"{now:+.1%} of the model's, at the end of the range the tuning searches "
                f"(±{PRIOR_RANGE:.0%} of the model's): not moved, and no later answer will "
                "move it further. The force model is far from this person here: a clinician "
                "sets their forces in a forces file for the session, and the clinic's model "
                "learns from its tuned people once it is retrained on them (docs/comfort.md)"
            )
        else:
            notes.append(
                f"{part} {phase}: the latest lift asked for {asked}, but the earlier answers "
                f"place the comfortable force at {estimate:+.1%} of the model's: "
                "not moved (the next lift's answer decides)"
            )
    answer = {-1: "less", 0: "right", 1: "more"}[direction]
    named = sum(1 for a, _ in answers if a != 0)
    return Cell(part, phase, answer, now, estimate, target, named), moves


def _solve(
    reckoner: Reckoner,
    current: tuple[ComfortForces, ...],
    now: np.ndarray,
    wanted: np.ndarray,
    weight: np.ndarray,
) -> np.ndarray:
    """The keyframe factors' change whose felt change (from ``now``) comes nearest ``wanted``
    in the ``weight``-ed squares, within the step bound and the factor range: solved on the
    sensitivity around ``current``, then corrected by the step's own felt forces."""
    factors = keyframe_factors(current, reckoner.model)
    low = np.minimum(0.0, np.maximum(-STEP_BOUND, FACTOR_RANGE[0] - factors))
    high = np.maximum(0.0, np.minimum(STEP_BOUND, FACTOR_RANGE[1] - factors))
    sensitivity = reckoner.sensitivity(current)
    step = solve_step(sensitivity, wanted, weight, low, high)
    for _ in range(REFINE):
        # The sensitivity is a tangent; the felt forces of the step itself correct it, a few
        # times (REFINE): a phase's neighbours, kept as felt, then stay within about 1 %.
        try:
            off = reckoner.felt(_apply(current, reckoner.model, step, 1.0)).ravel()
        except LiftError:
            break
        miss = off - now.ravel() - sensitivity @ step
        step = solve_step(sensitivity, wanted - miss, weight, low, high)
    step[np.abs(step) < 1e-6] = 0.0
    return step


def _apply(
    current: tuple[ComfortForces, ...],
    model: tuple[ComfortForces, ...],
    step: np.ndarray,
    scale: float,
) -> tuple[ComfortForces, ...]:
    """The current forces with ``scale`` of the keyframe factors' change ``step``, within
    ``FACTOR_RANGE`` of the model."""
    lo, hi = FACTOR_RANGE
    factors = keyframe_factors(current, model)
    moved = np.where(step != 0.0, np.clip(factors + scale * step, lo, hi), factors)
    return with_factors(current, model, moved)


def _trajectory(
    profile: Profile, forces: tuple[ComfortForces, ...], robot: RobotConfig, duration_s: float
) -> Trajectory:
    from liftcli.mechanics.trajectory import build_trajectory

    return build_trajectory(profile, forces, robot, duration_s)


def _verdict(traj: Trajectory, robot: RobotConfig) -> Verdict:
    from liftcli.verdict import judge

    return judge(traj, robot)


def _judged(
    profile: Profile, forces: tuple[ComfortForces, ...], robot: RobotConfig, duration_s: float
) -> tuple[str | None, Trajectory | None, Verdict | None]:
    """(why a session would refuse it, or None; the lift; its verdict). The lowering runs the
    same path backward, and is judged too."""
    from liftcli.mechanics.body import Body
    from liftcli.mechanics.trajectory import reversed_transfer
    from liftcli.verdict import hand_share_arrays

    try:
        traj = _trajectory(profile, forces, robot, duration_s)
        verdict = _verdict(traj, robot)
        lowering = _verdict(reversed_transfer(traj), robot)
    except LiftError as exc:  # a ceiling reached, forces no posture can hold
        return str(exc), None, None
    for v in (verdict, lowering):
        if not v.ok:
            return v.refusal(), traj, verdict
    body = Body(profile.height_m, profile.weight_kg)
    raw_alpha = np.array([k.raw.alpha_rad for k in traj.keyframes])
    hands = hand_share_arrays(body, raw_alpha, np.array([f.as_tuple() for f in forces]))
    if float(hands.min()) < 0.0:
        return "the sensed forces would carry more than the person's weight", traj, verdict
    return None, traj, verdict


def _shifts(
    before: Trajectory, after: Trajectory
) -> tuple[tuple[float, ...], tuple[float, ...], float, float]:
    """Per keyframe: how far the holder moves (m) and turns (rad); the largest move along the
    lift (m) and when (s)."""
    shift = tuple(
        math.hypot(b.x_m - a.x_m, b.y_m - a.y_m)
        for b, a in zip(before.keyframes, after.keyframes, strict=True)
    )
    turn = tuple(
        a.alpha_rad - b.alpha_rad for b, a in zip(before.keyframes, after.keyframes, strict=True)
    )
    sb, sa = before.sample(), after.sample()
    dist = np.hypot(*(sa.position[:, :2] - sb.position[:, :2]).T)
    i = int(np.argmax(dist))
    return shift, turn, float(dist[i]), float(sb.t_s[i])


def accept(proposal: Proposal, *, by: str, profiles_folder: Path | None = None) -> Entry:
    """Store the proposal as the person's personal forces (a tuning entry in their log)."""
    from liftcli.comfort.records import ComfortLog

    if not proposal.changed:
        raise InputError(
            f"the proposal for {proposal.profile_id} changes nothing: nothing to accept "
            f"({proposal.notes[-1] if proposal.notes else 'no change'})"
        )
    if not proposal.verdict.ok:  # never stored: propose() does not make one
        raise InputError(f"a session would refuse the proposed lift: {proposal.verdict.refusal()}")
    return ComfortLog(profiles_folder, proposal.profile_id).accept_tuning(proposal.tuning(), by=by)
