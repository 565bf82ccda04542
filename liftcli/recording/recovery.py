"""``liftcli logs recover``: a truncated recording (killed process) to a complete, indexed file.

The recovered file is written with :mod:`liftcli.fileio`: it appears whole or not at all, and of
two recoveries to the same ``--out`` exactly one wins. An existing ``--out`` is replaced only
with ``force``, and never if it is a recording: ``force`` replaces a file that is not an MCAP
file, or an earlier recovered one (it holds a ``liftcli.recovery`` record), never the source
and never a session's own recording.

A compaction's temporary copy (``.NAME.HEX.compacting``, left by a killed compaction) is refused:
it is no session of its own but part of a copy of ``NAME``, which holds the whole session.
"""

from __future__ import annotations

import json
import os
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

from liftcli.errors import MessagePart, RecordingError, Remedy
from liftcli.recording.foxglove import SceneBuilder
from liftcli.recording.leftovers import recording_of
from liftcli.recording.mcapio import MAGIC, ChannelInfo, RawMessage, Scan, scan, write_indexed
from liftcli.recording.metadata import METADATA_END, METADATA_RECOVERY, METADATA_START
from liftcli.recording.writer import library_id


@dataclass(frozen=True)
class RecoveryReport:
    source: Path
    out: Path
    was_complete: bool
    kept: dict[str, int]  # messages per topic
    dropped_bytes: int
    problem: str
    first_s: float | None  # log time span of what was kept, from the first message
    last_s: float | None

    @property
    def kept_total(self) -> int:
        return sum(self.kept.values())


def _exists(dest: Path) -> tuple[MessagePart, ...]:
    return (
        f"{dest} already exists; ",
        Remedy("out", text="choose another {option}"),
        ", or ",
        Remedy("force", text="pass {option} to replace it"),
        " (only a recovered file can be replaced: recordings never are)",
    )


def default_out(path: Path) -> Path:
    return path.with_name(f"{path.stem}.recovered.mcap")


def _check_replaceable(src: Path, dest: Path) -> None:
    """With ``force``: refuse to replace the source or any recording but a recovered one."""
    never = (
        "recordings are never overwritten, not even with ",
        Remedy("force"),
        ": ",
        Remedy("out", text="choose another {option}"),
    )
    try:
        same = os.path.samefile(src, dest)
        with dest.open("rb") as fh:
            is_mcap = fh.read(len(MAGIC)) == MAGIC
    except OSError:
        return  # nothing there (yet), or not a readable file: the write decides, atomically
    if same:
        raise RecordingError(
            Remedy("out", dest, "{option} {value}"), " is the recording being recovered; ", *never
        )
    if is_mcap:
        try:
            recovered = scan(dest).has_metadata(METADATA_RECOVERY)
        except RecordingError:
            recovered = False
        if not recovered:
            raise RecordingError(f"{dest} is a recording; ", *never)


def _refuse_temporary(src: Path) -> None:
    """A compaction's temporary copy is not recovered (see the module's docstring)."""
    recording = recording_of(src)
    if recording is None:
        return
    if recording.exists():
        where = (
            f"{recording} holds the whole session: recover or replay that; this copy is removed "
            "when the next session starts in its folder"
        )
    else:
        where = (
            f"{recording} is not there, so this may be the only copy left: copy it to a name "
            "ending in .mcap and recover that"
        )
    raise RecordingError(
        f"{src} is the temporary copy of a compaction of {recording.name} that did not finish, "
        f"not a recording; {where}"
    )


def _scene(
    found: Scan, scene: SceneBuilder | None
) -> tuple[dict[str, ChannelInfo], list[RawMessage]]:
    """The Foxglove 3-D figure of what was kept, as ``scene`` draws it
    (:data:`~liftcli.recording.foxglove.SceneBuilder`), or nothing if there is no builder or
    the recording does not say enough: the figure never stops a recovery."""
    if scene is None:
        return {}, []
    try:
        return scene(found)
    except Exception:  # the scene is an extra
        return {}, []


def recover(
    path: str | Path,
    out: str | Path | None = None,
    *,
    force: bool = False,
    scene: SceneBuilder | None = None,
) -> RecoveryReport:
    """Keep every whole chunk and record of ``path``; write them as ``out`` (default
    ``FILE.recovered.mcap``). An existing ``out`` is replaced only with ``force``, and only if
    it is not a recording (an earlier recovered file may be replaced). A session that never
    wrote its end gets an end record saying so. With ``scene``, the file also gets the Foxglove
    3-D figure of what was kept, when the recording says enough to draw it (not counted in
    ``kept``)."""
    src = Path(path)
    _refuse_temporary(src)
    dest = Path(out) if out is not None else default_out(src)
    if force:
        _check_replaceable(src, dest)
    elif dest.exists() or dest.is_symlink():
        raise RecordingError(*_exists(dest))
    found = scan(src)
    if not found.messages and not found.has_metadata(METADATA_START):
        # A session's start record is its first (written and flushed before anything moves):
        # with neither it nor a message there is nothing of a session to recover, and an empty
        # "recovered" file would read as an interrupted session. (Messages without it, past a
        # damaged start, are kept: a recovery never drops what it could read.)
        why = found.problem or f"it holds no {METADATA_START} record and no message"
        raise RecordingError(
            f"{src}: nothing of a session to recover ({why}; kept nothing of it): no file "
            "was written"
        )
    messages = found.messages
    metadata = _recovered_metadata(src, found)
    scene_channels, drawn = _scene(found, scene)
    write_indexed(
        dest,
        {**found.channels, **scene_channels},
        sorted(messages + drawn, key=lambda m: m.log_time_ns) if drawn else messages,
        metadata,
        library=library_id(),
        replace=force,
        exists_message=_exists(dest),
    )
    return _report(src, dest, found)


def _recovered_metadata(src: Path, found: Scan) -> list[tuple[str, dict[str, str]]]:
    """The metadata of the file recovered from ``src``: what it kept, an end record saying
    the session was interrupted if it wrote none, and a ``liftcli.recovery`` record of the
    recovery (which marks the file as one that ``force`` may replace)."""
    metadata = list(found.metadata)
    if not found.has_metadata(METADATA_END):
        metadata.append(
            (
                METADATA_END,
                {
                    "outcome": "interrupted",
                    "reason": "the session did not finish writing its recording (recovered)",
                },
            )
        )
    metadata.append(
        (
            METADATA_RECOVERY,
            {
                "source": str(src),
                "source_complete": json.dumps(found.complete),
                "kept_messages": str(len(found.messages)),
                "dropped_bytes": str(found.dropped_bytes),
                "problem": found.problem,
            },
        )
    )
    return metadata


def _report(src: Path, dest: Path, found: Scan) -> RecoveryReport:
    """What the recovery of ``src`` to ``dest`` kept (the Foxglove figure not counted)."""
    messages = found.messages
    t0 = min((m.log_time_ns for m in messages), default=None)
    t1 = max((m.log_time_ns for m in messages), default=None)
    return RecoveryReport(
        source=src,
        out=dest,
        was_complete=found.complete,
        kept=dict(Counter(m.topic for m in messages)),
        dropped_bytes=found.dropped_bytes,
        problem=found.problem,
        first_s=None if t0 is None else 0.0,
        last_s=None if t0 is None or t1 is None else (t1 - t0) * 1e-9,
    )
