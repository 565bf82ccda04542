"""Setpoints for each cycle: follow the reference (``position``) or comply with the chest
force (``compliant``).

``compliant`` is the paper's use of the designed trajectory as the reference of a compliant
controller (Section 5, ref. 19): it adjusts the chest-holder angle, within
:data:`ALPHA_OFFSET_BOUND_RAD` of the reference, from the error between the measured chest
force and the predicted comfort chest force at that moment of the lift.

How much angle to give for a newton of error comes from the human model itself: the local
slope dFc/dalpha of the forward statics at the planned pose, tabulated once over the lift.
Its sign is not the one Section 2 reports for a single-DOF sweep (chest force rising as the
angle falls): along these lifts rotating the holder also swings the hip and unloads the legs,
and in the four-link model that can win, so the slope may be positive (it was, 0.7-7.5 N/deg, at
the knots of the earlier demo lift). Using the model's slope keeps the correction pointing the
right way wherever that changes. The law, per cycle of length dt:

* filtered error e: first-order low-pass (:data:`FORCE_FILTER_S`) of measured - predicted;
* target offset: -GAIN * e / slope, the slope floored at :data:`MIN_SLOPE_N_PER_RAD` in
  magnitude (a flat slope must not ask for a huge angle), clamped to the bound;
* the offset moves toward the target at most :data:`OFFSET_RATE_RAD_S`, so the commanded
  angle stays smooth and far inside the axis's speed limit;
* the offset stays where the care-receiver's legs still reach the pose, with a margin
  (:data:`FEASIBILITY_MARGIN_RAD`), tabulated with the slope and looking
  :data:`LOOKAHEAD_S` ahead. Where a lift brings the knee nearly straight, lowering the holder
  angle by even half a degree would lift the feet off the pedal: there the controller may only
  raise it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from liftcli.robot.interface import RobotState, Setpoint
from liftcli.robot.person import PersonModel, interp
from liftcli.session.vocabulary import ControlMode

CONTROL_MODES = tuple(ControlMode)
ALPHA_OFFSET_BOUND_RAD = math.radians(5.0)
OFFSET_RATE_RAD_S = math.radians(2.0)
FORCE_FILTER_S = 0.2
GAIN = 0.5  # share of the force error the offset aims to remove
MIN_SLOPE_N_PER_RAD = math.degrees(0.5)  # 0.5 N/deg
SLOPE_GRID_S = 0.5
FEASIBILITY_STEP_RAD = math.radians(0.25)
FEASIBILITY_MARGIN_RAD = math.radians(0.5)  # keep this far from where the legs stop reaching
LOOKAHEAD_S = 3.0


@dataclass(frozen=True)
class ControlStep:
    setpoint: Setpoint
    alpha_offset_rad: float
    predicted_chest_n: float


class Controller:
    def __init__(self, person: PersonModel, mode: ControlMode | str) -> None:
        if mode not in CONTROL_MODES:
            raise ValueError(f"control mode {mode!r}")
        self.mode = ControlMode(mode)
        self.person = person
        self.reference = person.planned
        self._offset = 0.0
        self._offset_rate = 0.0
        self._error: float | None = None
        self._last_t: float | None = None
        self._slope_t: list[float] = []
        self._slope: list[float] = []
        self._grid: list[float] = [0.0, person.duration_s]
        self._low = [0.0, 0.0]
        self._high = [0.0, 0.0]
        if self.mode is ControlMode.COMPLIANT:
            self._tabulate_slope()

    def _tabulate_slope(self) -> None:
        """Slope and feasible offsets on a grid over the lift (once, before the session)."""
        duration = self.person.duration_s
        n = max(2, math.ceil(duration / SLOPE_GRID_S) + 1)
        grid = [float(t) for t in np.linspace(0.0, duration, n)]
        lows, highs = [], []
        for t in grid:
            lo, hi = self._feasible_offsets(t)
            lows.append(lo)
            highs.append(hi)
            g = self.person.chest_gain_n_per_rad(t)
            if not math.isfinite(g):
                g = self._one_sided_slope(t, lo, hi)
            if math.isfinite(g):
                self._slope_t.append(t)
                self._slope.append(g)
        if not self._slope:  # nowhere reachable: a compliant loop has nothing to work with
            self._slope_t, self._slope = [0.0], [MIN_SLOPE_N_PER_RAD]
        # Look ahead: the range at t is the tightest over the next LOOKAHEAD_S, so a range
        # that narrows is met at the offset's rate limit instead of by a jump.
        ahead = max(1, math.ceil(LOOKAHEAD_S / (grid[1] - grid[0])))
        self._grid = grid
        self._low = [max(lows[i : i + ahead + 1]) for i in range(n)]
        self._high = [min(highs[i : i + ahead + 1]) for i in range(n)]

    def _feasible_offsets(self, t_s: float) -> tuple[float, float]:
        """How far the angle may move from the reference, each way, with the legs still
        reaching (less :data:`FEASIBILITY_MARGIN_RAD`), within the bound."""
        pos = self.person.planned.position(t_s)
        hint = self.person._nearest_knot_angles(t_s)
        out = []
        for sign in (-1.0, 1.0):
            reach = 0.0
            k = 1
            while k * FEASIBILITY_STEP_RAD <= ALPHA_OFFSET_BOUND_RAD + FEASIBILITY_MARGIN_RAD:
                d = sign * k * FEASIBILITY_STEP_RAD
                if not self.person.load(t_s, pos[0], pos[1], pos[2] + d, hint).feasible:
                    break
                reach = k * FEASIBILITY_STEP_RAD
                k += 1
            out.append(sign * max(0.0, min(ALPHA_OFFSET_BOUND_RAD, reach - FEASIBILITY_MARGIN_RAD)))
        return out[0], out[1]

    def _one_sided_slope(self, t_s: float, lo: float, hi: float) -> float:
        pos = self.person.planned.position(t_s)
        hint = self.person._nearest_knot_angles(t_s)
        h = FEASIBILITY_STEP_RAD
        step = h if hi >= h else (-h if lo <= -h else 0.0)
        if step == 0.0:
            return math.nan
        f0 = self.person.load(t_s, pos[0], pos[1], pos[2], hint)
        f1 = self.person.load(t_s, pos[0], pos[1], pos[2] + step, hint)
        if not (f0.feasible and f1.feasible):
            return math.nan
        return (f1.forces.chest_n - f0.forces.chest_n) / step

    def offset_range_rad(self, t_s: float) -> tuple[float, float]:
        """The offsets allowed at ``t_s``: the tighter of the two grid points around it."""
        grid = self._grid
        if t_s <= grid[0]:
            return self._low[0], self._high[0]
        if t_s >= grid[-1]:
            return self._low[-1], self._high[-1]
        i = min(int((t_s - grid[0]) / (grid[1] - grid[0])), len(grid) - 2)
        return max(self._low[i], self._low[i + 1]), min(self._high[i], self._high[i + 1])

    def slope_n_per_rad(self, t_s: float) -> float:
        return interp(t_s, self._slope_t, self._slope)

    def step(self, t_s: float, state: RobotState | None) -> ControlStep:
        """The setpoint for session time ``t_s``, given the latest state (None: none yet)."""
        pos, vel, _ = self.reference(t_s)
        predicted = self.person.predicted_chest_n(t_s)
        if self.mode is ControlMode.COMPLIANT and state is not None:
            self._comply(t_s, state.chest_n - predicted)
        if t_s >= self.person.duration_s:
            vel = [0.0, 0.0, 0.0]
        sp = Setpoint(
            t_s,
            pos[0],
            pos[1],
            pos[2] + self._offset,
            vel[0],
            vel[1],
            vel[2] + self._offset_rate,
        )
        return ControlStep(sp, self._offset, predicted)

    def _comply(self, t_s: float, error_n: float) -> None:
        dt = 0.0 if self._last_t is None else max(0.0, t_s - self._last_t)
        self._last_t = t_s
        if self._error is None:
            self._error = error_n
        else:
            self._error += (error_n - self._error) * (1.0 - math.exp(-dt / FORCE_FILTER_S))
        slope = self.slope_n_per_rad(t_s)
        if abs(slope) < MIN_SLOPE_N_PER_RAD:
            slope = math.copysign(MIN_SLOPE_N_PER_RAD, slope)
        lo, hi = self.offset_range_rad(t_s)
        target = max(lo, min(hi, -GAIN * self._error / slope))
        step = max(-OFFSET_RATE_RAD_S * dt, min(OFFSET_RATE_RAD_S * dt, target - self._offset))
        new = max(lo, min(hi, self._offset + step))  # the range wins over the rate limit
        self._offset_rate = (new - self._offset) / dt if dt > 0 else 0.0
        self._offset = new
