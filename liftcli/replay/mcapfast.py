"""The messages of chosen topics of an MCAP file as numpy columns, fast.

Why not the ``mcap`` package's readers alone: they parse every record in Python, about 20 us
per message, and a 10-minute session at 100 Hz holds 180 000 messages (3-4 s before anything
is drawn; the replay budget is 3 s). Here:

1. the top-level records are walked with ``struct`` (a few per chunk); each chunk is
   decompressed once (zstd or lz4, as ``mcap`` does) and the chunks are joined into one buffer;
2. the message index records that ``mcap``'s writer puts after each chunk give every message's
   offset; one vectorised pass reads the records' headers and checks that each chunk holds
   exactly the indexed messages. A chunk without an index, or holding anything else (the
   schema and channel records, usually in the first chunk), is walked record by record;
   ``mcap``'s own record classes parse the schemas, channels and metadata;
3. messages are decoded with the schema stored in the file: for flat messages of scalar
   fields (liftcli's ``Setpoint`` and ``State``) by a vectorised reading of the Protobuf wire
   format across all messages at once (:func:`decode_columns`), otherwise, or if anything
   looks wrong, message by message with ``protobuf`` itself.

Like :func:`liftcli.recording.mcapio.scan`, a truncated file gives every whole record before
the cut, reading stops at the first damaged record, and a file without its footer always says
why (``problem``). ``tests/test_replay_session.py`` checks this reader against
``liftcli.recording`` and the vectorised decoder against ``protobuf`` on random messages.
"""

from __future__ import annotations

import io
import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from liftcli.errors import InputError

MAGIC = b"\x89MCAP0\r\n"
_PREFIX = struct.Struct("<BQ")  # opcode, record length
_CHUNK = struct.Struct("<QQQII")  # start, end, uncompressed size, crc, compression length
_MESSAGE_HEADER = 22  # channel id u16, sequence u32, log time u64, publish time u64
OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK, OP_MESSAGE_INDEX = 2, 3, 4, 5, 6, 7
OP_METADATA = 12

IntArray = npt.NDArray[np.int64]


@dataclass
class TopicMessages:
    """Where one topic's messages are in :attr:`McapContents.buffer`, in log-time order."""

    topic: str
    channel: Any  # mcap.records.Channel
    schema: Any  # mcap.records.Schema or None
    log_ns: IntArray
    starts: IntArray  # payload offsets
    lengths: IntArray  # payload sizes


@dataclass
class McapContents:
    complete: bool = False  # the footer and the closing magic are there
    problem: str = ""  # why reading stopped early, if it did
    metadata: list[tuple[str, dict[str, str]]] = field(default_factory=list)
    span_ns: tuple[int, int] | None = None  # first and last message log time
    buffer: npt.NDArray[np.uint8] = field(default_factory=lambda: np.zeros(0, np.uint8))
    topics: dict[str, TopicMessages] = field(default_factory=dict)

    def metadata_named(self, name: str) -> dict[str, str]:
        found: dict[str, str] = {}
        for n, d in self.metadata:
            if n == name:
                found = d
        return found

    def payload(self, msgs: TopicMessages, i: int) -> bytes:
        s = int(msgs.starts[i])
        return self.buffer[s : s + int(msgs.lengths[i])].tobytes()


def _record(op: int, payload: bytes) -> Any:
    from mcap.data_stream import ReadDataStream
    from mcap.records import Channel, Metadata, Schema

    cls: Any = {OP_SCHEMA: Schema, OP_CHANNEL: Channel, OP_METADATA: Metadata}[op]
    return cls.read(ReadDataStream(io.BytesIO(payload)))


class _Decompressor:
    def __init__(self) -> None:
        self._zstd: Any = None

    def __call__(self, compression: str, data: bytes, size: int) -> bytes:
        if compression == "":
            return data
        if compression == "zstd":
            if self._zstd is None:
                import zstandard

                self._zstd = zstandard.ZstdDecompressor()
            return bytes(self._zstd.decompress(data, max_output_size=size))
        if compression == "lz4":
            import lz4.frame

            return bytes(lz4.frame.decompress(data))
        raise ValueError(f"unsupported chunk compression {compression!r}")


def _u64_at(buf: npt.NDArray[np.uint8], offsets: IntArray) -> npt.NDArray[np.uint64]:
    """Little-endian u64 at each offset."""
    raw = buf[offsets[:, None] + np.arange(8)]
    return np.ascontiguousarray(raw).view("<u8").ravel()


def _index_entries(
    data: bytes, records: list[tuple[int, int, int]], chunk_base: list[int]
) -> tuple[IntArray, IntArray, IntArray]:
    """Every message index entry at once: record offset in the joined buffer, channel, chunk."""
    if not records:
        empty = np.zeros(0, np.int64)
        return empty, empty, empty
    raw = np.frombuffer(data, np.uint8)
    body, length, chunk = (np.array(col, np.int64) for col in zip(*records, strict=True))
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
    return offsets + np.array(chunk_base, np.int64)[which], np.repeat(channel, count), which


def read_mcap(path: Path, topics: tuple[str, ...], messages: bool = True) -> McapContents:
    """The metadata of ``path`` and the messages of ``topics``; ``messages`` False reads the
    metadata and the messages' time span only (no chunk is decompressed)."""
    from liftcli.recording.mcapio import end_problem, read_recording

    data = read_recording(path)  # refuses a folder, a FIFO, a file without the magic
    out = McapContents()
    decompress = _Decompressor()
    parts: list[bytes] = []
    chunk_base: list[int] = []
    chunk_size: list[int] = []
    indexed: list[bool] = []
    loose: list[int] = []  # chunks (by number) to walk record by record
    idx_records: list[tuple[int, int, int]] = []  # message index: body offset, length, chunk
    schemas: dict[int, Any] = {}
    channels: dict[int, Any] = {}
    base = 0
    lo = hi = None

    def add_part(blob: bytes, walk: bool) -> int:
        nonlocal base
        parts.append(blob)
        chunk_base.append(base)
        chunk_size.append(len(blob))
        indexed.append(False)
        if walk:
            loose.append(len(chunk_base) - 1)
        base += len(blob)
        return len(chunk_base) - 1

    off, n = len(MAGIC), len(data)
    current = -1
    while off + _PREFIX.size <= n:
        op, length = _PREFIX.unpack_from(data, off)
        body, end = off + _PREFIX.size, off + _PREFIX.size + length
        if end > n:
            out.problem = f"the last record ({length} bytes at offset {off}) is cut off"
            break
        try:
            if op == OP_CHUNK:
                start_ns, end_ns, size, crc, clen = _CHUNK.unpack_from(data, body)
                lo = start_ns if lo is None else min(lo, start_ns)
                hi = end_ns if hi is None else max(hi, end_ns)
                if messages:
                    p = body + _CHUNK.size
                    compression = data[p : p + clen].decode()
                    (dlen,) = struct.unpack_from("<Q", data, p + clen)
                    if p + clen + 8 + dlen > end:
                        raise ValueError("chunk data overruns its record")
                    inner = decompress(compression, data[p + clen + 8 : p + clen + 8 + dlen], size)
                    if len(inner) != size or (crc and zlib.crc32(inner) != crc):
                        raise ValueError("chunk CRC or size mismatch")
                    current = add_part(inner, walk=False)
            elif op == OP_MESSAGE_INDEX:
                if messages and current >= 0:
                    # channel id u16, entries' byte length u32, entries (log time, offset) u64
                    idx_records.append((body, length, current))
                    indexed[current] = True
            elif op == OP_METADATA:
                m = _record(op, data[body:end])
                out.metadata.append((m.name, dict(m.metadata)))
            elif op == OP_SCHEMA:
                s = _record(op, data[body:end])
                schemas[s.id] = s
            elif op == OP_CHANNEL:
                c = _record(op, data[body:end])
                channels[c.id] = c
            elif op == OP_MESSAGE:
                (log_ns,) = struct.unpack_from("<Q", data, body + 6)
                lo = log_ns if lo is None else min(lo, log_ns)
                hi = log_ns if hi is None else max(hi, log_ns)
                if messages:
                    add_part(data[off:end], walk=True)
                current = -1
            elif op == OP_FOOTER:
                out.complete = data[end : end + len(MAGIC)] == MAGIC
                if not out.complete:
                    out.problem = "the footer is there but the closing MCAP magic is not"
                break
            if op not in (OP_CHUNK, OP_MESSAGE_INDEX):
                current = -1
        except (ValueError, struct.error, EOFError, UnicodeDecodeError) as exc:
            out.problem = f"record at offset {off} is damaged ({exc})"
            break
        except Exception as exc:  # zstandard and lz4 raise their own types on corrupt data
            if type(exc).__module__.split(".")[0] in ("zstandard", "lz4", "mcap", "_zstd"):
                out.problem = f"record at offset {off} is damaged ({type(exc).__name__})"
                break
            raise
        off = end
    else:
        out.problem = out.problem or end_problem(n, off)
    out.span_ns = None if lo is None or hi is None else (int(lo), int(hi))
    if not messages:
        return out

    buf = np.frombuffer(b"".join(parts), np.uint8)
    out.buffer = buf
    nchunks = len(chunk_base)
    ok = np.array(indexed, dtype=bool)
    try:
        rec_off, rec_chan, rec_chunk = _index_entries(data, idx_records, chunk_base)
    except (ValueError, IndexError):  # a damaged index: walk every chunk instead
        rec_off = rec_chan = rec_chunk = np.zeros(0, np.int64)
        ok[:] = False
    if len(rec_off):
        lo_b = np.array(chunk_base, np.int64)[rec_chunk]
        hi_b = lo_b + np.array(chunk_size, np.int64)[rec_chunk]
        inside = (rec_off >= lo_b) & (rec_off + 9 + _MESSAGE_HEADER <= hi_b)
        ok[np.unique(rec_chunk[~inside])] = False
        rec_off, rec_chan, rec_chunk = rec_off[inside], rec_chan[inside], rec_chunk[inside]
        is_msg = buf[rec_off] == OP_MESSAGE
        sizes = 9 + _u64_at(buf, rec_off + 1).astype(np.float64)
        per_chunk = np.bincount(rec_chunk, weights=sizes, minlength=nchunks)
        bad = np.bincount(rec_chunk, weights=(~is_msg).astype(float), minlength=nchunks) > 0
        ok &= (per_chunk == np.array(chunk_size, dtype=np.float64)) & ~bad
        keep = ok[rec_chunk]
        rec_off, rec_chan = rec_off[keep], rec_chan[keep]
    slow_off: list[int] = []
    slow_chan: list[int] = []
    for c in sorted(set(loose) | {i for i in range(nchunks) if not ok[i]}):
        b0 = chunk_base[c]
        blob = parts[c]
        i = 0
        while i + _PREFIX.size <= len(blob):
            op, length = _PREFIX.unpack_from(blob, i)
            body, end = i + _PREFIX.size, i + _PREFIX.size + length
            if end > len(blob):
                out.problem = out.problem or f"a record overruns chunk {c}"
                break
            if op == OP_MESSAGE:
                (channel_id,) = struct.unpack_from("<H", blob, body)
                slow_off.append(b0 + i)
                slow_chan.append(channel_id)
            elif op == OP_SCHEMA:
                s = _record(op, blob[body:end])
                schemas[s.id] = s
            elif op == OP_CHANNEL:
                ch = _record(op, blob[body:end])
                channels[ch.id] = ch
            i = end
    all_off = np.concatenate([rec_off, np.array(slow_off, np.int64)])
    all_chan = np.concatenate([rec_chan, np.array(slow_chan, np.int64)])
    for topic in topics:
        ids = [cid for cid, ch in channels.items() if ch.topic == topic]
        if not ids:
            continue
        sel = np.isin(all_chan, ids)
        starts = all_off[sel]
        if len(starts):
            rec_len = _u64_at(buf, starts + 1).astype(np.int64)
            log_ns = _u64_at(buf, starts + 9 + 6).astype(np.int64)
        else:
            rec_len = log_ns = np.zeros(0, np.int64)
        order = np.argsort(log_ns, kind="stable")
        ch = channels[ids[0]]
        out.topics[topic] = TopicMessages(
            topic=topic,
            channel=ch,
            schema=schemas.get(ch.schema_id),
            log_ns=log_ns[order],
            starts=(starts + 9 + _MESSAGE_HEADER)[order],
            lengths=(rec_len - _MESSAGE_HEADER)[order],
        )
    return out


# ---------------------------------------------------------------------------------------------
# Decoding.

# protobuf FieldDescriptorProto types
_DOUBLE, _FLOAT, _INT64, _UINT64, _INT32, _FIXED64, _FIXED32, _BOOL = 1, 2, 3, 4, 5, 6, 7, 8
_UINT32, _ENUM, _SFIXED32, _SFIXED64, _SINT32, _SINT64 = 13, 14, 15, 16, 17, 18
_SCALAR = {_DOUBLE, _FLOAT, _INT64, _UINT64, _INT32, _FIXED64, _FIXED32, _BOOL, _UINT32, _ENUM,
           _SFIXED32, _SFIXED64, _SINT32, _SINT64}  # fmt: skip
_REPEATED = 3


def message_fields(schema: Any) -> dict[str, tuple[int, int, int]] | None:
    """name -> (number, type, label) of the schema's message, or None if not Protobuf."""
    if schema is None or schema.encoding != "protobuf":
        return None
    from google.protobuf import descriptor_pb2

    try:
        fds = descriptor_pb2.FileDescriptorSet.FromString(bytes(schema.data))
    except Exception:
        return None
    for f in fds.file:
        for m in f.message_type:
            full = f"{f.package}.{m.name}" if f.package else m.name
            if full == schema.name:
                return {fd.name: (fd.number, fd.type, fd.label) for fd in m.field}
    return None


def _varint(
    buf: npt.NDArray[np.uint8], p: IntArray, e: IntArray
) -> tuple[npt.NDArray[np.uint64], IntArray] | None:
    res = np.zeros(len(p), np.uint64)
    q = p.copy()
    going = np.ones(len(p), bool)
    for i in range(10):
        idx = np.flatnonzero(going)
        if idx.size == 0:
            return res, q
        if (q[idx] >= e[idx]).any():
            return None
        b = buf[q[idx]].astype(np.uint64)
        res[idx] |= (b & np.uint64(0x7F)) << np.uint64(7 * i)
        q[idx] += 1
        going[idx] = (b & np.uint64(0x80)) != 0
    return None if going.any() else (res, q)


def _convert(kind: int, raw: Any, width: int) -> npt.NDArray[np.float64]:
    if width == 8:
        bytes8 = np.ascontiguousarray(raw)
        if kind == _DOUBLE:
            return bytes8.view("<f8").ravel().astype(np.float64)
        if kind == _SFIXED64:
            return bytes8.view("<i8").ravel().astype(np.float64)
        return bytes8.view("<u8").ravel().astype(np.float64)
    if width == 4:
        bytes4 = np.ascontiguousarray(raw)
        if kind == _FLOAT:
            return bytes4.view("<f4").ravel().astype(np.float64)
        if kind == _SFIXED32:
            return bytes4.view("<i4").ravel().astype(np.float64)
        return bytes4.view("<u4").ravel().astype(np.float64)
    v: npt.NDArray[np.uint64] = raw  # a varint
    if kind in (_SINT32, _SINT64):
        signed = (v >> np.uint64(1)).astype(np.int64) ^ -(v & np.uint64(1)).astype(np.int64)
        return signed.astype(np.float64)
    if kind in (_INT32, _INT64, _ENUM):
        return v.view(np.int64).astype(np.float64)
    return v.astype(np.float64)


_WIDTH_KINDS = {0: {_INT64, _UINT64, _INT32, _BOOL, _UINT32, _ENUM, _SINT32, _SINT64},
                1: {_DOUBLE, _FIXED64, _SFIXED64}, 5: {_FLOAT, _FIXED32, _SFIXED32}}  # fmt: skip


def decode_columns(
    contents: McapContents, msgs: TopicMessages, names: tuple[str, ...]
) -> dict[str, npt.NDArray[np.float64]]:
    """The fields ``names`` of every message of a topic, as float64 columns (0 if absent)."""
    fields = message_fields(msgs.schema)
    if fields is not None and all(
        n in fields and fields[n][1] in _SCALAR and fields[n][2] != _REPEATED for n in names
    ):
        fast = _decode_wire(contents.buffer, msgs.starts, msgs.lengths, fields, names)
        if fast is not None:
            return fast
    return _decode_each(contents, msgs, names)


def _decode_wire(
    buf: npt.NDArray[np.uint8],
    starts: IntArray,
    lengths: IntArray,
    fields: dict[str, tuple[int, int, int]],
    names: tuple[str, ...],
) -> dict[str, npt.NDArray[np.float64]] | None:
    """Protobuf's wire format read across all messages at once, one field per message per
    step (a step per field of the longest message); None if anything is off."""
    n = len(starts)
    want = {fields[name][0]: (name, fields[name][1]) for name in names}
    out = {name: np.zeros(n, np.float64) for name in names}
    pos = starts.astype(np.int64).copy()
    end = pos + lengths
    if (end > len(buf)).any() or (pos < 0).any():
        return None
    for _ in range(4096):  # a message has at most this many fields
        act = np.flatnonzero(pos < end)
        if act.size == 0:
            break
        p, e = pos[act], end[act]
        first = buf[p]
        if (first < 0x80).all():  # one-byte tags (field numbers below 16): the usual case
            tag = first.astype(np.uint64)
            p = p + 1
        else:
            got = _varint(buf, p, e)
            if got is None:
                return None
            tag, p = got
        wire = (tag & np.uint64(7)).astype(np.int64)
        number = (tag >> np.uint64(3)).astype(np.int64)
        newp = p.copy()
        present = np.flatnonzero(np.bincount(wire, minlength=8))
        for w in present:
            m = np.flatnonzero(wire == w) if len(present) > 1 else np.arange(len(act))
            if w == 0:
                got = _varint(buf, p[m], e[m])
                if got is None:
                    return None
                raw, q = got
                newp[m] = q
                width = 0
            elif w in (1, 5):
                width = 8 if w == 1 else 4
                q0 = p[m]
                if (q0 + width > e[m]).any():
                    return None
                raw = buf[q0[:, None] + np.arange(width)]
                newp[m] = q0 + width
            elif w == 2:
                got = _varint(buf, p[m], e[m])
                if got is None:
                    return None
                size, q = got
                newp[m] = q + size.astype(np.int64)
                continue
            else:
                return None  # groups: not in liftcli's messages
            nums = number[m]
            counts = np.bincount(nums)
            for num in np.flatnonzero(counts):
                if int(num) not in want:
                    continue
                name, kind = want[int(num)]
                if kind not in _WIDTH_KINDS[int(w)]:
                    return None
                sel = np.flatnonzero(nums == num) if counts[num] != len(nums) else slice(None)
                out[name][act[m[sel]]] = _convert(kind, raw[sel], width)
        if (newp > e).any():
            return None
        pos[act] = newp
    if not np.array_equal(pos, end):
        return None
    return out


def _decoder(msgs: TopicMessages) -> Any:
    """The protobuf decoder for a topic's schema, or None; a schema that does not parse (a
    garbage FileDescriptorSet, a missing message type) is refused as bad input."""
    from mcap_protobuf.decoder import DecoderFactory

    if msgs.schema is None:
        return None
    try:
        return DecoderFactory().decoder_for(msgs.channel.message_encoding, msgs.schema)
    except Exception as exc:  # protobuf and mcap raise their own types on a garbage schema
        raise InputError(
            f"topic {msgs.topic}: its schema {msgs.schema.name!r} does not parse "
            f"({type(exc).__name__})"
        ) from None


def _decode_each(
    contents: McapContents, msgs: TopicMessages, names: tuple[str, ...]
) -> dict[str, npt.NDArray[np.float64]]:
    from operator import attrgetter

    decode = _decoder(msgs)
    if decode is None:
        raise InputError(
            f"topic {msgs.topic}: cannot decode {msgs.channel.message_encoding!r} messages"
        )
    get = attrgetter(*names)
    try:
        rows = [get(decode(contents.payload(msgs, i))) for i in range(len(msgs.starts))]
    except AttributeError as exc:
        raise InputError(f"topic {msgs.topic}: a field liftcli needs is missing ({exc})") from None
    except Exception as exc:
        raise InputError(f"topic {msgs.topic}: a message does not decode ({exc})") from None
    try:
        table = np.asarray(rows, dtype=np.float64).reshape(len(rows), len(names))
    except (TypeError, ValueError):  # a schema whose fields of these names are not numbers
        raise InputError(
            f"topic {msgs.topic}: the fields {', '.join(names)} are not all numbers in its "
            f"schema {msgs.schema.name!r}"
        ) from None
    return {name: table[:, i] for i, name in enumerate(names)}


def decode_messages(contents: McapContents, msgs: TopicMessages) -> list[Any]:
    """Every message of a topic as a protobuf object (for the few events)."""
    decode = _decoder(msgs)
    if decode is None:
        raise InputError(
            f"topic {msgs.topic}: cannot decode {msgs.channel.message_encoding!r} messages"
        )
    try:
        return [decode(contents.payload(msgs, i)) for i in range(len(msgs.starts))]
    except Exception as exc:
        raise InputError(f"topic {msgs.topic}: a message does not decode ({exc})") from None
