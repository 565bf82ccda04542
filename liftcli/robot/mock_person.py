"""The person in front of the simulated robot's holder, as the mock follows them in time.

The person's statics are :class:`liftcli.robot.person.PersonModel`'s; this is what the mock
keeps of them from sample to sample: how long they have leaned on (the session clock jumps to
the lift's zero, which takes them no time), their legs' last angles, the chest cushion between
the holder and the chest sensor, where the approach's faults (``no-contact``,
``early-contact``) seat them, and their rest when the host that moved them left
(:meth:`HeldPerson.rest`).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from liftcli.robot.faults import Fault, chest_offset_m
from liftcli.robot.interface import LEAN_PHASE_S
from liftcli.robot.person import LoadSample, PersonModel, lean_share
from liftcli.robotconfig import RobotConfig

if TYPE_CHECKING:
    from liftcli.robot.mock import MockConfig


class HeldPerson:
    """The simulated person over the session: their lift time, their lean on the holder and
    the chest cushion's force. ``last_t`` throughout: the session time of the robot's last
    fresh sample (None: none yet)."""

    def __init__(self, person: PersonModel, robot: RobotConfig, faults: tuple[Fault, ...]) -> None:
        self._robot = robot
        self._chest_offset_m = chest_offset_m(faults)
        self.person = self.placed(person)
        self.angles: tuple[float | None, float | None] = person.start_angles
        self.cushion_n: float | None = None
        self._cushion_ref_n = 0.0
        self._leaned = False  # the lift has begun (session time reached 0)
        # How long the person had been leaning on at the last sample before the lift (inf: no
        # sample before it, a person leaning on from the start); see lean_s.
        self._lean_before_lift_s = math.inf
        # The person as the last host left them (rest): (their lift time, the share of their
        # weight on the holder); None: a person who follows the session clock from seated.
        self._rest: tuple[float, float] | None = None

    def placed(self, person: PersonModel) -> PersonModel:
        """``person`` where the approach's faults (no-contact, early-contact) seat them."""
        offset = self._chest_offset_m
        if offset == person.chest_offset_m:
            return person
        return PersonModel(
            person.trajectory,
            self._robot,
            hand_support_scale=person.hand_support_scale,
            chest_offset_m=offset,
            lean_in_s=person.lean_in_s,
        )

    def seat(self, person: PersonModel, t: float, last_t: float | None) -> None:
        """``person`` is there now, where the one before was at ``t`` (as far along from the
        seat to the saddle, in their own lift), leaning on the holder as that one did: a
        lowering's person after its lift rests on the holder at C4, at the lowering's start; a
        lift's person after a lift is still on the saddle, at the lift's end."""
        t_person, share = self.at(t, last_t)
        before = self.person
        self.person = self.placed(person)
        self.seated_again()
        if share > 0.0:
            self._rest = (lift_time_at(self.person, progress(before, t_person)), share)

    def seated_again(self) -> None:
        """The person sits as before their lift: not leaning on, their lift not begun."""
        self._rest = None
        self.angles = self.person.start_angles
        self.cushion_n = None
        self._leaned = False
        self._lean_before_lift_s = math.inf

    def rest(self, t: float, last_t: float | None, pose: tuple[float, float, float]) -> bool:
        """The host that moved the person left at ``t``: they stay as they are (their lift
        time and their lean on the holder) until a host moves them again, whatever its session
        clock says. True if they bear on the holder (leaning on it, or the holder at their
        chest, at ``pose``)."""
        t_person, share = self.at(t, last_t)
        self._rest = (self.person.phase_s(t_person), share) if share > 0.0 else None
        x, y, a = pose
        return share > 0.0 or (t_person < 0.0 and self.person.touches(x, y, a))

    def resting(self) -> bool:
        """A person left resting on the holder by an earlier host (:meth:`rest`)."""
        return self._rest is not None and self._rest[1] > 0.0

    def at(self, t: float, last_t: float | None) -> tuple[float, float]:
        """(the person's lift time, the share of their weight on the holder) at session time
        ``t``: the session's own (leaning on from -LEAN_PHASE_S, sitting back at a lowering's
        end), but never less than the lean they rested with, and before the lift at the lift
        time they rested at (:meth:`rest`)."""
        share = lean_share(self.lean_s(t, last_t), self.person.lean_in_s)
        t_person = t
        if self._rest is not None:
            rest_t, rest_share = self._rest
            share = max(share, rest_share)
            if t < 0.0 and rest_t > 0.0:
                t_person = rest_t
        return t_person, share * self.person.sat_back_share(t)

    def lean_s(self, t: float, last_t: float | None) -> float:
        """How long the person has been leaning on at session time ``t``.

        Before the lift it is the time since the session's "leaning on" phase began
        (``t + LEAN_PHASE_S``; negative: not yet asked). The session clock jumps forward to the
        lift's zero once the person has leaned on, and that jump took no time for them: in the
        lift it is the last value before the lift, plus the lift's own time."""
        if t < 0.0:
            return t + LEAN_PHASE_S
        if not self._leaned:
            self._leaned = True
            before = last_t if last_t is not None else -math.inf
            if before < 0.0 and math.isfinite(before):
                self._lean_before_lift_s = max(0.0, before + LEAN_PHASE_S)
        return self._lean_before_lift_s + t

    def truth(
        self,
        t: float,
        last_t: float | None,
        pose: tuple[float, float, float],
        c: MockConfig,
    ) -> tuple[LoadSample, float]:
        """The person's load on the holder at ``pose`` and the chest cushion's force at ``t``:
        what the sensors carry, before bias, tare, noise and faults. Stores only what happens
        once (the cushion's first value, the lift's start); :meth:`sampled` keeps the rest."""
        x, y, a = pose
        t_person, share = self.at(t, last_t)
        # The cushion's compression beyond its preload moves the chest along the holder
        # normal n = (sin a, cos a), away from the holder when the cushion relaxes.
        # Its preload is the plan's start chest force (the person leaning on it); before the
        # lift the contact's own stiffness holds the cushion in (no shift).
        if self.cushion_n is None:
            first = self.person.load(t_person, x, y, a, self.angles, share)
            self.cushion_n = first.forces.chest_n
            self._cushion_ref_n = self.person.start_forces.chest_n
        shift_m = 0.0
        if t_person >= 0.0:
            shift_m = -(self.cushion_n - self._cushion_ref_n) / c.cushion_stiffness_n_m
        load = self.person.load(
            t_person, x + shift_m * math.sin(a), y + shift_m * math.cos(a), a, self.angles, share
        )
        dt = 0.0 if last_t is None else max(0.0, t - last_t)
        relax = 1.0 - math.exp(-dt / c.cushion_time_constant_s) if dt > 0 else 0.0
        return load, self.cushion_n + (load.forces.chest_n - self.cushion_n) * relax

    def sampled(self, load: LoadSample, cushion_n: float) -> None:
        """A fresh sample took ``load`` with the cushion at ``cushion_n``: the legs' angles
        (where the pose is feasible) start the next sample's solution."""
        self.cushion_n = cushion_n
        if load.feasible:
            self.angles = (load.calf_rad, load.thigh_rad)


def progress(person: PersonModel, t_s: float) -> float:
    """How far ``person`` is from the seat (0) to the saddle (1) at their lift time ``t_s``."""
    done = person.phase_s(t_s) / person.duration_s
    return 1.0 - done if person.trajectory.direction == "lower" else done


def lift_time_at(person: PersonModel, progress_: float) -> float:
    """The lift time at which ``person``'s own lift (or lowering) is ``progress_`` from the seat
    to the saddle."""
    done = 1.0 - progress_ if person.trajectory.direction == "lower" else progress_
    return done * person.duration_s
