"""A simulated care-receiver who answers the comfort questions, for the tuning's benchmark and
tests (``docs/comfort.md``, "The simulated care-receiver: what it is and is not").

**Their comfort.** For each part (chest, armpit) and each phase (C0-C1 ... C3-C4) the person
has their own factor ``c``: their comfortable force in that phase is ``1 + c`` times what the
force model's lift puts there. ``c`` is drawn (seeded) uniformly within ``+-spread`` (0.25: the
issue's +-25 %) around a population's ``shift`` (0 unless a population differs systematically,
such as everyone wanting 15 % less chest force). "What the model's lift puts there" is the mean
force over the phase along the model's planned path, by the same forward statics the mock
robot's person (:class:`liftcli.robot.person.PersonModel`) feels it with, without the robot's
tracking lag and sensor noise.

**What they felt.** The mean measured chest and armpit force over each phase of the finished
recording, as ``review`` reads it (:func:`liftcli.replay.review.review_session`). The measured
force, not the plan's, because it is what reached the person's body: on the mock it differs
from the plan's by the robot's tracking lag and the sensors' noise, and between keyframes it is
whatever the path's interpolation gives, which a person feels and a tuner never sets.

**Their answers.** Per part and phase, the deviation ``d = felt / comfortable - 1``:

* within the indifference band (``|d| <= band``, 6 %): right (not named);
* above it they want less, below it more; but a phase they would name is left unnamed with
  probability ``unnamed`` (10 %), and one they name is named the wrong way round with
  probability ``wrong`` (5 %: the lapse rate of psychophysical observers, who answer at random
  on 0-6 % of trials, Wichmann and Hill 2001; the benchmark also runs 10 % and 20 %);
* overall (0-10) falls with the root mean square of ``d`` over the eight cells: 10 at none, 0
  at ``OVERALL_ZERO`` (25 %) or more.

Every draw comes from the person's seed and the lift's number, so a person answers the same
lift the same way every time it is asked.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Literal

import numpy as np

from liftcli.comfort.phases import PHASES
from liftcli.comfort.records import PARTS, Rating, Want
from liftcli.comfort.tuning import PhaseForces, path_forces
from liftcli.errors import InputError
from liftcli.mechanics.compensation import PAPER_DURATION_S
from liftcli.mechanics.statics import ComfortForces
from liftcli.mechanics.trajectory import DEFAULT_RATE_HZ

if TYPE_CHECKING:
    from liftcli.profiles import Profile
    from liftcli.session.request import SessionRequest

Feels = Literal["measured", "plan"]
PART_FIELDS = {"chest": "chest_n", "armpit": "armpit_n"}
SPREAD = 0.25  # the person's factor lies within +-25 % of the model's force (the issue's)
OVERALL_ZERO = 0.25  # an RMS deviation this large or larger rates the lift 0/10


@dataclass(frozen=True)
class Habits:
    """How the person answers: their indifference band and how often they err."""

    band: float = 0.06  # |felt / comfortable - 1| within this: right
    wrong: float = 0.05  # of the phases they name: the opposite want
    unnamed: float = 0.10  # of the phases that were off: left unnamed

    def __post_init__(self) -> None:
        if not 0.0 <= self.band < 1.0:
            raise InputError(f"the indifference band {self.band!r} is not within 0-1")
        for name, p in (("wrong", self.wrong), ("unnamed", self.unnamed)):
            if not 0.0 <= p <= 1.0:
                raise InputError(f"the chance of a {name} answer {p!r} is not within 0-1")


@dataclass(frozen=True)
class Answer:
    """What the person says about one lift, before it is tied to a recording."""

    overall: int
    chest: Mapping[str, Want] = field(default_factory=dict)
    armpit: Mapping[str, Want] = field(default_factory=dict)
    deviation: Mapping[str, tuple[float, ...]] = field(default_factory=dict)  # part -> per phase

    def right_everywhere(self) -> bool:
        return not self.chest and not self.armpit


@dataclass(frozen=True)
class SimulatedPerson:
    """One simulated care-receiver (see the module's docstring)."""

    profile_id: str
    seed: int
    factors: Mapping[str, tuple[float, ...]]  # part -> per phase: comfortable / model - 1
    comfortable: PhaseForces  # per phase, N
    model_forces: tuple[ComfortForces, ...]  # the force model's keyframe forces they start from
    habits: Habits = Habits()
    feels: Feels = "measured"  # what they compare: the measured forces, or the plan's keyframes

    @property
    def comfortable_plan(self) -> PhaseForces:
        """Per phase, what they find comfortable in the plan's terms: one plus their factor
        times the mean of the model's forces at the phase's two keyframes."""
        return PhaseForces(
            *(
                tuple(
                    (1.0 + c) * m
                    for c, m in zip(
                        self.factors[part],
                        keyframe_means([getattr(f, PART_FIELDS[part]) for f in self.model_forces]),
                        strict=True,
                    )
                )
                for part in PARTS
            )
        )

    def comfortable_keyframe_n(self, part: str) -> tuple[float, ...]:
        """Their comfortable force at the five keyframes: the model's keyframe force times one
        plus the mean factor of the phases the keyframe belongs to (C0 and C4: one phase each,
        the others two). What the paper's Table 7 deviation is measured against."""
        name = PART_FIELDS[part]
        c = self.factors[part]
        out = []
        for k, f in enumerate(self.model_forces):
            near = [c[p] for p in (k - 1, k) if 0 <= p < len(PHASES)]
            out.append(getattr(f, name) * (1.0 + sum(near) / len(near)))
        return tuple(out)

    def keyframe_deviation(self, forces: tuple[ComfortForces, ...], part: str) -> float:
        """The paper's Table 7 metric for one part: the mean over the five keyframes of
        |planned - comfortable| / comfortable (a share: 0.05 is 5 %)."""
        name = PART_FIELDS[part]
        comfortable = self.comfortable_keyframe_n(part)
        return float(
            np.mean(
                [abs(getattr(f, name) - c) / c for f, c in zip(forces, comfortable, strict=True)]
            )
        )

    def answer(self, felt: PhaseForces, lift: int) -> Answer:
        """Their answers to the session's questions about lift number ``lift`` (from 1), given
        what they felt in each phase."""
        rng = np.random.default_rng((self.seed, lift))
        comfortable = self.comfortable if self.feels == "measured" else self.comfortable_plan
        wants: dict[str, dict[str, Want]] = {}
        deviation: dict[str, tuple[float, ...]] = {}
        for part in PARTS:
            said: dict[str, Want] = {}
            devs = []
            for i, phase in enumerate(PHASES):
                d = felt.of(part)[i] / comfortable.of(part)[i] - 1.0
                devs.append(d)
                skip_draw, wrong_draw = rng.random(2)  # both drawn always: streams stay aligned
                if abs(d) <= self.habits.band or skip_draw < self.habits.unnamed:
                    continue
                want: Want = "less" if d > 0 else "more"
                if wrong_draw < self.habits.wrong:
                    want = "more" if want == "less" else "less"
                said[phase] = want
            wants[part] = said
            deviation[part] = tuple(devs)
        rms = math.sqrt(float(np.mean([d * d for devs in deviation.values() for d in devs])))
        overall = round(10.0 * max(0.0, 1.0 - rms / OVERALL_ZERO))
        return Answer(overall, wants["chest"], wants["armpit"], deviation)

    def rate(self, recording: Path, lift: int) -> Rating:
        """The rating of a finished recording of their lift, as the technician would enter it."""
        return self.rate_and_answer(recording, lift)[0]

    def rate_and_answer(self, recording: Path, lift: int) -> tuple[Rating, Answer]:
        """The rating of a finished recording of their lift, and the answer it was made from
        (which also holds how far each phase was felt from their comfort)."""
        from liftcli.comfort.records import recording_ref

        ref = recording_ref(recording)
        if ref.profile_id != self.profile_id:
            raise InputError(
                f"{recording} is a lift of {ref.profile_id!r}, not of {self.profile_id!r}"
            )
        felt = felt_forces(recording) if self.feels == "measured" else planned_forces(recording)
        said = self.answer(felt, lift)
        rating = Rating(ref, said.overall, dict(said.chest), dict(said.armpit), note="simulated")
        return rating, said


def felt_forces(recording: Path) -> PhaseForces:
    """The mean measured chest and armpit force over each phase of a finished session (what
    ``review`` shows). A session that ended before or during its lift has nothing to rate."""
    from liftcli.replay.review import review_session

    review = review_session(recording)
    if not review.has_lift or (
        review.transfer is not None and review.transfer.outcome != "completed"
    ):
        raise InputError(f"{recording}: the lift did not complete; there is no whole lift to rate")
    by_phase = {p.phase: p.stats for p in review.phases}
    return PhaseForces(
        tuple(by_phase[p]["chest_n"].mean for p in PHASES),
        tuple(by_phase[p]["armpit_n"].mean for p in PHASES),
    )


def planned_forces(recording: Path) -> PhaseForces:
    """Per phase, the mean of the chest and armpit forces the recorded plan puts at its two
    keyframes (the session's metadata: the plan's forces at C0..C4, a lowering's too)."""
    from liftcli.recording.metadata import METADATA_START
    from liftcli.recording.reader import open_recording
    from liftcli.replay.session import keyframe_forces

    felt_forces(recording)  # the same refusals: a lift that did not complete is not rated
    forces = keyframe_forces(open_recording(recording).metadata(METADATA_START))
    if forces is None:
        raise InputError(f"{recording}: its metadata holds no planned forces at C0-C4")
    return PhaseForces(
        keyframe_means([f.chest_n for f in forces]),
        keyframe_means([f.armpit_n for f in forces]),
    )


def keyframe_means(values: list[float]) -> tuple[float, ...]:
    """Per phase: the mean of its two keyframes' values."""
    return tuple((values[i] + values[i + 1]) / 2 for i in range(len(PHASES)))


def draw_factors(
    seed: int, spread: float = SPREAD, shift: Mapping[str, float] | None = None
) -> dict[str, tuple[float, ...]]:
    """A person's factors: per part and phase, uniform within ``+-spread`` of the part's shift."""
    if not 0.0 <= spread < 1.0:
        raise InputError(f"the spread {spread!r} is not within 0-1")
    shift = shift or {}
    rng = np.random.default_rng((seed, 0x5EED))
    out = {}
    for part in PARTS:
        values = shift.get(part, 0.0) + rng.uniform(-spread, spread, len(PHASES))
        if np.any(values <= -1.0):
            raise InputError(f"{part}: a comfortable force at or below zero")
        out[part] = tuple(float(v) for v in values)
    return out


def make_person(
    profile: Profile,
    seed: int,
    *,
    spread: float = SPREAD,
    shift: Mapping[str, float] | None = None,
    habits: Habits | None = None,
    feels: Feels = "measured",
    model_path: Path | None = None,
    robot_config: Path | None = None,
    duration_s: float = PAPER_DURATION_S,
) -> SimulatedPerson:
    """A simulated person with ``profile``'s body whose comfort differs from the force model's
    (``model_path``; None: the one shipped) by their own seeded factors."""
    from liftcli.mechanics.trajectory import build_trajectory
    from liftcli.pipeline import resolve_forces
    from liftcli.robotconfig import load_robot_config

    robot = load_robot_config(robot_config)
    model = resolve_forces(profile, None, model_path, model_forces=True).forces
    along = path_forces(build_trajectory(profile, model, robot, duration_s), robot)
    factors = draw_factors(seed, spread, shift)
    comfortable = PhaseForces(
        tuple(f * (1.0 + c) for f, c in zip(along.chest_n, factors["chest"], strict=True)),
        tuple(f * (1.0 + c) for f, c in zip(along.armpit_n, factors["armpit"], strict=True)),
    )
    return SimulatedPerson(profile.id, seed, factors, comfortable, model, habits or Habits(), feels)


# ---------------------------------------------------------------------------------------------
# Tuning one simulated person through real mock sessions.


@dataclass(frozen=True)
class TuningRun:
    """How one simulated person's tuning went, lift by lift."""

    profile_id: str
    height_mm: float
    weight_kg: float
    lifts_to_comfort: int | None  # the first lift rated right everywhere (None: not within the cap)
    # per lift: (chest, armpit) Table 7 deviation, as felt: the mean over the four phases of
    # |felt / comfortable - 1| (what the person compares; their comfort is set per phase)
    deviation: tuple[tuple[float, float], ...]
    overall: tuple[int, ...]  # per lift: the overall rating
    refused: int  # proposals the verdict refused, or that a session refused to run
    stopped: int  # sessions that did not complete
    held_back: int  # proposals whose full step the verdict held back (a smaller one proposed)
    unchanged: int  # lifts rated off somewhere whose proposal changed nothing
    problems: tuple[str, ...] = ()  # what refused or stopped, in words
    # per lift: (chest, armpit) the planned keyframe forces' deviation from the comfortable
    # keyframe forces (SimulatedPerson.keyframe_deviation), the paper's literal Table 7 cells
    keyframe_deviation: tuple[tuple[float, float], ...] = ()


def tune_person(
    person: SimulatedPerson,
    profiles_folder: Path,
    logs_dir: Path,
    *,
    max_lifts: int = 20,
    rate_hz: float = DEFAULT_RATE_HZ,
    duration_s: float = PAPER_DURATION_S,
    model_path: Path | None = None,
    by: str = "simulated technician",
    keep_recordings: bool = False,
) -> TuningRun:
    """Lift the person on the mock robot (``session run``'s job at the simulated clock's
    speed), let them rate the lift, propose and accept their next forces, until a lift is rated
    right everywhere or ``max_lifts`` lifts were made. The person's profile must exist in
    ``profiles_folder``; their comfort log there grows with every lift."""
    from liftcli.profiles import load_profile
    from liftcli.session.request import SessionRequest
    from liftcli.session.vocabulary import Speed

    profile = load_profile(person.profile_id, profiles_folder)
    sessions = SessionRequest(
        profile.id,
        profiles_folder=profiles_folder,
        model_path=model_path,
        duration_s=duration_s,
        rate_hz=rate_hz,
        speed=Speed.MAX,
        logs_dir=logs_dir,
    )
    tuner = _Tuner(person, profile, sessions, by=by, keep_recordings=keep_recordings)
    for lift in range(1, max_lifts + 1):
        tuner.note_planned_forces()
        rating = tuner.lift(lift)
        if rating is None:
            break
        if rating.right_everywhere():
            tuner.tally.converged = lift
            break
        if lift == max_lifts or not tuner.retune(lift):
            break
    return tuner.tally.run(profile)


@dataclass
class _Tally:
    """What a tuning counts as it goes, lift by lift: a :class:`TuningRun` once it is over."""

    deviation: list[tuple[float, float]] = field(default_factory=list)
    keyframes: list[tuple[float, float]] = field(default_factory=list)
    overall: list[int] = field(default_factory=list)
    refused: int = 0
    stopped: int = 0
    held_back: int = 0
    unchanged: int = 0
    problems: list[str] = field(default_factory=list)
    converged: int | None = None

    def refusal(self, problem: str) -> None:
        """A plan or a proposal refused: counted, and said in words."""
        self.refused += 1
        self.problems.append(problem)

    def run(self, profile: Profile) -> TuningRun:
        return TuningRun(
            profile.id,
            profile.height_mm,
            profile.weight_kg,
            self.converged,
            tuple(self.deviation),
            tuple(self.overall),
            self.refused,
            self.stopped,
            self.held_back,
            self.unchanged,
            tuple(self.problems),
            tuple(self.keyframes),
        )


class _Tuner:
    """One person's tuning (their ``profile``), a lift at a time: the session on the mock robot
    (``sessions``, with the lift's recording and seed), the person's rating of it in their
    comfort log, and the proposal that gives the next lift its forces."""

    def __init__(
        self,
        person: SimulatedPerson,
        profile: Profile,
        sessions: SessionRequest,
        *,
        by: str,
        keep_recordings: bool,
    ) -> None:
        from liftcli.comfort.records import ComfortLog

        self.person, self.profile, self.sessions = person, profile, sessions
        self.by, self.keep_recordings = by, keep_recordings
        self.log = ComfortLog(sessions.profiles_folder, profile.id)
        self.tally = _Tally()

    def note_planned_forces(self) -> None:
        """How far the forces the next session will plan with (the personal forces once tuned)
        lie from the person's comfortable keyframe forces."""
        from liftcli.pipeline import resolve_forces

        req = self.sessions
        forces = resolve_forces(
            self.profile, None, req.model_path, profiles_folder=req.profiles_folder
        ).forces
        self.tally.keyframes.append(
            (
                self.person.keyframe_deviation(forces, "chest"),
                self.person.keyframe_deviation(forces, "armpit"),
            )
        )

    def lift(self, lift: int) -> Rating | None:
        """Lift number ``lift``, rated by the person (the rating logged); None when the session
        refused the plan or did not complete (counted, and said in the tally's problems)."""
        from liftcli.errors import LiftError
        from liftcli.session.runner import run_session
        from liftcli.session.vocabulary import Outcome

        out = self.sessions.logs_dir / f"{self.profile.id}-lift{lift:02d}.mcap"
        try:
            result = run_session(replace(self.sessions, out=out, seed=lift))
        except LiftError as exc:  # refused before any motion: the plan or its pre-flight
            self.tally.refusal(f"lift {lift}: the session refused the plan: {exc}")
            return None
        if result.outcome is not Outcome.COMPLETED:
            self.tally.stopped += 1
            self.tally.problems.append(f"lift {lift}: {result.outcome}: {result.reason}")
            return None
        rating, said = self.person.rate_and_answer(out, lift)
        chest_off, armpit_off = (float(np.mean(np.abs(said.deviation[p]))) for p in PARTS)
        self.tally.deviation.append((chest_off, armpit_off))
        self.log.rate(rating, by=self.by)
        self.tally.overall.append(rating.overall if rating.overall is not None else -1)
        if not self.keep_recordings:
            out.unlink()
        return rating

    def retune(self, lift: int) -> bool:
        """Propose the next lift's forces from the ratings so far and accept them. False when
        the proposal failed or the verdict refused it (counted, and said); a proposal that
        changes nothing is counted and not accepted: the next lift, on the same forces, is
        asked again."""
        from liftcli.comfort.tuning import accept, propose
        from liftcli.errors import LiftError

        req = self.sessions
        try:
            proposal = propose(
                self.profile.id,
                profiles_folder=req.profiles_folder,
                model_path=req.model_path,
                duration_s=req.duration_s,
            )
        except LiftError as exc:
            self.tally.refusal(f"lift {lift}: the proposal failed: {exc}")
            return False
        if not proposal.verdict.ok:
            self.tally.refusal(f"lift {lift}: the verdict refused the proposal")
            return False
        self.tally.held_back += any("refused" in note for note in proposal.notes)
        if not proposal.changed:
            self.tally.unchanged += 1
        else:
            accept(proposal, by=self.by, profiles_folder=req.profiles_folder)
        return True
