"""The types of a recording's metadata, checked on read: a recording is input like any other.

MCAP metadata values are strings. Every field liftcli reads back (``logs info``, ``logs list``,
``replay``, ``review``) has a kind here; :func:`check_metadata` parses the fields a record holds
and refuses a value of the wrong kind with a :class:`~liftcli.errors.RecordingError` (exit 2)
that names the record, the field and the value, instead of letting ``int('abc')`` or
``json.loads('abc')`` escape as a crash. Fields liftcli does not read are not checked (a newer
liftcli may add some); a missing field, or an empty one, is allowed (older recordings lack
some) and each reader says what it does without it.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import dataclass
from datetime import datetime
from typing import Any

from liftcli.errors import RecordingError

# The names of a recording's metadata records: the session's start (written by the recorder's
# begin), its end (written by its finish) and a recovery's note (``logs recover``). Here, in a
# module that imports nothing of liftcli but its errors, so that every reader and writer of a
# recording can name them without importing the recorder.
METADATA_START = "liftcli.session"
METADATA_END = "liftcli.session.end"
METADATA_RECOVERY = "liftcli.recovery"
MAX_NS = 2**63 - 1  # MCAP log times are u64; Python's datetime ends before 2**63 ns anyway


@dataclass(frozen=True)
class Kind:
    """What a field must be (``what`` is said in the message) and how to parse it."""

    what: str
    parse: Callable[[str], Any]


def _reject_constant(name: str) -> float:
    raise ValueError(f"{name} is not a JSON number")


def _finite_float(text: str) -> float:
    value = float(text)
    if not math.isfinite(value):
        raise ValueError("not finite")
    return value


def _json(text: str) -> Any:
    # strict JSON: no NaN or Infinity, and no number too big for a float (1e999)
    try:
        return json.loads(text, parse_constant=_reject_constant, parse_float=_finite_float)
    except RecursionError:  # a hostile file's arrays in arrays: not a liftcli recording's
        raise ValueError("nested too deeply") from None


def _number(value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ValueError("not a finite number")
    return float(value)


def _int_ns(text: str) -> int:
    if not text.isdigit() or not text.isascii():
        raise ValueError("not a whole number")
    value = int(text)
    if value > MAX_NS:
        raise ValueError("too large")
    return value


def _count(text: str) -> int:
    if not text.isdigit() or not text.isascii():
        raise ValueError("not a whole number")
    return int(text)


def _positive(text: str) -> float:
    value = _finite_float(text)
    if value <= 0:
        raise ValueError("not positive")
    return value


def _time(text: str) -> str:
    datetime.fromisoformat(text)
    return text


def _object(text: str) -> dict[str, Any]:
    value = _json(text)
    if not isinstance(value, dict):
        raise ValueError("not an object")
    return value


def _json_bool(text: str) -> bool | None:
    value = _json(text)
    if value is not None and not isinstance(value, bool):
        raise ValueError("not true, false or null")
    return value


def _texts(text: str) -> list[str]:
    value = _json(text)
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise ValueError("not a list of texts")
    return value


def _objects(text: str) -> list[dict[str, Any]]:
    value = _json(text)
    if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
        raise ValueError("not a list of objects")
    return value


def _limits(text: str) -> dict[str, float]:
    value = _object(text)
    for key in ("chest_n", "armpit_n", "chest_floor_n", "tracking_mm", "tracking_deg"):
        if key in value:
            _number(value[key])
    return value


def _numbers(value: Any, what: str) -> None:
    if not isinstance(value, list):
        raise ValueError(f"{what} is not a list")
    for v in value:
        _number(v)


def _trajectory(text: str) -> dict[str, Any]:
    value = _object(text)
    if "duration_s" in value and _number(value["duration_s"]) <= 0:
        raise ValueError("duration_s is not positive")
    if "knot_times_s" in value:
        _numbers(value["knot_times_s"], "knot_times_s")
    if "knot_velocities" in value:
        rows = value["knot_velocities"]
        if not isinstance(rows, list):
            raise ValueError("knot_velocities is not a list")
        for row in rows:
            _numbers(row, "a knot velocity")
    return value


def _direction(text: str) -> str:
    if text not in DIRECTIONS:
        raise ValueError("not a direction")
    return text


def _object_or_null(text: str) -> dict[str, Any] | None:
    value = _json(text)
    if value is not None and not isinstance(value, dict):
        raise ValueError("not an object or null")
    return value


# A transfer's direction (``liftcli.mechanics.trajectory.DIRECTIONS``, spelled out here so that
# reading a
# recording does not import the planner). A recording without the field is a lift: every
# liftcli before the lowering recorded lifts only.
DIRECTIONS = ("lift", "lower")
DIRECTION_LABELS = {
    "lift": "lift (seat to saddle)",
    "lower": "lowering (saddle to seat)",
}


def direction_of(start: dict[str, Any] | None) -> str:
    """The direction a recording's start metadata (raw or checked) says; "lift" if none."""
    value = (start or {}).get("direction")
    return value if value in DIRECTIONS else "lift"


def direction_label(start: dict[str, Any] | None) -> str:
    """What ``replay`` and ``review`` show for the direction: "lift (seat to saddle)" or
    "lowering (saddle to seat)"."""
    return DIRECTION_LABELS[direction_of(start)]


TEXT = Kind("text", str)
INT_NS = Kind("a whole number of nanoseconds", _int_ns)
COUNT = Kind("a whole number", _count)
NUMBER = Kind("a finite number", _finite_float)
POSITIVE = Kind("a positive number", _positive)
TIME = Kind("an ISO 8601 time", _time)
OBJECT = Kind("a JSON object", _object)
JSON_BOOL = Kind("true, false or null", _json_bool)
TEXTS = Kind("a JSON list of texts", _texts)
OBJECTS = Kind("a JSON list of objects", _objects)
LIMITS = Kind("a JSON object of finite numbers (chest_n, armpit_n, tracking_mm, ...)", _limits)
TRAJECTORY = Kind("a JSON object (duration_s > 0, knot times and velocities)", _trajectory)
DIRECTION = Kind("lift or lower", _direction)
OBJECT_OR_NULL = Kind("a JSON object or null", _object_or_null)

# Every field liftcli reads back, by record. Text fields are listed too: they are shown, so
# they are escaped for the terminal (``liftcli.fileio.printable``) wherever they appear.
FIELDS: dict[str, dict[str, Kind]] = {
    METADATA_START: {
        "liftcli_version": TEXT,
        "session_id": TEXT,
        "started_utc": TIME,
        "start_wall_ns": INT_NS,
        "model_id": TEXT,
        "forces_origin": TEXT,
        "in_training_range": JSON_BOOL,
        "robot_kind": TEXT,
        "robot_link": TEXT,
        "robot_config": OBJECT,
        "profile_id": TEXT,
        "profile_height_mm": POSITIVE,
        "profile_weight_kg": POSITIVE,
        "trajectory": TRAJECTORY,
        "keyframes": OBJECTS,
        "rate_hz": POSITIVE,
        "control_mode": TEXT,
        "speed": TEXT,
        "faults": TEXTS,
        "safety_limits": LIMITS,
        "direction": DIRECTION,
        "approach": OBJECT,
        "go": TEXT,
    },
    METADATA_END: {
        "outcome": TEXT,
        "reason_code": TEXT,
        "reason": TEXT,
        "stopped_at_s": NUMBER,
        "cycles": COUNT,
        "period_mean_ms": NUMBER,
        "jitter_p99_ms": NUMBER,
        "jitter_max_ms": NUMBER,
        "overruns": COUNT,
        "work_mean_ms": NUMBER,
        "work_max_ms": NUMBER,
        "clock": TEXT,
        "recording_failure": TEXT,
        "ended_in": TEXT,
        "go": TEXT,
        "go_wait_s": NUMBER,
        "lean_s": NUMBER,
        "sit_back_s": NUMBER,
        "approach": OBJECT_OR_NULL,
        "compaction_failure": TEXT,
    },
    METADATA_RECOVERY: {
        "source": TEXT,
        "source_complete": JSON_BOOL,
        "kept_messages": COUNT,
        "dropped_bytes": COUNT,
        "problem": TEXT,
    },
}


def check_metadata(record: str, data: dict[str, str], source: object) -> dict[str, Any]:
    """The known fields of one metadata ``record`` parsed to their types (an empty field is
    None); raises :class:`RecordingError` naming ``source``, the field and the value if one
    is not of its kind."""
    out: dict[str, Any] = {}
    for name, kind in FIELDS.get(record, {}).items():
        if name not in data:
            continue
        text = data[name]
        if not isinstance(text, str):  # the mcap library always gives text; be sure
            raise _wrong(source, record, name, text, kind)
        if text == "" and kind is not TEXT:
            out[name] = None
            continue
        try:
            out[name] = kind.parse(text)
        except (ValueError, TypeError, RecursionError):
            raise _wrong(source, record, name, text, kind) from None
    return out


def _wrong(source: object, record: str, name: str, value: object, kind: Kind) -> RecordingError:
    from liftcli.fileio import printable

    shown = printable(value if isinstance(value, str) else repr(value))
    if len(shown) > 40:
        shown = shown[:37] + "..."
    return RecordingError(
        f"{source}: recording metadata {record}.{name} is {shown!r}, not {kind.what}: the "
        "recording is damaged or was not written by liftcli"
    )
