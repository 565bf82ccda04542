"""A recording's comfort rating as the displays show it, and its Foxglove sidecar.

The rating of a recording is the one that stands for its SHA-256 in the person's comfort log
(``liftcli.comfort.records``; the person is the recording's ``profile_id``). ``review``,
``logs info``, ``replay`` and ``review history`` show it through :func:`rating_lookup`; a
damaged log is never used: the lookup says why in one line and holds no rating.

**The Foxglove sidecar.** The recording is never rewritten, so a rating cannot live in it.
:func:`write_sidecar` writes ``NAME.comfort.mcap`` beside ``NAME.mcap``: one ``foxglove.Log``
message on :data:`TOPIC_COMFORT` at the lift's end (the session's clock: its start plus the
lift's end in session time, the way ``/events`` is stamped), and a ``liftcli.comfort`` metadata
record naming the recording's SHA-256 and the log entry. Foxglove opens the two files together
as one merged source (select both in "Open local file(s)"). The sidecar is derived from the log,
never a record itself: it is rewritten whenever it is asked for, and only a file that is a
sidecar is ever replaced.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from liftcli import fileio
from liftcli.comfort.records import (
    ComfortLog,
    Entry,
    Rating,
    current_ratings,
    describe,
    file_sha256,
)
from liftcli.errors import ComfortRecordError, InputError, LiftError

if TYPE_CHECKING:
    from liftcli.recording.reader import Recording

RATING_EVENT_PREFIX = "comfort: "  # the viewers' event (and meshcat's label) of a rating
SIDECAR_SUFFIX = ".comfort.mcap"
SIDECAR_METADATA = "liftcli.comfort"
TOPIC_COMFORT = "/comfort"
SIDECAR_FORMAT_VERSION = "1"
LOG_INFO, LOG_WARNING = 2, 3  # foxglove.Log levels


@dataclass(frozen=True)
class RatingLookup:
    """What the person's comfort log says of one recording."""

    recording: Path
    profile_id: str
    log: Path | None  # the person's comfort log (None: the recording names no valid person)
    entry: Entry | None  # the rating that stands for the recording's SHA-256
    superseded: Entry | None = None  # the earlier rating it corrected
    problem: str = ""  # the log could not be used (damaged, unreadable): no rating is shown
    sha256: str = ""  # the recording's ("" when the log was not looked into)

    @property
    def rating(self) -> Rating | None:
        body = None if self.entry is None else self.entry.body
        return body if isinstance(body, Rating) else None


def rating_lookup(path: Path, profiles_folder: Path | None, profile_id: str) -> RatingLookup:
    """The rating that stands for the recording at ``path`` (of ``profile_id``, as its session
    metadata says) in that person's comfort log under ``profiles_folder``. No log, or no rating
    of this recording in it: no rating. A damaged or unreadable log: no rating, and
    ``problem`` says why in one line (it is never silently used)."""
    try:
        log = ComfortLog(profiles_folder, profile_id)
    except InputError:  # a profile id no log can carry: nobody's rating
        return RatingLookup(Path(path), profile_id, None, None)
    if not log.path.exists():
        return RatingLookup(Path(path), profile_id, log.path, None)
    try:
        entries = log.entries()
    except (ComfortRecordError, fileio.FileAccessError) as exc:
        return RatingLookup(
            Path(path), profile_id, log.path, None, problem=f"no rating shown: {exc}"
        )
    if not any(e.kind == "rating" for e in entries):
        return RatingLookup(Path(path), profile_id, log.path, None)
    sha = file_sha256(Path(path))
    return lookup_in(Path(path), profile_id, log.path, entries, sha)


def lookup_in(
    path: Path, profile_id: str, log: Path, entries: tuple[Entry, ...], sha256: str
) -> RatingLookup:
    """The rating of the recording of ``sha256`` among a verified log's ``entries``."""
    standing = [
        e
        for e in current_ratings(entries)
        if isinstance(e.body, Rating) and e.body.recording.sha256 == sha256
    ]
    entry = standing[-1] if standing else None
    superseded = None
    if entry is not None and entry.supersedes is not None:
        superseded = entries[entry.supersedes - 1]
    return RatingLookup(path, profile_id, log, entry, superseded, sha256=sha256)


def _wants_doc(rating: Rating) -> dict[str, Any]:
    return {
        "overall": rating.overall,
        "chest": dict(rating.chest),
        "armpit": dict(rating.armpit),
        "note": rating.note,
        "lean": rating.lean,  # null: not asked (a rating made before liftcli asked it)
    }


def entry_document(entry: Entry) -> dict[str, Any]:
    """A rating entry as data: who, when, overall (0-10 or null), the phases off per part
    (``{"C1-C2": "less"}``; a phase not named was right), the note."""
    rating = entry.body
    assert isinstance(rating, Rating)
    return {
        "entry": entry.seq,
        "by": entry.by,
        "at_utc": entry.at_utc,
        **_wants_doc(rating),
        "right_everywhere": rating.right_everywhere(),
        "text": describe(rating),
    }


def rating_document(lookup: RatingLookup | None) -> dict[str, Any] | None:
    """The ``rating`` key of ``review --json``, ``logs info --json`` and ``review history
    --json``: null when there is none (see ``rating_problem`` for a damaged log)."""
    if lookup is None or lookup.entry is None:
        return None
    doc = entry_document(lookup.entry)
    doc["recording_sha256"] = lookup.sha256
    doc["log"] = str(lookup.log)
    doc["supersedes"] = None if lookup.superseded is None else entry_document(lookup.superseded)
    return doc


def rating_text(lookup: RatingLookup) -> str:
    """The rating in one line, for the viewers: ``comfort: overall 7/10; chest: C1-C2 less;
    armpits: right (nurse-a, 2026-12-23T14:50:02Z, entry 3; corrects entry 2)``."""
    rating = lookup.rating
    if lookup.entry is None or rating is None:
        if lookup.problem:
            return f"{RATING_EVENT_PREFIX}{lookup.problem}"
        return f"{RATING_EVENT_PREFIX}not rated"
    e = lookup.entry
    text = f"{RATING_EVENT_PREFIX}{describe(rating)}"
    if rating.note:
        text += f"; note: {rating.note}"
    text += f" ({e.by}, {e.at_utc}, entry {e.seq}"
    if e.supersedes is not None:
        text += f"; corrects entry {e.supersedes}"
    return text + ")"


# -- the lift's end ------------------------------------------------------------------------------


def lift_end_s(
    path: Path, session: dict[str, str], end: dict[str, str], last_s: float | None
) -> float:
    """Session time (s) of the lift's end: its planned end, or the protective stop that cut it;
    the recording's last instant (``last_s``) if the session ended before the lift or the
    recording stops earlier."""
    from liftcli.recording.metadata import METADATA_END, check_metadata

    typed_end = check_metadata(METADATA_END, end, path) if end else {}
    t: float | None = None
    if typed_end.get("ended_in", "lift") == "lift":
        stopped = typed_end.get("stopped_at_s")
        if isinstance(stopped, float) and math.isfinite(stopped):
            t = stopped
        else:
            try:
                t = float(json.loads(session.get("trajectory", "{}"))["duration_s"])
            except (KeyError, TypeError, ValueError):
                t = None
    if t is None:
        return last_s if last_s is not None else 0.0
    return t if last_s is None else min(t, last_s)


# -- the Foxglove sidecar ------------------------------------------------------------------------


def sidecar_path(recording: Path) -> Path:
    """``logs/demo/lift.mcap`` -> ``logs/demo/lift.comfort.mcap``."""
    name = recording.name
    stem = name[: -len(".mcap")] if name.lower().endswith(".mcap") else name
    return recording.with_name(stem + SIDECAR_SUFFIX)


def is_sidecar(rec: Recording) -> bool:
    """Whether an MCAP file is a comfort sidecar (its ``liftcli.comfort`` metadata)."""
    return bool(rec.metadata(SIDECAR_METADATA))


@dataclass(frozen=True)
class Sidecar:
    path: Path
    lookup: RatingLookup
    t_s: float  # session time of its message
    replaced: bool  # an earlier sidecar was there


def write_sidecar(recording: Path, profiles_folder: Path | None) -> Sidecar:
    """Write (or rewrite) the recording's Foxglove sidecar from its rating in the person's log.

    Refused (exit 2, nothing written): a recording that is not a session recording or is
    itself a sidecar; a recording with no rating; a damaged log; a file at the sidecar's name
    that is not a sidecar (a recording is never replaced)."""
    from liftcli.recording.metadata import METADATA_END, METADATA_START
    from liftcli.recording.reader import open_recording, session_record_lost

    rec = open_recording(recording)
    if is_sidecar(rec):
        raise InputError(f"{recording} is a comfort sidecar, not a session recording")
    session = rec.metadata(METADATA_START)
    profile_id = session.get("profile_id", "")
    if not profile_id:
        raise InputError(
            session_record_lost(rec)
            or f"{recording} is not a liftcli session recording (no session metadata)"
        )
    start_ns, last_s = _clock(rec, session)
    t_s = lift_end_s(rec.path, session, rec.metadata(METADATA_END), last_s)
    dest = sidecar_path(Path(recording))
    # One writer at a time per recording, each writing the rating that stands when it holds
    # the lock: of two ratings made at once, the sidecar ends with the later one, as when
    # they are made one after the other (the second writer had found the first one's file
    # half made and left the earlier rating in place).
    with _one_writer(Path(recording)):
        lookup = rating_lookup(recording, profiles_folder, profile_id)
        if lookup.problem:
            raise ComfortRecordError(f"{recording}: nothing written for Foxglove, {lookup.problem}")
        if lookup.entry is None or lookup.rating is None:
            raise InputError(
                f"{recording} has no rating in {lookup.log}: nothing to write for Foxglove"
            )
        replaced = _check_replaceable(dest)
        _write(dest, lookup, start_ns + round(t_s * 1e9), replace=replaced)
    return Sidecar(dest, lookup, t_s, replaced)


@contextlib.contextmanager
def _one_writer(recording: Path) -> Iterator[None]:
    """An exclusive ``flock`` on the recording itself (read-only: the recording is never
    written) while its sidecar is written."""
    import fcntl

    try:
        fd = os.open(recording, os.O_RDONLY | getattr(os, "O_CLOEXEC", 0))
    except OSError as exc:
        raise fileio.read_error(recording, exc) from None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # the lock goes with the descriptor


def _clock(rec: Recording, session: dict[str, str]) -> tuple[int, float | None]:
    """The session's start (wall ns; the first message's if not recorded) and its last
    message's session time (s)."""
    from liftcli.recording.metadata import METADATA_START, check_metadata

    typed = check_metadata(METADATA_START, session, rec.path)
    span = rec.span_ns
    start_ns = int(typed.get("start_wall_ns") or (span[0] if span else 0))
    last_s = None if span is None else (span[1] - start_ns) * 1e-9
    return start_ns, last_s


def _check_replaceable(dest: Path) -> bool:
    """True if ``dest`` is an earlier sidecar (it is rewritten), False if nothing is there;
    anything else there is refused."""
    from liftcli.recording.reader import open_recording

    if not dest.exists() and not dest.is_symlink():
        return False
    try:
        ok = dest.is_file() and not dest.is_symlink() and is_sidecar(open_recording(dest))
    except LiftError:
        ok = False
    if not ok:
        raise InputError(
            f"{dest} exists and is not a comfort sidecar: nothing written (a recording or "
            "another file is never replaced)"
        )
    return True


def _write(dest: Path, lookup: RatingLookup, log_ns: int, *, replace: bool) -> None:
    from mcap.well_known import MessageEncoding, SchemaEncoding

    from liftcli import __version__
    from liftcli.recording import schemas
    from liftcli.recording.mcapio import ChannelInfo, RawMessage, SchemaInfo, write_indexed

    entry = lookup.entry
    assert entry is not None
    log_cls = schemas.foxglove_messages()["Log"]
    msg = log_cls(level=LOG_INFO, message=rating_text(lookup), name="liftcli.comfort")
    msg.timestamp.seconds, msg.timestamp.nanos = divmod(log_ns, 1_000_000_000)
    schema = SchemaInfo(
        log_cls.DESCRIPTOR.full_name,
        SchemaEncoding.Protobuf,
        schemas.file_descriptor_set(log_cls),
    )
    channel = ChannelInfo(TOPIC_COMFORT, MessageEncoding.Protobuf, schema)
    doc = rating_document(lookup) or {}
    metadata = {
        "format_version": SIDECAR_FORMAT_VERSION,
        "recording": lookup.recording.name,
        "recording_sha256": lookup.sha256,
        "profile_id": lookup.profile_id,
        "log": str(lookup.log),
        "entry": str(entry.seq),
        "rating": json.dumps(doc, sort_keys=True),
    }
    write_indexed(
        dest,
        {TOPIC_COMFORT: channel},
        [RawMessage(TOPIC_COMFORT, 0, log_ns, log_ns, msg.SerializeToString())],
        [(SIDECAR_METADATA, metadata)],
        library=f"liftcli {__version__}",
        replace=replace,
        exists_message=(f"{dest} appeared while it was written; nothing replaced",),
    )
