"""A complete MCAP file read from its summary: what ``logs info`` and ``logs list`` show,
without reading the chunks.

A file written to its end has, before its footer, a summary section: the schemas and channels,
a statistics record (message count per channel, first and last log time), a metadata index
(where each metadata record is) and a chunk index per chunk (where it is, and where its
message index for each channel is). :func:`read_summary` reads the footer and that section
(its CRC checked), the header and the metadata records, and nothing else; :meth:`Summary.messages`
then reads only the chunks that hold a topic's messages (the few events), through their message
indexes. Anything that does not add up raises :class:`SummaryUnusable`, and the caller reads
the whole file instead (:mod:`liftcli.recording._columns`), which says what is wrong with it.
An internal module: read recordings with :func:`liftcli.recording.reader.open_recording`.
"""

from __future__ import annotations

import io
import os
import struct
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any, BinaryIO

from liftcli.recording.mcapio import (
    FOOTER,
    MAGIC,
    OP_CHANNEL,
    OP_CHUNK,
    OP_CHUNK_INDEX,
    OP_FOOTER,
    OP_HEADER,
    OP_MESSAGE,
    OP_MESSAGE_INDEX,
    OP_METADATA,
    OP_METADATA_INDEX,
    OP_SCHEMA,
    OP_STATISTICS,
    PREFIX,
    ChannelInfo,
    SchemaInfo,
    damage_errors,
    decompress,
)

_CHUNK_INDEX = struct.Struct("<QQQQI")  # start time, end time, chunk offset, length, map bytes
_CHUNK = struct.Struct("<QQQII")  # start, end, uncompressed size, crc, compression length
_MESSAGE = struct.Struct("<BQHIQQ")  # prefix, channel id, sequence, log time, publish time


class SummaryUnusable(Exception):
    """The summary is absent, or does not agree with the file: read the whole file."""


@dataclass(frozen=True)
class _ChunkRef:
    start: int  # offset of the chunk record
    length: int  # its whole length


@dataclass
class Summary:
    fh: BinaryIO
    size_bytes: int
    library: str = ""
    metadata: list[tuple[str, dict[str, str]]] = field(default_factory=list)
    channels: dict[int, ChannelInfo] = field(default_factory=dict)
    counts: dict[int, int] = field(default_factory=dict)  # by channel id
    span_ns: tuple[int, int] | None = None
    chunk_index_bodies: list[int] = field(default_factory=list)  # offsets in ``section``
    section: bytes = b""

    def topic_counts(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for cid, ch in self.channels.items():
            out[ch.topic] = out.get(ch.topic, 0) + self.counts.get(cid, 0)
        return out

    def messages(self, topic: str, fh: BinaryIO) -> list[tuple[int, bytes]]:
        """(log time ns, payload) of every message of ``topic``, in log-time order, read from
        ``fh`` (the file, opened again)."""
        self.fh = fh
        ids = {cid for cid, ch in self.channels.items() if ch.topic == topic}
        expected = sum(self.counts.get(cid, 0) for cid in ids)
        found: list[tuple[int, bytes]] = []
        if expected:
            try:
                for chunk, index_offsets in self._chunks(ids):
                    found += self._chunk_messages(chunk, index_offsets, ids)
            except damage_errors() as exc:
                raise SummaryUnusable(str(exc)) from None
        if len(found) != expected:
            raise SummaryUnusable(f"{topic}: {len(found)} messages where {expected} are counted")
        return sorted(found, key=lambda m: m[0])

    def _chunks(self, ids: set[int]) -> Iterator[tuple[_ChunkRef, list[int]]]:
        """The chunks holding messages of the channels ``ids``, with the offsets of their
        message indexes for those channels (one pass over the chunk indexes' maps)."""
        s = self.section
        head, entry = _CHUNK_INDEX.unpack_from, struct.iter_unpack
        for body in self.chunk_index_bodies:
            _, _, start, length, nbytes = head(s, body)
            p = body + _CHUNK_INDEX.size
            hits = [off for cid, off in entry("<HQ", s[p : p + nbytes]) if cid in ids]
            if hits:
                yield _ChunkRef(start, length), hits

    def _read(self, offset: int, length: int) -> bytes:
        if offset < len(MAGIC) or offset + length > self.size_bytes:
            raise ValueError(f"an index points outside the file ({offset})")
        self.fh.seek(offset)
        data = self.fh.read(length)
        if len(data) != length:
            raise ValueError("the file is shorter than its index says")
        return data

    def _chunk_messages(
        self, chunk: _ChunkRef, index_offsets: list[int], ids: set[int]
    ) -> list[tuple[int, bytes]]:
        record = self._read(chunk.start, chunk.length)
        op, length = PREFIX.unpack_from(record)
        if op != OP_CHUNK or PREFIX.size + length != chunk.length:
            raise ValueError(f"no chunk at offset {chunk.start}")
        _, _, size, crc, clen = _CHUNK.unpack_from(record, PREFIX.size)
        p = PREFIX.size + _CHUNK.size
        compression = record[p : p + clen].decode()
        (dlen,) = struct.unpack_from("<Q", record, p + clen)
        inner = decompress(compression, record[p + clen + 8 : p + clen + 8 + dlen], size)
        if len(inner) != size or (crc and zlib.crc32(inner) != crc):
            raise ValueError(f"chunk at offset {chunk.start}: CRC or size mismatch")
        out = []
        for at in index_offsets:
            head = self._read(at, PREFIX.size)
            op, length = PREFIX.unpack_from(head)
            if op != OP_MESSAGE_INDEX:
                raise ValueError(f"no message index at offset {at}")
            entries = self._read(at + PREFIX.size, length)
            (nbytes,) = struct.unpack_from("<I", entries, 2)
            for q in range(6, 6 + nbytes, 16):
                (offset,) = struct.unpack_from("<Q", entries, q + 8)
                op, mlen, cid, _, log_ns, _ = _MESSAGE.unpack_from(inner, offset)
                if op != OP_MESSAGE or cid not in ids or offset + 9 + mlen > len(inner):
                    raise ValueError(f"chunk at offset {chunk.start}: an index entry is wrong")
                out.append((log_ns, inner[offset + _MESSAGE.size : offset + 9 + mlen]))
        return out


def _footer(fh: BinaryIO, size: int) -> tuple[int, bytes]:
    """The summary's start and the bytes from there to the footer's CRC field (CRC checked)."""
    if size < len(MAGIC) * 2 + FOOTER.size:
        raise SummaryUnusable("too short for a footer")
    fh.seek(size - FOOTER.size - len(MAGIC))
    tail = fh.read(FOOTER.size + len(MAGIC))
    op, length, start, _, crc = FOOTER.unpack_from(tail)
    if tail[FOOTER.size :] != MAGIC or op != OP_FOOTER or length != FOOTER.size - PREFIX.size:
        raise SummaryUnusable("no footer")
    if start == 0 or not len(MAGIC) < start <= size - FOOTER.size - len(MAGIC):
        raise SummaryUnusable("no summary")
    fh.seek(start)
    section = fh.read(size - len(MAGIC) - 4 - start)
    if crc and zlib.crc32(section) != crc:
        raise SummaryUnusable("the summary's CRC does not match")
    return start, section


def _parse(op: int, payload: bytes) -> Any:
    from mcap.data_stream import ReadDataStream
    from mcap.records import Channel, Header, Metadata, MetadataIndex, Schema, Statistics

    cls: Any = {
        OP_SCHEMA: Schema,
        OP_CHANNEL: Channel,
        OP_STATISTICS: Statistics,
        OP_METADATA_INDEX: MetadataIndex,
        OP_METADATA: Metadata,
        OP_HEADER: Header,
    }
    return cls[op].read(ReadDataStream(io.BytesIO(payload)))  # fmt: skip


def _section(out: Summary, section: bytes) -> list[Any]:
    """The summary section's records: schemas, channels, statistics, indexes."""
    schemas: dict[int, SchemaInfo] = {}
    channels: list[Any] = []
    metadata_index: list[Any] = []
    statistics = None
    end = len(section) - FOOTER.size + 4  # the footer's CRC field is not in ``section``
    off = 0
    while off < end:
        op, length = PREFIX.unpack_from(section, off)
        body, off = off + PREFIX.size, off + PREFIX.size + length
        if off > end:
            raise ValueError("a summary record overruns the summary")
        if op == OP_CHUNK_INDEX:
            out.chunk_index_bodies.append(body)
        elif op in (OP_SCHEMA, OP_CHANNEL, OP_STATISTICS, OP_METADATA_INDEX):
            rec = _parse(op, section[body:off])
            if op == OP_SCHEMA:
                schemas[rec.id] = SchemaInfo(rec.name, rec.encoding, bytes(rec.data))
            elif op == OP_CHANNEL:
                channels.append(rec)
            elif op == OP_STATISTICS:
                statistics = rec
            else:
                metadata_index.append(rec)
    if statistics is None:
        raise SummaryUnusable("no statistics in the summary")
    for c in channels:
        schema = schemas.get(c.schema_id)
        if c.schema_id and schema is None:
            raise SummaryUnusable(f"channel {c.topic}: its schema is not in the summary")
        out.channels[c.id] = ChannelInfo(c.topic, c.message_encoding, schema, dict(c.metadata))
    out.counts = dict(statistics.channel_message_counts)
    if statistics.message_count:
        out.span_ns = (statistics.message_start_time, statistics.message_end_time)
    if len(metadata_index) != statistics.metadata_count:
        raise SummaryUnusable("the metadata index does not list every metadata record")
    return metadata_index


def read_summary(fh: BinaryIO) -> Summary:
    """The summary of the open MCAP file ``fh`` (magic checked), with its header and metadata;
    :class:`SummaryUnusable` if it has none or it does not add up."""
    size = os.fstat(fh.fileno()).st_size
    out = Summary(fh, size)
    try:
        start, section = _footer(fh, size)
        out.section = section
        for index in _section(out, section):
            record = out._read(index.offset, index.length)
            op, length = PREFIX.unpack_from(record)
            if op != OP_METADATA or PREFIX.size + length != index.length:
                raise ValueError(f"no metadata record at offset {index.offset}")
            m = _parse(op, record[PREFIX.size :])
            out.metadata.append((m.name, dict(m.metadata)))
        head = out._read(len(MAGIC), PREFIX.size)
        op, length = PREFIX.unpack_from(head)
        if op != OP_HEADER or len(MAGIC) + PREFIX.size + length > start:
            raise ValueError("no header record")
        out.library = _parse(op, out._read(len(MAGIC) + PREFIX.size, length)).library
    except damage_errors() as exc:
        raise SummaryUnusable(str(exc)) from None
    return out
