"""A person's history: their recorded lifts in time order, with the forces each was planned
with, where those forces came from, how the person rated it and what changed from the lift
before (``liftcli review history ID``; ``docs/comfort.md``, "A person's history").

The lifts are the person's session recordings under the logs folder (``logs/ID/*.mcap``, where
``session run`` records them, as ``logs list`` finds them), in the order they started. Each
one's forces are its plan's comfort forces at the five keyframes, from its own metadata (the
recording says what it was planned with; nothing is recomputed), and its ``forces_origin``
says where they came from: ``model:<id>`` (the force model), ``personal:<seq>`` (the tuning
entry ``seq`` of the person's comfort log) or ``file:PATH``. The ratings are the ones that
stand in the person's comfort log, tied to each recording by its SHA-256; a damaged log shows
no rating at all (``problem`` says why).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from liftcli import fileio
from liftcli.comfort.phases import PHASES, knots_of
from liftcli.comfort.records import (
    ComfortLog,
    Entry,
    Rating,
    Tuning,
    current_ratings,
    file_sha256,
)
from liftcli.errors import ComfortRecordError, LiftError
from liftcli.mechanics.statics import ComfortForces
from liftcli.replay.comfort import RatingLookup, entry_document, lookup_in, rating_document

FORMAT = "liftcli-history"
FORMAT_VERSION = 1
PARTS = (("chest", "chest_n"), ("armpit", "armpit_n"))


@dataclass(frozen=True)
class KeyframeChange:
    """How one keyframe's chest and armpit forces changed from the lift before (N, and % of
    the earlier force; None where that was 0)."""

    posture: int
    chest_n: float
    chest_pct: float | None
    armpit_n: float
    armpit_pct: float | None


@dataclass(frozen=True)
class Change:
    """What changed from an earlier lift (the last one before with known forces)."""

    from_lift: int  # its number in the history (1 = the first)
    origin_before: str
    origin_after: str
    keyframes: tuple[KeyframeChange, ...]

    @property
    def forces_changed(self) -> bool:
        return any(k.chest_n != 0.0 or k.armpit_n != 0.0 for k in self.keyframes)


@dataclass(frozen=True)
class HistoryLift:
    number: int  # 1 = the first lift
    path: Path
    sha256: str  # "" when the log held no rating to look for
    session_id: str
    started_utc: str
    direction: str  # "lift" or "lower"
    outcome: str
    forces_origin: str  # "model:<id>", "personal:<seq>", "file:PATH"; "" not recorded
    tuning: Entry | None  # the tuning entry of a personal origin (None: not in the log)
    forces: tuple[ComfortForces, ...] | None  # the plan's, C0..C4 (None: not recorded)
    comfort: RatingLookup
    change: Change | None  # from the lift before (None: the first with forces)
    lean_s: float | None = None  # how long the person took to lean on (None: not recorded)
    sit_back_s: float | None = None  # a lowering's: how long they took to sit back

    @property
    def chest_per_phase_n(self) -> tuple[float, ...] | None:
        """The planned chest force per phase: the mean of the phase's two keyframes (the
        cell a rating names, as the tuning reads it)."""
        if self.forces is None:
            return None
        return tuple(
            0.5 * (self.forces[a].chest_n + self.forces[b].chest_n)
            for a, b in (knots_of(p) for p in PHASES)
        )


@dataclass(frozen=True)
class History:
    profile_id: str
    logs_folder: Path  # where the person's recordings were looked for
    log: Path  # the person's comfort log
    lifts: tuple[HistoryLift, ...]  # in the order they started
    unmatched: tuple[Entry, ...]  # standing ratings of recordings not among the lifts
    skipped: tuple[tuple[Path, str], ...]  # files under the folder that are not their lifts
    problem: str = ""  # the log could not be used: no rating is shown


def person_history(
    profile_id: str, *, profiles_folder: Path | None = None, logs_folder: Path | None = None
) -> History:
    """The person's lifts (their recordings under ``logs_folder/ID``), oldest first, each
    with its forces, their origin, its rating and its change from the lift before."""
    from liftcli.profiles import load_profile, profiles_dir
    from liftcli.session.request import DEFAULT_LOGS_DIR

    load_profile(profile_id, profiles_dir(profiles_folder))  # a person who exists
    log = ComfortLog(profiles_folder, profile_id)
    root = logs_folder if logs_folder is not None else DEFAULT_LOGS_DIR
    folder = root / log.profile_id
    ratings = _Ratings.read(log)
    recorded, skipped = _recordings(folder, log.profile_id)
    lifts: list[HistoryLift] = []
    for n, rec in enumerate(recorded, 1):
        before = next((x for x in reversed(lifts) if x.forces is not None), None)
        lifts.append(_history_lift(n, rec, before, ratings))
    return History(
        log.profile_id,
        folder,
        log.path,
        tuple(lifts),
        ratings.unmatched({x.sha256 for x in lifts}),
        tuple(skipped),
        ratings.problem,
    )


@dataclass(frozen=True)
class _Ratings:
    """The person's comfort log as their history reads it: its entries, whether any is a
    rating, and why no rating is shown (``problem``: the log could not be read)."""

    profile_id: str
    log: Path
    entries: tuple[Entry, ...]
    rated: bool
    problem: str

    @classmethod
    def read(cls, log: ComfortLog) -> _Ratings:
        """``log`` read; a damaged one gives no entries, and the problem."""
        entries: tuple[Entry, ...] = ()
        problem = ""
        try:
            entries = log.entries()
        except (ComfortRecordError, fileio.FileAccessError) as exc:
            problem = f"no rating shown: {exc}"
        rated = any(e.kind == "rating" for e in entries)
        return cls(log.profile_id, log.path, entries, rated, problem)

    def of(self, path: Path) -> tuple[str, RatingLookup]:
        """The recording's SHA-256 ("" when the log holds no rating to look for) and the
        rating that stands for it."""
        sha = file_sha256(path) if self.rated else ""
        comfort = (
            RatingLookup(path, self.profile_id, self.log, None, problem=self.problem)
            if self.problem
            else lookup_in(path, self.profile_id, self.log, self.entries, sha)
        )
        return sha, comfort

    def unmatched(self, shas: set[str]) -> tuple[Entry, ...]:
        """The standing ratings of recordings whose SHA-256 is not among ``shas``."""
        return tuple(
            e
            for e in current_ratings(self.entries)
            if isinstance(e.body, Rating) and e.body.recording.sha256 not in shas
        )


@dataclass(frozen=True)
class _Recorded:
    """One of the person's session recordings: where, when it started, its start and end
    metadata."""

    started_utc: str
    path: Path
    session: dict[str, str]
    end: dict[str, str]


def _recordings(folder: Path, profile_id: str) -> tuple[list[_Recorded], list[tuple[Path, str]]]:
    """The recordings of ``profile_id``'s lifts under ``folder`` in the order they started,
    and the files there that are not (each with why)."""
    from liftcli.replay.session import list_sessions

    skipped: list[tuple[Path, str]] = []
    recorded: list[_Recorded] = []
    for s in list_sessions(folder, missing_ok=True):
        if s.problem and s.outcome in ("unreadable", "not a session", "damaged"):
            skipped.append((s.path, s.problem))
            continue
        if s.profile_id != profile_id:
            skipped.append((s.path, f"a recording of {s.profile_id!r}"))
            continue
        try:
            session, end = _metadata(s.path)
        except LiftError as exc:
            skipped.append((s.path, str(exc)))
            continue
        recorded.append(_Recorded(s.started_utc, s.path, session, end))
    recorded.sort(key=lambda r: (r.started_utc, str(r.path)))
    return recorded, skipped


def _history_lift(
    number: int, rec: _Recorded, before: HistoryLift | None, ratings: _Ratings
) -> HistoryLift:
    """The history's lift ``number``, of the recording ``rec``; its change from ``before``,
    the last lift before it with known forces."""
    from liftcli.replay.session import end_seconds, keyframe_forces

    session, end = rec.session, rec.end
    sha, comfort = ratings.of(rec.path)
    origin = session.get("forces_origin", "")
    forces = keyframe_forces(session)
    return HistoryLift(
        number=number,
        path=rec.path,
        sha256=sha,
        session_id=session.get("session_id", ""),
        started_utc=rec.started_utc,
        direction=session.get("direction", "lift") or "lift",
        outcome=end.get("outcome", "") or _no_end(end),
        forces_origin=origin,
        tuning=_tuning_of(origin, ratings.entries),
        forces=forces,
        comfort=comfort,
        change=None if before is None else _change(before, origin, forces),
        lean_s=end_seconds(end.get("lean_s")),
        sit_back_s=end_seconds(end.get("sit_back_s")),
    )


def _metadata(path: Path) -> tuple[dict[str, str], dict[str, str]]:
    from liftcli.recording.metadata import METADATA_END, METADATA_START
    from liftcli.recording.reader import open_recording

    rec = open_recording(path)
    return rec.metadata(METADATA_START), rec.metadata(METADATA_END)


def _no_end(end: dict[str, str]) -> str:
    return "unknown" if end else "no end record"


def _tuning_of(origin: str, entries: tuple[Entry, ...]) -> Entry | None:
    """The tuning entry a ``personal:<seq>`` origin names, if the log holds it."""
    kind, _, seq = origin.partition(":")
    if kind != "personal" or not seq.isdigit():
        return None
    i = int(seq) - 1
    if 0 <= i < len(entries) and entries[i].kind == "tuning":
        return entries[i]
    return None


def _change(
    before: HistoryLift, origin: str, forces: tuple[ComfortForces, ...] | None
) -> Change | None:
    if forces is None or before.forces is None:
        return None
    keyframes = []
    for k, (old, new) in enumerate(zip(before.forces, forces, strict=True)):
        delta = {part: getattr(new, f) - getattr(old, f) for part, f in PARTS}
        pct = {
            part: (100.0 * delta[part] / getattr(old, f) if getattr(old, f) else None)
            for part, f in PARTS
        }
        keyframes.append(
            KeyframeChange(k, delta["chest"], pct["chest"], delta["armpit"], pct["armpit"])
        )
    return Change(before.number, before.forces_origin, origin, tuple(keyframes))


def origin_words(lift: HistoryLift) -> str:
    """Where a lift's forces came from, in words."""
    origin = lift.forces_origin
    kind = origin.partition(":")[0]
    if kind == "model":
        return f"{origin}: the force model"
    if kind == "personal":
        t = lift.tuning
        if t is None or not isinstance(t.body, Tuning):
            return f"{origin}: a tuning the comfort log does not hold"
        n = len(t.body.ratings)
        return f"{origin}: tuned from {n} rated lift{'s' if n != 1 else ''} ({t.by}, {t.at_utc})"
    if kind == "file":
        return f"{origin}: a forces file"
    return origin or "not recorded"


# -- the document --------------------------------------------------------------------------------


def _forces_doc(forces: tuple[ComfortForces, ...] | None) -> list[dict[str, float]] | None:
    if forces is None:
        return None
    return [
        {
            "posture": k,
            "chest_n": f.chest_n,
            "armpit_n": f.armpit_n,
            "foot_x_n": f.foot_x_n,
            "foot_y_n": f.foot_y_n,
        }
        for k, f in enumerate(forces)
    ]


def _tuning_doc(entry: Entry | None) -> dict[str, object] | None:
    if entry is None or not isinstance(entry.body, Tuning):
        return None
    t = entry.body
    return {
        "entry": entry.seq,
        "by": entry.by,
        "at_utc": entry.at_utc,
        "started_from": t.started_from,
        "ratings": list(t.ratings),
        "recordings": list(t.recordings),
        "step_bound": t.step_bound,
    }


def _change_doc(change: Change | None) -> dict[str, object] | None:
    if change is None:
        return None
    return {
        "from_lift": change.from_lift,
        "forces_origin_before": change.origin_before or None,
        "forces_origin_after": change.origin_after or None,
        "forces_changed": change.forces_changed,
        "keyframes": [
            {
                "posture": k.posture,
                "chest_n": k.chest_n,
                "chest_pct": k.chest_pct,
                "armpit_n": k.armpit_n,
                "armpit_pct": k.armpit_pct,
            }
            for k in change.keyframes
        ],
    }


def history_document(h: History) -> dict[str, object]:
    """``review history --json``: stable keys (docs/comfort.md); a value not known is null."""
    lifts = []
    for x in h.lifts:
        per_phase = x.chest_per_phase_n
        lifts.append(
            {
                "lift": x.number,
                "path": str(x.path),
                "sha256": x.sha256 or None,
                "session_id": x.session_id or None,
                "started_utc": x.started_utc or None,
                "direction": x.direction,
                "outcome": x.outcome,
                "forces_origin": x.forces_origin or None,
                "forces_from": origin_words(x),
                "tuning": _tuning_doc(x.tuning),
                "forces": _forces_doc(x.forces),
                "chest_n_per_phase": None
                if per_phase is None
                else dict(zip(PHASES, per_phase, strict=True)),
                "rating": rating_document(x.comfort),
                "change": _change_doc(x.change),
                "lean_s": x.lean_s,
                "sit_back_s": x.sit_back_s,
            }
        )
    return {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "profile_id": h.profile_id,
        "logs_folder": str(h.logs_folder),
        "comfort_log": str(h.log),
        "rating_problem": h.problem or None,
        "lifts": lifts,
        "ratings_without_recording": [
            {
                **entry_document(e),
                "recording": e.body.recording.name,
                "recording_sha256": e.body.recording.sha256,
            }
            for e in h.unmatched
            if isinstance(e.body, Rating)
        ],
        "skipped": [{"path": str(p), "problem": why} for p, why in h.skipped],
    }
