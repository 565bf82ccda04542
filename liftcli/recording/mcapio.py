"""Reading every complete record of an MCAP file, truncated or not, and writing one anew.

The ``mcap`` library reads complete files (summary, indexes) and streams records in order,
but a file cut off mid-record (a killed process, a full disk) ends its stream with an
exception and no way to tell what was whole. :func:`scan` walks the top-level records
itself: a record counts only if all of its bytes are in the file, and a chunk only if its
CRC matches; each record is then parsed by the library's own record classes. A file that ends
without its footer always says why (:attr:`Scan.problem`), wherever the cut fell: inside a
record, inside a record's header, or exactly between two records. Whatever the scan found can
be written back as a complete, indexed file with :func:`write_indexed`.
"""

from __future__ import annotations

import io
import struct
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from liftcli import fileio
from liftcli.errors import RecordingError

MAGIC = b"\x89MCAP0\r\n"
_PREFIX = struct.Struct("<BQ")  # opcode, record length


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
    complete: bool = False  # the footer and closing magic are there
    used_bytes: int = 0  # end of the last whole record
    problem: str = ""  # why the scan stopped early, if it did

    @property
    def dropped_bytes(self) -> int:
        return self.size_bytes - self.used_bytes if not self.complete else 0

    def metadata_named(self, name: str) -> dict[str, str] | None:
        found = None
        for n, data in self.metadata:
            if n == name:
                found = data
        return found


def scan(path: str | Path) -> Scan:
    """Every whole record of ``path``; raises RecordingError if it is not an MCAP file."""
    from mcap.exceptions import McapError
    from mcap.opcode import Opcode
    from mcap.records import Channel, Chunk, Footer, Header, Message, Metadata, Schema
    from mcap.stream_reader import StreamReader, breakup_chunk

    p = Path(path)
    data = read_recording(p)
    out = Scan(path=p, size_bytes=len(data), used_bytes=len(MAGIC))
    schemas: dict[int, SchemaInfo] = {}
    channels: dict[int, ChannelInfo] = {}

    def take(record: Any) -> None:
        if isinstance(record, Schema):
            schemas[record.id] = SchemaInfo(record.name, record.encoding, bytes(record.data))
        elif isinstance(record, Channel):
            info = ChannelInfo(
                record.topic,
                record.message_encoding,
                schemas.get(record.schema_id),
                dict(record.metadata),
            )
            channels[record.id] = info
            out.channels.setdefault(record.topic, info)
        elif isinstance(record, Message):
            ch = channels.get(record.channel_id)
            if ch is not None:
                out.messages.append(
                    RawMessage(
                        ch.topic,
                        record.sequence,
                        record.log_time,
                        record.publish_time,
                        bytes(record.data),
                    )
                )

    offset = len(MAGIC)
    while offset + _PREFIX.size <= len(data):
        opcode, length = _PREFIX.unpack_from(data, offset)
        end = offset + _PREFIX.size + length
        if end > len(data):
            out.problem = f"the last record ({length} bytes at offset {offset}) is cut off"
            break
        try:
            reader = StreamReader(io.BytesIO(data[offset:end]), skip_magic=True, emit_chunks=True)
            record = next(iter(reader.records))
            if isinstance(record, Chunk):
                for inner in breakup_chunk(record, validate_crc=True):
                    take(inner)
            elif isinstance(record, Header):
                out.library, out.profile = record.library, record.profile
            elif isinstance(record, Metadata):
                out.metadata.append((record.name, dict(record.metadata)))
            else:
                take(record)
        except (McapError, ValueError, struct.error, EOFError, StopIteration) as exc:
            out.problem = f"record at offset {offset} is damaged ({type(exc).__name__})"
            break
        out.used_bytes = end
        offset = end
        if opcode == Opcode.FOOTER or isinstance(record, Footer):
            out.complete = data[end : end + len(MAGIC)] == MAGIC
            if out.complete:
                out.used_bytes = end + len(MAGIC)
            else:
                out.problem = "the footer is there but the closing MCAP magic is not"
            break
    else:
        out.problem = out.problem or end_problem(len(data), offset)
    return out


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


def read_recording(path: Path) -> bytes:
    """The bytes of a recording; refused without reading it all if it is not a regular file or
    does not start with the MCAP magic (a huge file of garbage is not read whole)."""
    try:
        with fileio.open_regular(path) as fh:
            head = fh.read(len(MAGIC))
            if head != MAGIC:
                what = "an empty file" if not head else "no MCAP magic at the start"
                raise RecordingError(f"{path}: not an MCAP file ({what})")
            return head + fh.read()
    except fileio.FileAccessError as exc:
        raise RecordingError(str(exc)) from None
    except OSError as exc:
        if isinstance(exc, RecordingError):
            raise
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
    exists_message: str | None = None,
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
            exists_message=exists_message or f"{dest} already exists; choose another --out",
        ) as fh:
            writer = Writer(fh, compression=CompressionType.ZSTD)
            writer.start(profile=profile, library=library)
            schema_ids: dict[SchemaInfo, int] = {}
            channel_ids: dict[str, int] = {}
            for name, data in metadata:
                writer.add_metadata(name, data)
            for msg in messages:
                if msg.topic not in channel_ids:
                    ch = channels[msg.topic]
                    sid = 0
                    if ch.schema is not None:
                        if ch.schema not in schema_ids:
                            schema_ids[ch.schema] = writer.register_schema(
                                ch.schema.name, ch.schema.encoding, ch.schema.data
                            )
                        sid = schema_ids[ch.schema]
                    channel_ids[msg.topic] = writer.register_channel(
                        ch.topic, ch.message_encoding, sid, ch.metadata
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
        raise RecordingError(str(exc)) from None
    return count
