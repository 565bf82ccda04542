"""Compacting a cleanly finished recording: large compressed chunks, plus the 3-D scene.

While a session runs, the recorder closes a chunk every 50 ms so that a crash loses little
(:mod:`liftcli.recording.writer`); those chunks hold 0.15-2.4 KB each, uncompressed. Once
the session has finished cleanly, :func:`compact` rewrites the file once with chunks of
:data:`CHUNK_SIZE_BYTES`, zstd tuned for its numbers (:data:`ZSTD_PARAMETERS`), and adds what
only the whole session gives: the Foxglove 3-D figure, drawn by the builder it is given
(:data:`~liftcli.recording.foxglove.SceneBuilder`; the compaction draws nothing itself). With
the figure, ``/tf`` is kept at the figure's instants only (:func:`thinned_tf`); every other
message is kept byte for byte.

Safety: the rewrite goes to a temporary file in the same folder (not named ``*.mcap``, so
``logs list`` never shows it), is fsync-ed, then read back and checked: complete, every chunk's
CRC, the same number of messages on every topic as the original (``/tf`` as thinned) plus the
scene's, the same metadata records. Only then is it renamed over the original (one atomic step)
and the folder fsync-ed. On any failure the temporary file is removed and the original,
complete, crash-safe file stays as it was: a compaction never loses a recording.

Marking: the recorder finishes the crash-safe file with :data:`MARK` in its end record (the file
is not compacted, and lacks the 3-D figure), in the same write as the end record itself, so a
file whose compaction failed or was killed says so without being written again; the compacted
copy drops the mark, or says what it still lacks (the figure, when the scene could not be drawn).

Leftovers: a process killed while compacting leaves its temporary file (``.NAME.HEX.compacting``,
mode 0600, personal data). The compaction holds an exclusive ``flock`` on it from the moment it is
created until it is renamed or removed, so the lock is free exactly when its owner is gone (the
kernel drops a dead process's locks). :func:`remove_leftovers`, called when a recorder opens a
folder, removes every temporary there whose lock it can take and whose recording is beside it (a
temporary whose recording is gone may be the only copy left: it is kept, and ``logs list`` names
it). An empty temporary younger than :data:`LEFTOVER_GRACE_S` is kept too: its owner may have
created it and not locked it yet.
"""

from __future__ import annotations

import contextlib
import os
import time
import zlib
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO

from liftcli import fileio
from liftcli.errors import LiftError, RecordingError
from liftcli.recording.foxglove import (
    TOPIC_FIGURE_FRAME,
    TOPIC_FIGURE_SCENE,
    TOPIC_FIGURE_TF,
    SceneBuilder,
)
from liftcli.recording.leftovers import (  # noqa: F401 - the names compaction's users know
    MARK,
    NOT_COMPACTED,
    TEMPORARY_SUFFIX,
    Leftover,
    hold,
    leftovers,
    recording_of,
    remove_leftovers,
    temporary_path,
)
from liftcli.recording.mcapio import (
    ChannelInfo,
    RawMessage,
    Scan,
    SchemaInfo,
    register_channel,
    scan,
)
from liftcli.recording.schemas import TOPIC_EVENTS, TOPIC_LIMITS, TOPIC_TF

# 1 MiB: large enough that compression works and `rerun mcap convert` sees no chunk excess,
# small enough that a damaged chunk (a flipped byte on disk) costs under a minute of a lift.
CHUNK_SIZE_BYTES = 1024 * 1024
# Topics with a handful of messages per session, written in their own first chunk.
SPARSE_TOPICS = frozenset({TOPIC_EVENTS, TOPIC_LIMITS, TOPIC_FIGURE_FRAME, TOPIC_FIGURE_SCENE})
# zstd's lazy matcher with a 3-byte minimum match: the float-heavy payload packs 3 % tighter
# than at zstd's default level 3. The optimal parser (btopt, with the same tables) packed it
# 10 % tighter again, at 6 times the CPU: 90 ms of every lift's 0.9 s at --speed max, paid by
# every session of the test suite (2026-12-24, benchmarks/bench_recording_size.py).
ZSTD_PARAMETERS = {
    "strategy": 4,  # ZSTD_lazy
    "window_log": 18,
    "chain_log": 14,
    "hash_log": 14,
    "search_log": 1,
    "min_match": 3,
    "target_length": 16,
}


@dataclass(frozen=True)
class Compaction:
    path: Path
    ok: bool  # the file was replaced by its compacted form
    size_before_bytes: int
    size_after_bytes: int  # == size_before_bytes when not ok
    messages: int  # in the file now
    scene_messages: int  # the 3-D topics' share of them
    seconds: float
    problem: str = ""  # why the file was left as it was, or why it has no 3-D scene


def marked(end: dict[str, str]) -> dict[str, str]:
    """The end record of a crash-safe file that is about to be compacted: with :data:`MARK`,
    which stays if the compaction fails or is killed (see the module's docstring)."""
    return {**end, MARK: NOT_COMPACTED}


def _remarked(
    metadata: list[tuple[str, dict[str, str]]], note: str
) -> list[tuple[str, dict[str, str]]]:
    """The metadata of the compacted copy: a record with :data:`MARK` has it dropped or, with
    ``note`` (why there is no 3-D scene), saying so; a file without the mark gets none."""
    out = []
    for name, data in metadata:
        if MARK in data:
            data = {k: v for k, v in data.items() if k != MARK}
            if note:
                data[MARK] = f"compacted without the 3-D figure ({note})"
        out.append((name, data))
    return out


@contextlib.contextmanager
def _zstd_tuned() -> Iterator[None]:
    """mcap's writer compresses each chunk with ``zstandard.compress`` at zstd's default
    level and takes no setting; for the one final rewrite its module's ``zstandard`` is
    replaced by one that compresses with :data:`ZSTD_PARAMETERS`, and restored after. If a
    future mcap calls zstd in another way, this changes nothing (the file is then larger,
    never wrong)."""
    import mcap.writer as mcap_writer
    import zstandard

    if getattr(mcap_writer, "zstandard", None) is not zstandard:
        yield
        return

    class _Leveled:
        def __getattr__(self, name: str) -> Any:
            return getattr(zstandard, name)

        @staticmethod
        def compress(data: bytes) -> bytes:
            params = zstandard.ZstdCompressionParameters(**ZSTD_PARAMETERS)
            return bytes(zstandard.ZstdCompressor(compression_params=params).compress(data))

    mcap_writer.zstandard = _Leveled()  # type: ignore[assignment]
    try:
        yield
    finally:
        mcap_writer.zstandard = zstandard


def _write(
    fh: BinaryIO,
    library: str,
    profile: str,
    channels: dict[str, ChannelInfo],
    messages: list[RawMessage],
    metadata: list[tuple[str, dict[str, str]]],
) -> None:
    from mcap.writer import CompressionType, Writer

    with _zstd_tuned():
        writer = Writer(fh, chunk_size=CHUNK_SIZE_BYTES, compression=CompressionType.ZSTD)
        writer.start(profile=profile, library=library)
        schema_ids: dict[SchemaInfo, int] = {}
        channel_ids: dict[str, int] = {}
        for topic, ch in channels.items():
            channel_ids[topic] = register_channel(writer, ch, schema_ids)
        # the session's start before the messages, its end (and any later record) after them,
        # as the recorder wrote them: a copy cut short never claims an end it lacks
        for name, data in metadata[:1]:
            writer.add_metadata(name, data)
        add = writer.add_message
        # The sparse topics (events, limits, the figure's fixed geometry) in a chunk of their
        # own, first: `logs info` shows the events and then decompresses this small chunk only,
        # not the whole lift (bench_logs_info.py).
        sparse = [m for m in messages if m.topic in SPARSE_TOPICS]
        for m in sparse:
            add(channel_ids[m.topic], m.log_time_ns, m.data, m.publish_time_ns, m.sequence)
        if sparse:
            writer.flush()
        for m in messages:
            if m.topic not in SPARSE_TOPICS:
                add(channel_ids[m.topic], m.log_time_ns, m.data, m.publish_time_ns, m.sequence)
        writer.flush()  # the last chunk on disk before the end record (not after it)
        for name, data in metadata[1:]:
            writer.add_metadata(name, data)
        writer.finish()
        fh.flush()
        os.fsync(fh.fileno())


def verify(
    path: Path, counts: dict[str, int], metadata_names: list[str], library: str = ""
) -> None:
    """Read ``path`` back whole: raise :class:`RecordingError` unless it is complete, its
    summary agrees with its chunks, every chunk's CRC holds, and it holds exactly ``counts``
    messages per topic and the metadata records ``metadata_names``."""
    import struct

    import zstandard
    from mcap.reader import make_reader
    from mcap.records import Chunk, Metadata
    from mcap.stream_reader import StreamReader

    got: Counter[int] = Counter()
    names: list[str] = []
    with path.open("rb") as fh:
        summary = make_reader(fh).get_summary()
        if summary is None or summary.statistics is None:
            raise RecordingError(f"{path}: no summary")
        fh.seek(0)
        for record in StreamReader(fh, emit_chunks=True).records:
            if isinstance(record, Metadata):
                names.append(record.name)
            if not isinstance(record, Chunk):
                continue
            data = record.data
            if record.compression == "zstd":
                try:
                    data = zstandard.ZstdDecompressor().decompress(
                        data, max_output_size=record.uncompressed_size
                    )
                except zstandard.ZstdError as exc:
                    raise RecordingError(f"{path}: a chunk does not decompress ({exc})") from None
            elif record.compression:
                raise RecordingError(f"{path}: unexpected chunk compression {record.compression}")
            if len(data) != record.uncompressed_size or zlib.crc32(data) != record.uncompressed_crc:
                raise RecordingError(f"{path}: a chunk does not match its CRC")
            offset = 0
            while offset < len(data):
                opcode, length = struct.unpack_from("<BQ", data, offset)
                if opcode == 0x05:  # a message: its channel id is its first field
                    got[struct.unpack_from("<H", data, offset + 9)[0]] += 1
                offset += 9 + length
            if offset != len(data):
                raise RecordingError(f"{path}: a chunk's last record is cut off")
    topics = {cid: ch.topic for cid, ch in summary.channels.items()}
    by_topic = {topics[c]: n for c, n in got.items()}
    stats = {topics[c]: n for c, n in summary.statistics.channel_message_counts.items() if n}
    if by_topic != counts or stats != counts:
        raise RecordingError(
            f"{path}: reads back {by_topic} (summary {stats}) messages, not {counts}"
        )
    if sorted(names) != sorted(metadata_names):
        raise RecordingError(f"{path}: metadata {names} instead of {metadata_names}")


def compact(
    path: str | Path,
    expected_messages: int | None = None,
    *,
    scene: SceneBuilder | None = None,
    found: Scan | None = None,
) -> Compaction:
    """Rewrite the complete recording ``path`` with large chunks (and, with ``scene``, the
    3-D topics it draws from the file's contents); see the module's docstring. Never raises
    for what it finds in the file: a file it cannot compact is left as it was and the reason
    returned. ``found``: the file as its writer knows it wrote it (what :func:`scan` would
    read), so as not to read it again."""
    start = time.perf_counter()
    p = Path(path)
    try:
        size_before = p.stat().st_size
    except OSError as exc:
        return Compaction(p, False, 0, 0, 0, 0, 0.0, f"cannot read it: {fileio.reason(exc)}")

    def left(problem: str, n: int = 0) -> Compaction:
        took = time.perf_counter() - start
        return Compaction(p, False, size_before, size_before, n, 0, took, problem)

    if found is None or found.size_bytes != size_before:
        try:
            found = scan(p)
        except RecordingError as exc:
            return left(str(exc))
    refusal = _refusal(found, expected_messages)
    if refusal:
        return left(refusal, len(found.messages))
    channels, messages, added, note = _with_scene(found, scene)
    try:
        size_after = _rewrite(p, found, channels, messages, _remarked(found.metadata, note))
    except Exception as exc:  # whatever went wrong, the original stays
        why = fileio.reason(exc) if isinstance(exc, OSError) else _said(exc)
        return left(
            f"the compacted copy failed ({why}); the recording is kept as written",
            len(found.messages),
        )
    took = time.perf_counter() - start
    return Compaction(p, True, size_before, size_after, len(messages), len(added), took, note)


def _said(exc: BaseException) -> str:
    """An error as a message shows it: ours by their words, anyone else's with its type."""
    return str(exc) if isinstance(exc, LiftError) else repr(exc)


def _refusal(found: Scan, expected_messages: int | None) -> str:
    """Why a scanned file is not compacted ("" if it may be): only a complete file holding
    every message the recorder counted is rewritten."""
    if not found.complete:
        return f"the file is not complete ({found.problem})"
    if expected_messages is not None and len(found.messages) != expected_messages:
        return f"it holds {len(found.messages)} messages where {expected_messages} were recorded"
    return ""


def _with_scene(
    found: Scan, scene: SceneBuilder | None
) -> tuple[dict[str, ChannelInfo], list[RawMessage], list[RawMessage], str]:
    """The channels and messages to write, in time order: the file's, plus (with ``scene``)
    the 3-D topics; the scene's messages; and why there is no scene, if there is none."""
    channels = dict(found.channels)
    messages = list(found.messages)
    note = ""
    added: list[RawMessage] = []
    if scene is not None:
        try:
            extra_channels, added = scene(found)
        except Exception as exc:  # the scene is an extra: never lose the file to it
            note = f"no 3-D scene: {_said(exc)}"
        else:
            channels.update(extra_channels)
            messages = thinned_tf(messages, added) + added
    messages.sort(key=lambda m: m.log_time_ns)  # stable: equal times keep the file's order
    return channels, messages, added, note


def thinned_tf(messages: list[RawMessage], scene: list[RawMessage]) -> list[RawMessage]:
    """``messages`` with ``/tf`` kept only at the figure's instants (the times of its
    ``/figure/tf`` messages: 12.5 Hz and each posture) and at its first and last message.

    ``/tf`` is the chest holder's frame for Foxglove's 3-D panel, written with every state
    while recording: a copy of ``/state``'s x, y and alpha, which keeps every sample. At the
    control rate it was a quarter of a finished file (its MCAP index alone 16 bytes a message);
    at the figure's instants the holder's axes move with the figure's holder, interpolated
    between messages as the figure's frames are. The messages kept are the file's own."""
    instants = {m.log_time_ns for m in scene if m.topic == TOPIC_FIGURE_TF}
    tf = [i for i, m in enumerate(messages) if m.topic == TOPIC_TF]
    if not instants or not tf:
        return messages
    ends = {tf[0], tf[-1]}
    return [
        m
        for i, m in enumerate(messages)
        if m.topic != TOPIC_TF or m.log_time_ns in instants or i in ends
    ]


def _rewrite(
    p: Path,
    found: Scan,
    channels: dict[str, ChannelInfo],
    messages: list[RawMessage],
    metadata: list[tuple[str, dict[str, str]]],
) -> int:
    """Write the compacted copy beside ``p``, check it, and rename it over ``p``; its size.
    On any failure (or interruption) the copy is removed and ``p`` stays as it was. The copy
    is locked while it has its name (see the module's docstring)."""
    counts = dict(Counter(m.topic for m in messages))
    tmp = temporary_path(p)
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_CLOEXEC", 0)
    fd = os.open(tmp, flags, fileio.PRIVATE_MODE)
    try:
        hold(fd)
        with os.fdopen(fd, "wb", closefd=False) as fh:
            _write(fh, found.library, found.profile, channels, messages, metadata)
        verify(tmp, counts, [name for name, _ in metadata])
        size_after = tmp.stat().st_size
        os.replace(tmp, p)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)  # before the lock is let go: a free lock never guards a live copy
        raise
    finally:
        os.close(fd)
    # The rename is done: after a power cut the folder holds the crash-safe file or the
    # compacted one, both complete and fsync-ed, so a folder that cannot be fsync-ed is no
    # failure of the compaction.
    with contextlib.suppress(OSError):
        fileio.fsync_folder(p.parent)
    return size_after
