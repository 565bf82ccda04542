"""Recorded sessions for replay and review: reading, the session's scene, the catalogue.

The recording format is ``liftcli.recording``'s (``docs/sessions.md``): Protobuf messages on
``/setpoint`` and ``/state`` (plus ``/tf`` and ``/events``), the session's parameters in a
``liftcli.session`` metadata record and its outcome in ``liftcli.session.end``. Reading goes
through :func:`liftcli.recording.reader.open_recording` (its columnar read: a 10-minute session
in well under a second; the ``mcap`` package's pure-Python readers take 3-4 s), with the
schemas stored in the file.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from liftcli.errors import InputError, RecordingError
from liftcli.mechanics.body import Body
from liftcli.mechanics.compensation import Compensator, TableCompensation
from liftcli.mechanics.statics import FORCE_FIELDS, ComfortForces
from liftcli.mechanics.trajectory import PlanCompensation
from liftcli.recording import schemas
from liftcli.recording.mcapio import ended_by_damage, read_past_damage
from liftcli.recording.metadata import (
    METADATA_END,
    METADATA_START,
    check_metadata,
    direction_label,
    direction_of,
)
from liftcli.recording.reader import Recording, events, open_recording, session_record_lost
from liftcli.replay.figure import build_figure
from liftcli.replay.scene import figure_events, limit_plots, pose_plots
from liftcli.replay.scene_types import Caption, Event, Plot, Scene, Span
from liftcli.series import FloatArray, Series

if TYPE_CHECKING:
    from liftcli.replay.comfort import RatingLookup

RERUN_LEVELS = {"debug": "DEBUG", "info": "INFO", "warning": "WARN", "error": "ERROR"}

# Message fields -> SI series names (degrees become radians here, at the reader).
_DEG = math.pi / 180.0
STATE_FIELDS = {
    "x_m": ("x_m", 1.0),
    "y_m": ("y_m", 1.0),
    "alpha_deg": ("alpha_rad", _DEG),
    "vx_m_s": ("vx_m_s", 1.0),
    "vy_m_s": ("vy_m_s", 1.0),
    "valpha_deg_s": ("valpha_rad_s", _DEG),
    "chest_n": ("chest_n", 1.0),
    "armpit_n": ("armpit_n", 1.0),
    "foot_x_n": ("foot_x_n", 1.0),
    "foot_y_n": ("foot_y_n", 1.0),
    "flags": ("flags", 1.0),
}
SETPOINT_FIELDS = {
    "x_m": ("x_m", 1.0),
    "y_m": ("y_m", 1.0),
    "alpha_deg": ("alpha_rad", _DEG),
    "vx_m_s": ("vx_m_s", 1.0),
    "vy_m_s": ("vy_m_s", 1.0),
    "valpha_deg_s": ("valpha_rad_s", _DEG),
    "alpha_offset_deg": ("alpha_offset_rad", _DEG),
    "predicted_chest_n": ("predicted_chest_n", 1.0),
}


@dataclass(frozen=True)
class SessionEvent:
    t_s: float
    level: str  # "debug", "info", "warning", "error", "fatal"
    text: str


PHASES_ENDED_IN = ("approach", "go", "lean", "lift")  # the end record's ``ended_in``
# "withdrawn": the session took the question back (a fault, a force, the link, no answer)
GO_STATUSES = ("given", "refused", "withdrawn", "given in advance", "not asked")
ANSWERED = ("given", "refused", "withdrawn")
# The runner's event when the go is answered: "the operator's go was refused (why) after 2.1 s"
# or "operator's go given after 2.1 s" (the wait, where the end record does not say it).
_GO_ANSWER = re.compile(
    r"operator's go (?:was (?:refused|withdrawn) \(.*\) |given )after (\d+(?:\.\d+)?) s"
)
_GO_WAITING = "waiting for the operator's go"
_LEANED = re.compile(r"leaned on in (\d+(?:\.\d+)?) s")
_APPROACHED = re.compile(r"^approach done in (\d+(?:\.\d+)?) s: chest (-?\d+(?:\.\d+)?) N")


@dataclass(frozen=True)
class ApproachSummary:
    """How the approach went, as the session's end record says (SI; None: not recorded)."""

    outcome: str  # "contact", or the code of the stop that ended it
    duration_s: float | None  # from its start to its contact's settling, or to its stop
    contact_chest_n: float | None  # the chest force the contact settled at
    contact_error_m: float | None  # where the contact came, in x, from the lift's start pose
    peak_chest_n: float | None  # the largest chest force during the approach
    from_events: bool = False  # read from its event: the end record (a killed session's) lacks it


@dataclass(frozen=True)
class GoSummary:
    """The operator's go: one of :data:`GO_STATUSES` (None: the recording does not say), the
    recording's own words, and how long the operator took (None: not recorded)."""

    status: str | None
    recorded: str
    wait_s: float | None = None


@dataclass(frozen=True)
class LeanSummary:
    """The leaning-on phase: whether the person leaned on, and in how long (None: the
    recording does not say)."""

    leaned: bool
    took_s: float | None


@dataclass(frozen=True)
class TransferSummary:
    """The whole transfer a recording holds: the approach, the go, and where and how the
    session ended (the lift itself is the review's)."""

    outcome: str  # "completed", "protective-stop", "go-refused", ... (SessionRecording.outcome)
    reason_code: str
    reason: str
    ended_in: str | None  # "approach", "go" or "lift"; None: the recording does not tell
    stopped_at_s: float | None  # session time of a protective stop
    approach: ApproachSummary | None
    go: GoSummary
    direction: str = "lift"  # "lift" or "lower"
    lean: LeanSummary | None = None  # None: the session did not reach the phase
    sit_back_s: float | None = None  # a lowering's end: how long the person took to sit back

    @property
    def reached_lift(self) -> bool:
        return self.ended_in == "lift"

    @property
    def where(self) -> str:
        """Where it ended, in words: "in the approach", "at the operator's go", "in the lift"
        ("in the lowering"); "" if the recording does not tell."""
        if self.ended_in == "lift":
            return "in the lowering" if self.direction == "lower" else "in the lift"
        return {
            "approach": "in the approach",
            "go": "at the operator's go",
            "lean": "while the person leaned on",
        }.get(self.ended_in or "", "")


@dataclass(frozen=True)
class SessionRecording:
    """One recorded session, SI; times are session time (s from the session's start)."""

    path: Path
    complete: bool  # footer and closing magic present
    problem: str  # why reading stopped early, if it did
    session: dict[str, str]  # the liftcli.session metadata
    end: dict[str, str]  # the liftcli.session.end metadata ({} if the session never ended)
    state: Series  # empty if the session stopped before a state was read
    setpoint: Series  # empty if it stopped before its first setpoint (on its first cycle)
    events: tuple[SessionEvent, ...]
    counts: dict[str, int] = field(default_factory=dict)  # messages per topic, as read

    def meta_json(self, key: str, default: Any = None) -> Any:
        value = self.session.get(key)
        if value is None:
            return default
        try:
            return json.loads(value)
        except (json.JSONDecodeError, RecursionError):
            raise InputError(f"{self.path}: session metadata {key!r} is not valid JSON") from None

    @property
    def duration_s(self) -> float:
        """The planned lift's duration (not the recording's length)."""
        traj = self.meta_json("trajectory", {})
        try:
            return float(traj["duration_s"])
        except (KeyError, TypeError, ValueError):
            raise InputError(
                f"{self.path}: the session metadata has no trajectory duration"
            ) from None

    @property
    def body(self) -> Body:
        try:
            height_m = float(self.session["profile_height_mm"]) / 1000.0
            weight_kg = float(self.session["profile_weight_kg"])
        except (KeyError, ValueError):
            raise InputError(f"{self.path}: the session metadata has no profile body") from None
        return Body(height_m, weight_kg)

    @property
    def limits(self) -> dict[str, float]:
        """chest_n, armpit_n, chest_floor_n, tracking_m, tracking_rad, as far as the recording
        says."""
        raw = self.meta_json("safety_limits", {}) or {}
        out = {}
        for key, (name, factor) in {
            "chest_n": ("chest_n", 1.0),
            "armpit_n": ("armpit_n", 1.0),
            "chest_floor_n": ("chest_floor_n", 1.0),
            "tracking_mm": ("tracking_m", 1e-3),
            "tracking_deg": ("tracking_rad", _DEG),
        }.items():
            if isinstance(raw.get(key), int | float):
                out[name] = float(raw[key]) * factor
        return out

    def keyframe_forces(self) -> tuple[ComfortForces, ...] | None:
        """The comfort forces the lift (or lowering) was planned with, at C0..C4 (the
        ``trajectory`` metadata's forces per knot); None if the recording lacks them."""
        return keyframe_forces(self.session)

    def _keyframes(self) -> list[dict[str, Any]] | None:
        knots = self.meta_json("keyframes", None)
        if not isinstance(knots, list) or len(knots) != 5:
            return None
        return knots

    def compensation(self) -> Compensator:
        """The plan's compensation, rebuilt from the recorded keyframes and knot velocities
        (what the mock robot's person used); Table 2/3 alone if the recording lacks them."""
        knots = self._keyframes()
        traj = self.meta_json("trajectory", {}) or {}
        try:
            assert knots is not None
            t = [float(k["t_s"]) for k in knots]
            planned = [[k["x_m"], k["y_m"], math.radians(k["alpha_deg"])] for k in knots]
            raw = [[k["x_raw_m"], k["y_raw_m"], math.radians(k["alpha_raw_deg"])] for k in knots]
            return PlanCompensation(t, planned, traj["knot_velocities"], raw)
        except (AssertionError, KeyError, TypeError, ValueError):
            return TableCompensation(self.duration_s)

    def start_model_pose(self) -> tuple[float, float, float] | None:
        """The person's posture where the lift starts (the first keyframe, uncompensated):
        where they sit while the holder approaches; None if the recording lacks keyframes."""
        knots = self._keyframes()
        try:
            assert knots is not None
            k = knots[0]
            return (float(k["x_raw_m"]), float(k["y_raw_m"]), math.radians(k["alpha_raw_deg"]))
        except (AssertionError, KeyError, TypeError, ValueError):
            return None

    def knee_reference(self, t_s: FloatArray) -> FloatArray | None:
        """The statics postures' calf angles, interpolated in time (picks the knee solution)."""
        knots = self._keyframes()
        try:
            assert knots is not None
            kt = np.array([float(k["t_s"]) for k in knots])
            kc = np.unwrap(np.radians([float(k["calf_deg"]) for k in knots]))
        except (AssertionError, KeyError, TypeError, ValueError):
            return None  # the flexed knee
        return np.interp(np.clip(t_s, kt[0], kt[-1]), kt, kc)

    @property
    def outcome(self) -> str:
        if self.end:
            return self.end.get("outcome", "unknown")
        if self.complete:
            return "unknown (no end record)"
        if ended_by_damage(self.problem):
            return "unknown (the file is damaged: its end record is past the damage)"
        if read_past_damage(self.problem):
            return "interrupted (truncated file, a damaged chunk skipped)"
        return "interrupted (truncated file)"

    def lift(self, series: Series) -> Series:
        """The samples within the lift, [0, duration] (no settling, no stopping); none if the
        session ended before the lift (whatever it recorded at those times: the go's wait)."""
        keep = (series.t_s >= -1e-9) & (series.t_s <= self.duration_s + 1e-9)
        if not self.transfer().reached_lift:
            keep[:] = False
        return Series(series.t_s[keep], {k: v[keep] for k, v in series.values.items()})

    def holds(self) -> str:
        """What the recording holds, in words: "4 /events and 2 /limits messages and the
        session's metadata" (for a message saying what it lacks)."""
        parts = [f"{n} {topic}" for topic, n in sorted(self.counts.items())]
        if not parts:
            return "the session's metadata and no message"
        listed = parts[0] if len(parts) == 1 else f"{', '.join(parts[:-1])} and {parts[-1]}"
        return f"{listed} messages and the session's metadata"

    def transfer(self) -> TransferSummary:
        """The approach, the go and the end, as the end record says (the start record and the
        events where it says nothing: an older or a truncated recording)."""
        from liftcli.recording.metadata import direction_of

        end = check_metadata(METADATA_END, self.end, self.path)
        ended_in = end.get("ended_in")
        if ended_in not in PHASES_ENDED_IN:
            ended_in = self._ended_in_by_data()
        stopped = end.get("stopped_at_s")
        return TransferSummary(
            outcome=self.outcome,
            reason_code=self.end.get("reason_code", ""),
            reason=self.end.get("reason", ""),
            ended_in=ended_in,
            stopped_at_s=stopped if isinstance(stopped, float) else None,
            approach=_approach_summary(end.get("approach")) or self._approach_by_events(),
            go=self._go(ended_in),
            direction=direction_of(self.session),
            lean=self._lean(ended_in),
            sit_back_s=end_seconds(self.end.get("sit_back_s")),
        )

    def _approach_by_events(self) -> ApproachSummary | None:
        """The approach as its event says it ended in contact, where the end record says
        nothing of it (a killed session's file); None without that event."""
        for e in self.events:
            m = _APPROACHED.search(e.text)
            if m:
                took, chest = float(m.group(1)), float(m.group(2))
                return ApproachSummary("contact", took, chest, None, None, from_events=True)
        return None

    def _lean(self, ended_in: str | None) -> LeanSummary | None:
        """The leaning-on phase, from the end record's ``lean_s`` (or the phase's event)."""
        took = end_seconds(self.end.get("lean_s"))
        if took is not None:
            return LeanSummary(True, took)
        for e in self.events:
            m = _LEANED.search(e.text)
            if m:
                return LeanSummary(True, float(m.group(1)))
        if ended_in == "lean":
            return LeanSummary(False, None)
        return None

    def _ended_in_by_data(self) -> str | None:
        """Where a recording without ``ended_in`` ended (made before liftcli recorded it, or cut
        short): in the lift if it has states from session time zero on (every recording before
        the approach began at the lift), at the go if the go was asked and not given, in the
        approach if it has anything of it; None if it holds nothing to tell."""
        t = self.state.t_s
        if np.any(t >= -1e-9):
            return "lift"
        # A compacted file cut in its big chunk of samples keeps its events (their chunk comes
        # first): phases named from session time zero on say the lift began, samples or not.
        if any(e.t_s >= -1e-9 and e.text.startswith("phase: ") for e in self.events):
            return "lift"
        texts = [e.text for e in self.events]
        if any(_GO_WAITING in x for x in texts) and not any("go given" in x for x in texts):
            return "go"
        if len(t) or any(x.startswith("phase: approach") for x in texts):
            return "approach"
        return None

    def _go(self, ended_in: str | None) -> GoSummary:
        recorded = self.end.get("go") or self.session.get("go") or ""
        status: str | None
        if recorded in ANSWERED:
            status = recorded
        elif recorded.startswith("given in advance"):
            status = "given in advance"
        elif recorded.startswith("not asked"):
            status = "not asked"
        elif recorded and ended_in == "approach":
            status = "not asked"  # it would have been asked after the approach
        else:
            status = None
        wait = self._go_wait_s() if status in ANSWERED else None
        return GoSummary(status, recorded, wait)

    def _go_wait_s(self) -> float | None:
        """How long the operator took: the end record's ``go_wait_s`` if it has one, else the
        answer's event ("... after 2.1 s")."""
        wait = end_seconds(self.end.get("go_wait_s"))
        if wait is not None:
            return wait
        for e in self.events:
            m = _GO_ANSWER.search(e.text)
            if m:
                return float(m.group(1))
        return None


def end_seconds(value: str | None) -> float | None:
    """An end record's duration in seconds; None if it is missing, not a number, or negative."""
    try:
        s = float(value) if value else math.nan
    except ValueError:
        return None
    return s if math.isfinite(s) and s >= 0 else None


def keyframe_forces(session: dict[str, str]) -> tuple[ComfortForces, ...] | None:
    """The plan's comfort forces at its five keyframes C0..C4, from a recording's session
    metadata (``trajectory``: forces per knot, in the knots' time order: a lowering's run C4 to
    C0, and are put back in C0..C4 order here); None if it lacks them or they are not five sets
    of finite numbers."""
    try:
        knots = json.loads(session.get("trajectory") or "{}")["forces"]
        forces = tuple(ComfortForces(*(float(k[name]) for name in FORCE_FIELDS)) for k in knots)
    except (KeyError, TypeError, ValueError, RecursionError):
        return None
    if len(forces) != 5 or not all(math.isfinite(v) for f in forces for v in f.as_tuple()):
        return None
    return forces[::-1] if direction_of(session) == "lower" else forces


def _number_or_none(value: Any) -> float | None:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        return None
    return float(value)


def _approach_summary(record: Any) -> ApproachSummary | None:
    """The end record's ``approach`` (mm in, m out); None without one."""
    if not isinstance(record, dict):
        return None
    error_mm = _number_or_none(record.get("contact_error_mm"))
    outcome = record.get("outcome")
    return ApproachSummary(
        outcome=outcome if isinstance(outcome, str) and outcome else "unknown",
        duration_s=_number_or_none(record.get("duration_s")),
        contact_chest_n=_number_or_none(record.get("contact_chest_n")),
        contact_error_m=None if error_mm is None else error_mm / 1000.0,
        peak_chest_n=_number_or_none(record.get("peak_chest_n")),
    )


# ---------------------------------------------------------------------------------------------
# Reading.


def _series(
    rec: Recording, topic: str, fields: dict[str, tuple[str, float]], start_ns: int
) -> Series:
    """A topic's fields as SI series; empty if it has no messages (a session that stopped on
    its first cycle has states and no setpoint, or, if the robot did not answer, neither)."""
    cols = rec.columns(topic, tuple(fields))
    t = ((cols.log_ns - start_ns) * 1e-9).astype(np.float64)
    values = {name: cols.values[src] * factor for src, (name, factor) in fields.items()}
    return Series(t, values)


def read_session(path: str | Path) -> SessionRecording:
    """A session recording's setpoints, states, events and parameters. A session recording is
    told by its ``liftcli.session`` metadata alone: one that ended before its first setpoint,
    or before any state, is still one (the review says how it ended)."""
    rec = open_recording(path)
    p = rec.path
    session = rec.metadata(METADATA_START)
    if not session:
        raise InputError(
            session_record_lost(rec)
            or f"{p}: not a liftcli session recording (no {METADATA_START} metadata)"
        )
    typed = check_metadata(METADATA_START, session, p)
    end = rec.metadata(METADATA_END)
    check_metadata(METADATA_END, end, p)
    start_ns = typed.get("start_wall_ns") or 0
    if not start_ns:  # as logs info does: a recording without its start begins at its first message
        span = rec.span_ns
        start_ns = span[0] if span else 0
    state = _series(rec, schemas.TOPIC_STATE, STATE_FIELDS, start_ns)
    setpoint = _series(rec, schemas.TOPIC_SETPOINT, SETPOINT_FIELDS, start_ns)
    found = events(rec, start_ns)
    return SessionRecording(
        path=p,
        complete=rec.complete,
        problem=rec.problem,
        session=rec.metadata(METADATA_START),
        end=rec.metadata(METADATA_END),
        state=state,
        setpoint=setpoint,
        events=tuple(SessionEvent(e.t_s, e.level, e.message) for e in found),
        counts=rec.counts,
    )


# ---------------------------------------------------------------------------------------------
# The scene of a recorded session.


def session_scene(rec: SessionRecording) -> Scene:
    """The figure at the measured holder pose, setpoint against measured for each axis, the
    four measured forces (chest and armpit with their limits, the chest with its floor) and
    the planned chest force, and the events. A session that ended before the lift is drawn
    over what it recorded (the approach, the go's wait) against the approach's limits, the
    ones that held there; one with no state at all has nothing to draw (:class:`InputError`)."""
    st = rec.state
    transfer = rec.transfer()
    if len(st.t_s) == 0:
        raise InputError(_nothing_to_draw(rec, transfer))
    pose = np.column_stack([st.values["x_m"], st.values["y_m"], st.values["alpha_rad"]])
    limits = rec.limits if transfer.reached_lift else _approach_limits(rec)
    fig = build_figure(
        rec.body,
        _robot_for(rec),
        st.t_s,
        pose,
        rec.compensation(),
        chest_n=st.values["chest_n"],
        chest_limit_n=limits.get("chest_n"),
        seated_t_s=rec.duration_s if direction_of(rec.session) == "lower" else 0.0,
        start_model_pose=rec.start_model_pose(),
        prefer_calf_rad=rec.knee_reference(st.t_s),
    )
    plots = _session_plots(rec, transfer, pose, limits)
    spans = phase_spans(rec, transfer)
    plots += target_plots(rec, spans)
    events = [
        Event(e.t_s, RERUN_LEVELS.get(e.level, "ERROR"), e.text) for e in rec.events
    ] + figure_events(fig)
    return Scene(
        _session_title(rec, transfer),
        fig,
        tuple(plots),
        tuple(sorted(events, key=lambda e: e.t_s)),
        spans=spans,
        captions=session_captions(rec.events, st.t_s),
    )


def _session_plots(
    rec: SessionRecording,
    transfer: TransferSummary,
    pose: FloatArray,
    limits: dict[str, float],
) -> list[Plot]:
    """The plots of a recorded session: setpoint against the measured ``pose`` per axis, the
    planned chest force (of a session that reached the lift), the four measured forces and
    their ``limits`` over the recording."""
    st, sp = rec.state, rec.setpoint
    plots: list[Plot] = [*pose_plots("measured", st.t_s, pose)]
    if len(sp.t_s):  # none if the session stopped on its first cycle
        sp_pose = np.column_stack([sp.values["x_m"], sp.values["y_m"], sp.values["alpha_rad"]])
        plots[:0] = pose_plots("setpoint", sp.t_s, sp_pose)
    if transfer.reached_lift:  # the approach plans no chest force (its setpoints say 0)
        plots.append(Plot("chest", "planned", sp.t_s, sp.values["predicted_chest_n"]))
    for chart, name in (
        ("chest", "chest_n"),
        ("armpit", "armpit_n"),
        ("foot_x", "foot_x_n"),
        ("foot_y", "foot_y_n"),
    ):
        plots.append(Plot(chart, "measured", st.t_s, st.values[name]))
    plots += limit_plots(limits, float(st.t_s[0]), float(st.t_s[-1]))
    return plots


def _session_title(rec: SessionRecording, transfer: TransferSummary) -> str:
    """The scene's title: the person, the start, the direction and how it ended (where, for a
    session that ended before the lift)."""
    profile = rec.session.get("profile_id", "?")
    started = rec.session.get("started_utc", "")[:19]
    ended = rec.outcome if transfer.reached_lift else f"{rec.outcome} {transfer.where}".strip()
    return f"session {profile} {started}: {direction_label(rec.session)} ({ended})"


# The runner's events that say what the session is doing from then on (docs/sessions.md,
# "Phases"): the phases themselves ("phase: leaning on"), and the lines of the leaning on and
# the sitting back that say what the holder waits for and when the person got there.
_PHASE_EVENT = "phase: "
_CAPTION_EVENTS = (
    "waiting for the operator's go",
    "operator's go",
    "the operator's go",
    "leaning on: ",
    "leaned on in ",
    "sitting back: ",
    "sat back in ",
    "end: ",
)
_SAT_BACK = re.compile(r"sat back in (\d+(?:\.\d+)?) s")
_CLOCK_JUMP_S = 0.5  # a gap in the states this long is the session clock jumping forward


def session_captions(found: tuple[SessionEvent, ...], state_t_s: FloatArray) -> tuple[Caption, ...]:
    """What the session was doing, from event to event: each phase's name ("leaning on",
    "beginning of lifting (C0-C1)"), replaced by the runner's own line about the phase where
    it follows at the same moment ("leaning on: the holder holds the start pose while the
    person leans on; ..."). Where the states jump forward after an event (the session clock
    jumping to the lift's zero once the person has leaned on), the caption says so."""
    out: list[Caption] = []
    for e in found:
        text = e.text
        if text.startswith(_PHASE_EVENT):
            text = text[len(_PHASE_EVENT) :]
        elif not text.startswith(_CAPTION_EVENTS):
            continue
        if out and abs(out[-1].t_s - e.t_s) < 0.05 and text.startswith(out[-1].text):
            out[-1] = Caption(out[-1].t_s, text)  # "leaning on" said in full at once
            continue
        after = state_t_s[state_t_s > e.t_s + 1e-9]
        if len(after) and after[0] - e.t_s > _CLOCK_JUMP_S:
            text += f" (the session clock jumps to {after[0]:.2f} s)"
        out.append(Caption(e.t_s, text))
    return tuple(out)


def phase_spans(rec: SessionRecording, transfer: TransferSummary) -> tuple[Span, ...]:
    """The leaning on and a lowering's sitting back, where the recording has them: from the
    phase's event to the moment the person had leaned on (its start plus the end record's
    ``lean_s``) or sat back ("sat back in ..."); a phase cut short (a stop, a person who did
    not lean on in time) ends at the last state of the phase."""
    out = []
    st = rec.state.t_s
    for name in ("leaning on", "sitting back"):
        start = next((e.t_s for e in rec.events if e.text == _PHASE_EVENT + name), None)
        if start is None:
            continue
        took: float | None
        if name == "leaning on":
            done = transfer.lean is not None and transfer.lean.leaned
            took = transfer.lean.took_s if transfer.lean is not None else None
            # LeanJudge counts from the phase's start: its event is at the phase's first cycle
            end = start + took if done and took is not None else None
        else:
            done_at = next((e.t_s for e in rec.events if _SAT_BACK.search(e.text)), None)
            done = done_at is not None
            took = transfer.sit_back_s
            end = done_at
        if end is None:  # not done: to a stop in it, else its last state before what followed
            nxt = [e.t_s for e in rec.events if e.text.startswith(_PHASE_EVENT) and e.t_s > start]
            inside = st[(st >= start) & (st < (min(nxt) if nxt else math.inf))]
            end = float(inside[-1]) if len(inside) else start
            stop = transfer.stopped_at_s
            if stop is not None and start <= stop < end:
                end = stop  # the stop's own hold is not the phase
        out.append(Span(name, float(start), float(end), done, took))
    return tuple(out)


def target_plots(rec: SessionRecording, spans: tuple[Span, ...]) -> list[Plot]:
    """What the session took as "leaned on" and "sat back", over each span: the band about the
    plan's start forces (chest and vertical foot force; ``liftcli.session.lean``), and the
    ceiling the forces fall under when the person has sat back. None without the plan's
    keyframe forces."""
    from liftcli.session.lean import LeanTarget, SitBackTarget

    forces = rec.keyframe_forces()  # C0..C4
    if forces is None:
        return []
    # where the person leans on and where they sit back: a lowering leans on at C4
    lowering = direction_of(rec.session) == "lower"
    first, last = (forces[-1], forces[0]) if lowering else (forces[0], forces[-1])
    out = []
    for span in spans:
        t = np.array([span.t_start_s, span.t_end_s])
        if span.name == "leaning on":
            lean = LeanTarget.of(first)
            for chart, force in (("chest", lean.chest_n), ("foot_y", lean.foot_y_n)):
                band = lean.band_n(force)
                out.append(Plot(chart, "lean_low", t, np.full(2, force - band)))
                out.append(Plot(chart, "lean_high", t, np.full(2, force + band)))
        else:
            back = SitBackTarget.of(last)
            for chart, force in (("chest", back.chest_n), ("foot_y", back.foot_y_n)):
                out.append(Plot(chart, "sit_back", t, np.full(2, back.band_n(force))))
    return out


def _approach_limits(rec: SessionRecording) -> dict[str, float]:
    """The approach's chest and armpit limits (its ``approach`` start metadata), which the
    monitor held the approach to; the session's own if the recording lacks them."""
    approach = rec.meta_json("approach", {}) or {}
    raw = approach.get("limits") if isinstance(approach, dict) else None
    if not isinstance(raw, dict):
        return rec.limits
    out = {}
    for key, name in (("max_chest_n", "chest_n"), ("max_armpit_n", "armpit_n")):
        value = _number_or_none(raw.get(key))
        if value is not None:
            out[name] = value
    return out or rec.limits


def _nothing_to_draw(rec: SessionRecording, transfer: TransferSummary) -> str:
    """Why a recording without a state cannot be drawn, and what it holds instead."""
    if not rec.end:  # cut short, or a session that never got to its first cycle
        return (
            f"{rec.path}: no {schemas.TOPIC_STATE} messages, nothing to draw: the recording "
            f"has no end record and holds {rec.holds()}"
        )
    where = f" {transfer.where}" if transfer.where else ""
    reason = f": {transfer.reason}" if transfer.reason else ""
    return (
        f"{rec.path}: no {schemas.TOPIC_STATE} messages, nothing to draw: the session ended"
        f"{where} before the robot reported a state ({transfer.outcome}{reason}); the "
        f"recording holds {rec.holds()} (liftcli review shows them)"
    )


def _robot_for(rec: SessionRecording) -> Any:
    """The robot geometry the session ran with (its ``robot_config`` metadata); the built-in
    configuration for recordings made before liftcli recorded it."""
    from liftcli.errors import ConfigError
    from liftcli.robotconfig import load_robot_config, robot_config_from_dict

    recorded = rec.meta_json("robot_config", None)
    if recorded is None:
        return load_robot_config()
    if not isinstance(recorded, dict):
        raise RecordingError(f"{rec.path}: recording metadata robot_config is not an object")
    try:
        return robot_config_from_dict(recorded)
    except ConfigError as exc:
        raise RecordingError(f"{rec.path}: recording metadata robot_config: {exc}") from None
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        # a JSON object of the wrong shape, e.g. {"axes": 5}: the merge cannot even start
        raise RecordingError(
            f"{rec.path}: recording metadata robot_config is not a robot configuration "
            f"({type(exc).__name__}: {exc})"
        ) from None


def replay_session(
    path: Path,
    viewer: str,
    save: Path | None = None,
    *,
    force: bool = False,
    profiles_folder: Path | None = None,
) -> Any:
    """``liftcli replay``: a recorded session in rerun or meshcat (``--save`` replaces an
    existing file only with ``force``); of a session that ended before the lift, what it
    recorded before, and the ``about`` of what is shown says so. The person's rating of the
    lift (their comfort log under ``profiles_folder``) is an event at the lift's end; a
    damaged log is a warning event there and a note, and no rating."""
    import dataclasses

    from liftcli.replay.views import check_save_path, show_scene

    check_save_path(viewer, save, force=force)
    rec = read_session(path)
    lookup = session_rating(rec, profiles_folder)
    scene = with_rating(session_scene(rec), rec, lookup)
    transfer = rec.transfer()
    about = ""
    if not transfer.reached_lift:
        about = f"no lift: {transfer.outcome} {transfer.where}".rstrip()
    if lookup is not None and lookup.rating is not None:
        overall = lookup.rating.overall
        rated = f"rated {overall}/10" if overall is not None else "rated"
        about = f"{about}; {rated}" if about else rated
    shown = show_scene(scene, viewer, save, force=force)
    notes = shown.notes
    if lookup is not None and lookup.problem:
        notes = (*notes, lookup.problem)
    return dataclasses.replace(shown, about=about, notes=notes)


def session_rating(rec: SessionRecording, profiles_folder: Path | None) -> RatingLookup | None:
    """The rating that stands for the recording in its person's comfort log (None: the
    recording names no person)."""
    from liftcli.replay.comfort import rating_lookup

    profile_id = rec.session.get("profile_id", "")
    if not profile_id:
        return None
    return rating_lookup(rec.path, profiles_folder, profile_id)


def with_rating(scene: Scene, rec: SessionRecording, lookup: RatingLookup | None) -> Scene:
    """``scene`` with the rating (or why none is shown: a damaged log) as an event at the
    lift's end; unchanged when there is neither."""
    import dataclasses

    from liftcli.replay.comfort import lift_end_s, rating_text

    if lookup is None or (lookup.entry is None and not lookup.problem):
        return scene
    t = scene.figure.t_s
    last_s = float(t[-1]) if len(t) else None
    at_s = lift_end_s(rec.path, rec.session, rec.end, last_s)
    event = Event(at_s, "WARN" if lookup.problem else "INFO", rating_text(lookup))
    events = sorted((*scene.events, event), key=lambda e: e.t_s)
    return dataclasses.replace(scene, events=tuple(events))


# ---------------------------------------------------------------------------------------------
# The catalogue: ``liftcli logs list``.


@dataclass(frozen=True)
class SessionEntry:
    path: Path
    profile_id: str
    started_utc: str
    duration_s: float | None  # the recording's length: first to last message
    outcome: str
    problem: str = ""  # why the file could not be read as a session
    damaged: bool = False  # a leftover of a session that never began recording: not a session


def list_sessions(folder: Path, missing_ok: bool = False) -> tuple[SessionEntry, ...]:
    """Every ``*.mcap`` under ``folder``: profile, start, length, outcome; newest first.

    Reads only the metadata and the chunks' time spans (no messages are decoded), so a folder
    of long sessions lists quickly. A file that is not a session recording is listed with the
    reason rather than stopping the listing; one that is the leftover of a session that never
    began recording (empty, cut inside the MCAP magic, or a header with no session metadata
    and no end) is marked ``damaged``, for the caller to report apart from the sessions.
    ``missing_ok`` is for the default folder: on a machine that has recorded nothing yet it
    does not exist, and that is not an error.
    """
    if not folder.exists():
        if missing_ok:
            return ()
        raise InputError(f"{folder}: no such folder")
    if not folder.is_dir():
        raise InputError(f"{folder}: not a folder")
    out = []
    for p in sorted(folder.rglob("*.mcap")):
        if p.is_dir():
            continue  # a FIFO or a device is listed as unreadable (and never read blocking)
        entry = _session_entry(p)
        if entry is not None:
            out.append(entry)
    return tuple(sorted(out, key=lambda e: (e.started_utc, str(e.path)), reverse=True))


def _session_entry(p: Path) -> SessionEntry | None:
    """The file ``p`` as :func:`list_sessions` lists it; None for a recording's comfort
    sidecar, which is not listed."""
    try:
        rec = open_recording(p)
        session, end, span = (
            rec.metadata(METADATA_START),
            rec.metadata(METADATA_END),
            rec.span_ns,
        )
    except InputError as exc:
        why = _without_path(str(exc), p)
        if _cut_in_magic(p):
            return SessionEntry(p, "?", "", None, "damaged", why, damaged=True)
        return SessionEntry(p, "?", "", None, "unreadable", why)
    duration = None if span is None else (span[1] - span[0]) * 1e-9
    if not session and _is_sidecar(rec):
        return None  # a recording's comfort sidecar for Foxglove (replay/comfort.py)
    if not session:
        if not end and not rec.complete:
            why = f"no session metadata ({rec.problem})"
            return SessionEntry(p, "?", "", duration, "damaged", why, damaged=True)
        return SessionEntry(p, "?", "", duration, "not a session", "no session metadata")
    try:
        typed = check_metadata(METADATA_START, session, p)
        check_metadata(METADATA_END, end, p)
    except RecordingError as exc:
        return SessionEntry(p, "?", "", duration, "unreadable", _without_path(str(exc), p))
    started = session.get("started_utc", "")
    if not started and typed.get("start_wall_ns"):
        started = datetime.fromtimestamp(typed["start_wall_ns"] * 1e-9, UTC).isoformat()
    if end:
        outcome = end.get("outcome", "unknown")
    else:
        outcome = "no end record" if rec.complete else "interrupted (truncated)"
    profile_id = session.get("profile_id", "?")
    return SessionEntry(p, profile_id, started, duration, outcome, rec.problem)


LIST_FORMAT = "liftcli-sessions"
LIST_FORMAT_VERSION = 1


def list_document(folder: Path, entries: tuple[SessionEntry, ...]) -> dict[str, Any]:
    """``logs list --json``: the sessions (newest first) and the leftovers skipped."""
    return {
        "format": LIST_FORMAT,
        "format_version": LIST_FORMAT_VERSION,
        "folder": str(folder),
        "sessions": [
            {
                "path": str(e.path),
                "profile_id": e.profile_id,
                "started_utc": e.started_utc or None,
                "duration_s": e.duration_s,
                "outcome": e.outcome,
                "problem": e.problem or None,
            }
            for e in entries
            if not e.damaged
        ],
        "skipped": [{"path": str(e.path), "problem": e.problem} for e in entries if e.damaged],
    }


def _is_sidecar(rec: Recording) -> bool:
    from liftcli.replay.comfort import is_sidecar

    return is_sidecar(rec)


def _without_path(message: str, path: Path) -> str:
    """A reader's message without the path the listing shows anyway."""
    for prefix in (f"cannot read {path}: ", f"{path}: "):
        if message.startswith(prefix):
            return message[len(prefix) :]
    return message


def _cut_in_magic(path: Path) -> bool:
    """True for an empty file or one cut inside the MCAP magic: a recording that never got
    its header on disk."""
    from liftcli.fileio import open_regular
    from liftcli.recording.mcapio import MAGIC

    try:
        with open_regular(path) as fh:  # never a blocking open of a FIFO
            head = fh.read(len(MAGIC) + 1)
    except OSError:
        return False
    return len(head) < len(MAGIC) and MAGIC.startswith(head)
