"""The hand-written protobuf reader (liftcli/recording/_proto.py) against protobuf itself: the
field table of every schema liftcli writes, random flat messages, and what it leaves to
protobuf (a message that is not clean) through ``logs info`` on hostile files."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
from google.protobuf import descriptor_pb2
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.writer import Writer
from typer.testing import CliRunner

from liftcli.cli.app import app
from liftcli.errors import RecordingError
from liftcli.recording import _proto, schemas
from liftcli.recording.metadata import METADATA_START
from liftcli.recording.reader import events, open_recording, read_info


def _log_class() -> Any:
    return schemas.foxglove_messages()["Log"]


def _every_class() -> list[Any]:
    """Every message class liftcli writes: its own, /tf and /events', the figure's."""
    from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
    from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

    fox = schemas.foxglove_messages()
    return [*schemas.liftcli_messages().values(), fox["FrameTransform"], fox["Log"],
            FrameTransforms, SceneUpdate]  # fmt: skip


def test_the_field_table_is_protobufs_for_every_message_of_every_schema_liftcli_writes() -> None:
    checked = 0
    for cls in _every_class():
        data = schemas.file_descriptor_set(cls)
        for file in descriptor_pb2.FileDescriptorSet.FromString(data).file:
            for m in file.message_type:
                full = f"{file.package}.{m.name}" if file.package else m.name
                want = {f.name: (f.number, f.type, f.label, f.type_name) for f in m.field}
                usable = not any(f.label == 3 or f.HasField("oneof_index") for f in m.field)
                got = _proto.fields_of(data, full)
                assert got == (want if usable and got is not None else None), full
                checked += got is not None
    assert checked > 10  # the figure's schemas bring their dependencies
    # liftcli's own messages and the events: read without protobuf
    for cls in [*schemas.liftcli_messages().values(), _log_class()]:
        assert _proto.fields_of(schemas.file_descriptor_set(cls), cls.DESCRIPTOR.full_name)
    assert _proto.fields_of(schemas.file_descriptor_set(_log_class()), "foxglove.Nope") is None


def test_a_schema_that_is_not_a_descriptor_set_has_no_field_table() -> None:
    class Schema:
        encoding, name, data = "protobuf", "foxglove.Log", b"\x0a\xff\xff"

    assert _proto.message_fields(Schema) is None
    Schema.encoding = "jsonschema"
    assert _proto.message_fields(Schema) is None


LOG_NAMES = ("level", "message", "name", "file", "line")


def _table(cls: Any) -> _proto.Layout:
    layout = _proto.layout_of(schemas.file_descriptor_set(cls), cls.DESCRIPTOR.full_name)
    assert layout is not None
    return layout


@pytest.mark.slow  # 200 examples
@given(
    level=st.integers(-(2**31), 2**31 - 1),
    message=st.text(),
    name=st.text(max_size=20),
    line=st.integers(0, 2**32 - 1),
    seconds=st.integers(0, 2**32 - 1),
    twice=st.booleans(),
    unknown=st.binary(max_size=8),
)
@settings(max_examples=200, deadline=None)
def test_a_log_message_reads_as_protobuf_reads_it(
    level: int, message: str, name: str, line: int, seconds: int, twice: bool, unknown: bytes
) -> None:
    """Negative enums (ten-byte varints), any text, zeros omitted, a message sent twice (the
    last value wins) and an unknown field (skipped) read alike."""
    cls = _log_class()
    msg = cls(level=level, message=message, name=name, line=line)
    msg.timestamp.seconds = seconds
    data = msg.SerializeToString()
    if twice:
        data += cls(message=message[::-1]).SerializeToString()
    data += b"\xfa\x3e" + bytes([len(unknown)]) + unknown  # field 999, length-delimited
    theirs = cls.FromString(data)
    ours = _proto.decode_flat(data, _table(cls), LOG_NAMES)
    assert ours == {n: getattr(theirs, n) for n in LOG_NAMES}


@given(
    st.floats(width=64, allow_nan=False),
    st.integers(0, 2**64 - 1),
    st.integers(0, 2**32 - 1),
    st.booleans(),
)
@settings(max_examples=100, deadline=None)
def test_a_state_message_reads_as_protobuf_reads_it(
    x: float, seq: int, flags: int, fresh: bool
) -> None:
    cls = schemas.liftcli_messages()["State"]
    data = cls(x_m=x, seq=seq, flags=flags, fresh=fresh).SerializeToString()
    names = ("x_m", "seq", "flags", "fresh", "chest_n")
    theirs = cls.FromString(data)
    assert _proto.decode_flat(data, _table(cls), names) == {n: getattr(theirs, n) for n in names}


@pytest.mark.parametrize(
    "data",
    [
        b"\x1a\x05ab",  # message: a length past the end
        b"\x10\xff\xff",  # level: a cut varint
        b"\x1a\x02\xc3\x28",  # message: not UTF-8
        b"\x10\x03\x1a\x02hi\x22\x01\xff",  # name, a field not asked for: not UTF-8
        b"\x0a\x02\x08\xff\x10\x03\x1a\x02hi",  # the timestamp: a cut varint inside
        b"\x10\x03\x80\x80\x80\x80\x80\x01\x00",  # a tag of more than 32 bits
        b"\x13\x14",  # a group
        b"\x15\x00\x00\x00\x00",  # level in the 32-bit wire type
        b"\x00\x01",  # field number 0
    ],
)
def test_what_is_not_clean_is_left_to_protobuf(data: bytes) -> None:
    with pytest.raises(_proto.WireError):
        _proto.decode_flat(data, _table(_log_class()), ("level", "message"))


@pytest.mark.parametrize(
    "blob",
    [
        b"\x10\x03\x1a\x02hi\x22\x01\xff",
        b"\x0a\x02\x08\xff\x10\x03\x1a\x02hi",
        b"\x10\x03\x80\x80\x80\x80\x80\x01\x00",
    ],
)
def test_an_event_protobuf_refuses_is_refused(blob: bytes, tmp_path: Path) -> None:
    """Messages whose asked-for fields are fine but which protobuf does not parse."""
    from google.protobuf.message import DecodeError

    with pytest.raises(DecodeError):
        _log_class().FromString(blob)
    bad = write_events(tmp_path / "x.mcap", [blob])
    with pytest.raises(RecordingError, match=r"topic /events: message 0 does not decode"):
        read_info(bad)


def _descriptor_set(proto: str, *, syntax: str = "proto3", deps: tuple[str, ...] = ()) -> bytes:
    """A one-file FileDescriptorSet of message ``t.M`` from a compact text: ``name:number:type``
    fields (types by FieldDescriptorProto number), ``|oneof`` to put them in a oneof."""
    f = descriptor_pb2.FileDescriptorProto(name="t.proto", package="t", syntax=syntax)
    f.dependency.extend(deps)
    m = f.message_type.add(name="M")
    oneof = proto.endswith("|oneof")
    if oneof:
        m.oneof_decl.add(name="o")
    for spec in proto.removesuffix("|oneof").split():
        name, number, kind = spec.split(":")
        fd = m.field.add(name=name, number=int(number), type=int(kind), label=1)
        if oneof:
            fd.oneof_index = 0
    return descriptor_pb2.FileDescriptorSet(file=[f]).SerializeToString()


def test_only_schemas_read_exactly_as_protobuf_reads_them_get_a_layout() -> None:
    assert _proto.layout_of(_descriptor_set("a:1:5 b:2:9"), "t.M") is not None
    # proto2: default values and closed enums; a oneof: a later member clears the others; a
    # file it depends on that the set lacks: protobuf cannot build it
    assert _proto.layout_of(_descriptor_set("a:1:5 b:2:9", syntax="proto2"), "t.M") is None
    assert _proto.layout_of(_descriptor_set("a:1:5 b:2:9|oneof"), "t.M") is None
    assert _proto.layout_of(_descriptor_set("a:1:5", deps=("missing.proto",)), "t.M") is None
    # a message field whose type the set does not define
    f = descriptor_pb2.FileDescriptorSet.FromString(_descriptor_set("a:1:5"))
    f.file[0].message_type[0].field.add(name="x", number=2, type=11, type_name=".t.Nope")
    assert _proto.layout_of(f.SerializeToString(), "t.M") is None
    # a field typed by name only (protobuf resolves it; the layout does not guess)
    f.file[0].message_type[0].field[1].ClearField("type")
    assert _proto.layout_of(f.SerializeToString(), "t.M") is None


def test_events_of_a_schema_protobuf_cannot_build_are_refused(tmp_path: Path) -> None:
    """foxglove.Log without the timestamp.proto it imports: exit 2, as before."""
    cls = _log_class()
    full = descriptor_pb2.FileDescriptorSet.FromString(schemas.file_descriptor_set(cls))
    only = descriptor_pb2.FileDescriptorSet(file=[f for f in full.file if "Log" in f.name])
    assert len(only.file) == 1
    path = tmp_path / "x.mcap"
    with path.open("wb") as fh:
        w = Writer(fh)
        w.start(profile="", library="test")
        sid = w.register_schema("foxglove.Log", "protobuf", only.SerializeToString())
        cid = w.register_channel(schemas.TOPIC_EVENTS, "protobuf", sid)
        w.add_message(cid, 1, cls(level=2, message="go").SerializeToString(), 1)
        w.finish()
    with pytest.raises(RecordingError, match="does not parse"):
        events(open_recording(path), 0)


def write_events(path: Path, blobs: list[bytes], cls: Any = None) -> Path:
    """An MCAP file with the session's start metadata and ``blobs`` as its /events."""
    cls = cls or _log_class()
    with path.open("wb") as fh:
        w = Writer(fh)
        w.start(profile="", library="test")
        w.add_metadata(
            METADATA_START, {"profile_id": "demo", "started_utc": "2023-11-14T22:13:20+00:00"}
        )
        sid = w.register_schema(cls.DESCRIPTOR.full_name, "protobuf",
                                schemas.file_descriptor_set(cls))  # fmt: skip
        cid = w.register_channel(schemas.TOPIC_EVENTS, "protobuf", sid)
        for i, blob in enumerate(blobs):
            w.add_message(cid, 1_000_000_000 * (i + 1), blob, 1_000_000_000 * (i + 1))
        w.finish()
    return path


def test_events_read_without_protobuf_match_protobufs(tmp_path: Path) -> None:
    cls = _log_class()
    blobs = [cls(level=2, message="start").SerializeToString(),
             cls(level=4, message="über, ½ N").SerializeToString(),
             b"\x1a\x02\xc3\x28",  # not UTF-8: protobuf decides, and refuses it
             ]  # fmt: skip
    rec = open_recording(write_events(tmp_path / "x.mcap", blobs[:2]))
    got = events(rec, 0)
    assert [(e.t_s, e.level, e.message) for e in got] == [
        (1.0, "info", "start"),
        (2.0, "error", "über, ½ N"),
    ]
    bad = write_events(tmp_path / "bad.mcap", blobs)
    with pytest.raises(RecordingError, match=r"topic /events: message 2 does not decode"):
        read_info(bad)
    out = CliRunner().invoke(app, ["logs", "info", str(bad)])
    assert out.exit_code == 2 and out.stderr.count("\n") == 1, out.stderr


def test_events_of_another_schema_are_refused_in_one_line(tmp_path: Path) -> None:
    """A file whose /events are not foxglove.Log (here liftcli's Limits: no level, no
    message) is bad input: exit 2, one line, naming the topic."""
    limits = schemas.liftcli_messages()["Limits"]
    bad = write_events(tmp_path / "limits.mcap", [limits(chest_n=1).SerializeToString()], limits)
    out = CliRunner().invoke(app, ["logs", "info", str(bad), "--json"])
    assert out.exit_code == 2, out.output
    assert "topic /events" in out.stderr and out.stderr.count("\n") == 1, out.stderr
    assert out.stdout == ""


@pytest.mark.subprocess
def test_logs_info_of_a_session_imports_no_protobuf(tmp_path: Path) -> None:
    """What the budget of ``logs info`` is spent on (benchmarks/bench_logs_info.py): a
    complete file's events are read without protobuf, in a fresh interpreter."""
    import subprocess
    import sys

    cls = _log_class()
    path = write_events(tmp_path / "x.mcap", [cls(level=2, message="go").SerializeToString()])
    code = (
        "import sys\n"
        "from liftcli.cli import main\n"
        "rc = main(['logs', 'info', sys.argv[1]])\n"
        "heavy = sorted(m for m in sys.modules if m.split('.')[0] in "
        "('google', 'mcap_protobuf', 'numpy', 'rich', 'torch'))\n"
        "print(rc, heavy)\n"
    )
    done = subprocess.run([sys.executable, "-c", code, str(path)], capture_output=True,
                          text=True, check=True)  # fmt: skip
    assert done.stdout.strip().splitlines()[-1] == "0 []", done.stdout + done.stderr


def test_events_in_another_encoding_are_refused(tmp_path: Path) -> None:
    cls = _log_class()
    path = tmp_path / "x.mcap"
    with path.open("wb") as fh:
        w = Writer(fh)
        w.start(profile="", library="test")
        sid = w.register_schema("foxglove.Log", "protobuf", schemas.file_descriptor_set(cls))
        cid = w.register_channel(schemas.TOPIC_EVENTS, "json", sid)
        w.add_message(cid, 1, cls(level=2, message="go").SerializeToString(), 1)
        w.finish()
    with pytest.raises(RecordingError, match="cannot decode 'json' messages"):
        events(open_recording(path), 0)
