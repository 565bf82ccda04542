"""PLAN's acceptance: the lift a host's PLAN describes, planned on the robot's own
configuration, or the reason the simulated robot cannot simulate it (answered INVALID,
``docs/hardware-link.md`` §4.10); and the placeholder lift the emulator holds between
sessions when it has none of its own (:data:`IDLE_PERSON`).

The planner is imported where it is needed: a host that never sends a PLAN never loads it.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from liftcli.errors import InputError
from liftcli.link import protocol as p
from liftcli.robotconfig import RobotConfig

if TYPE_CHECKING:
    from liftcli.mechanics.trajectory import Trajectory

# Whom the mock holds between sessions when the emulator has no lift of its own: conformance's
# reference figures (id, height_m, weight_kg), on the shipped force model's forces and the
# paper's duration. Nobody is lifted as this person: a session's PLAN replaces them.
IDLE_PERSON = ("emulator-idle", 1.74, 70.0)

# How far PLAN's key postures may be from the knots the emulator plans from the same person,
# forces and duration. The handshake admits a robot whose ankle is up to 1 mm from the host's
# (docs/hardware-link.md §4.2), and the compensation scales positions by up to about 1.45: the
# same lift planned on both sides may differ by 1.5 mm. f32 rounding is below 1 um and 1 us.
KEY_TIME_TOLERANCE_S = 0.001
KEY_POSITION_TOLERANCE_M = 0.002
KEY_ALPHA_TOLERANCE_RAD = math.radians(0.2)


def plan_from_message(msg: p.PlanMsg, robot: RobotConfig) -> Trajectory:
    """The lift a PLAN describes, planned on this robot's own configuration (as the host
    planned it on the geometry the handshake confirmed). An InputError (answered INVALID) for
    a plan the simulated robot cannot simulate (docs/hardware-link.md §4.10):

    * a person the mock's body model is not made for: height and weight outside the ranges a
      profile accepts (``liftcli.profiles.HEIGHT_RANGE_MM``, ``WEIGHT_RANGE_KG``: 1200-2100 mm,
      30-150 kg), or a value that is not finite;
    * a lift whose duration a trajectory does not accept (``DURATION_RANGE_S``, 5-600 s; the
      five knots sit at the paper's fractions of it);
    * comfort forces the planner cannot turn into a lift (not finite, a chest force above the
      person's weight, a posture the four-link model has no solution for), or a lift whose
      knots put the holder outside the robot's axis ranges;
    * since 2.1, key postures (``msg.keys``) that are not this lift's knots within
      :data:`KEY_TIME_TOLERANCE_S`, :data:`KEY_POSITION_TOLERANCE_M` and
      :data:`KEY_ALPHA_TOLERANCE_RAD`: the host would command a lift other than the one the
      simulated person is simulated along. The emulator checks them and does not follow them:
      its person is simulated on its own planner's lift, whose knots they must be.
    """
    from liftcli.mechanics.statics import ComfortForces
    from liftcli.mechanics.trajectory import build_trajectory, limit_violations, reversed_transfer
    from liftcli.profiles import Profile

    sex = _checked_figures(msg)
    profile = Profile(msg.profile or "host", msg.height_m, msg.weight_kg, sex)
    forces = tuple(ComfortForces(*row) for row in msg.forces_n)
    traj = build_trajectory(profile, forces, robot, msg.duration_s)
    outside = [v for v in limit_violations(traj, robot) if v.quantity == "position"]
    if outside:
        raise InputError(f"PLAN: the lift leaves the robot's axis ranges: {outside[0].message()}")
    # A lowering is the lift played backward (``session run --lower``): the same person and
    # forces, from the saddle back to the seat.
    if msg.direction == p.Direction.LOWER:
        traj = reversed_transfer(traj)
    if msg.keys is not None:
        _check_key_postures(msg.keys, traj)
    return traj


def _checked_figures(msg: p.PlanMsg) -> str | None:
    """An InputError for a PLAN whose figures no lift is planned from (the person's height
    and weight, the duration, the forces, the direction, the sex code); else the person's sex,
    as a profile writes it."""
    from liftcli.mechanics.trajectory import DURATION_RANGE_S
    from liftcli.profiles import HEIGHT_RANGE_MM, WEIGHT_RANGE_KG

    for what, value, (low, high), unit in (
        ("height", msg.height_m * 1000.0, HEIGHT_RANGE_MM, "mm"),
        ("weight", msg.weight_kg, WEIGHT_RANGE_KG, "kg"),
        ("duration", msg.duration_s, DURATION_RANGE_S, "s"),
    ):
        if not (math.isfinite(value) and low <= value <= high):
            raise InputError(
                f"PLAN: {what} {value:g} {unit} is outside the {low:g}-{high:g} {unit} the "
                "simulated robot can simulate"
            )
    if not all(math.isfinite(v) for row in msg.forces_n for v in row):
        raise InputError("PLAN: a comfort force is not a finite number")
    if msg.direction not in (p.Direction.LIFT, p.Direction.LOWER):
        raise InputError(f"PLAN: direction {msg.direction} is not 0 (lift) or 1 (lower)")
    sexes = {v: k for k, v in p.SEX_CODES.items()}
    if msg.sex not in sexes:
        raise InputError(f"PLAN: sex code {msg.sex} is not 0, 1 or 2")
    return sexes[msg.sex]


def _check_key_postures(keys: tuple[p.KeyPosture, ...], traj: Trajectory) -> None:
    """An InputError naming the first key posture that is not ``traj``'s knot."""
    for i, (key, knot) in enumerate(zip(keys, p.key_postures(traj), strict=True)):
        # (what, how far off, the tolerance), in the units the message gives
        for what, off, most in (
            ("time (s)", abs(key.t_s - knot.t_s), KEY_TIME_TOLERANCE_S),
            ("x (mm)", abs(key.x_m - knot.x_m) * 1000.0, KEY_POSITION_TOLERANCE_M * 1000.0),
            ("y (mm)", abs(key.y_m - knot.y_m) * 1000.0, KEY_POSITION_TOLERANCE_M * 1000.0),
            (
                "alpha (deg)",
                math.degrees(abs(key.alpha_rad - knot.alpha_rad)),
                math.degrees(KEY_ALPHA_TOLERANCE_RAD),
            ),
        ):
            if not off <= most:  # NaN included
                raise InputError(
                    f"PLAN: key posture {i} (at {key.t_s:g} s) is {off:.3g} off in {what} "
                    f"from the lift the simulated robot plans for this person, forces and "
                    f"duration (at most {most:g}): the host commands another lift"
                )


def idle_trajectory(robot: RobotConfig) -> Trajectory:
    """The lift of :data:`IDLE_PERSON` on ``robot``: whom the mock holds between sessions
    when the emulator has no lift of its own (no profile file needed)."""
    from liftcli.defaults import PAPER_DURATION_S
    from liftcli.forces.model import load_model, predict
    from liftcli.mechanics.trajectory import build_trajectory
    from liftcli.profiles import Profile

    name, height_m, weight_kg = IDLE_PERSON
    forces = predict(load_model(None), height_m, weight_kg).forces
    return build_trajectory(Profile(name, height_m, weight_kg), forces, robot, PAPER_DURATION_S)
