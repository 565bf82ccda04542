"""The rating shown with the recording: review (text and --json), logs info, replay (rerun and
meshcat), the Foxglove sidecar read back with the mcap library, and a damaged log: one line,
no rating."""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import pytest
from conftest import BUNDLED_PROFILES
from typer.testing import CliRunner, Result

from liftcli.cli.app import app
from liftcli.comfort.records import ComfortLog, Rating, recording_ref
from liftcli.replay.comfort import (
    RATING_EVENT_PREFIX,
    SIDECAR_METADATA,
    TOPIC_COMFORT,
    sidecar_path,
)

# Every test here is `slow`: each needs the module's mock lift (``recorded``).


def invoke(*args: str) -> Result:
    return CliRunner().invoke(app, list(args))


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One 15 s mock lift of demo, made once for the module."""
    folder = tmp_path_factory.mktemp("recorded")
    shutil.copytree(BUNDLED_PROFILES, folder / "profiles")
    out = folder / "logs" / "demo" / "lift.mcap"
    result = invoke(
        *("session", "run", "demo", "--robot", "mock", "--speed", "max", "--quiet"),
        *("--duration", "15", "--out", str(out), "--profiles-dir", str(folder / "profiles")),
    )
    assert result.exit_code == 0, result.stderr
    return out


@pytest.fixture
def lift(recorded: Path, tmp_path: Path) -> tuple[Path, Path]:
    """A copy of the recording and a fresh copy of the bundled profiles (no ratings yet)."""
    (tmp_path / "logs" / "demo").mkdir(parents=True)
    copy = tmp_path / "logs" / "demo" / "lift.mcap"
    shutil.copy(recorded, copy)
    profiles = tmp_path / "profiles"
    shutil.copytree(BUNDLED_PROFILES, profiles)
    return copy, profiles


def rate_twice(path: Path, profiles: Path) -> None:
    """A rating by nurse-a, then a correction by nurse-b."""
    log = ComfortLog(profiles, "demo")
    ref = recording_ref(path)
    log.rate(Rating(ref, 5, {"C1-C2": "less"}, {}), by="nurse-a")
    log.rate(Rating(ref, 7, {"C1-C2": "less"}, {"C3-C4": "more"}, "asked again"), by="nurse-b")


RATING_KEYS = (
    *("entry", "by", "at_utc", "overall", "chest", "armpit", "note", "right_everywhere"),
    *("text", "recording_sha256", "log", "supersedes", "lean"),
)
CURRENT = "overall 7/10; chest: C1-C2 less; armpits: C3-C4 more"
EARLIER = "overall 5/10; chest: C1-C2 less; armpits: right"


def damage(profiles: Path) -> None:
    """Edit the first entry's overall by hand: its hash no longer matches."""
    log = profiles / "demo.comfort.jsonl"
    text = log.read_text()
    assert '"overall": 5' in text
    log.write_text(text.replace('"overall": 5', '"overall": 9', 1))


def one_line_warning(stderr: str) -> str:
    lines = [line for line in stderr.splitlines() if line.strip()]
    assert len(lines) == 1, stderr
    assert "was changed after it was written" in lines[0] and "no rating shown" in lines[0]
    return lines[0]


# -- review ------------------------------------------------------------------------------------


@pytest.mark.slow
def test_review_shows_no_rating_then_the_standing_one(lift: tuple[Path, Path]) -> None:
    path, profiles = lift
    result = invoke("review", str(path), "--profiles-dir", str(profiles))
    assert result.exit_code == 0, result.stderr
    assert "comfort: not rated (rate it: liftcli review rate" in result.stdout
    doc = json.loads(invoke("review", str(path), "--profiles-dir", str(profiles), "--json").stdout)
    assert doc["rating"] is None and doc["rating_problem"] is None
    assert doc["forces_origin"].startswith("model:")
    rate_twice(path, profiles)
    result = invoke("review", str(path), "--profiles-dir", str(profiles))
    assert result.exit_code == 0, result.stderr
    out = " ".join(result.stdout.split())
    assert f"comfort: {CURRENT}; note: asked again" in out
    assert "rated by nurse-b at" in out and "(entry 2 of" in out
    assert "corrects entry 1, by nurse-a at" in out and EARLIER in out
    result = invoke("review", str(path), "--profiles-dir", str(profiles), "--json")
    assert result.exit_code == 0, result.stderr
    rating = json.loads(result.stdout)["rating"]
    assert sorted(rating) == sorted(RATING_KEYS)
    assert (rating["entry"], rating["by"], rating["overall"]) == (2, "nurse-b", 7)
    assert rating["chest"] == {"C1-C2": "less"} and rating["armpit"] == {"C3-C4": "more"}
    assert rating["recording_sha256"] == recording_ref(path).sha256
    assert rating["supersedes"]["entry"] == 1 and rating["supersedes"]["overall"] == 5
    assert rating["supersedes"]["by"] == "nurse-a" and rating["supersedes"]["armpit"] == {}


@pytest.mark.slow
def test_review_of_a_damaged_log_says_so_in_one_line(lift: tuple[Path, Path]) -> None:
    path, profiles = lift
    rate_twice(path, profiles)
    damage(profiles)
    result = invoke("review", str(path), "--profiles-dir", str(profiles))
    assert result.exit_code == 0, result.stderr
    said = [line for line in result.stdout.splitlines() if "comfort" in line]
    assert len(said) == 1 and "no rating shown" in said[0] and "line 1" in said[0]
    assert "overall 7/10" not in result.stdout and "rated by" not in result.stdout
    result = invoke("review", str(path), "--profiles-dir", str(profiles), "--json")
    assert result.exit_code == 0
    one_line_warning(result.stderr)
    doc = json.loads(result.stdout)
    assert doc["rating"] is None and "line 1 was changed" in doc["rating_problem"]


@pytest.mark.slow
def test_a_rating_belongs_to_the_recordings_bytes(lift: tuple[Path, Path]) -> None:
    """The tie is the SHA-256: a copy is rated with it, a file whose bytes differ is not."""
    from liftcli.replay.comfort import rating_lookup

    path, profiles = lift
    rate_twice(path, profiles)
    other = path.with_name("other.mcap")
    shutil.copy(path, other)
    assert rating_lookup(other, profiles, "demo").rating is not None
    other.write_bytes(path.read_bytes() + b"\0")
    found = rating_lookup(other, profiles, "demo")
    assert found.rating is None and found.problem == ""


# -- logs info ----------------------------------------------------------------------------------


@pytest.mark.slow
def test_logs_info_shows_the_rating(lift: tuple[Path, Path]) -> None:
    path, profiles = lift
    result = invoke("logs", "info", str(path), "--profiles-dir", str(profiles))
    assert result.exit_code == 0, result.stderr
    assert "comfort: not rated" in result.stdout
    rate_twice(path, profiles)
    result = invoke("logs", "info", str(path), "--profiles-dir", str(profiles))
    assert result.exit_code == 0, result.stderr
    assert f"comfort: {CURRENT}; note: asked again" in result.stdout
    assert "corrects entry 1" in result.stdout
    doc = json.loads(invoke("logs", "info", str(path), "--profiles-dir", str(profiles),
                            "--json").stdout)  # fmt: skip
    assert doc["rating"]["overall"] == 7 and doc["rating_problem"] is None
    damage(profiles)
    result = invoke("logs", "info", str(path), "--profiles-dir", str(profiles))
    assert result.exit_code == 0
    said = [line for line in result.stdout.splitlines() if line.startswith("comfort")]
    assert len(said) == 1 and "no rating shown" in said[0]
    assert "overall 7/10" not in result.stdout
    result = invoke("logs", "info", str(path), "--profiles-dir", str(profiles), "--json")
    one_line_warning(result.stderr)
    doc = json.loads(result.stdout)
    assert doc["rating"] is None and "line 1" in doc["rating_problem"]


# -- replay ---------------------------------------------------------------------------------------


def _rating_events(scene: Any) -> list[Any]:
    return [e for e in scene.events if e.text.startswith(RATING_EVENT_PREFIX)]


@pytest.mark.slow
def test_the_scene_holds_the_rating_at_the_lifts_end(lift: tuple[Path, Path]) -> None:
    from liftcli.replay.session import read_session, session_rating, session_scene, with_rating

    path, profiles = lift
    rec = read_session(path)
    assert _rating_events(with_rating(session_scene(rec), rec, session_rating(rec, profiles))) == []
    rate_twice(path, profiles)
    scene = with_rating(session_scene(rec), rec, session_rating(rec, profiles))
    (event,) = _rating_events(scene)
    assert event.t_s == pytest.approx(rec.duration_s) and event.level == "INFO"
    assert CURRENT in event.text and "nurse-b" in event.text and "corrects entry 1" in event.text
    assert [e.t_s for e in scene.events] == sorted(e.t_s for e in scene.events)


@pytest.mark.slow
def test_replay_rerun_logs_the_rating(lift: tuple[Path, Path], tmp_path: Path) -> None:
    from test_replay_rerun import columns

    from liftcli.replay.rerun_view import TIMELINE

    path, profiles = lift
    rate_twice(path, profiles)
    out = tmp_path / "r.rrd"
    result = invoke("replay", str(path), "--out", str(out), "--profiles-dir", str(profiles))
    assert result.exit_code == 0, result.stderr
    assert "rated 7/10" in result.stdout
    events = columns(out, "/events")
    said = [
        (t_ns * 1e-9, text[0])
        for t_ns, text in zip(events[TIMELINE], events["TextLog:text"], strict=True)
        if text[0].startswith(RATING_EVENT_PREFIX)
    ]
    assert len(said) == 1 and CURRENT in said[0][1]
    assert said[0][0] == pytest.approx(15.0)  # at the lift's end


@pytest.mark.slow
def test_replay_meshcat_labels_the_rating(lift: tuple[Path, Path], tmp_path: Path) -> None:
    path, profiles = lift
    rate_twice(path, profiles)
    out = tmp_path / "r.html"
    args = ("replay", str(path), "--viewer", "meshcat", "--out", str(out))
    result = invoke(*args, "--profiles-dir", str(profiles))
    assert result.exit_code == 0, result.stderr
    html = out.read_text()
    assert f'<span id="liftcli-comfort">comfort: {CURRENT}; note: asked again (nurse-b' in html
    damage(profiles)
    result = invoke(*args, "--force", "--profiles-dir", str(profiles))
    assert result.exit_code == 0
    one_line_warning(result.stderr)
    html = out.read_text()
    assert "overall 7/10" not in html and "no rating shown" in html
    assert "; rated" not in result.stdout


@pytest.mark.slow
def test_a_replay_without_rating_has_no_label(lift: tuple[Path, Path], tmp_path: Path) -> None:
    path, profiles = lift
    out = tmp_path / "r.html"
    result = invoke("replay", str(path), "--viewer", "meshcat", "--out", str(out),
                    "--profiles-dir", str(profiles))  # fmt: skip
    assert result.exit_code == 0, result.stderr
    assert 'id="liftcli-comfort"' not in out.read_text() and "; rated" not in result.stdout


# -- Foxglove -------------------------------------------------------------------------------------


def read_sidecar(path: Path) -> tuple[dict[str, str], list[tuple[int, Any]], Any]:
    """The sidecar through the mcap library: its metadata, its /comfort messages (log time,
    decoded foxglove.Log) and its summary."""
    from foxglove_schemas_protobuf.Log_pb2 import Log
    from mcap.reader import make_reader

    with path.open("rb") as fh:
        reader = make_reader(fh)
        meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}[SIDECAR_METADATA]
        messages = []
        for schema, channel, message in reader.iter_messages(topics=[TOPIC_COMFORT]):
            assert schema is not None and schema.name == "foxglove.Log"
            assert channel.message_encoding == "protobuf"
            messages.append((message.log_time, Log.FromString(message.data)))
        summary = reader.get_summary()
    return meta, messages, summary


@pytest.mark.slow
def test_review_rate_writes_the_foxglove_sidecar(lift: tuple[Path, Path]) -> None:
    from liftcli.recording.reader import open_recording

    path, profiles = lift
    before = path.read_bytes()
    result = invoke("review", "rate", str(path), "--overall", "6", "--chest", "C2-C3=more",
                    "--by", "nurse-a", "--profiles-dir", str(profiles))  # fmt: skip
    assert result.exit_code == 0, result.stderr
    side = sidecar_path(path)
    assert side.name == "lift.comfort.mcap" and f"for Foxglove: {side}" in result.stdout
    meta, messages, summary = read_sidecar(side)
    assert meta["recording_sha256"] == recording_ref(path).sha256 and meta["entry"] == "1"
    assert meta["profile_id"] == "demo" and meta["recording"] == "lift.mcap"
    (log_ns, log), = messages  # fmt: skip
    assert log.message.startswith("comfort: overall 6/10; chest: C2-C3 more; armpits: right")
    assert log.level == 2 and log.name == "liftcli.comfort"
    assert log.timestamp.seconds * 10**9 + log.timestamp.nanos == log_ns
    session = open_recording(path).metadata("liftcli.session")
    start_ns = int(session["start_wall_ns"])
    assert log_ns == start_ns + 15 * 10**9  # the lift's end on the session's clock
    assert summary.statistics.message_count == 1
    # a correction rewrites it; the recording is never touched
    result = invoke("review", "rate", str(path), "--overall", "8", "--profiles-dir", str(profiles))
    assert result.exit_code == 0, result.stderr
    meta, messages, _ = read_sidecar(side)
    assert meta["entry"] == "2" and "corrects entry 1" in messages[0][1].message
    assert json.loads(meta["rating"])["supersedes"]["overall"] == 6
    assert path.read_bytes() == before
    # the sidecar is not a session: logs list does not list it
    listed = json.loads(invoke("logs", "list", str(path.parent), "--json").stdout)
    assert [s["path"] for s in listed["sessions"]] == [str(path)] and listed["skipped"] == []


@pytest.mark.slow
def test_ratings_made_at_once_leave_the_sidecar_with_the_standing_one(
    lift: tuple[Path, Path],
) -> None:
    """Eight ratings of one lift at once, each writing the sidecar after its rating: the
    sidecar ends with the rating that stands (the log's last), as one after the other would.
    Before, a writer that found another's file half made left an earlier rating in place."""
    import threading

    from liftcli.replay.comfort import write_sidecar

    path, profiles = lift
    ref = recording_ref(path)
    errors: list[BaseException] = []
    start = threading.Barrier(8)

    def rate(n: int) -> None:
        try:
            start.wait()
            ComfortLog(profiles, "demo").rate(Rating(ref, n, {}, {}), by=f"nurse-{n}")
            write_sidecar(path, profiles)
        except BaseException as exc:  # any failure, said by the assertion below
            errors.append(exc)

    threads = [threading.Thread(target=rate, args=(n,)) for n in range(1, 9)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert errors == []
    last = ComfortLog(profiles, "demo").entries()[-1]
    meta, messages, _ = read_sidecar(sidecar_path(path))
    assert meta["entry"] == str(last.seq) == "8"
    assert f"overall {last.body.overall}/10" in messages[0][1].message


@pytest.mark.slow
def test_logs_comfort_regenerates_and_refuses(lift: tuple[Path, Path]) -> None:
    path, profiles = lift
    args = ("logs", "comfort", str(path), "--profiles-dir", str(profiles))
    result = invoke(*args)
    assert result.exit_code == 2 and "has no rating" in result.stderr
    assert not sidecar_path(path).exists()
    rate_twice(path, profiles)
    result = invoke(*args)
    assert result.exit_code == 0, result.stderr
    assert result.stdout.startswith(f"wrote {sidecar_path(path)}: /comfort at t = 15.00 s")
    result = invoke(*args)
    assert result.exit_code == 0 and result.stdout.startswith("rewrote")
    _, messages, _ = read_sidecar(sidecar_path(path))
    assert CURRENT in messages[0][1].message
    # of the sidecar itself, or over a file that is not a sidecar: refused
    result = invoke("logs", "comfort", str(sidecar_path(path)), "--profiles-dir", str(profiles))
    assert result.exit_code == 2 and "is a comfort sidecar" in result.stderr
    sidecar_path(path).unlink()
    shutil.copy(path, sidecar_path(path))  # a recording at the sidecar's name
    result = invoke(*args)
    assert result.exit_code == 2 and "is not a comfort sidecar" in result.stderr
    assert sidecar_path(path).read_bytes() == path.read_bytes()
    sidecar_path(path).unlink()
    damage(profiles)
    result = invoke(*args)
    assert result.exit_code == 2 and "no rating shown" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1 and not sidecar_path(path).exists()
