"""The hand-written protobuf readers (liftcli/recording/_proto.py and _wire.py) against hostile
bytes: the crafted recordings of issue 18 (finding 7) through the CLI, then hypothesis against
protobuf itself with deep, long and large-tag messages and schemas. Whatever protobuf refuses,
they refuse (or leave to protobuf, which refuses it); whatever both read, they read alike; and
no input costs them more than time and memory in proportion to its size."""

from __future__ import annotations

import math
import struct
import time
import tracemalloc
from collections.abc import Callable
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
from conftest import START_WALL_NS, assert_bad_input, demo_start_metadata
from google.protobuf import descriptor_pb2
from google.protobuf.message import DecodeError
from hostile_mcap import delimited, hostile_copy, nested_schema, tag, varint
from hypothesis import example, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from liftcli.cli.app import app
from liftcli.recording import _proto, _wire, schemas
from liftcli.recording.writer import SessionRecorder

MiB = 1 << 20


def _small_session(path: Path) -> Path:
    """A 0.2 s session (21 cycles) that logs info, replay, review and review compare read."""
    rec = SessionRecorder(path, compact=False)
    rec.begin(START_WALL_NS, demo_start_metadata(0.2))
    rec.event(0, "info", "start")
    for k in range(21):
        t_s = k / 100
        t_ns = round(t_s * 1e9)
        sp = SimpleNamespace(t_s=t_s, x_m=0.4, y_m=1.2, alpha_rad=0.45, vx_m_s=0.0, vy_m_s=0.0,
                             valpha_rad_s=0.0)  # fmt: skip
        state = SimpleNamespace(t_s=t_s, seq=k, x_m=0.4, y_m=1.2, alpha_rad=0.45, vx_m_s=0.0,
                                vy_m_s=0.0, valpha_rad_s=0.0, chest_n=250.0, armpit_n=10.0,
                                foot_x_n=5.0, foot_y_n=90.0, flags=0)  # fmt: skip
        rec.state(t_ns, state, True)
        rec.setpoint(t_ns, sp, 0.0, 250.0)
        rec.transform(t_ns, state.x_m, state.y_m, state.alpha_rad)
        rec.maybe_flush(t_ns)
    rec.event(200_000_000, "info", "end")
    rec.finish({"outcome": "completed", "reason": "lift complete"})
    return path


def _in_message_3(extra: bytes) -> Callable[[int, bytes], bytes]:
    """A payload edit: ``extra`` after the fields of message 3 (the fourth)."""
    return lambda i, data: data + extra if i == 3 else data


# -- the crafted recordings of issue 18, finding 7 ----------------------------------------------


def _replay(path: Path, tmp: Path) -> list[str]:
    return ["replay", str(path), "--viewer", "meshcat", "--out", str(tmp / "view.html")]


READERS: dict[str, Callable[[Path, Path], list[str]]] = {
    "logs info": lambda path, tmp: ["logs", "info", str(path)],
    "review": lambda path, tmp: ["review", str(path)],
    "replay --out": _replay,
    "review compare": lambda path, tmp: ["review", "compare", str(path), str(path)],
}
STATE_READERS = ("review", "replay --out", "review compare")  # logs info never decodes /state


@pytest.fixture(scope="module")
def session(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The small session, read once by every reader (exit 0; and the imports are done before
    a test times them)."""
    folder = tmp_path_factory.mktemp("hostile")
    path = _small_session(folder / "small.mcap")
    for args in READERS.values():
        result = CliRunner().invoke(app, args(path, folder))
        assert result.exit_code == 0, (args, result.stderr)
    return path


CRAFTED: dict[str, tuple[dict[str, Any], tuple[str, ...], str]] = {
    # name: (hostile_copy arguments, the commands that read it, what the message says)
    "an /events schema nested 3000 deep": (
        {"schema_data": {"/events": nested_schema(3000)}},
        tuple(READERS),
        "topic /events: its schema 'foxglove.Log' does not parse",
    ),
    "a /state length of 2^64 - 2^40": (
        {"payload": {"/state": _in_message_3(delimited(15, b"", length=2**64 - 2**40))}},
        STATE_READERS,
        "topic /state: message 3 does not decode",
    ),
    "a /state tag of 2^40": (
        {"payload": {"/state": _in_message_3(varint(2**40) + varint(1))}},
        STATE_READERS,
        "topic /state: message 3 does not decode",
    ),
    "a /state field number 0": (
        {"payload": {"/state": _in_message_3(tag(0, 0) + varint(1))}},
        STATE_READERS,
        "topic /state: message 3 does not decode",
    ),
}


@pytest.mark.parametrize("case", sorted(CRAFTED))
def test_a_crafted_recording_is_exit_2_in_one_line_naming_the_file_and_topic(
    case: str, session: Path, tmp_path: Path
) -> None:
    """Each command that reads the topic: exit 2, one line naming the file and the topic
    (not a RecursionError, IndexError or MemoryError), in well under a second and without an
    allocation out of proportion to the file."""
    edits, commands, phrase = CRAFTED[case]
    path = hostile_copy(session, tmp_path / "crafted.mcap", **edits)
    assert path.stat().st_size < MiB
    for name in commands:
        traced = name == commands[0]  # tracemalloc triples the time: once a case is enough
        if traced:
            tracemalloc.start()
        started = time.perf_counter()
        try:
            result = CliRunner().invoke(app, READERS[name](path, tmp_path))
        finally:
            elapsed_s = time.perf_counter() - started
            peak_bytes = tracemalloc.get_traced_memory()[1]
            tracemalloc.stop()
        line = assert_bad_input(result)
        assert f"{path}: {phrase}" in line, (name, line)
        assert elapsed_s < 1.0, (name, elapsed_s)  # about 0.03 s, 0.15 s traced
        assert peak_bytes < 16 * MiB, (name, peak_bytes)  # about 0.5 MiB (2 MiB for /events)
    assert not (tmp_path / "view.html").exists()


# -- the readers, one finding at a time ---------------------------------------------------------


def _state() -> Any:
    return schemas.liftcli_messages()["State"]


def _state_layout() -> _proto.Layout:
    layout = _proto.layout_of(schemas.file_descriptor_set(_state()), "liftcli.State")
    assert layout is not None
    return layout


STATE_NAMES = tuple(f[0] for f in schemas.STATE_FIELDS)


def _decode_wire(blobs: list[bytes], names: tuple[str, ...] = STATE_NAMES) -> Any:
    lengths = np.array([len(b) for b in blobs], np.int64)
    starts = (np.cumsum(lengths) - lengths).astype(np.int64)
    buf = np.frombuffer(b"".join(blobs), np.uint8)
    return _wire.decode_wire(buf, starts, lengths, _state_layout().fields, names)


def _protobuf_refuses(cls: Any, data: bytes) -> bool:
    try:
        cls.FromString(data)
    except DecodeError:
        return True
    return False


def test_a_schema_nested_3000_deep_is_left_to_protobuf_which_refuses_it() -> None:
    data = nested_schema(3000)
    with pytest.raises(DecodeError):
        descriptor_pb2.FileDescriptorSet.FromString(data)
    with pytest.raises(_proto.WireError, match="nested too deep"):
        _proto.layout_of(data, "foxglove.Log")
    # the bound is the module's, stated: just within it the schema is read, just past it not
    assert _proto.layout_of(nested_schema(_proto.MAX_DEPTH - 3), "foxglove.Log") is not None
    with pytest.raises(_proto.WireError):
        _proto.layout_of(nested_schema(_proto.MAX_DEPTH - 2), "foxglove.Log")
    assert _proto.MAX_DEPTH < 100  # below protobuf's own limit: never reads what it refuses


@pytest.mark.parametrize("length", [2**64 - 2**40, 2**35 - 1, 2**31, 1])
def test_a_length_past_the_end_is_refused_not_read_backwards(length: int) -> None:
    """2^64 - 2^40 (10 bytes: more than protobuf reads a length in), and lengths of 5 bytes or
    fewer that run past the end: checked against the bytes there before they are used."""
    clean = _state()(x_m=1.5, seq=7).SerializeToString()
    hostile = clean + delimited(15, b"", length=length)
    assert _protobuf_refuses(_state(), hostile)
    assert _decode_wire([clean, hostile]) is None  # 2^64 - 2^40 was an IndexError
    with pytest.raises(_proto.WireError, match=r"past the end|longer than 5 bytes"):
        _proto.decode_flat(hostile, _state_layout(), ("x_m",))


@pytest.mark.parametrize(
    "number",
    [2**37, 2**29 - 1],  # the tag 2^40 (protobuf refuses it), the largest valid field number
)
def test_a_large_tag_allocates_nothing_in_proportion_to_it(number: int) -> None:
    clean = _state()(x_m=1.5, seq=7).SerializeToString()
    hostile = clean + tag(number, 0) + varint(1)
    tracemalloc.start()
    try:
        got = _decode_wire([clean, hostile])  # 2^37: was a MemoryError (bincount of 1 TiB)
        peak_bytes = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak_bytes < MiB, peak_bytes  # a count per field number would be 4 GiB at 2^29 - 1
    if _protobuf_refuses(_state(), hostile):
        assert number > 2**29 - 1 and got is None
    else:  # an unknown field protobuf skips: read alike
        assert got is not None and list(got["x_m"]) == [1.5, 1.5] and list(got["seq"]) == [7, 7]


def test_field_number_0_is_refused_by_both_readers() -> None:
    clean = _state()(x_m=1.5).SerializeToString()
    for hostile in (tag(0, 0) + varint(1) + clean, clean + tag(0, 1) + bytes(8),
                    clean + tag(0, 2, length=2) + varint(0)):  # fmt: skip
        assert _protobuf_refuses(_state(), hostile), hostile
        assert _decode_wire([clean, hostile]) is None, hostile  # was read, the field skipped
        with pytest.raises(_proto.WireError, match="field number 0"):
            _proto.decode_flat(hostile, _state_layout(), ("x_m",))


@pytest.mark.parametrize(
    "hostile_tag",
    [
        tag(3, 1, length=6),  # x_m's tag padded to 6 bytes (protobuf reads up to 5)
        b"\x99" + b"\x80" * 8 + b"\x02",  # x_m's in 10 bytes, plus a bit beyond 64
        varint((2**32 + 3) << 3 | 1),  # more than 32 bits
    ],
)  # fmt: skip
def test_a_tag_protobuf_refuses_is_refused_however_it_is_spelled(hostile_tag: bytes) -> None:
    data = hostile_tag + bytes(8)
    assert _protobuf_refuses(_state(), data)
    layout = _state_layout()
    with pytest.raises(_proto.WireError, match=r"tag|longer than 5 bytes"):
        _proto.decode_flat(data, layout, ("x_m",))
    assert _decode_wire([data]) is None
    # and padded to the 5 bytes protobuf allows, it is x_m
    padded = tag(3, 1, length=5) + struct.pack("<d", 1.5)
    assert _state().FromString(padded).x_m == 1.5
    assert _proto.decode_flat(padded, layout, ("x_m",)) == {"x_m": 1.5}
    assert list(_decode_wire([padded])["x_m"]) == [1.5]


def test_a_length_spelled_in_more_than_5_bytes_is_refused() -> None:
    """Found by the fuzzing below: protobuf reads a length in at most 5 bytes, as a tag."""
    clean = _state()(x_m=1.5).SerializeToString()
    for pad, refused in ((5, False), (6, True), (10, True)):
        data = clean + tag(15, 2) + varint(1, pad) + b"x"  # an unknown field, 1 byte long
        assert _protobuf_refuses(_state(), data) == refused, pad
        assert (_decode_wire([data]) is None) == refused, pad
        if refused:
            with pytest.raises(_proto.WireError, match="longer than 5 bytes"):
                _proto.decode_flat(data, _state_layout(), ("x_m",))
        else:
            assert _proto.decode_flat(data, _state_layout(), ("x_m",)) == {"x_m": 1.5}


def test_varints_wider_than_their_fields_read_as_protobuf_truncates_them() -> None:
    """A 10-byte varint in a 32-bit or a bool field: protobuf keeps the low 32 bits (a bool:
    anything but 0 is true); the columns say the same, not the 64-bit number."""
    value = 2**40 + 2**31 + 5  # low 32 bits: 2^31 + 5
    data = tag(13, 0) + varint(value) + tag(14, 0) + varint(2**33)  # flags, fresh
    theirs = _state().FromString(data)
    got = _decode_wire([data])
    assert got is not None
    assert got["flags"][0] == theirs.flags == 2**31 + 5
    assert got["fresh"][0] == float(theirs.fresh) == 1.0


def test_a_columnar_schema_with_a_string_field_is_left_to_protobuf() -> None:
    """protobuf checks every string of the message (UTF-8), the columns read none: a schema
    with one goes to protobuf even when the columns asked for are numbers."""
    f = descriptor_pb2.FileDescriptorProto(name="t.proto", package="t", syntax="proto3")
    m = f.message_type.add(name="M")
    m.field.add(name="a", number=1, type=1, label=1)
    m.field.add(name="s", number=2, type=9, label=1)
    data = descriptor_pb2.FileDescriptorSet(file=[f]).SerializeToString()
    fields = _proto.fields_of(data, "t.M")
    assert fields is not None and _wire.scalar_fields(fields, ("a",))
    blob = np.frombuffer(tag(1, 1) + bytes(8) + delimited(2, b"\xc3\x28"), np.uint8)
    starts, lengths = np.array([0]), np.array([len(blob)])
    assert _wire.decode_wire(blob, starts, lengths, fields, ("a",)) is None


def test_the_descriptor_table_is_descriptor_protos() -> None:
    """_proto's walk of a schema knows every message field, packable field and extension
    range of descriptor.proto as the installed protobuf has it."""
    from google.protobuf.descriptor import FieldDescriptor

    want: dict[str, tuple[dict[int, str], frozenset[int], int | None]] = {}
    todo = [descriptor_pb2.FileDescriptorSet.DESCRIPTOR]
    while todo:
        d = todo.pop()
        if d.name in want:
            continue
        messages = {f.number: f.message_type.name for f in d.fields if f.message_type}
        packable = frozenset(
            f.number
            for f in d.fields
            if f.is_repeated and f.message_type is None
            and f.type not in (FieldDescriptor.TYPE_STRING, FieldDescriptor.TYPE_BYTES)
        )  # fmt: skip
        starts = [lo for lo, _ in d.extension_ranges]
        want[d.name] = (messages, packable, min(starts) if starts else None)
        todo += [f.message_type for f in d.fields if f.message_type]
    assert want == _proto._DESCRIPTOR_TREE


# -- hypothesis: deep, long and large-tag messages against protobuf -----------------------------

# field numbers: the edges of protobuf's range and far past it
HOSTILE_NUMBERS = st.one_of(
    st.sampled_from([0, 2**29 - 1, 2**29, 2**32, 2**37, 2**61]), st.integers(0, 2**64)
)
# lengths that lie: past the end, and the u64s that read as negative int64s
LIES = st.one_of(
    st.sampled_from([2**64 - 2**40, 2**64 - 1, 2**63, 2**35 - 1, 2**32 + 1, 2**31]),
    st.integers(0, 2**64 - 1),
)
PAD = st.sampled_from([5, 6, 10, 11])  # a varint padded to this many bytes


@st.composite
def _field(draw: st.DrawFn, payloads: st.SearchStrategy[bytes], known: int = 16) -> bytes:
    """One field: most of the time well-formed (numbers up to ``known`` + 2, so the message's
    own fields and unknown ones), otherwise anything: a tag past protobuf's range or spelled
    long, a varint of any width, a fixed value cut, a length that lies, a group or a wire type
    that is none. Each part is hostile on its own, so that one bad part meets clean others."""

    def hostile() -> bool:
        return draw(st.integers(0, 5)) == 0

    number = draw(HOSTILE_NUMBERS if hostile() else st.integers(1, known + 2))
    wire = draw(st.sampled_from([3, 4, 6, 7] if hostile() else [0, 1, 2, 5]))
    head = tag(number, wire, draw(PAD) if hostile() else 0)
    if wire == 0:
        value = draw(st.integers(0, 2**70) if hostile() else st.integers(0, 2**64 - 1))
        return head + varint(value, draw(PAD) if hostile() else 0)
    if wire in (1, 5):
        width = 8 if wire == 1 else 4
        return head + draw(st.binary(min_size=width - hostile(), max_size=width))
    if wire == 2:
        payload = draw(payloads)
        length = draw(st.one_of(LIES, st.integers(0, len(payload) + 2))) if hostile() else None
        return head + varint(len(payload) if length is None else length,
                             draw(PAD) if hostile() else 0) + payload  # fmt: skip
    return head


def _message(fields: st.SearchStrategy[bytes]) -> st.SearchStrategy[bytes]:
    return st.lists(fields, max_size=5).map(b"".join)


FLAT = {"i32": _proto.INT32, "s": _proto.STRING, "d": _proto.DOUBLE, "u64": _proto.UINT64,
        "z32": _proto.SINT32, "b": _proto.BOOL, "f32": _proto.FIXED32, "u32": _proto.UINT32,
        "i64": _proto.INT64, "y": _proto.BYTES, "g": _proto.FLOAT, "z64": _proto.SINT64,
        "k": _proto.SFIXED64, "e": _proto.SFIXED32}  # fmt: skip


def _recursive_class() -> tuple[Any, bytes]:
    """``t.M``, a message holding itself (field 1) and a field of each kind the flat reader
    reads (:data:`FLAT`), and its FileDescriptorSet."""
    from google.protobuf import descriptor_pool, message_factory

    f = descriptor_pb2.FileDescriptorProto(name="t.proto", package="t", syntax="proto3")
    m = f.message_type.add(name="M")
    m.field.add(name="m", number=1, type=11, type_name=".t.M", label=1)
    for number, (name, kind) in enumerate(FLAT.items(), start=2):
        m.field.add(name=name, number=number, type=kind, label=1)
    pool = descriptor_pool.DescriptorPool()
    pool.Add(f)
    cls = message_factory.GetMessageClass(pool.FindMessageTypeByName("t.M"))
    return cls, descriptor_pb2.FileDescriptorSet(file=[f]).SerializeToString()


M, M_SCHEMA = _recursive_class()
M_LAYOUT = _proto.layout_of(M_SCHEMA, "t.M")
MESSAGES = st.recursive(
    _message(_field(st.binary(max_size=10), len(FLAT) + 1)),
    lambda inner: _message(
        _field(st.one_of(inner, st.text(max_size=4).map(str.encode)), len(FLAT) + 1)
    ),
    max_leaves=12,
)


def _nest(data: bytes, depth: int) -> bytes:
    """``data`` as t.M ``depth`` messages down (through field 1)."""
    for _ in range(depth):
        data = delimited(1, data)
    return data


def _same(a: Any, b: Any) -> bool:
    return a == b or (isinstance(a, float) and math.isnan(a) and math.isnan(b))


@pytest.mark.slow
@given(
    data=MESSAGES,
    depth=st.one_of(st.integers(0, 3), st.sampled_from([63, 64, 65, 99, 100, 101, 130])),
)
@example(data=tag(2, 0) + varint(5), depth=3000)
@example(data=delimited(2, b"", length=2**64 - 2**40), depth=0)
@example(data=tag(2**37, 0) + varint(1), depth=1)
@example(data=tag(0, 0) + varint(1), depth=2)
@example(data=tag(2, 0, length=6) + varint(1), depth=0)
@settings(max_examples=300, deadline=None)
def test_the_flat_reader_refuses_what_protobuf_refuses_and_reads_the_rest_alike(
    data: bytes, depth: int
) -> None:
    assert M_LAYOUT is not None
    blob = _nest(data, depth)
    try:
        theirs = M.FromString(blob)
    except DecodeError:
        theirs = None
    try:
        ours = _proto.decode_flat(blob, M_LAYOUT, tuple(FLAT))
    except _proto.WireError:
        return  # refused, or left to protobuf: protobuf's answer either way
    assert theirs is not None, "read what protobuf refuses"
    for name in FLAT:
        assert _same(ours[name], getattr(theirs, name)), (name, ours[name], theirs)


@st.composite
def _state_message(draw: st.DrawFn) -> bytes:
    """A State as protobuf writes it, with hostile fields before and after it."""
    clean = _state()(
        x_m=draw(st.floats()), seq=draw(st.integers(0, 2**64 - 1)),
        flags=draw(st.integers(0, 2**32 - 1)), fresh=draw(st.booleans()),
    ).SerializeToString()  # fmt: skip
    hostile = _message(_field(st.binary(max_size=10), len(STATE_NAMES)))
    return draw(hostile) + clean + draw(hostile)


@pytest.mark.slow
@given(st.lists(_state_message(), min_size=1, max_size=4))
@example([tag(15, 2) + varint(2**64 - 2**40)])
@example([tag(2**37, 0) + varint(1)])
@example([tag(2**29 - 1, 0) + varint(1)])
@example([tag(0, 0) + varint(1)])
@example([tag(13, 0) + varint(2**40 + 5) + tag(14, 0) + varint(2)])
@settings(max_examples=200, deadline=None)
def test_the_columnar_reader_refuses_what_protobuf_refuses_and_reads_the_rest_alike(
    blobs: list[bytes],
) -> None:
    theirs = []
    for blob in blobs:
        try:
            theirs.append(_state().FromString(blob))
        except DecodeError:
            theirs.append(None)
    ours = _decode_wire(blobs)
    if ours is None:
        return  # left to protobuf
    assert all(t is not None for t in theirs), "read what protobuf refuses"
    for i, t in enumerate(theirs):
        for name in STATE_NAMES:
            assert _same(float(ours[name][i]), float(getattr(t, name))), (name, i)


def _fields(buf: bytes) -> list[tuple[int, int, bytes, bytes]]:
    """(number, wire type, the field's bytes, its payload) of a well-formed message."""
    out, p = [], 0

    def read() -> int:
        nonlocal p
        value = shift = 0
        while True:
            b = buf[p]
            p += 1
            value |= (b & 0x7F) << shift
            shift += 7
            if b < 0x80:
                return value

    while p < len(buf):
        start = p
        key = read()
        wire = key & 7
        if wire == 0:
            read()
            payload = b""
        elif wire == 2:
            size = read()
            payload, p = buf[p : p + size], p + size
        else:
            payload, p = buf[p : p + (8 if wire == 1 else 4)], p + (8 if wire == 1 else 4)
        out.append((key >> 3, wire, buf[start:p], payload))
    return out


def _insert(buf: bytes, path: list[int], piece: bytes) -> bytes:
    """``piece`` appended to the message found by following ``path`` (field numbers, the first
    of each, added where missing) down from the message ``buf``."""
    if not path:
        return buf + piece
    out, done = bytearray(), False
    for number, wire, raw, payload in _fields(buf):
        if not done and number == path[0] and wire == 2:
            out += delimited(number, _insert(payload, path[1:], piece))
            done = True
        else:
            out += raw
    if not done:
        out += delimited(path[0], _insert(b"", path[1:], piece))
    return bytes(out)


@st.composite
def _descriptor_path(draw: st.DrawFn) -> list[int]:
    """A walk down descriptor.proto's messages from FileDescriptorSet, by protobuf's own
    descriptors: the field numbers of message fields, 0 to 6 of them."""
    d = descriptor_pb2.FileDescriptorSet.DESCRIPTOR
    path = []
    for _ in range(draw(st.integers(0, 6))):
        inner = [f for f in d.fields if f.message_type is not None]
        if not inner:
            break
        f = draw(st.sampled_from(inner))
        path.append(f.number)
        d = f.message_type
    return path


LOG_SCHEMA = schemas.file_descriptor_set(schemas.foxglove_messages()["Log"])


@pytest.mark.slow
@given(
    path=_descriptor_path(),
    piece=_message(_field(_message(_field(st.binary(max_size=6))))),
    depth=st.sampled_from([None, None, None, 0, 60, 61, 62, 63, 97, 98, 99, 150]),
)
@example(path=[], piece=b"", depth=3000)
@example(path=[1, 8], piece=delimited(1, b"", length=2**64 - 2**40), depth=None)
@example(path=[1, 4, 2, 8, 999], piece=tag(2**37, 2) + varint(0), depth=None)
@example(path=[1, 9, 1], piece=delimited(1, b"\x80"), depth=None)  # a cut packed path
@example(path=[1, 8], piece=delimited(1000, b"\x0a\x05"), depth=None)  # an extension
@settings(max_examples=150, deadline=None)
def test_the_schema_reader_refuses_what_protobuf_refuses(
    path: list[int], piece: bytes, depth: int | None
) -> None:
    """A schema protobuf refuses, anywhere (its options and source info too): no layout, so
    protobuf is asked, and says so. A layout: the field table protobuf builds."""
    data = LOG_SCHEMA if depth is None else nested_schema(depth)
    data = _insert(data, path, piece)
    try:
        descriptor_pb2.FileDescriptorSet.FromString(data)
        parses = True
    except DecodeError:
        parses = False
    try:
        layout = _proto.layout_of(data, "foxglove.Log")
    except _proto.WireError:
        layout = None
    if layout is None:
        return  # left to protobuf
    assert parses, "a layout of a schema protobuf refuses"
    from mcap.records import Schema
    from mcap_protobuf.decoder import DecoderFactory

    schema = Schema(id=1, name="foxglove.Log", encoding="protobuf", data=data)
    try:
        decode = DecoderFactory().decoder_for("protobuf", schema)
    except Exception:  # protobuf's pool raises TypeError, EncodeError, ...
        # Parsed but not built: protobuf's pool checks more than the bytes (names that are
        # identifiers, an enum's values, one symbol per name), and _proto does not. A gap of
        # its own, not one of depth, lengths or tags.
        return
    assert decode is not None
    file = descriptor_pb2.FileDescriptorProto()
    type(decode(b"")).DESCRIPTOR.file.CopyToProto(file)
    (log,) = (m for m in file.message_type if m.name == "Log")
    assert layout.fields == {f.name: (f.number, f.type, f.label, f.type_name) for f in log.field}
