"""Reading recorded sessions for replay and review: the fast reader against liftcli.recording's,
the vectorised Protobuf decoder against protobuf, damaged and foreign files, the catalogue."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from conftest import BARE_SESSION, BUNDLED_PROFILES, bare_mcap
from hypothesis import given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from liftcli.cli.app import app
from liftcli.errors import InputError, RecordingError
from liftcli.recording import _columns, _wire, schemas
from liftcli.recording.mcapio import scan
from liftcli.recording.reader import decoded, open_recording
from liftcli.replay.session import list_sessions, read_session, session_scene


def run_session(out: Path, *extra: str, duration: str = "15") -> Path:
    args = ["session", "run", "demo", "--robot", "mock",
            "--profiles-dir", str(BUNDLED_PROFILES), "--speed", "max", "--duration", duration,
            "--out", str(out), *extra]  # fmt: skip
    result = CliRunner().invoke(app, args)
    assert out.is_file(), (result.exit_code, result.stdout, result.stderr)
    return out


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return run_session(tmp_path_factory.mktemp("rec") / "demo.mcap")


@pytest.fixture(scope="module")
def crash_safe(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The session as the recorder writes it while it runs (a finished one is compacted):
    what a crash cuts short."""
    import functools

    import liftcli.recording.writer as writer

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(
            writer, "SessionRecorder", functools.partial(writer.SessionRecorder, compact=False)
        )
        return run_session(tmp_path_factory.mktemp("raw") / "demo.mcap")


@pytest.fixture(scope="module")
def stopped(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return run_session(tmp_path_factory.mktemp("rec") / "stop.mcap", "--fault", "chest-spike@3")


@pytest.mark.slow
def test_reader_agrees_with_liftcli_recording(recording: Path) -> None:
    rec = read_session(recording)
    found = scan(recording)
    start = int(found.metadata_named("liftcli.session")["start_wall_ns"])  # type: ignore[index]
    states = list(decoded(found, schemas.TOPIC_STATE))
    setpoints = list(decoded(found, schemas.TOPIC_SETPOINT))
    assert len(rec.state.t_s) == len(states) and len(rec.setpoint.t_s) == len(setpoints)
    np.testing.assert_allclose(rec.state.t_s, [(t - start) * 1e-9 for t, _ in states])
    for name in ("x_m", "y_m", "chest_n", "armpit_n", "foot_x_n", "foot_y_n", "flags"):
        np.testing.assert_array_equal(rec.state.values[name], [getattr(m, name) for _, m in states])
    np.testing.assert_allclose(
        rec.state.values["alpha_rad"], [math.radians(m.alpha_deg) for _, m in states]
    )
    np.testing.assert_array_equal(
        rec.setpoint.values["predicted_chest_n"], [m.predicted_chest_n for _, m in setpoints]
    )
    events = list(decoded(found, schemas.TOPIC_EVENTS))
    assert [e.text for e in rec.events] == [m.message for _, m in events]
    assert rec.complete and rec.outcome == "completed"
    assert rec.duration_s == 15.0
    assert rec.limits["chest_n"] == json.loads(rec.session["safety_limits"])["chest_n"]


@pytest.mark.slow
def test_fast_and_message_by_message_decoding_agree(recording: Path) -> None:
    contents = _columns.read_contents(recording.read_bytes())
    msgs = contents.topics[schemas.TOPIC_STATE]
    names = tuple(f[0] for f in schemas.STATE_FIELDS)
    fields = _wire.message_fields(msgs.channel.schema)
    assert fields is not None
    fast = _wire.decode_wire(contents.buffer, msgs.starts, msgs.lengths, fields, names)
    assert fast is not None  # liftcli's own messages take the vectorised path
    decode = [m for _, m in open_recording(recording).messages(schemas.TOPIC_STATE)]
    for n in names:
        np.testing.assert_array_equal(fast[n], [float(getattr(m, n)) for m in decode])


def _state_class() -> Any:
    return schemas.liftcli_messages()["State"]


doubles = st.floats(allow_nan=True, allow_infinity=True, width=64)


@pytest.mark.slow
@given(
    st.lists(
        st.tuples(doubles, doubles, st.integers(0, 2**64 - 1), st.integers(0, 2**32 - 1),
                  st.booleans()),
        min_size=1,
        max_size=40,
    )
)  # fmt: skip
@settings(max_examples=150, deadline=None)
def test_vectorised_decoder_reads_what_protobuf_writes(rows: list[tuple]) -> None:
    """Any State messages (zeros omitted, long varints, NaN and infinities) decode alike."""
    cls = _state_class()
    blobs = [
        cls(x_m=x, chest_n=c, seq=seq, flags=flags, fresh=fresh).SerializeToString()
        for x, c, seq, flags, fresh in rows
    ]
    buf = np.frombuffer(b"".join(blobs), np.uint8)
    lengths = np.array([len(b) for b in blobs], np.int64)
    starts = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64)

    class _Schema:
        encoding = "protobuf"
        name = cls.DESCRIPTOR.full_name
        data = schemas.file_descriptor_set(cls)

    fields = _wire.message_fields(_Schema)
    assert fields is not None
    names = ("x_m", "chest_n", "seq", "flags", "fresh", "foot_y_n")
    got = _wire.decode_wire(buf, starts, lengths, fields, names)
    assert got is not None
    for i, (x, c, seq, flags, fresh) in enumerate(rows):
        np.testing.assert_equal(got["x_m"][i], x)
        np.testing.assert_equal(got["chest_n"][i], c)
        assert got["seq"][i] == float(seq) and got["flags"][i] == float(flags)
        assert got["fresh"][i] == float(fresh) and got["foot_y_n"][i] == 0.0
    # a message cut short is refused rather than misread
    if lengths[0] > 0:
        assert _wire.decode_wire(buf, starts[:1], lengths[:1] - 1, fields, names) is None


@pytest.mark.slow
def test_truncated_recording_keeps_what_was_whole(
    recording: Path, crash_safe: Path, tmp_path: Path
) -> None:
    data = crash_safe.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    rec = read_session(cut)
    found = scan(cut)
    assert not rec.complete and rec.problem
    assert len(rec.state.t_s) == sum(1 for m in found.messages if m.topic == schemas.TOPIC_STATE)
    assert rec.outcome.startswith("interrupted")
    # and a flipped byte inside a chunk stops reading at that chunk, not with a crash
    from mcap.reader import make_reader

    with crash_safe.open("rb") as fh:
        summary = make_reader(fh).get_summary()
    assert summary is not None
    chunk = summary.chunk_indexes[len(summary.chunk_indexes) // 3]
    bad = bytearray(data)
    bad[chunk.chunk_start_offset + chunk.chunk_length // 2] ^= 0xFF  # inside a chunk's data
    broken = tmp_path / "broken.mcap"
    broken.write_bytes(bytes(bad))
    rec2 = read_session(broken)
    assert rec2.problem and len(rec2.state.t_s) < len(read_session(recording).state.t_s)


def test_not_a_recording(tmp_path: Path) -> None:
    text = tmp_path / "notes.mcap"
    text.write_text("hello")
    with pytest.raises(RecordingError, match="not an MCAP file"):
        read_session(text)
    with pytest.raises(InputError, match="no such file"):
        read_session(tmp_path / "missing.mcap")
    with pytest.raises(InputError, match="folder"):
        read_session(tmp_path)


def test_mcap_without_the_session_parts(tmp_path: Path) -> None:
    from mcap.writer import Writer

    foreign = tmp_path / "foreign.mcap"
    with foreign.open("wb") as fh:
        w = Writer(fh)
        w.start()
        ch = w.register_channel("/other", "json", w.register_schema("x", "jsonschema", b"{}"))
        w.add_message(ch, log_time=1, data=b"{}", publish_time=1)
        w.finish()
    with pytest.raises(InputError, match=r"no liftcli\.session metadata"):
        read_session(foreign)
    topicless = bare_mcap(tmp_path / "topicless.mcap", BARE_SESSION)
    # still a session recording (as one that stopped before its first cycle is), with nothing
    # to draw
    rec = read_session(topicless)
    assert len(rec.state.t_s) == 0 and len(rec.setpoint.t_s) == 0
    with pytest.raises(InputError, match="no /state messages, nothing to draw: the recording has"):
        session_scene(rec)


@pytest.mark.slow
def test_session_scene(recording: Path, stopped: Path) -> None:
    rec = read_session(recording)
    scene = session_scene(rec)
    assert scene.figure.n_frames == len(rec.state.t_s)
    charts = {(p.chart, p.series) for p in scene.plots}
    for c in ("x", "y", "alpha"):
        assert {(c, "setpoint"), (c, "measured")} <= charts
    for c in ("chest", "armpit", "foot_x", "foot_y"):
        assert (c, "measured") in charts
    assert {("chest", "limit"), ("armpit", "limit"), ("chest", "planned")} <= charts
    assert [e.text for e in scene.events if not e.text.startswith("figure:")] == [
        e.text for e in rec.events
    ]
    np.testing.assert_array_equal(scene.figure.chest_force.chest_n, rec.state.values["chest_n"])
    assert scene.figure.chest_force.limit_n == rec.limits["chest_n"]
    # the chest spike goes above the limit: the arrow turns red there
    srec = read_session(stopped)
    sfig = session_scene(srec).figure
    over = srec.state.values["chest_n"] > srec.limits["chest_n"]
    assert over.any() and srec.outcome == "protective-stop"
    assert (sfig.chest_force.rgb[over] == (220, 30, 30)).all()


@pytest.mark.slow
def test_list_sessions(recording: Path, crash_safe: Path, stopped: Path, tmp_path: Path) -> None:
    folder = tmp_path / "logs"
    (folder / "demo").mkdir(parents=True)
    for p in (recording, stopped):
        (folder / "demo" / p.name).write_bytes(p.read_bytes())
    data = crash_safe.read_bytes()
    (folder / "demo" / "cut.mcap").write_bytes(data[: len(data) // 2])
    (folder / "junk.mcap").write_text("not mcap")
    entries = {e.path.name: e for e in list_sessions(folder)}
    assert entries["demo.mcap"].outcome == "completed"
    assert entries["demo.mcap"].profile_id == "demo"
    t_s = read_session(recording).state.t_s  # the approach (t < 0) included: first to last
    assert entries["demo.mcap"].duration_s == pytest.approx(t_s[-1] - t_s[0], abs=0.02)
    assert entries["stop.mcap"].outcome == "protective-stop"
    assert entries["cut.mcap"].outcome.startswith("interrupted")
    assert entries["junk.mcap"].outcome == "unreadable"
    with pytest.raises(InputError, match="no such folder"):
        list_sessions(tmp_path / "nope")
    assert list_sessions(tmp_path / "nope", missing_ok=True) == ()
    with pytest.raises(InputError, match="not a folder"):
        list_sessions(folder / "junk.mcap", missing_ok=True)


@pytest.mark.slow
def test_replay_draws_the_robot_configuration_the_session_ran_with(tmp_path: Path) -> None:
    """A session run with --robot-config is drawn with that geometry, not the built-in one."""
    from liftcli.replay.session import _robot_for
    from liftcli.robotconfig import load_robot_config
    from liftcli.session.request import SessionRequest
    from liftcli.session.runner import run_session

    cfg = tmp_path / "robot.toml"
    cfg.write_text("[saddle]\nheight_m = 0.70\n", encoding="utf-8")
    out = tmp_path / "s.mcap"
    run_session(
        SessionRequest(
            profile_id="demo",
            profiles_folder=BUNDLED_PROFILES,
            robot_config=cfg,
            duration_s=15.0,
            speed="max",
            out=out,
        )
    )
    rec = read_session(out)
    assert json.loads(rec.session["robot_config"])["saddle"]["height_m"] == 0.70
    assert _robot_for(rec).saddle_height_m == 0.70
    assert load_robot_config().saddle_height_m != 0.70


@pytest.mark.slow
def test_a_finished_file_cut_in_its_samples_is_reviewed_as_a_lift_it_kept_none_of(
    recording: Path, tmp_path: Path
) -> None:
    """A compacted file's events come in its first chunk and its samples after: cut in
    those, review said "end: interrupted (truncated file) in the approach", "lift: not
    begun", while its events ran to "lift complete"."""
    from hostile_mcap import record_boundaries

    chunks = [(off, n) for off, op, n in record_boundaries(recording) if op == 0x06]
    assert len(chunks) >= 2
    off, n = chunks[1]
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(recording.read_bytes()[: off + n // 2])
    result = CliRunner().invoke(app, ["review", str(cut)])
    assert result.exit_code == 0, result.stderr
    lines = [line.strip() for line in result.stdout.splitlines()]
    assert "end: interrupted (truncated file) in the lift" in lines, lines
    assert (
        "lift: begun (its events name its phases), but the file kept none of its samples: no "
        "lift phase or tracking error to review"
    ) in lines
    compared = CliRunner().invoke(app, ["review", str(cut), "--reference", str(recording)])
    assert compared.exit_code == 2
    assert "no lift to compare with" in compared.stderr


@pytest.mark.slow
def test_a_file_without_its_end_record_says_its_approach_from_its_event(
    recording: Path, tmp_path: Path
) -> None:
    """The end record carries the approach; a file cut before it said "approach: not
    recorded" though its events held "approach done in 9.90 s: chest 17.6 N"."""
    from hostile_mcap import record_boundaries

    chunks = [(off, n) for off, op, n in record_boundaries(recording) if op == 0x06]
    off, n = chunks[1]
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(recording.read_bytes()[: off + n // 2])
    text = CliRunner().invoke(app, ["review", str(cut)]).stdout
    line = next(x.strip() for x in text.splitlines() if x.strip().startswith("approach"))
    assert line.startswith("approach: done in "), line
    assert line.endswith("(from its event: the file keeps no end record)"), line
    whole = CliRunner().invoke(app, ["review", str(recording)]).stdout
    assert "from its event" not in whole  # the end record's, when there is one
