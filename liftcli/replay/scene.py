"""A viewer-neutral scene: the figure, the charts beside it and the events, for one lift.

Built from a planned trajectory (:func:`trajectory_scene`) or a recorded session
(``liftcli.replay.session``); drawn by ``rerun_view`` (all of it) and ``meshcat_view`` (the
figure). Chart values are in edge units (mm, deg, N): a viewer is the edge.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from liftcli.pipeline import Plan
from liftcli.replay.figure import Figure, Rgb, trajectory_figure

FloatArray = npt.NDArray[np.float64]

# chart id -> title; the order is the layout's.
POSE_CHARTS = {"x": "x (mm)", "y": "y (mm)", "alpha": "α (deg)"}
FORCE_CHARTS = {
    "chest": "chest force (N)",
    "armpit": "armpit force (N)",
    "foot_x": "foot force, horizontal (N)",
    "foot_y": "foot force, vertical (N)",
}
SERIES_RGB: dict[str, Rgb] = {
    "setpoint": (60, 120, 220),
    "measured": (230, 120, 30),
    "planned": (60, 120, 220),
    "reference": (140, 140, 140),
    "limit": (220, 30, 30),
}


@dataclass(frozen=True)
class Plot:
    """One line on one chart."""

    chart: str  # a key of POSE_CHARTS or FORCE_CHARTS
    series: str  # "setpoint", "measured", "planned", "reference", "limit"
    t_s: FloatArray
    values: FloatArray  # edge units: mm, deg, N

    @property
    def rgb(self) -> Rgb:
        return SERIES_RGB.get(self.series, (100, 100, 100))


@dataclass(frozen=True)
class Event:
    t_s: float
    level: str  # "INFO", "WARN", "ERROR"
    text: str


@dataclass(frozen=True)
class Scene:
    title: str
    figure: Figure
    plots: tuple[Plot, ...]
    events: tuple[Event, ...]

    @property
    def duration_s(self) -> float:
        t = self.figure.t_s
        return float(t[-1] - t[0]) if len(t) else 0.0


def pose_plots(series: str, t_s: FloatArray, pose: FloatArray) -> tuple[Plot, ...]:
    """x, y (m -> mm) and alpha (rad -> deg) of poses (n, 3) as three plots."""
    return (
        Plot("x", series, t_s, pose[:, 0] * 1000.0),
        Plot("y", series, t_s, pose[:, 1] * 1000.0),
        Plot("alpha", series, t_s, np.degrees(pose[:, 2])),
    )


def limit_plot(chart: str, t0_s: float, t1_s: float, limit: float) -> Plot:
    """A limit as a horizontal line over the lift."""
    return Plot(chart, "limit", np.array([t0_s, t1_s]), np.array([limit, limit]))


def trajectory_scene(plan: Plan, rate_hz: float = 100.0) -> Scene:
    """The scene of a planned lift, before any lift.

    Charts: the setpoint of each axis with the keyframes, and the planned comfort forces,
    interpolated linearly between the five postures. Events: the postures and the plan's
    warnings.
    """
    traj = plan.trajectory
    fig = trajectory_figure(traj, plan.robot, rate_hz)
    samples = traj.sample(rate_hz)
    plots = list(pose_plots("setpoint", samples.t_s, samples.position))
    knot_t = traj.knot_times_s
    for chart, field in zip(
        FORCE_CHARTS, ("chest_n", "armpit_n", "foot_x_n", "foot_y_n"), strict=True
    ):
        knots = np.array([getattr(f, field) for f in traj.forces])
        plots.append(Plot(chart, "planned", samples.t_s, np.interp(samples.t_s, knot_t, knots)))
    events = [
        Event(
            k.t_s,
            "INFO",
            f"posture C{k.posture}: x {k.x_m * 1000:.0f} mm, y {k.y_m * 1000:.0f} mm, "
            f"α {math.degrees(k.alpha_rad):.1f} deg (model: {k.raw.x_m * 1000:.0f} mm, "
            f"{k.raw.y_m * 1000:.0f} mm, {k.raw.alpha_deg:.1f} deg)",
        )
        for k in traj.keyframes
    ]
    events += [Event(knot_t[f.posture], "WARN", f.message) for f in traj.findings]
    events += figure_events(fig)
    p = plan.profile
    title = f"plan {p.id}: {p.height_mm:.0f} mm, {p.weight_kg:g} kg, {traj.duration_s:g} s lift"
    return Scene(title, fig, tuple(plots), tuple(sorted(events, key=lambda e: e.t_s)))


def figure_events(fig: Figure) -> list[Event]:
    """One warning per run of frames in which the legs cannot reach the model's hip."""
    return [
        Event(
            a,
            "WARN",
            f"figure: the legs cannot reach the model's hip from t = {a:.2f} s to {b:.2f} s; "
            "drawn straight toward it",
        )
        for a, b in fig.unreachable_spans_s
    ]
