"""The comfort review: per-phase statistics, tracking error, time above limits, deviations.

Definitions (``docs/replay.md``):

* **lift phases**: C0-C1, C1-C2, C2-C3, C3-C4, between the keyframe times of a lift of the
  reviewed duration (0, 5, 10, 18, 26 s for the paper's 26 s lift, scaled with the duration);
  a sample at a boundary belongs to the phase it starts, the last one to C3-C4;
* **peak**: the sample of largest magnitude, with its sign; **mean**: the sample mean;
* **tracking error** of an axis: measured minus setpoint on the recording's own samples
  (for ``review compare A B``: A minus B on the common grid): mean |e|, max |e|, RMS;
* **time above a limit**: the total length of the sample intervals [t_i, t_i+1) whose starting
  sample is above the limit;
* **the session** (a recording's): how it ended (where: in the approach, at the operator's go,
  in the lift), its approach and its go, as its end record says; a session that ended before
  the lift has no lift figure (its phases and tracking error are NaN, ``null`` at the edge);
* **deviation** (the paper's Tables 6 and 7): 100 * mean|a - r| / mean|r| over the common time
  grid, the reviewed lift ``a`` against the reference ``r``, per axis and for the chest force.
  Undefined (``None``) where mean|r| is 0. Between two sessions, the same metric over the five
  keyframes of their plans' comfort forces, chest and armpit (Table 7 as the paper computes it:
  the forces a lift was planned with against the person's own). The common grid is the
  coarser of the two sample grids (the other is interpolated linearly onto it); the two must
  span the same time, within half a sample interval of the coarser grid, or the comparison is
  refused.

Values are SI inside (m, rad, N, s); :func:`review_document` converts to mm and degrees.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from liftcli.errors import InputError, Remedy
from liftcli.recording.metadata import direction_of
from liftcli.series import (
    FloatArray,
    PhaseStats,
    Series,
    Span,
    phase_spans_s,
    phase_stats,
)

if TYPE_CHECKING:
    from liftcli.mechanics.statics import ComfortForces
    from liftcli.replay.comfort import RatingLookup
    from liftcli.replay.session import SessionRecording, TransferSummary

AXES = ("x_m", "y_m", "alpha_rad")
FORCES = ("chest_n", "armpit_n", "foot_x_n", "foot_y_n")
DEVIATION_QUANTITIES = {"x": "x_m", "y": "y_m", "alpha": "alpha_rad", "chest": "chest_n"}

# SI quantity -> (edge name, factor) for the JSON document and the tables.
EDGE_UNITS = {
    "x_m": ("x_mm", 1000.0),
    "y_m": ("y_mm", 1000.0),
    "alpha_rad": ("alpha_deg", 180.0 / math.pi),
    "vx_m_s": ("vx_mm_s", 1000.0),
    "vy_m_s": ("vy_mm_s", 1000.0),
    "valpha_rad_s": ("valpha_deg_s", 180.0 / math.pi),
    "chest_n": ("chest_n", 1.0),
    "armpit_n": ("armpit_n", 1.0),
    "foot_x_n": ("foot_x_n", 1.0),
    "foot_y_n": ("foot_y_n", 1.0),
}
FORMAT = "liftcli-review"
FORMAT_VERSION = 1


@dataclass(frozen=True)
class ErrorStats:
    mean_abs: float
    max_abs: float
    rms: float


@dataclass(frozen=True)
class TimeAbove:
    quantity: str
    limit: float
    seconds: float


@dataclass(frozen=True)
class Review:
    subject: str  # what was reviewed (a file name)
    kind: str  # "session" or "trajectory"
    duration_s: float
    phases: tuple[PhaseStats, ...]
    tracking: dict[str, ErrorStats]  # by axis
    time_above: tuple[TimeAbove, ...] = ()
    reference: str | None = None
    reference_phases: tuple[PhaseStats, ...] = ()
    deviations: dict[str, float | None] = field(default_factory=dict)  # "x", "y", ... -> %
    notes: tuple[str, ...] = ()
    tracking_of: str = "measured - setpoint"  # what the tracking error is the difference of
    direction: str | None = None  # a session's: "lift" or "lower" (recording/metadata.py)
    transfer: TransferSummary | None = None  # a session's approach, go and end
    comfort: RatingLookup | None = None  # a session's rating in the person's comfort log
    forces_origin: str | None = None  # a session's plan's forces: "model:<id>", "personal:<seq>"
    reference_comfort: RatingLookup | None = None
    reference_forces_origin: str | None = None
    # between two sessions: the plans' keyframe forces, A against B, % (chest, armpit)
    forces_deviations: dict[str, float | None] = field(default_factory=dict)
    reference_transfer: TransferSummary | None = None  # a session reference's approach, go, end
    lift_kept: bool = True  # False: the lift began, but a cut or damaged file kept none of it

    @property
    def has_lift(self) -> bool:
        """False for a session that ended before its lift, or whose file kept none of its
        samples: its phases and tracking are None."""
        return (self.transfer is None or self.transfer.reached_lift) and self.lift_kept


# ---------------------------------------------------------------------------------------------
# The metrics.


def error_stats(error: FloatArray) -> ErrorStats:
    e = np.abs(error[np.isfinite(error)])
    if e.size == 0:
        return ErrorStats(math.nan, math.nan, math.nan)
    return ErrorStats(float(e.mean()), float(e.max()), float(np.sqrt(np.mean(e * e))))


def time_above_s(t_s: FloatArray, values: FloatArray, limit: float) -> float:
    """Total length of the sample intervals whose starting sample is above ``limit``."""
    if len(t_s) < 2:
        return 0.0
    above = values[:-1] > limit
    return float(np.sum(np.diff(t_s)[above]))


def deviation_percent(a: FloatArray, r: FloatArray) -> float | None:
    """The paper's average deviation: 100 * mean|a - r| / mean|r|; None if mean|r| is 0 (or
    below the smallest normal double, where the ratio is rounding, not a deviation)."""
    ok = np.isfinite(a) & np.isfinite(r)
    if not ok.any():
        return None
    scale = float(np.mean(np.abs(r[ok])))
    if scale < np.finfo(float).tiny:
        return None
    return 100.0 * float(np.mean(np.abs(a[ok] - r[ok]))) / scale


def common_grid(a: Series, r: Series, what: str = "reference") -> FloatArray:
    """The coarser of the two sample grids; refuses two lifts of different time spans."""
    coarse = a if len(a.t_s) <= len(r.t_s) else r
    tol = max(0.5 * coarse.step_s, 1e-6)
    (a0, a1), (r0, r1) = a.span_s, r.span_s
    if abs(a0 - r0) > tol or abs(a1 - r1) > tol:
        raise InputError(
            f"the {what} spans {r0:g}-{r1:g} s and the reviewed lift {a0:g}-{a1:g} s: a "
            "deviation needs both on the same time span"
        )
    lo, hi = max(a0, r0), min(a1, r1)
    # the coarse grid's own ends may lie just outside the other's span: pull them in
    return np.unique(np.clip(coarse.t_s, lo, hi))


def resample(series: Series, grid: FloatArray, names: tuple[str, ...]) -> dict[str, FloatArray]:
    return {n: np.interp(grid, series.t_s, series.values[n]) for n in names if n in series.values}


def deviations(
    a: Series, r: Series, what: str = "reference"
) -> tuple[dict[str, float | None], FloatArray, dict[str, FloatArray], dict[str, FloatArray]]:
    """Deviation per quantity both have, and the resampled values behind them."""
    grid = common_grid(a, r, what)
    names = tuple(q for q in DEVIATION_QUANTITIES.values() if q in a.values and q in r.values)
    av, rv = resample(a, grid, names), resample(r, grid, names)
    out = {
        key: deviation_percent(av[q], rv[q])
        for key, q in DEVIATION_QUANTITIES.items()
        if q in names
    }
    return out, grid, av, rv


# ---------------------------------------------------------------------------------------------
# Trajectory CSVs.


def read_trajectory_series(path: Path) -> Series:
    """A trajectory file (``liftcli trajectory generate --out X.csv`` or ``X.json``) as SI
    series; the kind is told by the content (a JSON document starts with ``{``)."""
    if _sniff(path) == "trajectory JSON":
        return _trajectory_series(path, _read_trajectory_json(path))
    from liftcli.export import read_trajectory_csv

    return _trajectory_series(path, read_trajectory_csv(path))


def _sniff(path: Path) -> str:
    """What ``path`` holds by its first bytes: "session" (MCAP), "trajectory JSON" or
    "trajectory CSV"; a missing or special file is refused here, before it is read."""
    from liftcli import fileio
    from liftcli.recording.mcapio import MAGIC

    try:
        with fileio.open_regular(path) as fh:
            head = fh.read(64)
    except fileio.FileAccessError as exc:
        raise InputError(str(exc)) from None
    except OSError as exc:
        raise InputError(fileio.read_error(path, exc).args[0]) from None
    if head.startswith(MAGIC):
        return "session"
    if head.lstrip(b"\xef\xbb\xbf \t\r\n").startswith(b"{"):
        return "trajectory JSON"
    return "trajectory CSV"


def _read_trajectory_json(path: Path) -> dict[str, npt.NDArray[np.float64]]:
    import json

    from liftcli import fileio
    from liftcli.export import CSV_COLUMNS, MAX_TRAJECTORY_CSV_BYTES

    try:
        doc = json.loads(fileio.read_text_capped(path, MAX_TRAJECTORY_CSV_BYTES, "trajectory"))
    except fileio.FileAccessError as exc:
        raise InputError(f"{exc}; not a trajectory JSON") from None
    except ValueError as exc:
        raise InputError(f"{path}: not a trajectory JSON ({exc})") from None
    samples = doc.get("samples") if isinstance(doc, dict) else None
    if not isinstance(samples, dict) or not all(c in samples for c in CSV_COLUMNS):
        raise InputError(
            f"{path}: not a trajectory JSON (",
            Remedy(
                "out", "X.json", "liftcli trajectory generate {option} {value}", "a plan's JSON"
            ),
            f"): its samples must hold {', '.join(CSV_COLUMNS)}",
        )
    cols = {}
    for name in CSV_COLUMNS:
        try:
            cols[name] = np.asarray(samples[name], dtype=np.float64).reshape(-1)
        except (TypeError, ValueError):
            raise InputError(f"{path}: samples.{name} is not a list of numbers") from None
    if len({len(c) for c in cols.values()}) != 1:
        raise InputError(f"{path}: the sample lists are not all of the same length")
    return cols


def _trajectory_series(path: Path, cols: dict[str, npt.NDArray[np.float64]]) -> Series:
    t = cols["t_s"]
    if len(t) < 2:
        raise InputError(f"{path}: a trajectory needs at least two samples, found {len(t)}")
    if not np.all(np.diff(t) > 0):
        raise InputError(f"{path}: t_s must increase from row to row")
    values = {
        "x_m": cols["x_m"],
        "y_m": cols["y_m"],
        "alpha_rad": np.radians(cols["alpha_deg"]),
        "vx_m_s": cols["vx_m_s"],
        "vy_m_s": cols["vy_m_s"],
        "valpha_rad_s": np.radians(cols["valpha_deg_s"]),
    }
    for name, v in values.items():
        if not np.all(np.isfinite(v)):
            raise InputError(f"{path}: column {name} holds a value that is not a number")
    return Series(t, values)


@dataclass(frozen=True)
class Lift:
    """One side of a comparison: a session's measured lift or a trajectory's samples."""

    path: Path
    kind: str  # "session", "trajectory CSV" or "trajectory JSON"
    series: Series  # SI; a session's from its start, over [0, duration]
    duration_s: float
    transfer: TransferSummary | None = None  # a session's approach, go and end
    forces_origin: str | None = None  # a session's: where its plan's forces came from
    keyframe_forces: tuple[ComfortForces, ...] | None = None  # a session's plan's, C0..C4
    comfort: RatingLookup | None = None  # a session's rating
    direction: str = "lift"  # a session's, from its metadata; a trajectory file's: a lift

    @property
    def spans_s(self) -> tuple[Span, ...]:
        t0 = 0.0 if self.kind == "session" else float(self.series.t_s[0])
        return phase_spans_s(t0, self.duration_s, self.direction)


def read_lift(path: Path, profiles_folder: Path | None = None) -> Lift:
    """A session recording (.mcap) or a trajectory file (CSV or JSON), told by its content; a
    session's with its plan's forces and its rating (the comfort log under
    ``profiles_folder``)."""
    kind = _sniff(path)
    if kind != "session":
        series = read_trajectory_series(path)
        t0, t1 = series.span_s
        return Lift(path, kind, series, t1 - t0)
    from liftcli.replay.session import read_session, session_rating

    rec = read_session(path)
    transfer = rec.transfer()
    if not transfer.reached_lift:
        raise InputError(f"{path}: no lift to compare: {_no_lift(transfer)}")
    lift = rec.lift(rec.state)
    if len(lift.t_s) < 2:
        raise InputError(f"{path}: fewer than two state samples within the lift")
    measured = Series(lift.t_s, {q: lift.values[q] for q in AXES + FORCES})
    return Lift(
        path,
        kind,
        measured,
        rec.duration_s,
        transfer,
        forces_origin=rec.session.get("forces_origin") or None,
        keyframe_forces=rec.keyframe_forces(),
        comfort=session_rating(rec, profiles_folder),
        direction=direction_of(rec.session),
    )


def _directions_note(a: str, b: str) -> str:
    """What a comparison of a lift with a lowering compares: in time, the one against the
    other's reverse motion; the planned forces, keyframe by keyframe."""
    words = {"lift": "a lift", "lower": "a lowering"}
    return (
        f"A is {words[a]} and B {words[b]}: the deviations and B's phases are taken in time, on "
        "A's phases; the planned forces keyframe by keyframe (C0-C4)"
    )


def _no_lift(transfer: TransferSummary) -> str:
    """Why a session has no lift: "the session ended at the operator's go (go-refused)"."""
    where = f" {transfer.where}" if transfer.where else ""
    return f"the session ended{where} ({transfer.outcome}), before its lift"


def compare_trajectories(path_a: Path, path_b: Path, profiles_folder: Path | None = None) -> Review:
    """``review compare A B``: lift A reviewed against lift B, the reference; each a session
    (its measured lift) or a trajectory file (CSV or JSON), any pair. Two sessions are also
    compared by their plans' keyframe forces (chest, armpit), and each says where its forces
    came from (the model, the person's tuning) and how the person rated it."""
    a, b = read_lift(path_a, profiles_folder), read_lift(path_b, profiles_folder)
    devs, grid, av, bv = deviations(a.series, b.series, what=f"reference {path_b.name}")
    notes = [f"A: {path_a} ({a.kind}); B: {path_b} ({b.kind})"]
    if a.forces_origin or b.forces_origin:
        notes.append(f"forces: A {_origin_words(a)}; B {_origin_words(b)}")
    if a.direction != b.direction:
        notes.append(_directions_note(a.direction, b.direction))
    forces_devs = keyframe_deviations(a.keyframe_forces, b.keyframe_forces)
    if "chest" not in devs and "session" in (a.kind, b.kind):
        devs["chest"] = None  # as a session's review against a trajectory says
        notes.append("a trajectory has no chest force: no chest deviation")
    notes.append(
        f"common grid: {len(grid)} samples, {grid[0]:g}-{grid[-1]:g} s; tracking error is A minus B"
    )
    return Review(
        subject=str(path_a),
        kind="session" if a.kind == "session" else "trajectory",
        duration_s=a.duration_s,
        phases=phase_stats(a.series, a.spans_s),
        tracking={q: error_stats(av[q] - bv[q]) for q in AXES},
        reference=f"{path_b} ({b.kind})",
        reference_phases=phase_stats(b.series, a.spans_s),
        deviations=devs,
        notes=tuple(notes),
        tracking_of="A - B",
        transfer=a.transfer,
        comfort=a.comfort,
        forces_origin=a.forces_origin,
        reference_comfort=b.comfort,
        reference_forces_origin=b.forces_origin,
        forces_deviations=forces_devs,
        reference_transfer=b.transfer,
    )


def _origin_words(lift: Lift) -> str:
    """Where a lift's forces came from, in words: "model:4fb6... (the force model's)"."""
    origin = lift.forces_origin
    if origin is None:
        return "(a trajectory file: not recorded)" if lift.kind != "session" else "(not recorded)"
    kind = origin.split(":", 1)[0]
    words = {
        "model": "the force model's",
        "personal": "the person's tuned forces, comfort log entry " + origin.split(":", 1)[-1],
        "file": "a forces file's",
    }.get(kind)
    return f"{origin} ({words})" if words else origin


def keyframe_deviations(
    a: tuple[ComfortForces, ...] | None, r: tuple[ComfortForces, ...] | None
) -> dict[str, float | None]:
    """The paper's deviation over the five keyframes of two plans' forces, chest and armpit
    (``a`` against the reference ``r``); {} unless both are known."""
    if a is None or r is None or len(a) != len(r):
        return {}
    out: dict[str, float | None] = {}
    for part in ("chest_n", "armpit_n"):
        av = np.array([getattr(f, part) for f in a], dtype=np.float64)
        rv = np.array([getattr(f, part) for f in r], dtype=np.float64)
        out[part.removesuffix("_n")] = deviation_percent(av, rv)
    return out


# ---------------------------------------------------------------------------------------------
# Edge form.


def edge(quantity: str, value: float) -> tuple[str, float | None]:
    name, factor = EDGE_UNITS.get(quantity, (quantity, 1.0))
    return name, (None if not math.isfinite(value) else value * factor)


def _phases_doc(phases: tuple[PhaseStats, ...]) -> list[dict[str, object]]:
    out: list[dict[str, object]] = []
    for p in phases:
        d: dict[str, object] = {"phase": p.phase, "t_start_s": p.t_start_s, "t_end_s": p.t_end_s}
        for q, s in p.stats.items():
            name, pk = edge(q, s.peak)
            _, mean = edge(q, s.mean)
            d[name] = {"peak": pk, "mean": mean}
        out.append(d)
    return out


def _limit_name(quantity: str) -> str:
    """ "chest_n" stays; "tracking_x_m" becomes "tracking_x_mm" (the unit of its limit)."""
    if quantity.startswith("tracking_"):
        return "tracking_" + edge(quantity.removeprefix("tracking_"), 0.0)[0]
    return edge(quantity, 0.0)[0]


def _limit_edge(ta: TimeAbove) -> float | None:
    return edge(ta.quantity.removeprefix("tracking_"), ta.limit)[1]


def review_document(review: Review) -> dict[str, object]:
    """The review as JSON-ready data, in mm, degrees and newtons (unit in every key); the
    rating (``rating``: null when none; ``rating_problem``: why none is shown, a damaged
    log)."""
    from liftcli.replay.comfort import rating_document

    tracking: dict[str, object] = {}
    for q, e in review.tracking.items():
        name, mean_abs = edge(q, e.mean_abs)
        tracking[name] = {
            "mean_abs": mean_abs,
            "max_abs": edge(q, e.max_abs)[1],
            "rms": edge(q, e.rms)[1],
        }
    doc: dict[str, object] = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "subject": review.subject,
        "kind": review.kind,
        "direction": review.direction,
        "duration_s": review.duration_s,
        "phases": _phases_doc(review.phases),
        "tracking_error": tracking,
        "time_above_limit_s": {
            _limit_name(ta.quantity): {
                "limit": _limit_edge(ta),
                "seconds": ta.seconds if math.isfinite(ta.seconds) else None,
            }
            for ta in review.time_above
        },
        "reference": None,
        "notes": list(review.notes),
    }
    if review.reference is not None:
        doc["reference"] = {
            "subject": review.reference,
            "phases": _phases_doc(review.reference_phases),
            "deviation_percent": dict(review.deviations),
        }
    doc["session"] = None if review.transfer is None else transfer_document(review.transfer)
    doc["forces_origin"] = review.forces_origin
    doc["rating"] = rating_document(review.comfort)
    doc["rating_problem"] = (review.comfort.problem or None) if review.comfort else None
    if review.reference is not None:
        reference: dict[str, object] = doc["reference"]  # type: ignore[assignment]
        reference["forces_origin"] = review.reference_forces_origin
        reference["rating"] = rating_document(review.reference_comfort)
        rc = review.reference_comfort
        reference["rating_problem"] = (rc.problem or None) if rc else None
        reference["planned_forces_deviation_percent"] = dict(review.forces_deviations) or None
        rt = review.reference_transfer
        reference["session"] = None if rt is None else transfer_document(rt)
        reference["transfer_phases_s"] = transfer_phases(review.transfer, rt)
    return doc


TRANSFER_PHASES = ("lean", "sit_back")  # the phases around the lift, as the end record has them


def transfer_phase_s(t: TransferSummary, phase: str) -> float | None:
    """How long a session's person took to lean on (``lean``) or to sit back (``sit_back``,
    a lowering's end); None where the recording does not say (or they did not)."""
    if phase == "lean":
        return t.lean.took_s if t.lean is not None and t.lean.leaned else None
    return t.sit_back_s


def transfer_phases(
    a: TransferSummary | None, b: TransferSummary | None
) -> dict[str, dict[str, float | None]] | None:
    """Two sessions' leaning on and sitting back side by side (s): A's, B's and A minus B
    (None where either is not known); None unless both are sessions."""
    if a is None or b is None:
        return None
    out: dict[str, dict[str, float | None]] = {}
    for phase in TRANSFER_PHASES:
        sa, sb = transfer_phase_s(a, phase), transfer_phase_s(b, phase)
        diff = None if sa is None or sb is None else round(sa - sb, 9)
        out[phase] = {"a": sa, "b": sb, "a_minus_b": diff}
    return out


def transfer_document(t: TransferSummary) -> dict[str, object]:
    """A session's approach, go and end as data: the same keys for every session (a value
    the recording does not hold is null; ``approach`` is null if none was recorded)."""
    a = t.approach
    approach: dict[str, object] | None = None
    if a is not None:
        # back to the mm it was recorded in, without the m round trip's last-digit noise
        error_mm = None if a.contact_error_m is None else round(a.contact_error_m * 1000, 9)
        approach = {
            "outcome": a.outcome,
            "duration_s": a.duration_s,
            "contact_chest_n": a.contact_chest_n,
            "contact_error_mm": error_mm,
            "peak_chest_n": a.peak_chest_n,
        }
    return {
        "outcome": t.outcome,
        "reason_code": t.reason_code or None,
        "reason": t.reason or None,
        "ended_in": t.ended_in,
        "stopped_at_s": t.stopped_at_s,
        "lift_reached": t.reached_lift,
        "approach": approach,
        "go": {"status": t.go.status, "recorded": t.go.recorded or None, "wait_s": t.go.wait_s},
        "lean": {
            "leaned_on": None if t.lean is None else t.lean.leaned,
            "took_s": None if t.lean is None else t.lean.took_s,
        },
        "sit_back_s": t.sit_back_s,
    }


# ---------------------------------------------------------------------------------------------
# Recorded sessions.


def _time_above(
    limits: dict[str, float], state: Series, t_track: FloatArray, errors: dict[str, FloatArray]
) -> list[TimeAbove]:
    """Time above the chest and armpit limits over the whole recording, above the tracking
    limits during the lift (NaN without a tracked lift: a session that ended before it)."""
    above = []
    for q in ("chest_n", "armpit_n"):
        if q in limits:
            above.append(
                TimeAbove(q, limits[q], time_above_s(state.t_s, state.values[q], limits[q]))
            )
    for q, key in (("x_m", "tracking_m"), ("y_m", "tracking_m"), ("alpha_rad", "tracking_rad")):
        if key in limits:
            seconds = (
                time_above_s(t_track, np.abs(errors[q]), limits[key]) if len(t_track) else math.nan
            )
            above.append(TimeAbove(f"tracking_{q}", limits[key], seconds))
    return above


def review_session(
    path: Path, reference: Path | None = None, profiles_folder: Path | None = None
) -> Review:
    """``liftcli review SESSION.mcap [--reference REF]``.

    Per-phase statistics of the measured pose and forces over the lift [0, duration];
    tracking error (measured minus setpoint, the setpoint interpolated onto the measured
    samples); time above the chest and armpit limits over the whole recording (stopping
    included) and above the tracking limits during the lift; with a reference, the paper's
    deviations of the measured lift against the reference's (a session's measured lift, or a
    trajectory CSV, which has no chest force). The person's rating of the lift comes from
    their comfort log under ``profiles_folder``.
    """
    from liftcli.replay.session import read_session, session_rating

    rec = read_session(path)
    duration = rec.duration_s
    transfer = rec.transfer()
    lift = rec.lift(rec.state)  # none if the session ended before the lift
    lift_kept = not (transfer.reached_lift and len(lift.t_s) == 0)
    if not lift_kept and rec.complete:
        raise InputError(f"{path}: no state samples within the lift (0-{duration:g} s)")
    measured = Series(lift.t_s, {q: lift.values[q] for q in AXES + FORCES})
    t_track, errors = _tracking_errors(lift, rec.setpoint)
    direction = direction_of(rec.session)
    review = Review(
        subject=str(path),
        kind="session",
        direction=direction,
        duration_s=duration,
        phases=phase_stats(measured, phase_spans_s(0.0, duration, direction)),
        tracking={q: error_stats(e) for q, e in errors.items()},
        time_above=tuple(_time_above(rec.limits, rec.state, t_track, errors)),
        notes=tuple(_session_notes(rec, transfer, lift_kept)),
        transfer=transfer,
        lift_kept=lift_kept,
        comfort=session_rating(rec, profiles_folder),
        forces_origin=rec.session.get("forces_origin") or None,
    )
    if reference is None:
        return review
    if not transfer.reached_lift:
        raise InputError(f"{path}: no lift to compare with {reference}: {_no_lift(transfer)}")
    if not lift_kept:
        raise InputError(f"{path}: no lift to compare with {reference}: the file kept none of it")
    return _against_reference(review, measured, reference, profiles_folder, rec.keyframe_forces())


def _tracking_errors(lift: Series, sp: Series) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Measured minus setpoint (interpolated onto the measured samples) where the setpoint
    was sent: the samples' times and each axis's errors (none without setpoints)."""
    if len(sp.t_s) == 0:
        return np.zeros(0), {q: np.zeros(0) for q in AXES}
    inside = (lift.t_s >= sp.t_s[0]) & (lift.t_s <= sp.t_s[-1])
    t_track = lift.t_s[inside]
    errors = {q: lift.values[q][inside] - np.interp(t_track, sp.t_s, sp.values[q]) for q in AXES}
    return t_track, errors


def _session_notes(
    rec: SessionRecording, transfer: TransferSummary, lift_kept: bool = True
) -> list[str]:
    """Whether the session has a lift to review, and whether the file is whole (how it
    ended is the review's ``transfer``)."""
    notes = []
    if not lift_kept:
        notes.append(
            "lift: begun (its events name its phases), but the file kept none of its samples: "
            "no lift phase or tracking error to review"
        )
    elif not transfer.reached_lift:
        where = f" {transfer.where}" if transfer.where else ""
        notes.append(
            f"lift: not begun (the session ended{where}): no lift phase or tracking error to review"
        )
    if not rec.complete:
        from liftcli.recording.mcapio import cut_or_damaged, read_past_damage

        how = cut_or_damaged(rec.problem)
        # a skipped chunk says itself that what follows it is read
        stopped = how == "damaged" and not read_past_damage(rec.problem)
        after = ": nothing after the damage is read" if stopped else ""
        notes.append(f"the recording is {how} ({rec.problem or 'no summary'}){after}")
    return notes


def _against_reference(
    review: Review,
    measured: Series,
    reference: Path,
    profiles_folder: Path | None = None,
    keyframe_forces: tuple[ComfortForces, ...] | None = None,
) -> Review:
    """``review`` with the paper's deviations of the measured lift against ``reference``'s,
    and the reference's own phase statistics."""
    lift = read_lift(reference, profiles_folder)
    ref, kind = lift.series, lift.kind
    devs, grid, _, _ = deviations(measured, ref, what=f"reference {reference.name}")
    notes = list(review.notes)
    if "chest_n" not in ref.values:
        devs["chest"] = None
        notes.append("a trajectory CSV has no chest force: no chest deviation")
    notes.append(f"deviation grid: {len(grid)} samples, {grid[0]:g}-{grid[-1]:g} s")
    ref_phases = phase_stats(
        Series(ref.t_s, {q: v for q, v in ref.values.items() if q in AXES + FORCES}),
        phase_spans_s(0.0, review.duration_s, review.direction or "lift"),
    )
    # replace(): everything else of the session's review is kept (its direction was dropped
    # here before)
    return replace(
        review,
        reference=f"{reference} ({kind})",
        reference_phases=ref_phases,
        deviations=devs,
        notes=tuple(notes),
        reference_comfort=lift.comfort,
        reference_forces_origin=lift.forces_origin,
        forces_deviations=keyframe_deviations(keyframe_forces, lift.keyframe_forces),
        reference_transfer=lift.transfer,
    )
