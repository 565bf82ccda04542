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
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from liftcli.errors import InputError, RecordingError
from liftcli.mechanics.body import Body
from liftcli.recording import schemas
from liftcli.recording.metadata import check_metadata, direction_label, direction_of
from liftcli.recording.reader import Recording, events, open_recording
from liftcli.recording.writer import METADATA_END, METADATA_START
from liftcli.replay.figure import (
    Compensator,
    PlanCompensation,
    TableCompensation,
    build_figure,
)
from liftcli.replay.review import FloatArray, Series
from liftcli.replay.scene import Event, Plot, Scene, figure_events, limit_plots, pose_plots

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


@dataclass(frozen=True)
class SessionRecording:
    """One recorded session, SI; times are session time (s from the session's start)."""

    path: Path
    complete: bool  # footer and closing magic present
    problem: str  # why reading stopped early, if it did
    session: dict[str, str]  # the liftcli.session metadata
    end: dict[str, str]  # the liftcli.session.end metadata ({} if the session never ended)
    state: Series
    setpoint: Series
    events: tuple[SessionEvent, ...]

    def meta_json(self, key: str, default: Any = None) -> Any:
        value = self.session.get(key)
        if value is None:
            return default
        try:
            return json.loads(value)
        except json.JSONDecodeError:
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
        return "unknown (no end record)" if self.complete else "interrupted (truncated file)"

    def lift(self, series: Series) -> Series:
        """The samples within the lift, [0, duration] (no settling, no stopping)."""
        keep = (series.t_s >= -1e-9) & (series.t_s <= self.duration_s + 1e-9)
        return Series(series.t_s[keep], {k: v[keep] for k, v in series.values.items()})


# ---------------------------------------------------------------------------------------------
# Reading.


def _series(
    rec: Recording, topic: str, fields: dict[str, tuple[str, float]], start_ns: int
) -> Series:
    cols = rec.columns(topic, tuple(fields))
    if len(cols.log_ns) == 0:
        raise InputError(
            f"{rec.path}: no {topic} messages: not a liftcli session recording, or the session "
            "stopped before its first cycle"
        )
    t = ((cols.log_ns - start_ns) * 1e-9).astype(np.float64)
    values = {name: cols.values[src] * factor for src, (name, factor) in fields.items()}
    return Series(t, values)


def read_session(path: str | Path) -> SessionRecording:
    """A session recording's setpoints, states, events and parameters."""
    rec = open_recording(path)
    p = rec.path
    session = rec.metadata(METADATA_START)
    if not session:
        raise InputError(f"{p}: not a liftcli session recording (no {METADATA_START} metadata)")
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
    )


# ---------------------------------------------------------------------------------------------
# The scene of a recorded session.


def session_scene(rec: SessionRecording) -> Scene:
    """The figure at the measured holder pose, setpoint against measured for each axis, the
    four measured forces (chest and armpit with their limits, the chest with its floor) and
    the planned chest force, and the events."""
    st, sp = rec.state, rec.setpoint
    pose = np.column_stack([st.values["x_m"], st.values["y_m"], st.values["alpha_rad"]])
    limits = rec.limits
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
    sp_pose = np.column_stack([sp.values["x_m"], sp.values["y_m"], sp.values["alpha_rad"]])
    plots: list[Plot] = [
        *pose_plots("setpoint", sp.t_s, sp_pose),
        *pose_plots("measured", st.t_s, pose),
        Plot("chest", "planned", sp.t_s, sp.values["predicted_chest_n"]),
    ]
    for chart, name in (
        ("chest", "chest_n"),
        ("armpit", "armpit_n"),
        ("foot_x", "foot_x_n"),
        ("foot_y", "foot_y_n"),
    ):
        plots.append(Plot(chart, "measured", st.t_s, st.values[name]))
    t0, t1 = float(st.t_s[0]), float(st.t_s[-1])
    plots += limit_plots(limits, t0, t1)
    events = [
        Event(e.t_s, RERUN_LEVELS.get(e.level, "ERROR"), e.text) for e in rec.events
    ] + figure_events(fig)
    profile = rec.session.get("profile_id", "?")
    started = rec.session.get("started_utc", "")[:19]
    title = f"session {profile} {started}: {direction_label(rec.session)} ({rec.outcome})"
    return Scene(title, fig, tuple(plots), tuple(sorted(events, key=lambda e: e.t_s)))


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
    path: Path, viewer: str, save: Path | None = None, *, force: bool = False
) -> Any:
    """``liftcli replay``: a recorded session in rerun or meshcat (``--save`` replaces an
    existing file only with ``force``)."""
    from liftcli.replay.views import check_save_path, show_scene

    check_save_path(viewer, save, force=force)
    return show_scene(session_scene(read_session(path)), viewer, save, force=force)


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
                out.append(SessionEntry(p, "?", "", None, "damaged", why, damaged=True))
            else:
                out.append(SessionEntry(p, "?", "", None, "unreadable", why))
            continue
        duration = None if span is None else (span[1] - span[0]) * 1e-9
        if not session:
            if not end and not rec.complete:
                why = f"no session metadata ({rec.problem})"
                out.append(SessionEntry(p, "?", "", duration, "damaged", why, damaged=True))
            else:
                why = "no session metadata"
                out.append(SessionEntry(p, "?", "", duration, "not a session", why))
            continue
        try:
            typed = check_metadata(METADATA_START, session, p)
            check_metadata(METADATA_END, end, p)
        except RecordingError as exc:
            why = _without_path(str(exc), p)
            out.append(SessionEntry(p, "?", "", duration, "unreadable", why))
            continue
        started = session.get("started_utc", "")
        if not started and typed.get("start_wall_ns"):
            started = datetime.fromtimestamp(typed["start_wall_ns"] * 1e-9, UTC).isoformat()
        if end:
            outcome = end.get("outcome", "unknown")
        else:
            outcome = "no end record" if rec.complete else "interrupted (truncated)"
        out.append(
            SessionEntry(p, session.get("profile_id", "?"), started, duration, outcome, rec.problem)
        )
    return tuple(sorted(out, key=lambda e: (e.started_utc, str(e.path)), reverse=True))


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
