"""The MCAP format as liftcli reads and writes it: constants, records, the damage policy, the
recovery scan and the indexed writer.

This is the lowest layer of :mod:`liftcli.recording`; readers go through
:func:`liftcli.recording.reader.open_recording`. Here:

* the format's constants (:data:`MAGIC`, the opcodes, the record prefix), defined once;
* :func:`read_recording` and :func:`open_mcap`, which refuse anything but a regular file that
  starts with the MCAP magic, and :func:`damage_errors`, the one list of exceptions that mean
  "these bytes are damaged" (``mcap``, ``struct``, ``zstandard`` and ``lz4`` raise their own);
* :func:`scan`, the recovery scan: the ``mcap`` library streams records in order but a file cut
  off mid-record (a killed process, a full disk) ends its stream with an exception and no way to
  tell what was whole. :func:`scan` walks the top-level records itself: a record counts only if
  all of its bytes are in the file, and a chunk only if its CRC matches (a damaged chunk is
  skipped, and what follows it read: :class:`Skipped`); each record is then parsed by the
  library's own record classes. A file that ends without its footer always says
  why (:attr:`Scan.problem`), wherever the cut fell: inside a record, inside a record's header,
  or exactly between two records;
* :func:`write_indexed`: whatever a scan found, written back as a complete, indexed file.
"""

from __future__ import annotations

import io
import struct
import zlib
from collections.abc import Iterable
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import Any, BinaryIO

from liftcli import fileio
from liftcli.errors import RecordingError, Remedy

MAGIC = b"\x89MCAP0\r\n"
PREFIX = struct.Struct("<BQ")  # opcode, record length
_PREFIX = PREFIX  # the name the writer's branch knew
# a message record's fields before its data: channel id, sequence, log time, publish time
MESSAGE_FIELDS = struct.Struct("<HIQQ")
FOOTER = struct.Struct("<BQQQI")  # opcode, length, summary start, summary offsets start, CRC
# the record opcodes of the MCAP specification
(OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK, OP_MESSAGE_INDEX,
 OP_CHUNK_INDEX, OP_ATTACHMENT, OP_ATTACHMENT_INDEX, OP_STATISTICS, OP_METADATA,
 OP_METADATA_INDEX, OP_SUMMARY_OFFSET, OP_DATA_END) = range(1, 16)  # fmt: skip


@cache
def damage_errors() -> tuple[type[BaseException], ...]:
    """The exceptions that mean damaged bytes, whoever raises them: every reader of
    :mod:`liftcli.recording` catches exactly these, and lets anything else (a bug) through."""
    import zstandard
    from mcap.exceptions import McapError

    return (
        McapError,
        ValueError,  # also UnicodeDecodeError
        struct.error,
        EOFError,
        StopIteration,
        IndexError,
        zstandard.ZstdError,
        RuntimeError,  # lz4.frame's error on a corrupt frame
        OverflowError,  # a length too large for the platform
    )


CHUNK_HEADER = struct.Struct("<QQQII")  # start, end, uncompressed size, crc, compression length
# No chunk of a recording declares more (liftcli's hold 4 MiB at most): a larger declared size
# is a damaged field, never an allocation to attempt.
MAX_CHUNK_BYTES = 1 << 30


class ChunkFraming(ValueError):
    """A chunk record whose own lengths disagree with the record's: the record after it cannot
    be found by walking (a read resumes only where the file's index says a chunk starts)."""


class DamagedChunk(ValueError):
    """A chunk record that is framed right (its own lengths add up to the record's) but whose
    contents fail their check: a read may skip it (:class:`Skipped`)."""


def chunk_contents(data: bytes, body: int, end: int) -> tuple[int, int, bytes]:
    """The chunk record whose fields span ``data[body:end]``: its start and end times and its
    records, decompressed and checked. :class:`ChunkFraming` when its lengths disagree with
    the record's (the framing is damaged: what follows cannot be trusted); :class:`DamagedChunk`
    when only its contents are (a flipped byte in its data, its CRC, its sizes or its
    compression)."""
    p = _chunk_records_at(data, body, end)
    start_ns, end_ns, size, crc, _ = CHUNK_HEADER.unpack_from(data, body)
    records = data[p:end]
    if size > MAX_CHUNK_BYTES:
        raise DamagedChunk(f"the chunk declares {size} bytes")
    name = data[body + CHUNK_HEADER.size : p - 8]
    try:
        inner = decompress(name.decode(), records, size)
    except (*damage_errors(), MemoryError) as exc:  # type: ignore[misc]
        raise DamagedChunk(f"the chunk does not decompress ({type(exc).__name__})") from None
    if crc and zlib.crc32(inner) != crc:
        raise DamagedChunk("the chunk's CRC does not match its records")
    if not crc and len(inner) != size:
        raise DamagedChunk("the chunk's size does not match its records")
    # a size field flipped beside records whose CRC holds: the records are whole, and kept
    return start_ns, end_ns, inner


def _chunk_records_at(data: bytes, body: int, end: int) -> int:
    """Where the records of the chunk whose fields span ``data[body:end]`` begin;
    :class:`ChunkFraming` unless its compression name and records fill the record exactly."""
    if body + CHUNK_HEADER.size > end:
        raise ChunkFraming("the chunk's header overruns its record")
    clen = CHUNK_HEADER.unpack_from(data, body)[4]
    p = body + CHUNK_HEADER.size
    if p + clen + 8 > end:
        raise ChunkFraming("the chunk's compression name overruns its record")
    (dlen,) = struct.unpack_from("<Q", data, p + clen)
    if p + clen + 8 + dlen != end:
        raise ChunkFraming("the chunk's lengths disagree with its record's")
    return p + clen + 8


def decompress(compression: str, data: bytes, size: int) -> bytes:
    """A chunk's records, as ``mcap`` decompresses them (zstd, lz4 or none)."""
    if compression == "":
        return data
    if compression == "zstd":
        import zstandard

        declared = zstandard.frame_content_size(data)  # -1: the frame does not say
        if declared > size:  # a damaged frame header must not size the allocation
            raise ValueError(f"the zstd frame declares {declared} bytes, the chunk {size}")
        return bytes(_zstd().decompress(data, max_output_size=size))
    if compression == "lz4":
        import lz4.frame

        return bytes(lz4.frame.decompress(data))
    raise ValueError(f"unsupported chunk compression {compression!r}")


@cache
def _zstd() -> Any:
    import zstandard

    return zstandard.ZstdDecompressor()


@dataclass(frozen=True)
class SchemaInfo:
    name: str
    encoding: str
    data: bytes


@dataclass(frozen=True)
class ChannelInfo:
    topic: str
    message_encoding: str
    schema: SchemaInfo | None
    metadata: dict[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class RawMessage:
    topic: str
    sequence: int
    log_time_ns: int
    publish_time_ns: int
    data: bytes


def metadata_named(records: Iterable[tuple[str, dict[str, str]]], name: str) -> dict[str, str]:
    """The last metadata record called ``name``; ``{}`` if there is none (the one policy for
    absent metadata: an absent record reads as an empty one)."""
    found: dict[str, str] = {}
    for n, data in records:
        if n == name:
            found = data
    return found


@dataclass
class Scan:
    """What a file holds, in file order."""

    path: Path
    size_bytes: int
    library: str = ""
    profile: str = ""
    channels: dict[str, ChannelInfo] = field(default_factory=dict)  # by topic
    messages: list[RawMessage] = field(default_factory=list)
    metadata: list[tuple[str, dict[str, str]]] = field(default_factory=list)
    complete: bool = False  # the footer and closing magic are there, and nothing was damaged
    used_bytes: int = 0  # end of the last whole record
    problem: str = ""  # why the scan stopped early or skipped a chunk, if it did
    skipped: Skipped = field(default_factory=lambda: Skipped())  # damaged chunks passed over
    unnamed: int = 0  # messages of a channel no record defines (lost with a damaged chunk)
    unnamed_bytes: int = 0

    @property
    def dropped_bytes(self) -> int:
        if self.complete:
            return 0
        return self.size_bytes - self.used_bytes + self.skipped.total_bytes + self.unnamed_bytes

    def metadata_named(self, name: str) -> dict[str, str]:
        """The record called ``name``; ``{}`` if absent (see :meth:`has_metadata`)."""
        return metadata_named(self.metadata, name)

    def has_metadata(self, name: str) -> bool:
        return any(n == name for n, _ in self.metadata)


class _ScanState:
    """The schemas and channels seen so far, and the scan being filled."""

    def __init__(self, out: Scan) -> None:
        self.out = out
        self.schemas: dict[int, SchemaInfo] = {}
        self.channels: dict[int, ChannelInfo] = {}
        # messages by channel id, in file order: named once the whole file is walked, so that
        # a channel known only from the summary (its chunk was damaged) still names them
        self.messages: list[tuple[int, int, int, int, bytes]] = []

    def take(self, record: Any) -> None:
        from mcap.records import Channel, Header, Message, Metadata, Schema

        out = self.out
        if isinstance(record, Schema):
            self.schemas[record.id] = SchemaInfo(record.name, record.encoding, bytes(record.data))
        elif isinstance(record, Channel):
            info = ChannelInfo(
                record.topic,
                record.message_encoding,
                self.schemas.get(record.schema_id),
                dict(record.metadata),
            )
            self.channels[record.id] = info
            out.channels.setdefault(record.topic, info)
        elif isinstance(record, Message):
            self.messages.append((record.channel_id, record.sequence, record.log_time,
                                  record.publish_time, bytes(record.data)))  # fmt: skip
        elif isinstance(record, Header):
            out.library, out.profile = record.library, record.profile
        elif isinstance(record, Metadata):
            out.metadata.append((record.name, dict(record.metadata)))

    def named(self) -> list[RawMessage]:
        """Every message whose channel the file names, anywhere in it, in file order; the
        others (their channel's record was in a damaged chunk) are counted in the scan."""
        channels, out, named = self.channels, self.out, []
        for cid, seq, log_ns, pub_ns, data in self.messages:
            if cid in channels:
                named.append(RawMessage(channels[cid].topic, seq, log_ns, pub_ns, data))
            else:
                out.unnamed += 1
                out.unnamed_bytes += PREFIX.size + MESSAGE_FIELDS.size + len(data)
        return named


def _scan_record(state: _ScanState, data: bytes, offset: int, end: int) -> None:
    """Parse one whole top-level record: a chunk's records from its checked contents
    (:func:`chunk_contents`, as the columnar reader reads them), any other by ``mcap``."""
    from mcap.stream_reader import StreamReader

    def one(blob: bytes) -> Any:
        return next(iter(StreamReader(io.BytesIO(blob), skip_magic=True).records))

    if data[offset] != OP_CHUNK:
        state.take(one(data[offset:end]))
        return
    _, _, inner = chunk_contents(data, offset + PREFIX.size, end)
    at, n = 0, len(inner)
    while at < n:
        op, length = PREFIX.unpack_from(inner, at)
        body, stop = at + PREFIX.size, at + PREFIX.size + length
        if stop > n:
            raise DamagedChunk("a record overruns its chunk")
        if op == OP_MESSAGE:  # the bulk of a chunk: its fields by hand, as the spec lays them
            channel_id, seq, log_ns, pub_ns = MESSAGE_FIELDS.unpack_from(inner, body)
            data_at = body + MESSAGE_FIELDS.size
            state.messages.append((channel_id, seq, log_ns, pub_ns, inner[data_at:stop]))
        else:
            state.take(one(inner[at:stop]))
        at = stop


def scan(path: str | Path) -> Scan:
    """Every whole record of ``path`` (past a damaged chunk: :class:`Skipped`); raises
    RecordingError if it is not an MCAP file."""
    p = Path(path)
    data = read_recording(p)
    out = Scan(path=p, size_bytes=len(data), used_bytes=len(MAGIC))
    state = _ScanState(out)
    offset = len(MAGIC)
    stopped = ""
    while offset + PREFIX.size <= len(data):
        opcode, length = PREFIX.unpack_from(data, offset)
        end = offset + PREFIX.size + length
        if end > len(data):
            resumed = out.skipped.resumes(data, offset, RUNS_PAST)
            if resumed is None:
                stopped = cut_problem(length, offset)
                break
            out.used_bytes = offset = resumed
            continue
        try:
            if opcode in _KEPT:  # indexes and statistics are rebuilt, never needed: not parsed
                _scan_record(state, data, offset, end)
        except damage_errors() as exc:
            resumed = out.skipped.past_damage(data, opcode, offset, end, exc)
            if resumed is None:
                stopped = damaged_problem(offset, exc)
                break
            out.used_bytes = offset = resumed
            continue
        out.used_bytes = offset = end
        if opcode == OP_FOOTER:
            if data[end : end + len(MAGIC)] == MAGIC:
                out.used_bytes = end + len(MAGIC)
                out.complete = not out.skipped
            else:
                stopped = NO_CLOSING_MAGIC
            break
    else:
        stopped = end_problem(len(data), offset)
    out.messages = state.named()
    out.problem = out.skipped.problem(stopped)
    if out.unnamed:
        out.complete = False
        out.problem = unnamed_problem(out.problem, out.unnamed)
    return out


def unnamed_problem(problem: str, n: int) -> str:
    """``problem``, and the ``n`` messages a read could not name."""
    said = (
        f"{n} messages name a channel that no record of the file defines (its record was lost "
        "with the damage): they cannot be read"
    )
    return f"{problem}; {said}" if problem else said


_KEPT = (OP_HEADER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK, OP_METADATA)
NO_CLOSING_MAGIC = "the footer is there but the closing MCAP magic is not"


def cut_problem(length: int, offset: int) -> str:
    return f"the last record ({length} bytes at offset {offset}) is cut off"


DAMAGED = "is damaged"  # in a problem: the file is not cut short but has a bad record


def damage_reason(exc: BaseException) -> str:
    return str(exc) if isinstance(exc, ChunkFraming) else type(exc).__name__


def damaged_problem(offset: int, exc: BaseException) -> str:
    return f"record at offset {offset} {DAMAGED} ({damage_reason(exc)})"


def cut_or_damaged(problem: str) -> str:
    """What a read that stopped early says of the file: "damaged" (a record fails its check:
    a flipped byte) or "truncated" (it is cut short)."""
    return "damaged" if DAMAGED in problem or read_past_damage(problem) else "truncated"


SKIPPED = "skipped, the records after it read"  # in a problem: the read went on past the damage
RUNS_PAST = "its length runs past the file"  # why a record's bytes were skipped to the index's


@dataclass
class Skipped:
    """The damaged records a read passed over. A chunk whose record is whole (its length fits
    the file) but whose contents fail their check (a flipped byte: its CRC, its compression)
    loses only its own messages: the records after it are read, so one flipped byte costs the
    chunk's stretch of the session (a 50 ms chunk while recording, under a minute of a lift
    after the compaction), not the rest of the file. Past any other damaged record (one whose
    framing is damaged: a chunk whose lengths disagree, a length that runs past the file) the
    next record cannot be found by walking; the read resumes at the next chunk the file's own
    index names (:func:`chunk_starts`, checked to be a chunk framed right), and without an
    index (a killed session's file) it ends there."""

    chunks: list[tuple[int, int, str]] = field(default_factory=list)  # offset, bytes, error
    _starts: list[int] | None = field(default=None, repr=False)  # the index's, read once

    def __bool__(self) -> bool:
        return bool(self.chunks)

    @property
    def total_bytes(self) -> int:
        return sum(n for _, n, _ in self.chunks)

    def past_damage(
        self, data: bytes, opcode: int, offset: int, end: int, exc: BaseException
    ) -> int | None:
        """Where a read that found the record at ``offset`` damaged goes on (noted as
        skipped): past it, if it is a chunk framed right whose contents alone are damaged
        (:meth:`passes`); else where the file's index resumes it (:meth:`resumes`); None: the
        read ends here."""
        if self.passes(opcode, offset, end, exc):
            return end
        return self.resumes(data, offset, damage_reason(exc))

    def resumes(self, data: bytes, offset: int, why: str) -> int | None:
        """Where a read that met damage it cannot pass over at ``offset`` (a record whose
        framing is damaged, or whose length runs past the file) goes on: the next chunk the
        file's own index names, if the file has an index and that offset starts a chunk whose
        lengths add up (noted as skipped); None: the read ends here."""
        if self._starts is None:
            self._starts = chunk_starts(data)
        nxt = next((at for at in self._starts if at > offset), None)
        if nxt is None or not _framed_chunk(data, nxt):
            return None
        self.chunks.append((offset, nxt - offset, why))
        return nxt

    def passes(self, opcode: int, offset: int, end: int, exc: BaseException) -> bool:
        """Whether the read goes on past this damaged record (a chunk framed right, whose
        contents alone are damaged): noted if so."""
        if opcode != OP_CHUNK or not isinstance(exc, DamagedChunk):
            return False
        self.chunks.append((offset, end - offset, str(exc)))
        return True

    def problem(self, stopped: str) -> str:
        """The read's problem: the chunks it skipped, then why it stopped early, if it did."""
        if not self.chunks:
            return stopped
        offset, _, error = self.chunks[0]
        n_bytes = self.total_bytes
        if len(self.chunks) == 1:
            said = f"the record at offset {offset} {DAMAGED} ({error}): its {n_bytes} bytes"
        else:
            said = (
                f"{len(self.chunks)} records are damaged (the first at offset {offset}, "
                f"{error}): their {n_bytes} bytes"
            )
        said += f" {SKIPPED}"
        return f"{said}; {stopped}" if stopped else said


def chunk_starts(data: bytes) -> list[int]:
    """The chunk offsets the file's summary lists (its chunk indexes), in file order; [] for a
    file without a footer, or a summary that cannot be walked."""
    n = len(data)
    at = n - len(MAGIC) - FOOTER.size
    if at < len(MAGIC) or data[n - len(MAGIC) :] != MAGIC or data[at] != OP_FOOTER:
        return []
    _, _, summary_start, _, _ = FOOTER.unpack_from(data, at)
    starts, off = [], summary_start
    while len(MAGIC) <= off and off + PREFIX.size <= at:
        op, length = PREFIX.unpack_from(data, off)
        if off + PREFIX.size + length > at:
            break
        if op == OP_CHUNK_INDEX and length >= 24:  # start time, end time, chunk start offset
            (chunk_at,) = struct.unpack_from("<Q", data, off + PREFIX.size + 16)
            if len(MAGIC) <= chunk_at < summary_start:
                starts.append(chunk_at)
        off += PREFIX.size + length
    return sorted(starts)


def _framed_chunk(data: bytes, offset: int) -> bool:
    """Whether a chunk record starts at ``offset`` whose own lengths add up to its record's."""
    if offset + PREFIX.size > len(data) or data[offset] != OP_CHUNK:
        return False
    (length,) = struct.unpack_from("<Q", data, offset + 1)
    end = offset + PREFIX.size + length
    if end > len(data):
        return False
    try:
        _chunk_records_at(data, offset + PREFIX.size, end)
    except ChunkFraming:
        return False
    return True


def read_past_damage(problem: str) -> bool:
    """Whether a read with this problem went on past a damaged chunk (:class:`Skipped`)."""
    return SKIPPED in problem


def ended_by_damage(problem: str) -> bool:
    """Whether a read with this problem ended at a damaged record (not at a cut or the end)."""
    return DAMAGED in (problem.split(SKIPPED, 1)[1] if SKIPPED in problem else problem)


def end_problem(size_bytes: int, offset: int) -> str:
    """Why a file whose records stop at ``offset`` without a footer is incomplete."""
    if offset < size_bytes:
        return (
            f"the file ends inside a record's header ({size_bytes - offset} bytes at offset "
            f"{offset})"
        )
    return (
        f"the file ends after the record before offset {offset}, without its footer and "
        "summary: the writer did not finish it"
    )


def open_mcap(path: Path) -> BinaryIO:
    """``path`` opened for reading, its MCAP magic checked; refused without reading further if
    it is not a regular file or does not start with the magic (a huge file of garbage is not
    read). The one place a missing, unreadable or foreign file becomes a RecordingError."""
    try:
        fh = fileio.open_regular(path)
    except fileio.FileAccessError as exc:
        raise RecordingError(str(exc)) from None
    try:
        head = fh.read(len(MAGIC))
    except OSError as exc:
        fh.close()
        raise RecordingError(fileio.read_error(path, exc).args[0]) from None
    if head != MAGIC:
        fh.close()
        what = "an empty file" if not head else "no MCAP magic at the start"
        raise RecordingError(f"{path}: not an MCAP file ({what})")
    return fh


def read_recording(path: Path) -> bytes:
    """The bytes of a recording (see :func:`open_mcap` for what is refused)."""
    with open_mcap(path) as fh:
        try:
            return MAGIC + fh.read()
        except OSError as exc:
            raise RecordingError(fileio.read_error(path, exc).args[0]) from None


def write_indexed(
    dest: str | Path,
    channels: dict[str, ChannelInfo],
    messages: Iterable[RawMessage],
    metadata: Iterable[tuple[str, dict[str, str]]],
    *,
    library: str,
    profile: str = "",
    replace: bool = False,
    exists_message: fileio.ExistsMessage = None,
) -> int:
    """Write a complete, indexed MCAP file with :func:`liftcli.fileio.creating` (atomic, mode
    0600, never over an existing ``dest`` unless ``replace``).

    Returns the number of messages written. Raises :class:`RecordingError` if ``dest`` exists
    (``exists_message`` then says what to do) or cannot be written.
    """
    from mcap.writer import CompressionType, Writer

    dest = Path(dest)
    count = 0
    try:
        with fileio.creating(
            dest,
            force=replace,
            exists_message=exists_message
            or (f"{dest} already exists; ", Remedy("out", text="choose another {option}")),
        ) as fh:
            writer = Writer(fh, compression=CompressionType.ZSTD)
            writer.start(profile=profile, library=library)
            schema_ids: dict[SchemaInfo, int] = {}
            channel_ids: dict[str, int] = {}
            for name, data in metadata:
                writer.add_metadata(name, data)
            for msg in messages:
                if msg.topic not in channel_ids:
                    channel_ids[msg.topic] = register_channel(
                        writer, channels[msg.topic], schema_ids
                    )
                writer.add_message(
                    channel_ids[msg.topic],
                    log_time=msg.log_time_ns,
                    data=msg.data,
                    publish_time=msg.publish_time_ns,
                    sequence=msg.sequence,
                )
                count += 1
            writer.finish()
    except (fileio.OutputExistsError, fileio.FileAccessError) as exc:
        raise RecordingError(*exc.parts) from None  # the remedies stay for the CLI to spell
    return count


def register_channel(writer: Any, channel: ChannelInfo, schema_ids: dict[SchemaInfo, int]) -> int:
    """Register ``channel`` with an mcap ``Writer`` and return its id; its schema is registered
    once per writer (``schema_ids`` remembers the ones already written)."""
    sid = 0
    if channel.schema is not None:
        if channel.schema not in schema_ids:
            schema_ids[channel.schema] = writer.register_schema(
                channel.schema.name, channel.schema.encoding, channel.schema.data
            )
        sid = schema_ids[channel.schema]
    return int(
        writer.register_channel(channel.topic, channel.message_encoding, sid, channel.metadata)
    )
