"""The simulated robot's three axes (x, y, alpha) and their motion.

Each axis is a servo with a first-order lag toward its latest setpoint, saturated at the axis's
speed and acceleration limits and clamped to its range (:class:`Axis`). Together
(:class:`Axes`) they are stepped in substeps up to the session clock, brake an axis whose
injected ``axis-fault`` has begun, and make a protective stop: one deceleration time for all
axes, so that the holder's path keeps its tangent.
"""

from __future__ import annotations

import math

from liftcli.robot.faults import Fault
from liftcli.robotconfig import AXES, AxisLimits, RobotConfig

STOP_ACCEL_FRACTION = 0.9  # of each axis's acceleration limit, during a protective stop


class Axis:
    """One servo axis: position ``p``, velocity ``v``, following ``target`` (moving at
    ``target_v``), or decelerating at ``stop_a`` in a protective stop."""

    __slots__ = ("braking", "limits", "p", "stop_a", "target", "target_v", "v")

    def __init__(self, limits: AxisLimits, p: float) -> None:
        self.limits = limits
        self.p = p
        self.v = 0.0
        self.target = p
        self.target_v = 0.0
        self.stop_a = 0.0
        self.braking = False  # axis fault: brakes to rest and ignores setpoints

    def track(self, dt: float, lag_s: float) -> None:
        # Written out with comparisons rather than min/max: this runs for every axis and
        # substep of the session.
        lim = self.limits
        if self.braking:
            v_want = 0.0
        else:
            err = self.target - self.p
            v_want = err / lag_s
            # Approach no faster than it can still match the setpoint's own velocity within
            # the remaining distance (at 80 % of the acceleration limit): without this the
            # accel limit makes a large step overshoot and ring.
            v_close = math.sqrt(1.6 * lim.max_accel * abs(err))
            if err > 0 and v_want > self.target_v + v_close:
                v_want = self.target_v + v_close
            elif err < 0 and v_want < self.target_v - v_close:
                v_want = self.target_v - v_close
            if v_want > lim.max_speed:
                v_want = lim.max_speed
            elif v_want < -lim.max_speed:
                v_want = -lim.max_speed
        dv = v_want - self.v
        dv_max = lim.max_accel * dt
        if dv > dv_max:
            dv = dv_max
        elif dv < -dv_max:
            dv = -dv_max
        v_new = self.v + dv
        self.p += 0.5 * (self.v + v_new) * dt
        self.v = v_new
        if self.p < lim.min or self.p > lim.max:
            self._clamp()

    def stop_step(self, dt: float) -> None:
        v_new = self.v + self.stop_a * dt
        if self.v == 0.0 or (v_new > 0) != (self.v > 0):
            # The stop ends inside this step: integrate only up to v = 0.
            t_rest = abs(self.v / self.stop_a) if self.stop_a else 0.0
            self.p += self.v * t_rest + 0.5 * self.stop_a * t_rest * t_rest
            self.v = 0.0
        else:
            self.p += 0.5 * (self.v + v_new) * dt
            self.v = v_new
        self._clamp()

    def _clamp(self) -> None:
        lim = self.limits
        if self.p < lim.min or self.p > lim.max:
            self.p = min(max(self.p, lim.min), lim.max)
            self.v = 0.0

    @property
    def at_limit(self) -> bool:
        return self.p <= self.limits.min or self.p >= self.limits.max


class Axes:
    """The robot's x, y and alpha axes, powered up at ``start``, with the injected axis
    faults: each from its time on, its axis brakes to rest and ignores setpoints."""

    def __init__(
        self, robot: RobotConfig, start: tuple[float, float, float], faults: tuple[Fault, ...]
    ) -> None:
        self.axes = [Axis(robot.axis(name), p) for name, p in zip(AXES, start, strict=True)]
        # Per axis, when an axis-fault makes it stop following (inf: never).
        self._fault_t = [
            min(
                (f.t_s for f in faults if f.kind == "axis-fault" and f.axis == name),
                default=math.inf,
            )
            for name in AXES
        ]
        self.stop_end_t: float | None = None  # when the protective stop running ends

    def position(self) -> tuple[float, float, float]:
        a = self.axes
        return (a[0].p, a[1].p, a[2].p)

    def velocity(self) -> tuple[float, float, float]:
        a = self.axes
        return (a[0].v, a[1].v, a[2].v)

    def at_limit(self) -> bool:
        return any(axis.at_limit for axis in self.axes)

    def follow(self, values: tuple[float, ...], speeds: tuple[float, ...]) -> None:
        """Follow a setpoint: its position, moving at its velocity (0 where not finite)."""
        for axis, value, speed in zip(self.axes, values, speeds, strict=True):
            axis.target = value
            axis.target_v = speed if math.isfinite(speed) else 0.0

    def stay(self) -> None:
        """Follow where each axis is, at rest."""
        for axis in self.axes:
            axis.target = axis.p
            axis.target_v = 0.0

    def brake(self) -> None:
        """Disabled: the brakes hold each axis where it is."""
        for axis in self.axes:
            axis.v = 0.0
        self.stay()

    def begin_stop(self, now: float) -> bool:
        """A protective stop from the velocity each axis has, at ``now``: all end together,
        each within :data:`STOP_ACCEL_FRACTION` of its acceleration limit. True if it is over
        at once (nothing was moving)."""
        t_stop = 0.0
        for axis in self.axes:
            a = STOP_ACCEL_FRACTION * axis.limits.max_accel
            t_stop = max(t_stop, abs(axis.v) / a)
        for axis in self.axes:
            axis.stop_a = -axis.v / t_stop if t_stop > 0 else 0.0
            axis.target = axis.p
            axis.target_v = 0.0
        self.stop_end_t = now + t_stop
        return t_stop == 0.0

    def hold(self) -> None:
        """The stop is over: each axis at rest where it is."""
        for axis in self.axes:
            axis.v = 0.0
            axis.stop_a = 0.0
        self.stay()
        self.stop_end_t = None

    def brake_faulted(self, t: float) -> None:
        """The axes whose injected fault has begun by ``t`` brake from now on."""
        for i, t_fault in enumerate(self._fault_t):
            if t >= t_fault:
                self.axes[i].braking = True

    def jump(self, gap_s: float, stopping: bool) -> None:
        """A clock jump too long to integrate: whatever was moving has long come to rest (a
        stop at its end, a followed axis at its setpoint within range). The caller holds a
        stop that was ``stopping``."""
        if stopping:
            for axis in self.axes:
                axis.stop_step(gap_s)
            return
        for axis in self.axes:
            if not axis.braking:
                axis.p = min(max(axis.target, axis.limits.min), axis.limits.max)
            axis.v = 0.0

    def run(
        self, t: float, now: float, stopping: bool, enabled: bool, lag_s: float, substep_s: float
    ) -> tuple[float, bool]:
        """The motion from ``t`` to ``now`` in substeps of at most ``substep_s``: a running
        stop, or (``enabled``) following the setpoints. Returns the time reached (``now``, to
        the substeps' rounding) and whether the stop ended (the axes hold)."""
        axes = self.axes
        held = False
        while t < now:
            dt = min(substep_s, now - t)
            t_next = t + dt
            self.brake_faulted(t_next)
            if stopping:
                for axis in axes:
                    axis.stop_step(dt)
                if self.stop_end_t is not None and t_next >= self.stop_end_t - 1e-12:
                    self.hold()
                    stopping = False
                    held = True
            elif enabled:
                for axis in axes:
                    axis.track(dt, lag_s)
            t = t_next
        return t, held
