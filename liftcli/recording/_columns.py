"""The fast columnar read of an MCAP file: every message of a topic as numpy columns.

Why not the ``mcap`` package's readers alone: they parse every record in Python, about 20 us
per message, and a 10-minute session at 100 Hz holds 180 000 messages (3-4 s before anything
is drawn; the replay budget is 3 s). Here:

1. the top-level records are walked with ``struct`` (a few per chunk); each chunk is
   decompressed once (zstd or lz4, as ``mcap`` does), its CRC checked, and the chunks are
   joined into one buffer;
2. the message index records that ``mcap``'s writer puts after each chunk give every message's
   offset; one vectorised pass reads the records' headers and checks that each chunk holds
   exactly the indexed messages. A chunk without an index, or holding anything else (the
   schema and channel records, usually in the first chunk), is walked record by record;
   ``mcap``'s own record classes parse the schemas, channels and metadata;
3. messages are decoded with the schema stored in the file (:mod:`liftcli.recording.reader`,
   with :mod:`liftcli.recording._wire` for flat messages of scalar fields).

Like the recovery scan (:func:`liftcli.recording.mcapio.scan`), a truncated file gives every
whole record before the cut, a damaged chunk is skipped and the records after it read, any
other damaged record ends the read (the same :func:`~liftcli.recording.mcapio.damage_errors`
and :class:`~liftcli.recording.mcapio.Skipped`), and a file without its footer always says why
(``problem``). An internal module: read recordings with
:func:`liftcli.recording.reader.open_recording`.
"""

from __future__ import annotations

import io
import struct
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from liftcli.recording.mcapio import (
    CHUNK_HEADER,
    MAGIC,
    NO_CLOSING_MAGIC,
    OP_CHANNEL,
    OP_CHUNK,
    OP_FOOTER,
    OP_HEADER,
    OP_MESSAGE,
    OP_MESSAGE_INDEX,
    OP_METADATA,
    OP_SCHEMA,
    PREFIX,
    RUNS_PAST,
    ChannelInfo,
    SchemaInfo,
    Skipped,
    chunk_contents,
    cut_problem,
    damage_errors,
    damaged_problem,
    end_problem,
    metadata_named,
    unnamed_problem,
)

MESSAGE_HEADER = 22  # channel id u16, sequence u32, log time u64, publish time u64

IntArray = npt.NDArray[np.int64]


@dataclass
class TopicMessages:
    """Where one topic's messages are in :attr:`Contents.buffer`, in log-time order."""

    topic: str
    channel: ChannelInfo
    log_ns: IntArray
    starts: IntArray  # payload offsets
    lengths: IntArray  # payload sizes


@dataclass
class Contents:
    complete: bool = False  # the footer and the closing magic are there
    problem: str = ""  # why reading stopped early, if it did
    library: str = ""
    metadata: list[tuple[str, dict[str, str]]] = field(default_factory=list)
    span_ns: tuple[int, int] | None = None  # first and last message log time
    buffer: npt.NDArray[np.uint8] = field(default_factory=lambda: np.zeros(0, np.uint8))
    channels: dict[str, ChannelInfo] = field(default_factory=dict)  # by topic, first one
    topics: dict[str, TopicMessages] = field(default_factory=dict)

    def metadata_named(self, name: str) -> dict[str, str]:
        return metadata_named(self.metadata, name)

    def payload(self, msgs: TopicMessages, i: int) -> bytes:
        s = int(msgs.starts[i])
        return self.buffer[s : s + int(msgs.lengths[i])].tobytes()


def parse_record(op: int, payload: bytes) -> Any:
    """One schema, channel, metadata or header record, parsed by ``mcap``'s own class."""
    from mcap.data_stream import ReadDataStream
    from mcap.records import Channel, Header, Metadata, Schema

    cls: Any = {OP_SCHEMA: Schema, OP_CHANNEL: Channel, OP_METADATA: Metadata, OP_HEADER: Header}
    return cls[op].read(ReadDataStream(io.BytesIO(payload)))


def _u64_at(buf: npt.NDArray[np.uint8], offsets: IntArray) -> npt.NDArray[np.uint64]:
    """Little-endian u64 at each offset."""
    raw = buf[offsets[:, None] + np.arange(8)]
    return np.ascontiguousarray(raw).view("<u8").ravel()


class _Walk:
    """What the walk over the top-level records has found so far."""

    def __init__(self, data: bytes, messages: bool) -> None:
        self.data = data
        self.messages = messages  # False: metadata and time span only, no chunk decompressed
        self.out = Contents()
        self.parts: list[bytes] = []  # the chunks' records (and loose messages), joined later
        self.chunk_base: list[int] = []
        self.chunk_size: list[int] = []
        self.indexed: list[bool] = []
        self.loose: list[int] = []  # parts (by number) to walk record by record
        self.idx_records: list[tuple[int, int, int]] = []  # message index: body, length, part
        self.schemas: dict[int, Any] = {}  # mcap.records.Schema by id
        self.channels: dict[int, Any] = {}  # mcap.records.Channel by id
        self.base = 0
        self.current = -1  # the part whose message indexes follow
        self.lo: int | None = None
        self.hi: int | None = None

    def time(self, start_ns: int, end_ns: int) -> None:
        self.lo = start_ns if self.lo is None else min(self.lo, start_ns)
        self.hi = end_ns if self.hi is None else max(self.hi, end_ns)

    def add_part(self, blob: bytes, walk: bool) -> int:
        self.parts.append(blob)
        self.chunk_base.append(self.base)
        self.chunk_size.append(len(blob))
        self.indexed.append(False)
        if walk:
            self.loose.append(len(self.chunk_base) - 1)
        self.base += len(blob)
        return len(self.chunk_base) - 1

    def chunk(self, body: int, end: int) -> None:
        if not self.messages:
            start_ns, end_ns, *_ = CHUNK_HEADER.unpack_from(self.data, body)
            self.time(start_ns, end_ns)
            return
        start_ns, end_ns, inner = chunk_contents(self.data, body, end)  # as the scan checks
        self.time(start_ns, end_ns)
        self.current = self.add_part(inner, walk=False)

    def record(self, op: int, off: int, body: int, end: int) -> None:
        """One whole top-level record other than the footer."""
        if op == OP_CHUNK:
            self.chunk(body, end)
            return
        if op == OP_MESSAGE_INDEX:
            if self.messages and self.current >= 0:
                # channel id u16, entries' byte length u32, entries (log time, offset) u64
                self.idx_records.append((body, end - body, self.current))
                self.indexed[self.current] = True
            return
        self.current = -1
        if op in (OP_METADATA, OP_SCHEMA, OP_CHANNEL, OP_HEADER):
            self.parsed(op, parse_record(op, self.data[body:end]))
        elif op == OP_MESSAGE:
            (log_ns,) = struct.unpack_from("<Q", self.data, body + 6)
            self.time(log_ns, log_ns)
            if self.messages:
                self.add_part(self.data[off:end], walk=True)

    def parsed(self, op: int, rec: Any) -> None:
        if op == OP_METADATA:
            self.out.metadata.append((rec.name, dict(rec.metadata)))
        elif op == OP_SCHEMA:
            self.schemas[rec.id] = rec
        elif op == OP_CHANNEL:
            self.channels[rec.id] = rec
        else:
            self.out.library = rec.library


def _walk_top(data: bytes, messages: bool) -> _Walk:
    """Every whole top-level record up to the footer or the cut; past damage where
    :class:`~liftcli.recording.mcapio.Skipped` says it goes on."""
    w = _Walk(data, messages)
    out = w.out
    off, n = len(MAGIC), len(data)
    skipped, stopped = Skipped(), ""
    while off + PREFIX.size <= n:
        op, length = PREFIX.unpack_from(data, off)
        body, end = off + PREFIX.size, off + PREFIX.size + length
        if end > n:
            resumed = skipped.resumes(data, off, RUNS_PAST)
            if resumed is None:
                stopped = cut_problem(length, off)
                break
            off, w.current = resumed, -1
            continue
        if op == OP_FOOTER:
            out.complete = data[end : end + len(MAGIC)] == MAGIC and not skipped
            stopped = "" if data[end : end + len(MAGIC)] == MAGIC else NO_CLOSING_MAGIC
            break
        try:
            w.record(op, off, body, end)
        except damage_errors() as exc:
            w.current = -1  # the skipped chunk's message indexes point into nothing read
            resumed = skipped.past_damage(data, op, off, end, exc)
            if resumed is None:
                stopped = damaged_problem(off, exc)
                break
            off = resumed
            continue
        off = end
    else:
        stopped = end_problem(n, off)
    out.problem = skipped.problem(stopped)
    out.span_ns = None if w.lo is None or w.hi is None else (int(w.lo), int(w.hi))
    return w


def _index_entries(w: _Walk) -> tuple[IntArray, IntArray, IntArray]:
    """Every message index entry at once: record offset in the joined buffer, channel, part."""
    if not w.idx_records:
        empty = np.zeros(0, np.int64)
        return empty, empty, empty
    raw = np.frombuffer(w.data, np.uint8)
    body, length, chunk = (np.array(col, np.int64) for col in zip(*w.idx_records, strict=True))
    channel = raw[body].astype(np.int64) | (raw[body + 1].astype(np.int64) << 8)
    nbytes = np.ascontiguousarray(raw[body[:, None] + 2 + np.arange(4)]).view("<u4").ravel()
    count = nbytes.astype(np.int64) // 16
    if (6 + 16 * count > length).any():
        raise ValueError("a message index overruns its record")
    total = int(count.sum())
    first = np.repeat(body + 6, count)
    within = np.arange(total) - np.repeat(np.cumsum(count) - count, count)
    offsets = _u64_at(raw, first + 16 * within + 8).astype(np.int64)
    which = np.repeat(chunk, count)
    return offsets + np.array(w.chunk_base, np.int64)[which], np.repeat(channel, count), which


def _indexed_messages(w: _Walk, buf: npt.NDArray[np.uint8]) -> tuple[IntArray, IntArray, Any]:
    """The messages the indexes locate, in the parts whose indexes hold exactly their
    records; and which parts (``ok``) those are: the others are walked."""
    nchunks = len(w.chunk_base)
    ok = np.array(w.indexed, dtype=bool)
    try:
        rec_off, rec_chan, rec_chunk = _index_entries(w)
    except (ValueError, IndexError):  # a damaged index: walk every chunk instead
        empty = np.zeros(0, np.int64)
        return empty, empty, np.zeros(nchunks, bool)
    if len(rec_off) == 0:
        return rec_off, rec_chan, ok
    sizes_b = np.array(w.chunk_size, np.int64)
    lo_b = np.array(w.chunk_base, np.int64)[rec_chunk]
    inside = (rec_off >= lo_b) & (rec_off + 9 + MESSAGE_HEADER <= lo_b + sizes_b[rec_chunk])
    ok[np.unique(rec_chunk[~inside])] = False
    rec_off, rec_chan, rec_chunk = rec_off[inside], rec_chan[inside], rec_chunk[inside]
    is_msg = buf[rec_off] == OP_MESSAGE
    # the channel is the message record's own (the index, which has no CRC, only points at it)
    own = buf[rec_off + 9].astype(np.int64) | (buf[rec_off + 10].astype(np.int64) << 8)
    wrong = ~is_msg | (own != rec_chan)
    sizes = 9 + _u64_at(buf, rec_off + 1).astype(np.float64)
    per_chunk = np.bincount(rec_chunk, weights=sizes, minlength=nchunks)
    bad = np.bincount(rec_chunk, weights=wrong.astype(float), minlength=nchunks) > 0
    ok &= (per_chunk == sizes_b.astype(np.float64)) & ~bad
    keep = ok[rec_chunk]
    return rec_off[keep], rec_chan[keep], ok


def _walked_messages(w: _Walk, ok: Any) -> tuple[list[int], list[int]]:
    """Record by record through the parts no index covers: messages, schemas, channels."""
    offs: list[int] = []
    chans: list[int] = []
    for c in sorted(set(w.loose) | {i for i in range(len(w.chunk_base)) if not ok[i]}):
        b0, blob = w.chunk_base[c], w.parts[c]
        i = 0
        while i + PREFIX.size <= len(blob):
            op, length = PREFIX.unpack_from(blob, i)
            body, end = i + PREFIX.size, i + PREFIX.size + length
            if end > len(blob):
                w.out.problem = w.out.problem or f"a record overruns chunk {c}"
                break
            if op == OP_MESSAGE:
                (channel_id,) = struct.unpack_from("<H", blob, body)
                offs.append(b0 + i)
                chans.append(channel_id)
            elif op in (OP_SCHEMA, OP_CHANNEL):
                w.parsed(op, parse_record(op, blob[body:end]))
            i = end
    return offs, chans


def _channel_infos(w: _Walk) -> dict[int, ChannelInfo]:
    def schema(sid: int) -> SchemaInfo | None:
        s = w.schemas.get(sid)
        return None if s is None else SchemaInfo(s.name, s.encoding, bytes(s.data))

    return {
        cid: ChannelInfo(c.topic, c.message_encoding, schema(c.schema_id), dict(c.metadata))
        for cid, c in w.channels.items()
    }


def _topics(
    buf: npt.NDArray[np.uint8], infos: dict[int, ChannelInfo], offs: IntArray, chans: IntArray
) -> dict[str, TopicMessages]:
    """Each topic's messages in log-time order (a topic may have several channels)."""
    out: dict[str, TopicMessages] = {}
    for topic in dict.fromkeys(ch.topic for ch in infos.values()):
        ids = [cid for cid, ch in infos.items() if ch.topic == topic]
        starts = offs[np.isin(chans, ids)]
        if len(starts):
            rec_len = _u64_at(buf, starts + 1).astype(np.int64)
            log_ns = _u64_at(buf, starts + 9 + 6).astype(np.int64)
        else:
            rec_len = log_ns = np.zeros(0, np.int64)
        order = np.argsort(log_ns, kind="stable")
        out[topic] = TopicMessages(
            topic=topic,
            channel=infos[ids[0]],
            log_ns=log_ns[order],
            starts=(starts + 9 + MESSAGE_HEADER)[order],
            lengths=(rec_len - MESSAGE_HEADER)[order],
        )
    return out


def read_contents(data: bytes, messages: bool = True) -> Contents:
    """The metadata of the MCAP bytes ``data`` and the messages of every topic; ``messages``
    False reads the metadata and the messages' time span only (no chunk is decompressed)."""
    w = _walk_top(data, messages)
    out = w.out
    if not messages:
        infos = _channel_infos(w)
        out.channels = {ch.topic: ch for ch in reversed(infos.values())}
        return out
    buf = np.frombuffer(b"".join(w.parts), np.uint8)
    out.buffer = buf
    rec_off, rec_chan, ok = _indexed_messages(w, buf)
    slow_off, slow_chan = _walked_messages(w, ok)
    all_off = np.concatenate([rec_off, np.array(slow_off, np.int64)])
    all_chan = np.concatenate([rec_chan, np.array(slow_chan, np.int64)])
    infos = _channel_infos(w)
    out.channels = {ch.topic: ch for ch in reversed(infos.values())}
    out.topics = _topics(buf, infos, all_off, all_chan)
    unnamed = int(np.count_nonzero(~np.isin(all_chan, list(infos))))
    if unnamed:  # as the recovery scan says it
        out.complete = False
        out.problem = unnamed_problem(out.problem, unnamed)
    return out
