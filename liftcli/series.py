"""Named quantities sampled at common times, and their statistics over a lift's phases.

A leaf (numpy and the planner's keyframe times only): the comfort review
(:mod:`liftcli.replay.review`), the replay of a session (:mod:`liftcli.replay.session`) and the
comfort tuning (:mod:`liftcli.comfort.tuning`) share it, so none of them imports another for it.
The phases are those of ``docs/replay.md``: C0-C1 ... C3-C4, each named by the two keyframes
it runs between, at the keyframe times of a transfer of the reviewed duration, in time order: a
lift runs C0-C1 first, a lowering (keyframe C_i at T - t_i) C3-C4 first and C0-C1 last. A sample
at a boundary belongs to the phase it starts, the last one to the last phase. A phase's **peak**
is its sample of largest magnitude, with its sign.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from liftcli.mechanics.trajectory import knot_times_s

FloatArray = npt.NDArray[np.float64]

PHASES = ("C0-C1", "C1-C2", "C2-C3", "C3-C4")


@dataclass(frozen=True)
class Series:
    """Named quantities sampled at common times, SI; ``t_s`` strictly increasing."""

    t_s: FloatArray
    values: dict[str, FloatArray]

    def __post_init__(self) -> None:
        for name, v in self.values.items():
            if v.shape != self.t_s.shape:
                raise ValueError(f"{name}: {v.shape} values for {self.t_s.shape} times")

    @property
    def span_s(self) -> tuple[float, float]:
        return float(self.t_s[0]), float(self.t_s[-1])

    @property
    def step_s(self) -> float:
        """The median sample interval."""
        return float(np.median(np.diff(self.t_s))) if len(self.t_s) > 1 else 0.0


@dataclass(frozen=True)
class Stats:
    peak: float  # the value of largest magnitude, signed
    mean: float


@dataclass(frozen=True)
class PhaseStats:
    phase: str
    t_start_s: float
    t_end_s: float
    stats: dict[str, Stats]


Span = tuple[str, float, float]  # a phase's name, start and end (s)


def phase_spans_s(t0_s: float, duration_s: float, direction: str = "lift") -> tuple[Span, ...]:
    """The four phases of a transfer starting at ``t0_s`` and lasting ``duration_s``, in time
    order, each with its start and end: a lift's C0-C1 ... C3-C4; a lowering (``"lower"``),
    which passes keyframe C_i at T - t_i, runs C3-C4 (lifting off the saddle) first and C0-C1
    (putting down on the seat) last. A phase keeps its name either way: it is the same two
    keyframes, and a rating of it speaks of the same forces (docs/comfort.md)."""
    knots = knot_times_s(duration_s)
    if direction == "lower":
        times, names = [duration_s - t for t in reversed(knots)], PHASES[::-1]
    else:
        times, names = list(knots), PHASES
    return tuple((name, t0_s + times[i], t0_s + times[i + 1]) for i, name in enumerate(names))


def peak(values: FloatArray) -> float:
    """The sample of largest magnitude, with its sign (NaN samples ignored)."""
    finite = values[np.isfinite(values)]
    if finite.size == 0:
        return math.nan
    return float(finite[int(np.argmax(np.abs(finite)))])


def phase_stats(series: Series, spans: tuple[Span, ...]) -> tuple[PhaseStats, ...]:
    """Each phase's statistics (``spans``: :func:`phase_spans_s`), in the spans' order."""
    out = []
    t = series.t_s
    for i, (name, a, b) in enumerate(spans):
        last = i == len(spans) - 1
        mask = (t >= a) & ((t <= b) if last else (t < b))
        stats = {}
        for q, v in series.values.items():
            sel = v[mask]
            sel = sel[np.isfinite(sel)]
            stats[q] = Stats(peak(sel), float(sel.mean()) if sel.size else math.nan)
        out.append(PhaseStats(name, a, b, stats))
    return tuple(out)
