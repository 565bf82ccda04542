"""The person's comfort and the tuning decisions: clinical records, appended, never rewritten.

One log per person, beside their profile: ``PROFILES_DIR/<ID>.comfort.jsonl``, mode 0600 (it
holds health data), one JSON object a line (``docs/comfort.md``, "The records"):

    {"seq": 1, "kind": "rating", "at_utc": "2026-12-23T14:50:02Z", "by": "nurse-a",
     "supersedes": null, "prev": "<64 hex>", "body": {...}, "sha256": "<64 hex>"}

**The chain.** A line's own hash, its last member ``sha256``, is the SHA-256 of the line's bytes
with that member left out (the line as written up to ``, "sha256": ...``, closed by ``}``). The
next line carries it as ``prev`` (the first line: 64 zeros), and ``seq`` counts the lines from
1. So an edited line (the last one too: its own hash no longer matches), a removed, inserted or
reordered line, and a line cut short by a crash while it was appended are all found, and the
log is refused, naming the file and the line, instead of being used. The chain finds damage and
edits by hand; it is not a signature (whoever may write the file may also rewrite the whole
chain), and the removal of the last whole lines leaves no trace in what remains: the file's
owner-only mode and the clinic's backups guard those.

**Ratings.** A rating is tied to its recording by the recording's SHA-256 (the file is never
touched); it names who gave it and when (UTC). A correction is a new entry that supersedes the
earlier one of the same recording; nothing is erased. A rating of another person's recording is
refused: a rating attached to the wrong recording would tune the wrong person's lift.

**Two writers.** Every append takes an exclusive ``flock`` on the file, verifies the chain as it
stands, writes its line in one ``write`` and ``fsync``-s it before the lock is released, so two
technicians rating at once both land, one after the other, each chained to the other.

These dataclasses are the records' shape; :class:`ComfortLog` reads and appends them.
"""

from __future__ import annotations

import contextlib
import errno
import getpass
import hashlib
import json
import math
import os
import re
import stat
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, cast

from liftcli import fileio
from liftcli.comfort.phases import (
    LEAN_ANSWERS,
    LEAN_WORDS,
    PHASES,
    Lean,
    phase_named,
    phases_reached,
)
from liftcli.errors import ComfortRecordError, InputError
from liftcli.profiles import load_profile, profiles_dir, validate_id

if TYPE_CHECKING:
    from liftcli.mechanics.statics import ComfortForces  # numpy: kept out of logs info's path

Want = Literal["less", "more"]
WANTS: tuple[Want, ...] = ("less", "more")
PARTS = ("chest", "armpit")  # where the person is held, as a rating names them
ALL_PHASES = "all"

OPERATOR_ENV = "LIFTCLI_OPERATOR"
LOG_SUFFIX = ".comfort.jsonl"
GENESIS = "0" * 64  # the ``prev`` of the first line
MAX_BY_CHARS = 100
MAX_NOTE_CHARS = 2000
HASH_CHUNK_BYTES = fileio.MIB
_TAIL = re.compile(rb', "sha256": "([0-9a-f]{64})"\}\Z')


@dataclass(frozen=True)
class RecordingRef:
    """Which recording a rating is of: its SHA-256 (the tie), and what its metadata says."""

    sha256: str
    name: str  # the file's name when it was rated (a hint: the hash is the tie)
    session_id: str
    started_utc: str
    direction: str  # "lift" or "lower"
    profile_id: str
    outcome: str = ""  # how the session ended: "completed", "protective-stop", ... ("": unknown)
    forces_origin: str = ""  # the lift's forces: "model:<id>", "personal:<seq>", "file:..."
    # The phases the person went through (a lift stopped in C2-C3 never reached C3-C4): what a
    # rating made now may name. Read from the recording, not kept in the log.
    reached: tuple[str, ...] = field(default=PHASES, compare=False)
    stopped_at_s: float | None = field(default=None, compare=False)
    lean_reached: bool = field(default=True, compare=False)  # the leaning on began


@dataclass(frozen=True)
class Rating:
    """What the person felt in one lift. ``overall``: 0 (worst imaginable) to 10 (could not be
    better), None when not given. ``chest`` and ``armpit``: the phases that were off (``PHASES``
    names) and whether the person wanted less or more force there; a phase not named was right."""

    recording: RecordingRef
    overall: int | None
    chest: Mapping[str, Want] = field(default_factory=dict)
    armpit: Mapping[str, Want] = field(default_factory=dict)
    note: str = ""
    # How the leaning on before the lift felt (``comfort.phases.LEAN_ANSWERS``); None: not
    # asked (a rating made before liftcli asked it, or ``review rate`` without ``--lean``).
    lean: Lean | None = None

    def right_everywhere(self) -> bool:
        return not self.chest and not self.armpit


@dataclass(frozen=True)
class Tuning:
    """An accepted proposal: the person's forces at the five keyframes from now on, and where
    they came from."""

    forces: tuple[ComfortForces, ...]  # C0..C4
    started_from: str  # the forces origin the proposal tuned: "model:<id>" or "personal:<seq>"
    ratings: tuple[int, ...]  # the seqs of the rating entries it used
    recordings: tuple[str, ...]  # their recordings' SHA-256
    step_bound: str  # the bound its steps kept, in words


@dataclass(frozen=True)
class Entry:
    """One line of the log, verified."""

    seq: int
    kind: Literal["rating", "tuning"]
    at_utc: str
    by: str
    supersedes: int | None
    body: Rating | Tuning
    prev: str  # the previous line's SHA-256 (64 zeros for the first)
    sha256: str  # this line's


# -- where, who, which recording ------------------------------------------------------------------


def log_path(profiles_folder: Path | None, profile_id: str) -> Path:
    """The person's comfort log: ``<profiles folder>/<ID>.comfort.jsonl``."""
    return profiles_dir(profiles_folder) / f"{validate_id(profile_id)}{LOG_SUFFIX}"


def default_operator() -> str:
    """Who gives a rating when no one is named: $LIFTCLI_OPERATOR, else the login name."""
    name = os.environ.get(OPERATOR_ENV, "").strip()
    if name:
        return name
    try:
        return getpass.getuser()
    except (OSError, KeyError):  # no login name (a container's bare uid)
        return f"uid {os.getuid()}" if hasattr(os, "getuid") else "unknown"


def file_sha256(path: Path) -> str:
    """The SHA-256 of a file's bytes, read in chunks (a recording can be large)."""
    digest = hashlib.sha256()
    with fileio.open_regular(path) as fh:
        try:
            for chunk in iter(lambda: fh.read(HASH_CHUNK_BYTES), b""):
                digest.update(chunk)
        except OSError as exc:
            raise fileio.read_error(path, exc) from None
    return digest.hexdigest()


def recording_ref(path: Path) -> RecordingRef:
    """What a rating of ``path`` is tied to: the file's SHA-256 and its session metadata.

    Refused (exit 2) unless ``path`` is a finished liftcli session recording: a file that is
    not MCAP, an MCAP file without liftcli's session metadata, or one cut short (its bytes, and
    so its hash, are not final until it is recovered into a whole file)."""
    # The recording reader is imported here, not with the module: the planner reads this log
    # for the person's forces and should not pay for MCAP's reader on every plan.
    from liftcli.recording.metadata import (
        METADATA_END,
        METADATA_START,
        check_metadata,
        direction_of,
    )
    from liftcli.recording.reader import open_recording, session_record_lost
    from liftcli.recording.writer import recover_command

    rec = open_recording(path)  # missing, not a regular file, not MCAP: RecordingError
    start = rec.metadata(METADATA_START)
    if not start.get("session_id") or not start.get("profile_id"):
        raise InputError(
            session_record_lost(rec)
            or f"{path} is not a liftcli session recording (it has no session metadata: no "
            "session id or profile)"
        )
    if not rec.complete:
        why = f" ({rec.problem})" if rec.problem else ""
        raise InputError(
            f"{path} is incomplete{why}: a rating is tied to a finished recording; recover "
            f"it first ({recover_command(path)}) and rate the recovered file"
        )
    typed = check_metadata(METADATA_START, start, rec.path)
    end = check_metadata(METADATA_END, rec.metadata(METADATA_END), rec.path)
    stopped_at_s, lean_reached = _how_far(rec, typed, end)
    knots = (typed.get("trajectory") or {}).get("knot_times_s") or ()
    return RecordingRef(
        sha256=file_sha256(Path(path)),
        name=Path(path).name,
        session_id=str(typed["session_id"]),
        started_utc=str(typed.get("started_utc", "")),
        direction=direction_of(typed),
        profile_id=str(typed["profile_id"]),
        outcome=str(end.get("outcome", "")),
        forces_origin=str(typed.get("forces_origin", "")),
        reached=phases_reached(direction_of(typed), knots, stopped_at_s),
        stopped_at_s=stopped_at_s,
        lean_reached=lean_reached,
    )


def _how_far(
    rec: Any, start: Mapping[str, Any], end: Mapping[str, Any]
) -> tuple[float | None, bool]:
    """How far a session that did not complete got: (its lift time when it ended: -inf before
    its lift, None when it completed or nothing tells; whether its leaning on began). The end
    record says, or else (a killed session's file, recovered: its end record says only
    "interrupted") the last state sample does, and the events name the leaning on."""
    from liftcli.recording import schemas
    from liftcli.recording.reader import events

    if end.get("outcome") in (None, "", "completed"):
        return None, True
    ended_in = end.get("ended_in")
    if ended_in in ("approach", "go"):
        return -math.inf, False
    if ended_in == "lean":
        return -math.inf, True
    try:
        t = float(end.get("stopped_at_s", "nan"))
    except (TypeError, ValueError):
        t = math.nan
    if math.isfinite(t):
        return t, True
    start_ns = start.get("start_wall_ns")
    if not isinstance(start_ns, int) or start_ns <= 0:
        return None, True  # nothing to measure the samples from: nothing is refused
    log_ns = rec.columns(schemas.TOPIC_STATE, ("x_m",)).log_ns
    last = float((int(log_ns.max()) - start_ns) * 1e-9) if len(log_ns) else -math.inf
    if last >= 0.0:
        return last, True
    leaned = any(e.message.startswith("phase: leaning on") for e in events(rec, start_ns))
    return -math.inf, leaned


def parse_wants(text: str, part: str) -> dict[str, Want]:
    """``"C1-C2=less,c3-c4=more"`` (or ``"all=less"``) -> ``{"C1-C2": "less", "C3-C4": "more"}``
    in the lift's order; ``part`` ("chest" or "armpit") names the answer in a message. A phase
    twice (``all`` with another too), a phase or a want not known: bad input (exit 2)."""
    found: dict[str, Want] = {}
    for item in text.split(","):
        item = item.strip()
        if not item:
            continue  # "C1-C2=less," : a stray comma says nothing
        name, sep, want_text = item.partition("=")
        want = want_text.strip().lower()
        if not sep or not name.strip():
            raise InputError(f"{part}: {item!r} is not PHASE=less or PHASE=more")
        if want not in WANTS:
            raise InputError(f"{part}: {item!r}: the force wanted is less or more, not {want!r}")
        phases = PHASES if name.strip().lower() == ALL_PHASES else (_phase(name, part),)
        for phase in phases:
            if phase in found:
                raise InputError(f"{part}: phase {phase} is given twice")
            found[phase] = want
    return {p: found[p] for p in PHASES if p in found}


def _phase(text: str, part: str) -> str:
    name = phase_named(text)
    if name is None:
        raise InputError(
            f"{part}: phase {text.strip()!r} is not one of {', '.join(PHASES)} (either way "
            f"round: a lowering's C4-C3 is C3-C4) or {ALL_PHASES}"
        )
    return name


def describe(rating: Rating) -> str:
    """A rating in one line, as ``review`` and the session say it back:
    ``overall 7/10; chest: C1-C2 less; armpits: right``."""
    overall = "overall not given" if rating.overall is None else f"overall {rating.overall}/10"
    parts = [overall]
    for part, label in zip(PARTS, ("chest", "armpits"), strict=True):
        wants: Mapping[str, Want] = getattr(rating, part)
        said = ", ".join(f"{p} {w}" for p, w in wants.items()) if wants else "right"
        parts.append(f"{label}: {said}")
    if rating.lean is not None:  # not said of a rating made before the question
        parts.append(f"leaning on: {LEAN_WORDS[rating.lean]}")
    return "; ".join(parts)


def describe_personal(tuning: Tuning) -> str:
    """How a plan names personal forces: ``personal, tuned from 3 rated lifts``."""
    n = len(tuning.ratings)
    return f"personal, tuned from {n} rated lift{'s' if n != 1 else ''}"


# -- the log -----------------------------------------------------------------------------------


class ComfortLog:
    """One person's comfort log (see the module's docstring). Every read verifies the whole
    chain; every append verifies it under the lock first, so nothing is ever added to a damaged
    log."""

    def __init__(self, profiles_folder: Path | None, profile_id: str) -> None:
        self.profile_id = validate_id(profile_id)
        self.folder = profiles_dir(profiles_folder)
        self.path = log_path(profiles_folder, profile_id)

    # reading

    def entries(self) -> tuple[Entry, ...]:
        """Every entry, verified; a :class:`ComfortRecordError` naming the line otherwise."""
        try:
            fd = os.open(self.path, os.O_RDONLY | getattr(os, "O_CLOEXEC", 0))
        except FileNotFoundError:
            return ()  # no rating yet
        except OSError as exc:
            raise fileio.read_error(self.path, exc) from None
        try:
            self._check_regular(fd)
            with _locked(fd, exclusive=False):  # never a line half-written by another process
                data = _read_all(fd, self.path)
        finally:
            os.close(fd)
        return self._verify(data)

    def ratings(self) -> tuple[Entry, ...]:
        """The ratings that stand (none superseded by a correction), in log order."""
        return current_ratings(self.entries())

    def personal_forces(self) -> Entry | None:
        """The latest accepted tuning (its body is a :class:`Tuning`), or None."""
        tunings = [e for e in self.entries() if e.kind == "tuning"]
        return tunings[-1] if tunings else None

    def rating_of(self, sha256: str) -> Entry | None:
        """The rating that stands for one recording, or None."""
        return _standing_rating(self.entries(), sha256)

    # appending

    def rate(self, rating: Rating, *, by: str) -> Entry:
        """Append a rating; it supersedes the rating that stood for the same recording."""
        _check_rating(rating, self.profile_id)

        def make(entries: tuple[Entry, ...]) -> tuple[str, int | None, dict[str, Any]]:
            earlier = _standing_rating(entries, rating.recording.sha256)
            return "rating", None if earlier is None else earlier.seq, _rating_doc(rating)

        return self._append(make, by)

    def accept_tuning(self, tuning: Tuning, *, by: str) -> Entry:
        """Append an accepted tuning: the person's forces from now on (it supersedes the
        tuning before it)."""
        body = _tuning_doc(tuning)

        def make(entries: tuple[Entry, ...]) -> tuple[str, int | None, dict[str, Any]]:
            _check_tuning_sources(tuning, entries, self.path)
            tunings = [e.seq for e in entries if e.kind == "tuning"]
            return "tuning", tunings[-1] if tunings else None, body

        return self._append(make, by)

    def _append(
        self,
        make: Any,  # (entries so far) -> (kind, supersedes, body)
        by: str,
    ) -> Entry:
        by = _check_by(by)
        load_profile(self.profile_id, self.folder)  # a log beside a person who exists
        existed = self.path.exists()
        flags = os.O_RDWR | os.O_APPEND | os.O_CREAT | getattr(os, "O_CLOEXEC", 0)
        try:
            fd = os.open(self.path, flags, fileio.PRIVATE_MODE)
        except OSError as exc:
            raise fileio.write_error(self.path, exc) from None
        try:
            self._check_regular(fd)
            with _locked(fd, exclusive=True):
                data = _read_all(fd, self.path)
                entries = self._verify(data)
                kind, supersedes, body = make(entries)
                prev = entries[-1].sha256 if entries else GENESIS
                seq = len(entries) + 1
                line = _line(seq, kind, _now_utc(), by, supersedes, prev, body)
                try:
                    _write_all(fd, line + b"\n")
                    os.fsync(fd)  # on disk before the lock goes: the next writer chains to it
                except OSError as exc:
                    # A full disk can take part of the line: cut it off again, still under the
                    # lock, so that the log stays whole and the next rating or lift is not
                    # refused for a torn last line nobody wrote on purpose.
                    with contextlib.suppress(OSError):
                        os.ftruncate(fd, len(data))
                        os.fsync(fd)
                    raise fileio.write_error(self.path, exc) from None
        finally:
            os.close(fd)
        if not existed:
            with contextlib.suppress(OSError):
                fileio.fsync_folder(self.path.parent)  # the new file's name survives a crash
        entry = _entry(line, seq, prev, self.path, self.profile_id)
        return entry

    # verification

    def _check_regular(self, fd: int) -> None:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            raise ComfortRecordError(f"{self.path}: not a regular file; a comfort log is one")

    def _verify(self, data: bytes) -> tuple[Entry, ...]:
        if not data:
            return ()
        lines = data.split(b"\n")
        torn = lines.pop() != b""  # the data does not end with a newline
        if torn:
            n = len(lines) + 1
            intact = f"lines 1-{n - 1} are intact" if n > 2 else "line 1 is intact"
            if n == 1:
                intact = "there is no line before it"
            raise ComfortRecordError(
                f"{self.path}: line {n} is cut short (no end of line: an append interrupted "
                f"by a crash or a full disk); {intact}. Nothing is read or added until it is "
                "resolved: keep a copy of the file, remove the incomplete last line (its "
                "entry was never confirmed) and give that entry again"
            )
        entries: list[Entry] = []
        prev = GENESIS
        for n, line in enumerate(lines, 1):
            entry = _entry(line, n, prev, self.path, self.profile_id)
            _check_supersedes(entry, entries, self.path)
            if isinstance(entry.body, Tuning):
                _check_tuning_sources(entry.body, tuple(entries), self.path, line=n)
            entries.append(entry)
            prev = entry.sha256
        return tuple(entries)


def current_ratings(entries: tuple[Entry, ...]) -> tuple[Entry, ...]:
    """The rating entries no later entry supersedes, in log order."""
    superseded = {e.supersedes for e in entries if e.kind == "rating"}
    return tuple(e for e in entries if e.kind == "rating" and e.seq not in superseded)


def _standing_rating(entries: tuple[Entry, ...], sha256: str) -> Entry | None:
    found = [
        e
        for e in current_ratings(entries)
        if isinstance(e.body, Rating) and e.body.recording.sha256 == sha256
    ]
    return found[-1] if found else None


# -- one line ------------------------------------------------------------------------------------


def _line(
    seq: int,
    kind: str,
    at_utc: str,
    by: str,
    supersedes: int | None,
    prev: str,
    body: dict[str, Any],
) -> bytes:
    """The line's bytes (no newline): the object without its hash, then the hash of that."""
    doc = {
        "seq": seq,
        "kind": kind,
        "at_utc": at_utc,
        "by": by,
        "supersedes": supersedes,
        "prev": prev,
        "body": body,
    }
    try:  # ASCII only (non-ASCII escaped): the bytes hashed are the bytes any editor keeps
        head = json.dumps(doc, ensure_ascii=True, allow_nan=False).encode("ascii")
    except ValueError:
        raise InputError("a comfort record holds a number that is not finite") from None
    digest = hashlib.sha256(head).hexdigest()
    return head[:-1] + f', "sha256": "{digest}"}}'.encode("ascii")


def _entry(line: bytes, seq: int, prev: str, path: Path, profile_id: str) -> Entry:
    """Line ``seq`` of the log, verified against its own hash and the line before it."""

    def damaged(what: str) -> ComfortRecordError:
        return ComfortRecordError(
            f"{path}: line {seq} {what}; the log is not used until it is checked: keep this "
            "copy for the record and restore the log from a backup"
        )

    tail = _TAIL.search(line)
    if tail is None:
        raise damaged("is not a comfort record (no sha256 at its end)")
    digest = tail.group(1).decode("ascii")
    if hashlib.sha256(line[: tail.start()] + b"}").hexdigest() != digest:
        raise damaged("was changed after it was written (its sha256 does not match it)")
    try:
        doc = json.loads(line)
    except (UnicodeDecodeError, json.JSONDecodeError):
        raise damaged("is not JSON") from None
    try:
        if doc["seq"] != seq:
            raise damaged(
                f"holds entry {doc['seq']!r} where entry {seq} belongs: a line was removed, "
                "added or moved"
            )
        if doc["prev"] != prev:
            raise damaged(
                "does not follow the line before it (its prev is not that line's sha256): a "
                "line before it was removed, added or moved"
            )
        body = _body(doc["kind"], doc["body"])
        if isinstance(body, Rating) and body.recording.profile_id != profile_id:
            raise damaged(
                f"rates a recording of {body.recording.profile_id!r}, not of {profile_id!r}: "
                "it belongs in another person's log"
            )
        supersedes = doc["supersedes"]
        if supersedes is not None and (not _is_int(supersedes) or not 1 <= supersedes < seq):
            raise damaged(f"supersedes {supersedes!r}, which is not an earlier entry")
        at_utc = _text(doc["at_utc"])
        datetime.fromisoformat(at_utc)
        return Entry(
            seq=seq,
            kind=doc["kind"],
            at_utc=at_utc,
            by=_text(doc["by"]),
            supersedes=supersedes,
            body=body,
            prev=prev,
            sha256=digest,
        )
    except ComfortRecordError:
        raise
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise damaged(f"is not a comfort record ({type(exc).__name__}: {exc})") from None


def _check_supersedes(entry: Entry, earlier: list[Entry], path: Path) -> None:
    if entry.supersedes is None:
        return
    old = earlier[entry.supersedes - 1]
    what = ""
    if old.kind != entry.kind:
        what = f"supersedes entry {old.seq}, a {old.kind}, not a {entry.kind}"
    elif (
        isinstance(entry.body, Rating)
        and isinstance(old.body, Rating)
        and entry.body.recording.sha256 != old.body.recording.sha256
    ):
        what = f"corrects entry {old.seq}, which rates another recording"
    if not what and any(e.supersedes == old.seq and e.kind == old.kind for e in earlier):
        what = f"supersedes entry {old.seq}, which an earlier entry already superseded"
    if what:
        raise ComfortRecordError(
            f"{path}: line {entry.seq} {what}; the log is not used until it is checked"
        )


def _check_tuning_sources(
    tuning: Tuning, entries: tuple[Entry, ...], path: Path, line: int | None = None
) -> None:
    ratings = {e.seq: e for e in entries if e.kind == "rating"}
    unknown = [s for s in tuning.ratings if s not in ratings]
    if not unknown:
        return
    what = f"a tuning names rating entries the log does not hold before it: {unknown}"
    if line is None:
        raise InputError(f"{path}: {what}")
    raise ComfortRecordError(f"{path}: line {line}: {what}; the log is not used until checked")


# -- bodies --------------------------------------------------------------------------------------


def _rating_doc(r: Rating) -> dict[str, Any]:
    ref = r.recording
    return {
        "recording": {
            "sha256": ref.sha256,
            "name": ref.name,
            "session_id": ref.session_id,
            "started_utc": ref.started_utc,
            "direction": ref.direction,
            "profile_id": ref.profile_id,
            "outcome": ref.outcome,
            "forces_origin": ref.forces_origin,
        },
        "overall": r.overall,
        "chest": {p: r.chest[p] for p in PHASES if p in r.chest},
        "armpit": {p: r.armpit[p] for p in PHASES if p in r.armpit},
        "note": r.note,
        "lean": r.lean,
    }


def _tuning_doc(t: Tuning) -> dict[str, Any]:
    if len(t.forces) != len(PHASES) + 1:
        raise InputError(f"a tuning holds forces at {len(t.forces)} keyframes, not at C0-C4")
    return {
        "forces": [
            {
                "chest_n": f.chest_n,
                "armpit_n": f.armpit_n,
                "foot_x_n": f.foot_x_n,
                "foot_y_n": f.foot_y_n,
            }
            for f in t.forces
        ],
        "started_from": t.started_from,
        "ratings": list(t.ratings),
        "recordings": list(t.recordings),
        "step_bound": t.step_bound,
    }


def _body(kind: object, doc: Any) -> Rating | Tuning:
    if kind == "rating":
        ref = doc["recording"]
        sha = _text(ref["sha256"])
        if not re.fullmatch(r"[0-9a-f]{64}", sha):
            raise ValueError("the recording's sha256 is not 64 hex digits")
        rating = Rating(
            recording=RecordingRef(
                sha256=sha,
                name=_text(ref["name"]),
                session_id=_text(ref["session_id"]),
                started_utc=_text(ref["started_utc"]),
                direction=_text(ref["direction"]),
                profile_id=_text(ref["profile_id"]),
                outcome=_text(ref.get("outcome", "")),
                forces_origin=_text(ref.get("forces_origin", "")),
            ),
            overall=doc["overall"],
            chest=_wants(doc["chest"]),
            armpit=_wants(doc["armpit"]),
            note=_text(doc.get("note", "")),
            lean=_lean(doc.get("lean")),  # absent from the ratings made before it was asked
        )
        _check_values(rating)
        return rating
    if kind == "tuning":
        from liftcli.mechanics.statics import ComfortForces

        forces = tuple(
            ComfortForces(*(_number(f[k]) for k in ("chest_n", "armpit_n", "foot_x_n", "foot_y_n")))
            for f in doc["forces"]
        )
        if len(forces) != len(PHASES) + 1:
            raise ValueError(f"forces at {len(forces)} keyframes, not 5")
        ratings = tuple(doc["ratings"])
        if not all(_is_int(s) for s in ratings):
            raise ValueError("the ratings used are not entry numbers")
        return Tuning(
            forces=forces,
            started_from=_text(doc["started_from"]),
            ratings=ratings,
            recordings=tuple(_text(s) for s in doc["recordings"]),
            step_bound=_text(doc["step_bound"]),
        )
    raise ValueError(f"kind {kind!r} is neither rating nor tuning")


def _wants(doc: Any) -> dict[str, Want]:
    if not isinstance(doc, dict):
        raise ValueError("the phases are not an object")
    if any(p not in PHASES or w not in WANTS for p, w in doc.items()):
        raise ValueError(f"phases {doc!r} are not PHASE: less or more")
    return {p: doc[p] for p in PHASES if p in doc}


def _lean(value: Any) -> Lean | None:
    if value is None:
        return None
    if value not in LEAN_ANSWERS:
        raise ValueError(f"leaning on {value!r} is not one of {', '.join(LEAN_ANSWERS)}")
    return cast(Lean, value)


def _text(value: Any) -> str:
    if not isinstance(value, str):
        raise ValueError(f"{value!r} is not text")
    return value


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _number(value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ValueError(f"{value!r} is not a number")
    return float(value)


# -- checks on what is added ---------------------------------------------------------------------


def _check_rating(rating: Rating, profile_id: str) -> None:
    ref = rating.recording
    if ref.profile_id != profile_id:
        raise ComfortRecordError(
            f"{ref.name} is a recording of {ref.profile_id!r}, not of {profile_id!r}: a "
            "rating is kept only in the log of the person whose lift it rates"
        )
    if not re.fullmatch(r"[0-9a-f]{64}", ref.sha256):
        raise InputError(f"{ref.name}: its sha256 {ref.sha256!r} is not 64 hex digits")
    _check_values(rating)
    _check_reached(rating)
    if fileio.has_control_characters(rating.note.replace("\n", " ")):
        raise InputError("the note holds control characters")
    if len(rating.note) > MAX_NOTE_CHARS:
        raise InputError(f"the note is {len(rating.note)} characters, more than {MAX_NOTE_CHARS}")


def _check_reached(rating: Rating) -> None:
    """A stopped lift's rating names only the phases the person went through: one that never
    began was not felt (and would tune the next lift where nothing was said of it)."""
    ref = rating.recording
    what = "lowering" if ref.direction == "lower" else "lift"
    t = ref.stopped_at_s
    ended = (
        f"the {what} stopped at t = {t:.2f} s"
        if t is not None and math.isfinite(t)
        else f"the session ended before its {what} began"
    )
    if rating.lean is not None and not ref.lean_reached:
        raise InputError(
            "leaning on: the session ended before the person was asked to lean on; rate it "
            "overall only"
        )
    for part in PARTS:
        named = getattr(rating, part)
        missed = [p for p in named if p not in ref.reached]
        if not missed:
            continue
        if ref.reached:
            went = ", ".join(ref.reached)
        else:
            went = "none: rate it overall" + (" and its leaning on" if ref.lean_reached else "")
        those = "that phase" if len(missed) == 1 else "those phases"
        if set(named) == set(PHASES) and len(missed) < len(PHASES):  # "all", or each typed
            raise InputError(
                f"{part} all: it names {', '.join(missed)} too, and {ended}, before {those}; "
                f"name the phases the person went through ({went})"
            )
        raise InputError(
            f"{part} {', '.join(missed)}: {ended}, before {those}; a rating names only the "
            f"phases the person went through ({went})"
        )


def _check_values(rating: Rating) -> None:
    o = rating.overall
    if o is not None and (not _is_int(o) or not 0 <= o <= 10):
        raise InputError(
            f"overall {o!r} is outside 0-10 (0 = worst imaginable, 10 = could not be better)"
        )
    if rating.lean is not None and rating.lean not in LEAN_ANSWERS:
        raise InputError(f"leaning on: {rating.lean!r} is not one of {', '.join(LEAN_ANSWERS)}")
    for part in PARTS:
        for phase, want in getattr(rating, part).items():
            if phase not in PHASES:
                raise InputError(f"{part}: phase {phase!r} is not one of {', '.join(PHASES)}")
            if want not in WANTS:
                raise InputError(f"{part}: {phase}: the force wanted is less or more")


def _check_by(by: str) -> str:
    name = by.strip()
    if not name:
        raise InputError("who gives it is not named (an empty name)")
    if fileio.has_control_characters(name) or len(name) > MAX_BY_CHARS:
        raise InputError(
            f"who gives it is named {name[:40]!r}: a name of at most {MAX_BY_CHARS} characters "
            "on one line"
        )
    return name


# -- the file ------------------------------------------------------------------------------------


@contextlib.contextmanager
def _locked(fd: int, *, exclusive: bool) -> Iterator[None]:
    """The file locked for reading (shared) or appending (exclusive), until the block ends.
    fcntl is POSIX's; it is imported here so that the planner, which reads this log for the
    person's forces, still imports where there is none."""
    import fcntl

    fcntl.flock(fd, fcntl.LOCK_EX if exclusive else fcntl.LOCK_SH)
    try:
        yield
    finally:
        fcntl.flock(fd, fcntl.LOCK_UN)


def _read_all(fd: int, path: Path) -> bytes:
    chunks = []
    offset = 0
    try:
        while chunk := os.pread(fd, HASH_CHUNK_BYTES, offset):
            chunks.append(chunk)
            offset += len(chunk)
    except OSError as exc:
        raise fileio.read_error(path, exc) from None
    return b"".join(chunks)


def _write_all(fd: int, data: bytes) -> None:
    view = memoryview(data)
    while view:
        written = os.write(fd, view)
        if written <= 0:
            raise OSError(errno.EIO, "nothing written")
        view = view[written:]


def _now_utc() -> str:
    return datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ")
