"""Session recordings: schema (golden), read-back with the mcap library, crash safety,
recovery of truncated files, I/O failures, conversion with rerun."""

from __future__ import annotations

import itertools
import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
from conftest import BUNDLED_PROFILES, copy_recording
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from liftcli.errors import RecordingError
from liftcli.forces.model import load_model
from liftcli.recording import schemas
from liftcli.recording.mcapio import scan
from liftcli.recording.metadata import METADATA_END, METADATA_START
from liftcli.recording.reader import read_info
from liftcli.recording.recovery import recover
from liftcli.recording.writer import FLUSH_INTERVAL_S, SessionRecorder
from liftcli.replay.foxglove_view import scene_from_recording
from liftcli.robot.interface import RobotState, Setpoint
from liftcli.session.request import SessionRequest
from liftcli.session.runner import run_session

GOLDEN = Path(__file__).resolve().parent / "golden" / "session_recording.json"
PERIOD_NS = 10_000_000


@pytest.fixture(scope="module")
def session_file(
    demo_session: tuple[Path, dict[str, Any]], tmp_path_factory: pytest.TempPathFactory
) -> Path:
    """The demo's 15 s session at --speed max (recorded once per run: conftest's demo_session)."""
    return copy_recording(demo_session[0], tmp_path_factory.mktemp("rec") / "lift.mcap")


def _schema_summary(path: Path) -> dict[str, object]:
    from google.protobuf import descriptor_pb2

    found = scan(path)
    topics: dict[str, object] = {}
    for topic, ch in sorted(found.channels.items()):
        assert ch.schema is not None
        fds = descriptor_pb2.FileDescriptorSet.FromString(ch.schema.data)
        name = ch.schema.name.rsplit(".", 1)[-1]
        package = ch.schema.name.rsplit(".", 1)[0]
        message = next(
            m for f in fds.file if f.package == package for m in f.message_type if m.name == name
        )
        topics[topic] = {
            "schema": ch.schema.name,
            "schema_encoding": ch.schema.encoding,
            "message_encoding": ch.message_encoding,
            "fields": [
                f"{descriptor_pb2.FieldDescriptorProto.Type.Name(f.type)[5:].lower()} "
                f"{f.name} = {f.number}"
                for f in message.field
            ],
        }
    return {
        "topics": topics,
        "metadata": {name: sorted(data) for name, data in found.metadata},
    }


@pytest.mark.slow
def test_topics_schemas_and_metadata_match_the_golden_file(session_file: Path) -> None:
    got = _schema_summary(session_file)
    if os.environ.get("LIFTCLI_UPDATE_GOLDEN"):
        GOLDEN.write_text(json.dumps(got, indent=2) + "\n", encoding="utf-8")
    assert got == json.loads(GOLDEN.read_text(encoding="utf-8"))


@pytest.mark.slow
def test_a_recording_reads_back_with_the_mcap_library(session_file: Path) -> None:
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    with session_file.open("rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        counts = {
            summary.channels[c].topic: n
            for c, n in summary.statistics.channel_message_counts.items()
        }
        setpoints = [m for *_, m in reader.iter_decoded_messages(topics=["/setpoint"])]
        states = [m for *_, m in reader.iter_decoded_messages(topics=["/state"])]
        tfs = [m for *_, m in reader.iter_decoded_messages(topics=["/tf"])]
        events = [m for *_, m in reader.iter_decoded_messages(topics=["/events"])]
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    n = 1501 + 30  # the 15 s lift at 100 Hz, then 0.3 s settling, after the approach
    approach = sum(1 for s in setpoints if s.t_s < 0)  # and the leaning on
    assert approach > 0 and setpoints[approach].t_s == 0.0
    assert counts["/setpoint"] == len(setpoints) == approach + n
    # the leaning-on phase's last cycle reads the state that ends it, and sends no setpoint:
    # the lift's first comes at t = 0
    assert counts["/state"] == len(states) == approach + n + 1
    # /tf, thinned on the clean finish to the figure's instants (tests/test_foxglove.py)
    assert counts["/tf"] == len(tfs) == counts["/figure/tf"]  # the first and last are among them
    lift = setpoints[approach:]
    assert [round(s.t_s, 6) for s in lift[:3]] == [0.0, 0.01, 0.02]
    assert all(b.seq > a.seq for a, b in itertools.pairwise(states))
    assert tfs[0].parent_frame_id == "robot" and tfs[0].child_frame_id == "chest_holder"
    assert [e.message.split(":")[0] for e in events][-2:] == ["lift complete", "end"]
    start, end = metadata[METADATA_START], metadata[METADATA_END]
    assert start["profile_id"] == "demo" and start["profile_height_mm"] == "1740"
    assert start["profile_weight_kg"] == "70"
    assert start["robot_kind"] == "mock" and start["control_mode"] == "position"
    # no --forces: the shipped force model's own forces, for a person inside its training range
    assert start["model_id"] == load_model().model_id != "none"
    assert start["forces_origin"] == f"model:{start['model_id']}"
    assert start["in_training_range"] == "true"
    assert len(json.loads(start["keyframes"])) == 5
    assert json.loads(start["trajectory"])["duration_s"] == 15.0
    assert end["outcome"] == "completed"
    assert float(end["period_mean_ms"]) == pytest.approx(10.0)
    assert {"jitter_p99_ms", "jitter_max_ms", "overruns"} <= set(end)
    assert oct(session_file.stat().st_mode & 0o777) == "0o600"  # health data


def test_proto_source_documents_the_built_schema() -> None:
    text = schemas.proto_source()
    for name, kind, number, _ in schemas.STATE_FIELDS:
        assert f"{kind} {name} = {number};" in text
    cls = schemas.liftcli_messages()["State"]
    assert [f.name for f in cls.DESCRIPTOR.fields] == [f[0] for f in schemas.STATE_FIELDS]


# -- a recorder driven by hand ----------------------------------------------------------------


def _state(k: int) -> RobotState:
    return RobotState(k, k * 0.01, 0.5, 1.2, 0.4, 0.0, 0.0, 0.0, 260.0, 15.0, 5.0, 80.0, 7)


def _record(
    path: Path, cycles: int, *, fail_at: int | None = None, finish: bool = True
) -> SessionRecorder:
    rec = SessionRecorder(path, scene=scene_from_recording)
    rec.begin(1_700_000_000_000_000_000, {"profile_id": "demo"})
    rec.event(0, "info", "start")
    for k in range(cycles):
        if fail_at is not None and k == fail_at:
            rec.inject_failure()
        t_ns = k * PERIOD_NS
        rec.state(t_ns, _state(k), True)
        rec.setpoint(t_ns, Setpoint(k * 0.01, 0.5, 1.2, 0.4))
        rec.maybe_flush(t_ns)
    if finish:
        rec.finish({"outcome": "completed"})
    return rec


def _killed_copy(rec: SessionRecorder, dest: Path) -> Path:
    """What SIGKILL would leave: the file as the OS has it now, none of the writer's buffers
    (then the live recorder is closed normally)."""
    dest.write_bytes(rec.path.read_bytes())
    rec.finish({})
    return dest


def test_the_file_on_disk_is_never_more_than_one_flush_interval_behind(tmp_path: Path) -> None:
    path = tmp_path / "live.mcap"
    rec = _record(path, 0, finish=False)
    for k in range(100):
        t_ns = k * PERIOD_NS
        rec.state(t_ns, _state(k), True)
        rec.maybe_flush(t_ns)
        on_disk = [m for m in scan(path).messages if m.topic == "/state"]
        newest = (on_disk[-1].log_time_ns - rec.start_wall_ns) if on_disk else -PERIOD_NS
        assert t_ns - newest <= FLUSH_INTERVAL_S * 1e9 + PERIOD_NS
    rec.finish({})


@pytest.mark.slow
@settings(
    max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(st.floats(0.0, 1.0))
def test_recovery_keeps_every_whole_chunk_of_a_cut_file(tmp_path: Path, cut: float) -> None:
    full = tmp_path / "full.mcap"
    if not full.exists():
        _killed_copy(_record(tmp_path / "live.mcap", 150, finish=False), full)
    data = full.read_bytes()
    cut_at = int(cut * len(data))
    part = tmp_path / f"cut-{cut_at}.mcap"
    part.write_bytes(data[:cut_at])
    out = tmp_path / f"cut-{cut_at}.recovered.mcap"
    out.unlink(missing_ok=True)  # hypothesis may try the same cut twice
    if cut_at < 8:
        with pytest.raises(RecordingError, match="not an MCAP file"):
            recover(part, out)
        return
    report = recover(part, out)
    before = scan(full).messages
    kept = scan(out)
    assert kept.complete
    # What survives is a prefix of what the whole file holds: nothing invented, no gaps.
    assert [(m.topic, m.sequence) for m in kept.messages] == [
        (m.topic, m.sequence) for m in before[: len(kept.messages)]
    ]
    assert report.kept_total == len(kept.messages)
    assert kept.has_metadata("liftcli.recovery")
    assert kept.metadata_named(METADATA_END) == {
        "outcome": "interrupted",
        "reason": "the session did not finish writing its recording (recovered)",
    }


def test_a_killed_recording_recovers_all_but_the_last_flush_interval(tmp_path: Path) -> None:
    path = _killed_copy(
        _record(tmp_path / "live.mcap", 137, finish=False), tmp_path / "killed.mcap"
    )
    info = read_info(path)
    assert not info.complete
    report = recover(path)
    assert report.out == tmp_path / "killed.recovered.mcap"
    states = [m for m in scan(report.out).messages if m.topic == "/state"]
    assert 136 - states[-1].sequence + 1 <= FLUSH_INTERVAL_S / 0.01 + 1
    with pytest.raises(RecordingError, match="already exists"):
        recover(path)


def test_an_io_error_keeps_everything_and_rebuilds_the_file(tmp_path: Path) -> None:
    path = tmp_path / "full-disk.mcap"
    rec = _record(path, 120, fail_at=57, finish=False)
    assert rec.failure is not None and "No space left" in rec.failure
    report = rec.finish({"outcome": "protective-stop"})
    assert report.ok and report.rebuilt
    found = scan(path)
    assert found.complete
    for topic in ("/state", "/setpoint"):
        seqs = [m.sequence for m in found.messages if m.topic == topic]
        assert seqs == list(range(1, 121))  # no loss, no duplicates
    assert found.metadata_named(METADATA_END) == {"outcome": "protective-stop"}


def test_when_the_rebuild_fails_too_the_report_says_how_to_recover(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import liftcli.recording.writer as writer

    def disk_still_full(*args: object, **kwargs: object) -> int:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(writer, "write_indexed", disk_still_full)
    path = tmp_path / "doomed.mcap"
    rec = _record(path, 60, fail_at=30, finish=False)
    report = rec.finish({"outcome": "protective-stop"})
    assert not report.ok
    assert f"liftcli logs recover {path}" in report.problem
    assert recover(path).kept_total > 0  # what was flushed is still recoverable


def test_recordings_are_never_overwritten(tmp_path: Path) -> None:
    path = tmp_path / "taken.mcap"
    path.write_bytes(b"precious")
    with pytest.raises(RecordingError, match="never overwritten"):
        SessionRecorder(path)
    assert path.read_bytes() == b"precious"


def test_a_file_that_is_not_mcap_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "notes.mcap"
    path.write_text("hello")
    with pytest.raises(RecordingError, match="not an MCAP file"):
        read_info(path)
    with pytest.raises(RecordingError, match="no such file"):
        read_info(tmp_path / "missing.mcap")


# the rerun CLI ships with rerun-sdk (a dev dependency) next to this interpreter; CI does not put
# the venv on PATH, and a missing CLI fails the test rather than skipping it
RERUN_CLI = Path(sys.executable).with_name("rerun")


def _mcap_states(path: Path) -> dict[int, Any]:
    """Every /state message of a recording, read with the mcap library: {seq: message}."""
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    with path.open("rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        return {m.seq: m for *_, m in reader.iter_decoded_messages(topics=["/state"])}


def _rrd_states(path: Path) -> dict[int, dict[str, object]]:
    """Every /state row rerun's converter wrote, read with rerun's chunk reader: {seq: fields}."""
    from rerun.chunk import RrdReader

    out: dict[int, dict[str, object]] = {}
    for chunk in RrdReader(path).stream().to_chunks():
        if chunk.entity_path != "/state" or chunk.is_static:
            continue
        for row in chunk.to_record_batch().column("liftcli.State:message").to_pylist():
            (fields,) = row
            out[fields["seq"]] = fields
    return out


@pytest.mark.subprocess
def test_rerun_converts_a_recording_and_a_recovered_one(session_file: Path, tmp_path: Path) -> None:
    assert RERUN_CLI.is_file(), f"{RERUN_CLI} missing: install the dev extra (rerun-sdk)"
    killed = _killed_copy(
        _record(tmp_path / "live.mcap", 80, finish=False), tmp_path / "killed.mcap"
    )
    recovered = recover(killed).out
    for source in (session_file, recovered):
        rrd = tmp_path / f"{source.stem}.rrd"
        proc = subprocess.run(
            [str(RERUN_CLI), "mcap", "convert", str(source), "-o", str(rrd)],
            capture_output=True,
            text=True,
            timeout=120,
            check=False,
        )
        assert proc.returncode == 0, proc.stderr[-2000:]
        # the values rerun decoded from the Protobuf schema are the ones recorded
        recorded, converted = _mcap_states(source), _rrd_states(rrd)
        assert sorted(converted) == sorted(recorded) and len(recorded) > 10
        last = max(recorded)
        for field in ("t_s", "x_m", "alpha_deg", "chest_n"):
            assert converted[last][field] == getattr(recorded[last], field), field


# -- a recorder that cannot start ---------------------------------------------------------------


def test_a_recorder_whose_metadata_cannot_be_written_leaves_no_file(tmp_path: Path) -> None:
    path = tmp_path / "s.mcap"
    rec = SessionRecorder(path)
    assert scan(path).library.startswith("liftcli/")  # the header is on disk at once
    rec.inject_failure()  # the disk fills now, before the session's metadata
    with pytest.raises(RecordingError, match=r"No space left on device.*nothing was recorded"):
        rec.begin(1_700_000_000_000_000_000, {"profile_id": "demo"})
    assert not path.exists()
    report = rec.finish({"outcome": "error"})  # what the runner's emergency path does
    assert not report.ok and "nothing was recorded" in report.problem
    assert list(tmp_path.iterdir()) == []


def test_a_recorder_whose_header_cannot_be_made_durable_leaves_no_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import liftcli.recording.writer as writer

    def no_fsync(fd: int) -> None:
        raise OSError(5, "Input/output error")

    monkeypatch.setattr(writer.os, "fsync", no_fsync)
    with pytest.raises(RecordingError, match=r"cannot create .*s\.mcap: Input/output error"):
        SessionRecorder(tmp_path / "s.mcap")
    assert list(tmp_path.iterdir()) == []


def test_the_recover_command_is_quoted_for_a_shell() -> None:
    import shlex

    from liftcli.recording.writer import recover_command

    assert recover_command(Path("logs/demo/a.mcap")) == "liftcli logs recover logs/demo/a.mcap"
    tricky = Path("/data/it's a $HOME; rm -rf ~.mcap")
    assert shlex.split(recover_command(tricky)) == ["liftcli", "logs", "recover", str(tricky)]


# -- compaction on a clean finish ---------------------------------------------------------------


@pytest.fixture(scope="module")
def crash_safe_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The same 15 s session as ``session_file``, left as the crash-safe recorder wrote it."""
    import functools

    import liftcli.recording.writer as writer

    out = tmp_path_factory.mktemp("raw") / "lift.mcap"
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(writer, "SessionRecorder", functools.partial(SessionRecorder, compact=False))
        result = run_session(
            SessionRequest(
                "demo", profiles_folder=BUNDLED_PROFILES, duration_s=15.0, speed="max", out=out
            )
        )
    assert result.outcome == "completed" and result.recording_ok
    return out


def _chunk_count(path: Path) -> int:
    from mcap.reader import make_reader

    with path.open("rb") as fh:
        summary = make_reader(fh).get_summary()
    assert summary is not None
    return len(summary.chunk_indexes)


def _compacted(path: Path) -> bool:
    """Large chunks only: every chunk holds at least CHUNK_SIZE_BYTES of messages but the
    sparse topics' own chunk (the first) and the last one."""
    from mcap.reader import make_reader

    from liftcli.recording.compaction import CHUNK_SIZE_BYTES

    with path.open("rb") as fh:
        summary = make_reader(fh).get_summary()
    assert summary is not None
    small = [c for c in summary.chunk_indexes if c.uncompressed_size < CHUNK_SIZE_BYTES]
    return len(small) <= 2


@pytest.mark.slow
def test_the_sparse_topics_have_a_chunk_of_their_own(session_file: Path) -> None:
    """`logs info` reads the events: they sit in the small first chunk, so it decompresses
    that one and not the lift."""
    from mcap.reader import make_reader

    from liftcli.recording.compaction import SPARSE_TOPICS

    with session_file.open("rb") as fh:
        summary = make_reader(fh).get_summary()
    assert summary is not None
    by_id = {c.id: c.topic for c in summary.channels.values()}
    first, *rest = sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
    assert {by_id[i] for i in first.message_index_offsets} <= SPARSE_TOPICS
    assert "/events" in {by_id[i] for i in first.message_index_offsets}
    assert rest  # a session long enough for more than one chunk
    assert all(not ({by_id[i] for i in c.message_index_offsets} & SPARSE_TOPICS) for c in rest)


@pytest.mark.slow
@pytest.mark.parametrize("scene", [False, True])
def test_compaction_makes_the_file_smaller_and_keeps_every_message(
    crash_safe_file: Path, tmp_path: Path, scene: bool
) -> None:
    from liftcli.recording.compaction import compact

    path = tmp_path / "lift.mcap"
    path.write_bytes(crash_safe_file.read_bytes())
    before = scan(path)
    assert _chunk_count(path) > 100  # flushed every 50 ms
    done = compact(path, len(before.messages), scene=scene_from_recording if scene else None)
    assert done.ok, done.problem
    after = scan(path)
    assert after.complete and _compacted(path)
    assert done.size_after_bytes == path.stat().st_size
    # the crash-safe file's every message, byte for byte (with the scene, /tf only at the
    # figure's instants and at its ends), and its metadata
    figure = {m.log_time_ns for m in after.messages if m.topic == "/figure/tf"}
    tf = [m.log_time_ns for m in before.messages if m.topic == "/tf"]
    kept = {*figure, tf[0], tf[-1]} if scene else set(tf)
    old = {(m.topic, m.sequence): m for m in before.messages
           if m.topic != "/tf" or m.log_time_ns in kept}  # fmt: skip
    new = {(m.topic, m.sequence): m for m in after.messages if m.topic in before.channels}
    assert new == old
    assert after.metadata == before.metadata
    assert (len(figure) > 0) == scene == (done.scene_messages > 0)
    shrink = 1 - done.size_after_bytes / done.size_before_bytes
    assert shrink >= 0.25, shrink  # issue 11: at least 20 % smaller, the 3-D figure included
    assert oct(path.stat().st_mode & 0o777) == "0o600"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["lift.mcap"]  # no temporary left


@pytest.mark.slow
def test_the_session_says_how_many_messages_its_finished_file_holds(
    demo_session: tuple[Path, dict[str, Any]],
) -> None:
    """What ``session run`` reports is what ``logs info`` then counts in the file (the demo's
    15 s session at --speed max, --json: conftest's demo_session)."""
    out, doc = demo_session
    assert doc["messages"] == sum(read_info(out).counts.values()) == len(scan(out).messages)


@pytest.mark.slow
def test_a_finished_session_is_compacted_with_its_scene(session_file: Path, tmp_path: Path) -> None:
    found = scan(session_file)
    assert found.complete and _compacted(session_file)
    assert {"/figure/tf", "/figure/scene", "/figure/moving"} <= set(found.channels)
    # its end record comes after the messages, as the recorder wrote it: a copy cut short
    # does not claim an end it lacks
    data = session_file.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    assert scan(cut).has_metadata(METADATA_START)
    assert not scan(cut).has_metadata(METADATA_END)


@pytest.mark.slow
@pytest.mark.parametrize("failure", ["write", "verify", "rename"])
def test_a_failed_compaction_keeps_the_recording_as_written(
    crash_safe_file: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, failure: str
) -> None:
    import liftcli.recording.compaction as compaction

    path = tmp_path / "lift.mcap"
    original = crash_safe_file.read_bytes()
    path.write_bytes(original)
    real_write = compaction._write

    def full_disk(fh: Any, *args: Any) -> None:
        real_write(fh, *args)
        raise OSError(28, "No space left on device")

    def bad_copy(*args: Any) -> None:
        raise RecordingError("reads back 3 messages")

    def no_rename(*args: Any) -> None:
        raise OSError(5, "Input/output error")

    if failure == "write":
        monkeypatch.setattr(compaction, "_write", full_disk)
    elif failure == "verify":
        monkeypatch.setattr(compaction, "verify", bad_copy)
    else:
        monkeypatch.setattr(compaction.os, "replace", no_rename)
    done = compaction.compact(path, scene=scene_from_recording)
    assert not done.ok and "kept as written" in done.problem
    assert path.read_bytes() == original
    assert sorted(p.name for p in tmp_path.iterdir()) == ["lift.mcap"]


def test_a_recorder_whose_compaction_fails_still_reports_a_complete_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import liftcli.recording.compaction as compaction

    monkeypatch.setattr(compaction, "verify", lambda *a: (_ for _ in ()).throw(RecordingError("x")))
    rec = _record(tmp_path / "s.mcap", 30)
    path = rec.path
    found = scan(path)
    assert found.complete and _chunk_count(path) > 1  # the crash-safe file, complete
    assert len([m for m in found.messages if m.topic == "/state"]) == 30


def test_compaction_leaves_an_incomplete_file_alone(tmp_path: Path) -> None:
    from liftcli.recording.compaction import compact

    live = _record(tmp_path / "live.mcap", 40, finish=False)
    cut = _killed_copy(live, tmp_path / "killed.mcap")
    data = cut.read_bytes()
    done = compact(cut)
    assert not done.ok and "not complete" in done.problem
    assert cut.read_bytes() == data


@pytest.mark.slow
def test_verification_catches_a_damaged_chunk(crash_safe_file: Path, tmp_path: Path) -> None:
    from liftcli.recording.compaction import compact, verify

    path = tmp_path / "lift.mcap"
    path.write_bytes(crash_safe_file.read_bytes())
    assert compact(path).ok
    found = scan(path)
    counts: dict[str, int] = {}
    for m in found.messages:
        counts[m.topic] = counts.get(m.topic, 0) + 1
    names = [n for n, _ in found.metadata]
    verify(path, counts, names)
    with pytest.raises(RecordingError, match="not"):
        verify(path, {**counts, "/state": counts["/state"] + 1}, names)
    data = path.read_bytes()
    for at in (len(data) // 3, len(data) // 5):  # inside the one chunk
        damaged = bytearray(data)
        damaged[at] ^= 0xFF
        path.write_bytes(bytes(damaged))
        with pytest.raises(RecordingError, match=r"does not match its CRC|does not decompress"):
            verify(path, counts, names)


@pytest.mark.slow
def test_a_flipped_byte_is_said_as_damage_not_as_a_cut(session_file: Path, tmp_path: Path) -> None:
    """A byte flipped inside the compacted file's large chunk: review and recover say the file
    is damaged, not that it was cut short; only that chunk is lost. The records after it are
    read: review finds the end record (the session completed), and recover keeps every
    message of the other chunks, up to the session's last."""
    from typer.testing import CliRunner

    from liftcli.cli.app import app

    data = bytearray(session_file.read_bytes())
    data[len(data) // 3] ^= 0x55
    damaged = tmp_path / "d.mcap"
    damaged.write_bytes(bytes(data))
    result = CliRunner().invoke(
        app, ["review", str(damaged), "--profiles-dir", str(BUNDLED_PROFILES)]
    )
    assert result.exit_code == 0, result.stderr
    assert "the recording is damaged (the record at offset" in result.stdout
    assert "bytes skipped, the records after it read)" in result.stdout
    assert "end: completed" in result.stdout
    assert "truncated" not in result.stdout and "nothing after the damage" not in result.stdout
    out = tmp_path / "r.mcap"
    result = CliRunner().invoke(app, ["logs", "recover", str(damaged), "--out", str(out)])
    assert result.exit_code == 0, result.stderr
    assert result.stdout.startswith(f"{damaged} was damaged (the record at offset")
    whole, kept = scan(session_file), scan(out)
    lost = {(m.topic, m.sequence) for m in whole.messages} - {
        (m.topic, m.sequence) for m in kept.messages
    }
    assert lost and kept.complete
    # the states after the damaged chunk are kept, up to the last, and the lost ones are one
    # stretch of the session: the chunk's
    states = [m.log_time_ns for m in whole.messages if m.topic == schemas.TOPIC_STATE]
    kept_states = [m.log_time_ns for m in kept.messages if m.topic == schemas.TOPIC_STATE]
    assert kept_states[-1] == states[-1]
    gone = sorted(set(states) - set(kept_states))
    assert gone and [t for t in states if gone[0] <= t <= gone[-1]] == gone


@pytest.mark.subprocess
def test_rerun_does_not_flag_a_compacted_recording_for_chunk_excess(
    session_file: Path, tmp_path: Path
) -> None:
    rrd = tmp_path / "lift.rrd"
    convert = subprocess.run(
        [str(RERUN_CLI), "mcap", "convert", str(session_file), "-o", str(rrd)],
        capture_output=True, text=True, timeout=120, check=False,
    )  # fmt: skip
    assert convert.returncode == 0, convert.stderr[-2000:]
    stats = subprocess.run(
        [str(RERUN_CLI), "rrd", "stats", str(rrd)],
        capture_output=True, text=True, timeout=120, check=False,
    )  # fmt: skip
    assert stats.returncode == 0, stats.stderr[-2000:]
    text = stats.stdout + stats.stderr
    assert "Optimization check" in text and "unoptimized" not in text, text[-1500:]
