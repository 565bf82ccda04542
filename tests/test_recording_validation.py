"""A recording is input: wrong metadata, corrupt messages and garbage schemas are exit 2 naming
the field (logs info, replay, review, logs list); a file cut anywhere always says why."""

from __future__ import annotations

import json
import subprocess
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from conftest import assert_bad_input, copy_recording, python_process
from hostile_mcap import (
    DELETE,
    delimited,
    hostile_copy,
    nested_schema,
    record_boundaries,
    tag,
    varint,
)
from typer.testing import CliRunner

from liftcli.cli.app import app
from liftcli.errors import RecordingError
from liftcli.recording.mcapio import scan
from liftcli.recording.reader import open_recording
from liftcli.recording.recovery import default_out, recover
from liftcli.recording.writer import SessionRecorder
from liftcli.robot.interface import RobotState, Setpoint

SESSION, END, RECOVERY = "liftcli.session", "liftcli.session.end", "liftcli.recovery"


def invoke(*args: str):  # type: ignore[no-untyped-def]
    return CliRunner().invoke(app, list(args), env={"COLUMNS": "200"})


@pytest.fixture(scope="module")
def recording(
    demo_session: tuple[Path, dict[str, Any]], tmp_path_factory: pytest.TempPathFactory
) -> Path:
    """A real 15 s mock session (the demo's shortest lift is 14.7 s), at --speed max (recorded
    once per run: conftest's demo_session)."""
    return copy_recording(demo_session[0], tmp_path_factory.mktemp("rec") / "demo.mcap")


@pytest.fixture(scope="module")
def recovered(recording: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The recording cut in half and recovered: it holds a liftcli.recovery record."""
    folder = tmp_path_factory.mktemp("cut")
    data = recording.read_bytes()
    cut = folder / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    return recover(cut).out


# -- metadata of the wrong kind -----------------------------------------------------------------

# (record, field, value, what the message says it must be)
WRONG_METADATA = [
    (SESSION, "start_wall_ns", "abc", "a whole number of nanoseconds"),
    (SESSION, "start_wall_ns", "-5", "a whole number of nanoseconds"),
    (SESSION, "start_wall_ns", "1" + "0" * 30, "a whole number of nanoseconds"),
    (SESSION, "started_utc", "yesterday", "an ISO 8601 time"),
    (SESSION, "robot_config", "abc", "a JSON object"),
    (SESSION, "robot_config", "[1, 2]", "a JSON object"),
    (SESSION, "faults", "5", "a JSON list of texts"),
    (SESSION, "faults", "[1]", "a JSON list of texts"),
    (SESSION, "safety_limits", "1e999", "a JSON object of finite numbers"),
    (SESSION, "safety_limits", '{"chest_n": "high"}', "a JSON object of finite numbers"),
    (SESSION, "safety_limits", '{"chest_n": 1e999}', "a JSON object of finite numbers"),
    (SESSION, "safety_limits", '{"chest_n": NaN}', "a JSON object of finite numbers"),
    (SESSION, "profile_height_mm", "tall", "a positive number"),
    (SESSION, "profile_weight_kg", "-70", "a positive number"),
    (SESSION, "profile_weight_kg", "nan", "a positive number"),
    (SESSION, "rate_hz", "0", "a positive number"),
    (SESSION, "trajectory", '{"duration_s": "long"}', "a JSON object (duration_s > 0"),
    (SESSION, "trajectory", "null", "a JSON object (duration_s > 0"),
    (SESSION, "trajectory", '{"knot_velocities": [[0, "x", 0]]}', "a JSON object (duration_s"),
    (SESSION, "keyframes", "{}", "a JSON list of objects"),
    (SESSION, "in_training_range", '"yes"', "true, false or null"),
    (END, "cycles", "many", "a whole number"),
    (END, "period_mean_ms", "fast", "a finite number"),
    (END, "stopped_at_s", "soon", "a finite number"),
]
COMMANDS = {
    "logs info": lambda path, tmp: ["logs", "info", str(path)],
    "replay": lambda path, tmp: [
        "replay",
        str(path),
        "--viewer",
        "meshcat",
        "--save",
        str(tmp / "view.html"),
    ],
    "review": lambda path, tmp: ["review", str(path)],
}
READERS = {**COMMANDS, "review compare": lambda path, tmp: ["review", "compare", str(path),
                                                           str(path)]}  # fmt: skip


def _ids(case: tuple[str, str, str, str]) -> str:
    return f"{case[0].rsplit('.', 1)[-1]}.{case[1]}={case[2][:12]}"


@pytest.mark.slow
@pytest.mark.parametrize("case", WRONG_METADATA, ids=_ids)
def test_metadata_of_the_wrong_kind_is_exit_2_naming_the_field(
    case: tuple[str, str, str, str], recording: Path, tmp_path: Path
) -> None:
    record, field, value, kind = case
    path = hostile_copy(recording, tmp_path / "hostile.mcap", metadata={record: {field: value}})
    for name, args in COMMANDS.items():
        line = assert_bad_input(invoke(*args(path, tmp_path)))
        assert f"{path}: recording metadata {record}.{field} is " in line, (name, line)
        assert kind in line, (name, line)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["hostile.mcap"]  # no view written


@pytest.mark.slow
def test_a_recovery_record_of_the_wrong_kind_is_exit_2(recovered: Path, tmp_path: Path) -> None:
    assert invoke("logs", "info", str(recovered)).exit_code == 0
    path = hostile_copy(recovered, tmp_path / "r.mcap", metadata={RECOVERY: {"kept_messages": "x"}})
    line = assert_bad_input(invoke("logs", "info", str(path)))
    assert "liftcli.recovery.kept_messages is 'x', not a whole number" in line


@pytest.mark.slow
def test_missing_and_empty_fields_are_allowed(recording: Path, tmp_path: Path) -> None:
    """Older recordings lack fields: each reader does without them."""
    path = hostile_copy(
        recording,
        tmp_path / "old.mcap",
        metadata={
            SESSION: {"start_wall_ns": "", "faults": DELETE, "safety_limits": DELETE,
                      "robot_config": DELETE, "started_utc": DELETE},
            END: {"period_mean_ms": DELETE, "stopped_at_s": ""},
        },
    )  # fmt: skip
    info = invoke("logs", "info", str(path))
    assert info.exit_code == 0, info.stderr
    assert "limits:" not in info.stdout and "loop (" not in info.stdout
    assert invoke("review", str(path)).exit_code == 0
    listed = invoke("logs", "list", str(tmp_path))
    assert listed.exit_code == 0 and "old.mcap" in listed.stdout and "completed" in listed.stdout


@pytest.mark.slow
def test_a_robot_config_that_is_not_one_is_exit_2_in_replay(
    recording: Path, tmp_path: Path
) -> None:
    for value in ('{"axes": 5}', '{"axes": {"x": {"min_m": 2, "max_m": 1}}}'):
        path = hostile_copy(
            recording, tmp_path / "r.mcap", metadata={SESSION: {"robot_config": value}}
        )
        save = tmp_path / "v.html"
        line = assert_bad_input(
            invoke("replay", str(path), "--viewer", "meshcat", "--save", str(save))
        )
        assert f"{path}: recording metadata robot_config" in line, line
        assert not save.exists()


@pytest.mark.slow
def test_logs_list_names_the_bad_field_and_goes_on(recording: Path, tmp_path: Path) -> None:
    folder = tmp_path / "logs"
    folder.mkdir()
    (folder / "good.mcap").write_bytes(recording.read_bytes())
    hostile_copy(recording, folder / "bad.mcap", metadata={SESSION: {"start_wall_ns": "abc"}})
    result = invoke("logs", "list", str(folder))
    assert result.exit_code == 0, result.stderr
    bad = next(line for line in result.stdout.splitlines() if "bad.mcap" in line)
    assert "unreadable" in bad and "start_wall_ns" in bad
    good = next(line for line in result.stdout.splitlines() if "good.mcap" in line)
    assert "completed" in good


# -- messages and schemas -----------------------------------------------------------------------


def _state_schema(recording: Path) -> bytes:
    schema = scan(recording).channels["/state"].schema
    assert schema is not None
    return schema.data


def _after_message_3(extra: bytes) -> Callable[[int, bytes], bytes]:
    return lambda i, data: data + extra if i == 3 else data


HOSTILE_CONTENT = {
    # name: (hostile_copy arguments, commands that read it, a phrase of the message)
    "corrupt event": (
        {"payload": {"/events": lambda i, data: b"\xff\xff\xff\xff" if i == 1 else data}},
        ("logs info", "replay", "review"),
        "/events",
    ),
    "garbage event schema": (
        {"schema_data": {"/events": b"garbage\xff\x00"}},
        ("logs info", "replay", "review"),
        "/events: its schema 'foxglove.Log' does not parse",
    ),
    "event schema names a missing type": (
        {"schema_name": {"/events": "foxglove.Nope"}},
        ("logs info", "replay", "review"),
        "/events: its schema 'foxglove.Nope' does not parse",
    ),
    "garbage state schema": (
        {"schema_data": {"/state": b"\x0a\x05junk!"}},
        ("replay", "review"),
        "/state",
    ),
    "corrupt state message": (
        {"payload": {"/state": lambda i, data: b"\x0a\xff\xff" if i == 3 else data}},
        ("replay", "review"),
        "/state",
    ),
    # issue 18, finding 7: what crashed the hand-written readers (tests/test_hostile_readers.py)
    "event schema nested 3000 deep": (
        {"schema_data": {"/events": nested_schema(3000)}},
        ("logs info", "replay", "review", "review compare"),
        "/events: its schema 'foxglove.Log' does not parse",
    ),
    "state length of 2^64 - 2^40": (
        {"payload": {"/state": _after_message_3(delimited(15, b"", length=2**64 - 2**40))}},
        ("replay", "review", "review compare"),
        "/state: message 3 does not decode",
    ),
    "state tag of 2^40": (
        {"payload": {"/state": _after_message_3(varint(2**40) + varint(1))}},
        ("replay", "review", "review compare"),
        "/state: message 3 does not decode",
    ),
    "state field number 0": (
        {"payload": {"/state": _after_message_3(tag(0, 0) + varint(1))}},
        ("replay", "review", "review compare"),
        "/state: message 3 does not decode",
    ),
}


@pytest.mark.slow
@pytest.mark.parametrize("case", sorted(HOSTILE_CONTENT))
def test_corrupt_messages_and_schemas_are_exit_2_naming_the_topic(
    case: str, recording: Path, tmp_path: Path
) -> None:
    edits, commands, phrase = HOSTILE_CONTENT[case]
    path = hostile_copy(recording, tmp_path / "hostile.mcap", **edits)  # type: ignore[arg-type]
    for name in commands:
        line = assert_bad_input(invoke(*READERS[name](path, tmp_path)))
        assert str(path) in line and phrase in line, (name, line)


@pytest.mark.slow
def test_an_events_topic_with_another_message_type_is_refused(
    recording: Path, tmp_path: Path
) -> None:
    """A well-formed schema of the wrong message: /events carrying liftcli.State."""
    path = hostile_copy(
        recording,
        tmp_path / "swapped.mcap",
        schema_data={"/events": _state_schema(recording)},
        schema_name={"/events": "liftcli.State"},
    )
    for name in ("logs info", "replay", "review"):
        line = assert_bad_input(invoke(*COMMANDS[name](path, tmp_path)))
        assert "/events" in line, (name, line)


@pytest.mark.slow
def test_text_from_a_recording_never_reaches_the_terminal_raw(
    recording: Path, tmp_path: Path
) -> None:
    from foxglove_schemas_protobuf.Log_pb2 import Log

    def evil_event(i: int, data: bytes) -> bytes:
        msg = Log.FromString(data)
        msg.message = "phase \x1b[2J\x1b]0;pwned\x07 done\r"
        return msg.SerializeToString()

    path = hostile_copy(
        recording,
        tmp_path / "evil.mcap",
        metadata={SESSION: {"profile_id": "p\x1b[31m1", "robot_kind": "[bold]mock[/]"}},
        payload={"/events": evil_event},
    )
    for args in (("logs", "info", str(path)), ("logs", "list", str(tmp_path))):
        result = invoke(*args)
        assert result.exit_code == 0, result.stderr
        shown = result.stdout + result.stderr
        assert "\x1b" not in shown and "\x07" not in shown and "\r" not in shown
        assert "p\\x1b[31m1" in shown
    assert "\\x1b[2J" in invoke("logs", "info", str(path)).stdout
    assert "[bold]mock[/]" in invoke("logs", "info", str(path)).stdout


# -- a file cut anywhere says why ---------------------------------------------------------------


def _small_recording(path: Path) -> Path:
    """A real recording of 20 cycles: a few chunks, their indexes, the summary, the footer."""
    rec = SessionRecorder(path, compact=False)  # the crash-safe form, as a crash leaves it
    rec.begin(1_700_000_000_000_000_000, {"profile_id": "demo"})
    rec.event(0, "info", "start")
    for k in range(20):
        t_ns = k * 10_000_000
        state = RobotState(k, k * 0.01, 0.5, 1.2, 0.4, 0.0, 0.0, 0.0, 260.0, 15.0, 5.0, 80.0, 7)
        rec.state(t_ns, state, True)
        rec.setpoint(t_ns, Setpoint(k * 0.01, 0.5, 1.2, 0.4))
        rec.maybe_flush(t_ns)
    rec.finish({"outcome": "completed"})
    return path


def _cuts(path: Path) -> list[int]:
    """Every record boundary, and points inside each record and inside its 9-byte header."""
    cuts = set()
    for offset, _, length in record_boundaries(path):
        cuts.update({offset, offset + 1, offset + 8, offset + 9, offset + length // 2,
                     offset + length - 1})  # fmt: skip
    size = path.stat().st_size
    cuts.update({size - 8, size - 4, size - 1})  # inside the closing magic
    return sorted(c for c in cuts if 8 <= c < size)


@pytest.mark.slow
def test_a_cut_at_every_boundary_and_inside_every_record_says_why(tmp_path: Path) -> None:
    full = _small_recording(tmp_path / "full.mcap")
    data = full.read_bytes()
    records = record_boundaries(full)
    assert len(records) > 15 and records[-1][1] == 0x02  # chunks, indexes, summary, footer
    assert scan(full).complete and scan(full).problem == ""
    boundaries = {offset for offset, _, _ in records}
    before = [(m.topic, m.sequence) for m in scan(full).messages]
    for cut in _cuts(full):
        part = tmp_path / f"cut-{cut}.mcap"
        part.write_bytes(data[:cut])
        found, fast = scan(part), open_recording(part)
        fast.columns("/state", ("x_m",))
        where = "at a boundary" if cut in boundaries else "inside a record"
        assert not found.complete and found.problem, (cut, where)
        assert not fast.complete and fast.problem, (cut, where)
        if cut in boundaries and not found.messages and not found.metadata:
            # before the session's start record: nothing to recover, and no file written
            with pytest.raises(RecordingError, match="nothing of a session to recover"):
                recover(part)
            assert not default_out(part).exists()
        elif cut in boundaries:  # the case that used to say nothing
            assert "without its footer" in found.problem, (cut, found.problem)
            out = recover(part)  # and what survives is a prefix: nothing invented, no gaps
            kept = scan(out.out)
            assert kept.complete and out.problem == found.problem
            assert [(m.topic, m.sequence) for m in kept.messages] == before[: len(kept.messages)]
            out.out.unlink()
        part.unlink()


def test_a_file_cut_inside_its_start_record_is_nothing_to_recover(tmp_path: Path) -> None:
    """A session killed as it began, its start record cut: recover says so in one line, exit
    2, and writes no file (it wrote an empty "recovered" file that logs info called an
    interrupted session, and that review refused as no session)."""
    full = _small_recording(tmp_path / "full.mcap")
    start = next(off for off, op, _ in record_boundaries(full) if op == 0x0C)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(full.read_bytes()[: start + 20])
    line = assert_bad_input(invoke("logs", "recover", str(cut)))
    assert line.startswith(f"liftcli: error: {cut}: nothing of a session to recover (the last ")
    assert line.endswith(
        f" bytes at offset {start}) is cut off; kept nothing of it): no file was written"
    )
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cut.mcap", "full.mcap"]
    # logs info says the same, not "recover it with liftcli logs recover ..."
    first = invoke("logs", "info", str(cut)).stdout.splitlines()[0]
    assert "nothing of a session in it: nothing can be replayed or recovered: delete it" in first
    assert "logs recover" not in first


def test_logs_info_calls_a_flipped_byte_damage_and_a_cut_truncation(tmp_path: Path) -> None:
    full = _small_recording(tmp_path / "full.mcap")
    start = next(off for off, op, _ in record_boundaries(full) if op == 0x0C)
    data = bytearray(full.read_bytes())
    data[start + 30 : start + 34] = b"\xff\xff\xff\xff"  # inside the start record's text
    flipped = tmp_path / "flipped.mcap"
    flipped.write_bytes(bytes(data))
    first = invoke("logs", "info", str(flipped)).stdout.splitlines()[0]
    assert first.startswith(f"{flipped}: DAMAGED (the record at offset {start} is damaged"), first
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(full.read_bytes()[: full.stat().st_size // 2])
    assert f"{cut}: TRUNCATED (" in invoke("logs", "info", str(cut)).stdout


def test_logs_info_and_list_say_why_a_cut_file_is_incomplete(tmp_path: Path) -> None:
    full = _small_recording(tmp_path / "full.mcap")
    chunks = [offset for offset, opcode, _ in record_boundaries(full) if opcode == 0x06]
    boundary = chunks[2]  # mid-session: two chunks and their indexes are whole
    cut = tmp_path / "logs" / "cut at boundary.mcap"
    cut.parent.mkdir()
    cut.write_bytes(full.read_bytes()[:boundary])
    info = invoke("logs", "info", str(cut))
    assert info.exit_code == 0, info.stderr
    first = info.stdout.splitlines()[0]
    assert "TRUNCATED (the file ends after the record before offset" in first
    assert first.endswith(f"recover it with liftcli logs recover '{cut}'; {first.split('; ')[-1]}")
    listed = invoke("logs", "list", str(cut.parent))
    assert "interrupted (truncated)" in listed.stdout


# -- leftovers of a session that never began ----------------------------------------------------


@pytest.mark.slow
def test_logs_list_skips_leftovers_with_a_note(recording: Path, tmp_path: Path) -> None:
    folder = tmp_path / "logs"
    (folder / "demo").mkdir(parents=True)
    (folder / "demo" / "good.mcap").write_bytes(recording.read_bytes())
    (folder / "demo" / "empty.mcap").write_bytes(b"")
    (folder / "demo" / "magic.mcap").write_bytes(recording.read_bytes()[:5])
    header_end = record_boundaries(recording)[1][0]  # the magic and the header record
    (folder / "demo" / "header.mcap").write_bytes(recording.read_bytes()[:header_end])
    (folder / "junk.mcap").write_text("not mcap")
    result = invoke("logs", "list", str(folder))
    assert result.exit_code == 0, result.stderr
    for name in ("empty.mcap", "magic.mcap", "header.mcap"):
        assert name not in result.stdout
        note = next(line for line in result.stderr.splitlines() if name in line)
        # cut short, all three (it said "damaged" of every leftover, a flipped byte or not)
        assert note.startswith("liftcli: warning: skipped ") and "truncated, not a session" in note
    assert "good.mcap" in result.stdout and "completed" in result.stdout
    assert "junk.mcap" in result.stdout and "unreadable" in result.stdout  # not a leftover
    json.dumps(result.stdout)  # plain text


@pytest.mark.subprocess
def test_logs_list_never_opens_a_fifo_blocking(recording: Path, tmp_path: Path) -> None:
    """In a subprocess: a listing that opened the FIFO would wait for a writer for ever."""
    import os

    (tmp_path / "good.mcap").write_bytes(recording.read_bytes())
    os.mkfifo(tmp_path / "pipe.mcap")
    done = python_process(
        "-m", "liftcli", "logs", "list", str(tmp_path), env={**os.environ, "COLUMNS": "200"}
    )
    assert done.returncode == 0, done.stderr
    pipe = next(line for line in done.stdout.splitlines() if "pipe.mcap" in line)
    assert "unreadable: it is a FIFO (named pipe), not a regular file" in pipe
    line = assert_bad_input_text(
        python_process("-m", "liftcli", "logs", "info", str(tmp_path / "pipe.mcap"))
    )
    assert "FIFO" in line


def assert_bad_input_text(done: subprocess.CompletedProcess[str]) -> str:
    assert done.returncode == 2, (done.returncode, done.stderr)
    (line,) = done.stderr.splitlines()
    assert line.startswith("liftcli: error:") and done.stdout == ""
    return line


@pytest.mark.slow
def test_a_damaged_session_record_is_said_as_lost_not_as_no_session(
    recording: Path, tmp_path: Path
) -> None:
    """A flipped byte in the start record of a finished file: review, replay and rate said
    "not a liftcli session recording", and so did they of the file `logs recover` made of it."""
    start = next(off for off, op, _ in record_boundaries(recording) if op == 0x0C)
    data = bytearray(recording.read_bytes())
    data[start + 200 : start + 204] = b"\xff\xff\xff\xff"
    path = tmp_path / "flipped.mcap"
    path.write_bytes(bytes(data))
    lost = f"{path}: its session record (liftcli.session) cannot be read: the file is damaged ("
    for args in (["review"], ["replay", "--viewer", "meshcat", "--out", str(tmp_path / "v.html")],
                 ["review", "rate", "--overall", "5"]):  # fmt: skip
        line = assert_bad_input(invoke(*args, str(path)))
        assert line.startswith(f"liftcli: error: {lost}"), (args, line)
        assert line.endswith("without it nothing says whom it lifted or with what plan"), line
    assert invoke("logs", "recover", str(path)).exit_code == 0
    line = assert_bad_input(invoke("review", str(default_out(path))))
    assert (
        f"it holds no session record (liftcli.session): it was recovered from {path}, which "
        "was damaged ("
    ) in line
