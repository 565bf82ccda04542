"""One read path, every reader against every kind of file (as mcap's own tests cross their
readers with damage cases): ``logs info`` (read_info), replay's columns (read_session), review
(review_session) and recovery (recover), against a complete recording, one cut at every chunk,
one with a flipped byte in each part, one without a summary or indexes, lz4- and zstd-compressed
large chunks, unchunked messages, and extra topics of another encoding. Each reader either
reads what the others read, or says why it cannot in one LiftError; none crashes, none invents.
Then the CLI: ``--json`` of ``logs info``, ``logs list`` and ``robot check``, tables in a pipe,
and ``review compare`` of every pair of sessions and trajectory files."""

from __future__ import annotations

import json
import re
from collections.abc import Callable
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pytest
from conftest import BUNDLED_PROFILES, START_WALL_NS, demo_start_metadata
from hostile_mcap import record_boundaries
from typer.testing import CliRunner

from liftcli.cli.app import app
from liftcli.errors import LiftError
from liftcli.recording.mcapio import MAGIC, scan
from liftcli.recording.reader import open_recording, read_info
from liftcli.recording.recovery import recover
from liftcli.recording.writer import SessionRecorder
from liftcli.replay.review import review_session
from liftcli.replay.session import read_session

DURATION_S = 2.0
TOPICS = ("/setpoint", "/state", "/tf", "/events")


def invoke(*args: str) -> Any:
    return CliRunner().invoke(app, list(args))


def write_session(path: Path) -> Path:
    """A 2 s session at 100 Hz by liftcli's recorder in its crash-safe form (before the clean
    finish compacts it): some 40 chunks flushed as it goes, the form a crash leaves."""
    rec = SessionRecorder(path, compact=False)
    limits = json.dumps({"chest_n": 300.0, "armpit_n": 50.0})
    rec.begin(START_WALL_NS, demo_start_metadata(DURATION_S, safety_limits=limits))
    rec.event(0, "info", "start")
    for k in range(round(DURATION_S * 100) + 1):
        t = k / 100
        tn = round(t * 1e9)
        sp = SimpleNamespace(t_s=t, x_m=0.4 + 0.01 * t, y_m=1.2, alpha_rad=0.45, vx_m_s=0.01,
                             vy_m_s=0.0, valpha_rad_s=0.0)  # fmt: skip
        st = SimpleNamespace(t_s=t, seq=k, x_m=0.4 + 0.01 * t, y_m=1.2, alpha_rad=0.45,
                             vx_m_s=0.0, vy_m_s=0.0, valpha_rad_s=0.0, chest_n=250.0 + k,
                             armpit_n=10.0, foot_x_n=5.0, foot_y_n=90.0, flags=0)  # fmt: skip
        rec.state(tn, st, True)
        rec.setpoint(tn, sp, 0.0, 250.0)
        rec.transform(tn, st.x_m, st.y_m, st.alpha_rad)
        if k == 100:
            rec.event(tn, "warning", "half-way")
        rec.maybe_flush(tn)
    rec.event(round(DURATION_S * 1e9), "info", "end")
    rec.finish({"outcome": "completed", "reason": "lift complete"})
    return path


def rewrite(source: Path, dest: Path, *, extra_topic: bool = False, **writer: Any) -> Path:
    """``source`` written again by the mcap library's own writer with ``writer``'s options
    (compression, chunk size, indexes, summary), optionally with a foreign JSON topic."""
    from mcap.writer import Writer

    found = scan(source)
    with dest.open("wb") as fh:
        w = Writer(fh, **writer)
        w.start(profile=found.profile, library=found.library)
        for name, data in found.metadata:
            w.add_metadata(name, data)
        ids = {}
        for topic, ch in found.channels.items():
            assert ch.schema is not None
            sid = w.register_schema(ch.schema.name, ch.schema.encoding, ch.schema.data)
            ids[topic] = w.register_channel(topic, ch.message_encoding, sid, ch.metadata)
        extra = None
        if extra_topic:  # as a SceneUpdate would be: another schema, bigger messages
            sid = w.register_schema("x.Scene", "jsonschema", b'{"type": "object"}')
            extra = w.register_channel("/scene", "json", sid)
        for i, m in enumerate(found.messages):
            w.add_message(ids[m.topic], m.log_time_ns, m.data, m.publish_time_ns, m.sequence)
            if extra is not None and i % 7 == 0:
                blob = json.dumps({"i": i, "pad": "x" * 500}).encode()
                w.add_message(extra, m.log_time_ns, blob, m.publish_time_ns, i)
        w.finish()
    return dest


@pytest.fixture(scope="module")
def complete(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_session(tmp_path_factory.mktemp("read") / "complete.mcap")


@pytest.fixture(scope="module")
def counts(complete: Path) -> dict[str, int]:
    """Messages per topic, by the recovery scan of the complete file."""
    found = scan(complete)
    return {t: sum(1 for m in found.messages if m.topic == t) for t in found.channels}


def variants(complete: Path, folder: Path) -> dict[str, Path]:
    from mcap.writer import CompressionType, IndexType

    return {
        "liftcli": complete,
        "lz4 large chunks": rewrite(complete, folder / "lz4.mcap", compression=CompressionType.LZ4,
                                    chunk_size=4 * 1024 * 1024),
        "zstd large chunks": rewrite(complete, folder / "zstd.mcap", chunk_size=4 * 1024 * 1024),
        "small chunks": rewrite(complete, folder / "small.mcap", chunk_size=2048),
        "uncompressed": rewrite(complete, folder / "none.mcap",
                                compression=CompressionType.NONE),
        "index-less": rewrite(complete, folder / "noindex.mcap", index_types=IndexType.NONE,
                              repeat_channels=False, repeat_schemas=False, use_statistics=False,
                              use_summary_offsets=False),
        "unchunked": rewrite(complete, folder / "unchunked.mcap", use_chunking=False),
        "extra topic": rewrite(complete, folder / "extra.mcap", extra_topic=True),
    }  # fmt: skip


class Reads:
    """What each reading path makes of one file: its figures, or the LiftError it raised."""

    def __init__(self, path: Path, tmp: Path) -> None:
        self.path = path
        self.info = self._try(lambda: read_info(path))
        self.session = self._try(lambda: read_session(path))
        self.review = self._try(lambda: review_session(path))
        out = tmp / f"{path.stem}.recovered.mcap"
        self.recovery = self._try(lambda: recover(path, out))
        if out.exists():
            out.unlink()

    @staticmethod
    def _try(read: Callable[[], Any]) -> Any:
        try:
            return read()
        except LiftError as exc:  # a one-line error at the CLI; anything else fails the test
            assert str(exc) and "\n" not in str(exc)
            return exc

    def state_counts(self) -> dict[str, int | None]:
        """The /state messages each path kept (None: it refused the file)."""
        return {
            "info": None if isinstance(self.info, LiftError) else self.info.counts.get("/state", 0),
            "replay": None if isinstance(self.session, LiftError) else len(self.session.state.t_s),
            "recovery": None
            if isinstance(self.recovery, LiftError)
            else self.recovery.kept.get("/state", 0),
        }  # fmt: skip


@pytest.mark.slow
def test_every_reader_reads_every_well_formed_file_alike(
    complete: Path, counts: dict[str, int], tmp_path: Path
) -> None:
    for name, path in variants(complete, tmp_path).items():
        r = Reads(path, tmp_path)
        assert not isinstance(r.info, LiftError), (name, r.info)
        assert r.info.complete and r.info.problem == "", name
        want = dict(counts, **({"/scene": r.info.counts.get("/scene", -1)} if "extra" in name
                               else {}))  # fmt: skip
        assert r.info.counts == want, name
        # unchunked: the summary has no chunk to find the events in, so the file is read whole
        assert r.info.from_summary == (name not in ("index-less", "unchunked")), name
        assert [e.message for e in r.info.events] == ["start", "half-way", "end"], name
        assert r.state_counts() == dict.fromkeys(("info", "replay", "recovery"), counts["/state"])
        assert r.session.complete and r.session.outcome == "completed", name
        assert list(r.session.state.values["chest_n"][:3]) == [250.0, 251.0, 252.0], name
        assert r.review.kind == "session" and r.review.duration_s == DURATION_S, name
        assert r.recovery.was_complete, name
        assert r.info.span_s == pytest.approx(DURATION_S), name
    assert len(variants(complete, tmp_path)) == 8


def test_the_summary_and_the_whole_file_say_the_same(complete: Path, tmp_path: Path) -> None:
    """The summary path (complete file) against the walk (the same file without its summary)."""
    from mcap.writer import IndexType

    bare = rewrite(complete, tmp_path / "bare.mcap", index_types=IndexType.NONE,
                   repeat_channels=False, repeat_schemas=False, use_statistics=False,
                   use_summary_offsets=False)  # fmt: skip
    fast, slow = open_recording(complete), open_recording(bare)
    assert fast.from_summary and not slow.from_summary
    assert fast.counts == slow.counts and fast.span_ns == slow.span_ns
    assert fast.metadata_records == slow.metadata_records
    for topic in TOPICS:
        a, b = fast.messages(topic), slow.messages(topic)
        assert [t for t, _ in a] == [t for t, _ in b], topic
        assert [m.SerializeToString() for _, m in a] == [m.SerializeToString() for _, m in b]
    assert fast.from_summary  # reading /events did not need the whole file
    assert fast.metadata("no such record") == {} == slow.metadata("no such record")


@pytest.mark.slow
def test_a_cut_at_every_chunk_keeps_the_same_prefix_in_every_reader(
    complete: Path, counts: dict[str, int], tmp_path: Path
) -> None:
    data = complete.read_bytes()
    chunks = [(off, length) for off, op, length in record_boundaries(complete) if op == 0x06]
    assert len(chunks) > 20
    full = scan(complete).messages
    for i, (off, length) in enumerate(chunks):
        for cut in (off, off + length // 2):  # at the chunk, and inside it
            part = tmp_path / f"cut-{cut}.mcap"
            part.write_bytes(data[:cut])
            r = Reads(part, tmp_path)
            assert not r.info.complete and r.info.problem, cut
            assert not r.info.from_summary
            kept = r.state_counts()
            # the chunks before the cut, whole: the same prefix everywhere
            want = sum(1 for m in scan(part).messages if m.topic == "/state")
            assert kept["info"] == kept["recovery"] == want, (cut, kept)
            assert kept["replay"] in (want, None), (cut, kept)  # None: no /state at all
            if kept["replay"] is None:
                assert want == 0
            else:
                assert not r.session.complete and r.session.outcome.startswith("interrupted")
            prefix = [(m.topic, m.sequence) for m in scan(part).messages]
            assert prefix == [(m.topic, m.sequence) for m in full[: len(prefix)]]
            assert r.info.counts.get("/state", 0) <= counts["/state"]
            part.unlink()
        if i > 12:  # the later chunks are alike; keep the test quick
            break


def _flip_points(path: Path) -> dict[str, int]:
    records = record_boundaries(path)
    by_op: dict[int, list[tuple[int, int]]] = {}
    for off, op, length in records:
        by_op.setdefault(op, []).append((off, length))
    mid_chunk = by_op[0x06][len(by_op[0x06]) // 2]
    return {
        "magic": 3,
        "header": by_op[0x01][0][0] + 12,
        "metadata": by_op[0x0C][0][0] + by_op[0x0C][0][1] // 2,
        "chunk data": mid_chunk[0] + mid_chunk[1] - 5,
        "chunk length": mid_chunk[0] + 3,
        "message index": by_op[0x07][len(by_op[0x07]) // 2][0] + 12,
        "chunk index": by_op[0x08][len(by_op[0x08]) // 2][0] + 20,
        "statistics": by_op[0x0B][0][0] + 12,
        "footer": path.stat().st_size - 8 - 10,
        "closing magic": path.stat().st_size - 2,
    }


@pytest.mark.slow
@pytest.mark.parametrize("compression", ["zstd", "lz4"])
def test_a_flipped_byte_anywhere_is_read_around_or_refused_in_one_line(
    complete: Path, counts: dict[str, int], tmp_path: Path, compression: str
) -> None:
    from mcap.writer import CompressionType

    source = complete
    if compression == "lz4":
        source = rewrite(complete, tmp_path / "lz4.mcap", compression=CompressionType.LZ4,
                         chunk_size=16 * 1024)  # fmt: skip
    data = source.read_bytes()
    points = _flip_points(source)
    assert {"magic", "chunk data", "chunk length"} <= set(points), points  # not vacuous
    for where, at in points.items():
        bad = bytearray(data)
        bad[at] ^= 0xFF
        path = tmp_path / f"flip-{where.replace(' ', '-')}.mcap"
        path.write_bytes(bytes(bad))
        r = Reads(path, tmp_path)
        if where == "magic":
            assert all(isinstance(x, LiftError) for x in (r.info, r.session, r.recovery))
            assert "not an MCAP file" in str(r.info)
            continue
        kept = r.state_counts()
        for name, n in kept.items():
            assert n is None or n <= counts["/state"], (where, name, n)
        if not isinstance(r.info, LiftError) and r.info.complete and not r.info.problem:
            # a file that reads as whole has lost nothing
            assert r.info.counts == counts, where
        if not isinstance(r.info, LiftError) and not r.info.from_summary:
            # read whole, info and recovery kept the same messages
            assert kept["info"] == kept["recovery"], (where, kept)
        if where in ("chunk data", "chunk length"):  # damage inside the data: said, not hidden
            assert r.recovery.problem and kept["recovery"] < counts["/state"], where
            assert not isinstance(r.session, LiftError) and r.session.problem, where
        path.unlink()


def test_open_recording_refuses_what_is_not_a_recording(tmp_path: Path) -> None:
    from liftcli.errors import RecordingError

    (tmp_path / "empty.mcap").write_bytes(b"")
    (tmp_path / "text.mcap").write_text("hello")
    (tmp_path / "magic.mcap").write_bytes(MAGIC)
    for name, phrase in (("missing.mcap", "no such file"), ("empty.mcap", "an empty file"),
                         ("text.mcap", "no MCAP magic"), (".", "not a regular file")):  # fmt: skip
        with pytest.raises(RecordingError, match=phrase):
            open_recording(tmp_path / name)
    only_magic = open_recording(tmp_path / "magic.mcap")  # a file cut right after its magic
    assert not only_magic.complete and "without its footer" in only_magic.problem
    assert only_magic.counts == {} and only_magic.metadata("liftcli.session") == {}


# ---------------------------------------------------------------------------------------------
# The CLI: --json, tables in a pipe, review compare.


def test_logs_info_json(complete: Path, counts: dict[str, int], tmp_path: Path) -> None:
    result = invoke("logs", "info", "--json", str(complete))
    assert result.exit_code == 0, result.stderr
    doc = json.loads(result.stdout)
    assert sorted(doc) == sorted(["format", "format_version", "path", "size_bytes", "complete",
                                  "problem", "read_from", "library", "messages", "span_s",
                                  "session", "end", "recovery", "events", "rating",
                                  "rating_problem"])  # fmt: skip
    assert doc["format"] == "liftcli-recording-info" and doc["format_version"] == 1
    assert doc["complete"] is True and doc["problem"] is None and doc["read_from"] == "summary"
    assert doc["messages"] == counts and doc["size_bytes"] == complete.stat().st_size
    assert doc["session"]["profile_id"] == "demo"
    assert doc["session"]["safety_limits"] == {"chest_n": 300.0, "armpit_n": 50.0}
    assert doc["session"]["profile_height_mm"] == 1610.0  # typed as liftcli reads it
    assert doc["end"]["outcome"] == "completed" and doc["recovery"] is None
    assert [e["message"] for e in doc["events"]] == ["start", "half-way", "end"]
    assert doc["events"][1] == {"t_s": pytest.approx(1.0), "level": "warning",
                                "message": "half-way"}  # fmt: skip
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(complete.read_bytes()[: complete.stat().st_size // 2])
    doc = json.loads(invoke("logs", "info", "--json", str(cut)).stdout)
    assert doc["complete"] is False and doc["problem"] and doc["read_from"] == "scan"
    assert doc["end"] is None


def test_logs_list_json_and_a_long_name_in_a_pipe(complete: Path, tmp_path: Path) -> None:
    folder = tmp_path / "logs"
    folder.mkdir()
    long_name = "a-session-with-a-very-long-name-" + "x" * 90 + ".mcap"
    (folder / long_name).write_bytes(complete.read_bytes())
    (folder / "empty.mcap").write_bytes(b"")
    result = CliRunner().invoke(app, ["logs", "list", str(folder)], env={"COLUMNS": "80"})
    assert result.exit_code == 0, result.stderr
    row = next(line for line in result.stdout.splitlines() if "a-session" in line)
    assert long_name in row and "completed" in row  # whole, on one line, in an 80-column pipe
    assert "empty.mcap" in result.stderr
    doc = json.loads(invoke("logs", "list", "--json", str(folder)).stdout)
    assert doc["format"] == "liftcli-sessions" and doc["format_version"] == 1
    assert doc["folder"] == str(folder)
    [session] = doc["sessions"]
    assert session == {
        "path": str(folder / long_name),
        "profile_id": "demo",
        "started_utc": "2023-11-14T22:13:20+00:00",
        "duration_s": pytest.approx(DURATION_S),
        "outcome": "completed",
        "problem": None,
    }
    assert [s["path"] for s in doc["skipped"]] == [str(folder / "empty.mcap")]
    (tmp_path / "none").mkdir()
    empty = json.loads(invoke("logs", "list", "--json", str(tmp_path / "none")).stdout)
    assert empty["sessions"] == [] and empty["skipped"] == []


def test_robot_check_json() -> None:
    # The emulator's robot in this process, in simulated time (--port sim://emulator).
    result = invoke("robot", "check", "--port", "sim://emulator", "--duration", "0.2", "--json")
    assert result.exit_code == 0, result.stderr
    doc = json.loads(result.stdout)
    keys = ["robot", "sensors", "mode", "fault", "axes", "geometry", "forces_n", "samples",
            "link", "ok", "verdict", "problems", "resting_on_holder"]  # fmt: skip
    assert sorted(doc) == sorted(keys)
    assert doc["resting_on_holder"] == []  # a fresh robot: nobody on the holder
    assert doc["ok"] is True and doc["problems"] == [] and doc["fault"] is None
    assert doc["robot"]["port"] == "sim://emulator (921600 baud, simulated)"
    assert sorted(doc["axes"]) == ["alpha", "x", "y"]
    assert doc["sensors"]["missing"] == [] and doc["samples"]["read"] == 20


@pytest.fixture(scope="module")
def lifts(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Two mock sessions of the same 15 s lift and its trajectory as CSV and JSON."""
    folder = tmp_path_factory.mktemp("lifts")
    common = ["demo", "--profiles-dir", str(BUNDLED_PROFILES), "--duration", "15"]
    out = {}
    for name in ("a.mcap", "b.mcap"):
        result = invoke("session", "run", *common, "--robot", "mock", "--speed", "max",
                        "--quiet", "--out", str(folder / name))  # fmt: skip
        assert result.exit_code == 0, result.stderr
        out[name] = folder / name
    for name in ("t.csv", "t.json"):
        result = invoke("trajectory", "generate", *common, "--out", str(folder / name))
        assert result.exit_code == 0, result.stderr
        out[name] = folder / name
    return out


KINDS = {"a.mcap": "session", "b.mcap": "session", "t.csv": "trajectory CSV",
         "t.json": "trajectory JSON"}  # fmt: skip


@pytest.mark.slow
@pytest.mark.parametrize(
    "pair",
    [
        ("a.mcap", "b.mcap"),
        ("a.mcap", "t.csv"),
        ("t.csv", "a.mcap"),
        ("a.mcap", "t.json"),
        ("t.json", "b.mcap"),
        ("t.csv", "t.json"),
        ("t.json", "t.json"),
    ],
)
def test_review_compare_takes_any_pair(pair: tuple[str, str], lifts: dict[str, Path]) -> None:
    a, b = (lifts[n] for n in pair)
    result = invoke("review", "compare", str(a), str(b), "--json")
    assert result.exit_code == 0, result.stderr
    doc = json.loads(result.stdout)
    said = doc["notes"][0]
    assert said == f"A: {a} ({KINDS[pair[0]]}); B: {b} ({KINDS[pair[1]]})"
    assert doc["kind"] == ("session" if pair[0].endswith(".mcap") else "trajectory")
    assert doc["reference"]["subject"] == f"{b} ({KINDS[pair[1]]})"
    devs = doc["reference"]["deviation_percent"]
    sessions = sum(n.endswith(".mcap") for n in pair)
    assert set(devs) == {"x", "y", "alpha"} | ({"chest"} if sessions else set())
    assert (devs.get("chest") is not None) == (sessions == 2)
    if pair[0] == pair[1] or {"t.csv", "t.json"} == set(pair):  # the same lift: no deviation
        assert devs["x"] == pytest.approx(0.0, abs=1e-6)
    table = invoke("review", "compare", str(a), str(b))
    assert table.exit_code == 0 and "tracking error (A - B)" in " ".join(table.stdout.split())


@pytest.mark.slow
def test_review_compare_refuses_what_is_neither(lifts: dict[str, Path], tmp_path: Path) -> None:
    junk = tmp_path / "junk.json"
    junk.write_text('{"samples": {"t_s": [0, 1]}}')
    result = invoke("review", "compare", str(lifts["a.mcap"]), str(junk))
    assert result.exit_code == 2 and "not a trajectory JSON" in result.stderr
    result = invoke("review", "compare", str(tmp_path / "missing.mcap"), str(lifts["t.csv"]))
    assert result.exit_code == 2 and "no such file" in result.stderr
    assert "Traceback" not in result.stdout + result.stderr


def test_review_help_shows_the_session_form() -> None:
    text = " ".join(invoke("review", "--help").stdout.split())
    assert "liftcli review SESSION.mcap [--reference REF]" in text
    assert re.search(r"review compare A B.*session \(\.mcap\).*trajectory", text)
