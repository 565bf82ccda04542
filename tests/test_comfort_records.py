"""The comfort log (liftcli/comfort/records.py), ``review rate`` and the session's comfort
question: records appended and chained, never rewritten; every damage found; two writers at
once; bad input exit 2 in one line."""

from __future__ import annotations

import hashlib
import json
import math
import multiprocessing
import shutil
import signal
import stat
import threading
from pathlib import Path
from typing import Any

import pytest
from conftest import BUNDLED_PROFILES, assert_bad_input, bare_mcap
from typer.testing import CliRunner, Result

from liftcli.cli.app import app
from liftcli.comfort.records import (
    GENESIS,
    ComfortLog,
    Rating,
    RecordingRef,
    Tuning,
    Want,
    default_operator,
    log_path,
    parse_wants,
    recording_ref,
)
from liftcli.errors import ComfortRecordError, InputError, ProfileNotFoundError
from liftcli.fileio import FileAccessError
from liftcli.mechanics.statics import ComfortForces


def ref(n: int = 1, profile_id: str = "demo") -> RecordingRef:
    sha = hashlib.sha256(f"recording {n}".encode()).hexdigest()
    return RecordingRef(sha, f"r{n}.mcap", f"s{n}", "2026-01-02T03:04:05+00:00", "lift", profile_id)


def rating(
    n: int = 1,
    overall: int | None = 7,
    chest: dict[str, Want] | None = None,
    armpit: dict[str, Want] | None = None,
    note: str = "",
) -> Rating:
    return Rating(ref(n), overall, chest or {}, armpit or {}, note)


def lines(path: Path) -> list[bytes]:
    return path.read_bytes().splitlines(keepends=True)


# -- the log --------------------------------------------------------------------------------------


def test_round_trip_and_a_correction_supersedes(profiles_dir: Path) -> None:
    log = ComfortLog(profiles_dir, "demo")
    assert log.entries() == () and log.ratings() == () and log.personal_forces() is None
    first = log.rate(rating(1, 7, chest={"C1-C2": "less"}), by="nurse-a")
    other = log.rate(rating(2, 9, armpit={"C3-C4": "more"}, note="été"), by="nurse-b")
    fixed = log.rate(rating(1, 6, chest={"C1-C2": "less", "C0-C1": "more"}), by="nurse-c")
    assert (first.seq, other.seq, fixed.seq) == (1, 2, 3)
    assert first.prev == GENESIS and other.prev == first.sha256 and fixed.prev == other.sha256
    assert fixed.supersedes == 1 and first.supersedes is None and other.supersedes is None
    entries = log.entries()
    assert entries == (first, other, fixed)  # read back exactly as written
    assert isinstance(fixed.body, Rating)
    assert list(fixed.body.chest) == ["C0-C1", "C1-C2"]  # in the lift's order
    assert [e.seq for e in log.ratings()] == [2, 3]  # entry 1 is superseded, not erased
    assert log.rating_of(ref(1).sha256) == fixed
    assert first.by == "nurse-a" and first.at_utc.endswith("Z")
    assert log.path == log_path(profiles_dir, "demo") == profiles_dir / "demo.comfort.jsonl"
    assert stat.S_IMODE(log.path.stat().st_mode) == 0o600
    # each line is one JSON object whose sha256 covers the line without it
    line = lines(log.path)[0].rstrip(b"\n")
    doc = json.loads(line)
    head = line[: line.rindex(b', "sha256"')] + b"}"
    assert doc["sha256"] == hashlib.sha256(head).hexdigest() == first.sha256


def test_a_second_correction_supersedes_the_first_correction(profiles_dir: Path) -> None:
    log = ComfortLog(profiles_dir, "demo")
    log.rate(rating(1, 3), by="a")
    log.rate(rating(1, 4), by="a")
    third = log.rate(rating(1, 5), by="a")
    assert third.supersedes == 2 and [e.seq for e in log.ratings()] == [3]
    assert len(log.entries()) == 3


def test_tunings_are_kept_and_the_latest_is_the_personal_forces(profiles_dir: Path) -> None:
    log = ComfortLog(profiles_dir, "demo")
    r = log.rate(rating(1), by="a")
    forces = tuple(ComfortForces(100.0 + i, 50.5, 10.0, 300.25) for i in range(5))
    t = Tuning(forces, "model:abc", (r.seq,), (ref(1).sha256,), "at most 10 % a step")
    one = log.accept_tuning(t, by="dr-x")
    two = log.accept_tuning(t, by="dr-y")
    assert two.supersedes == one.seq and log.personal_forces() == two
    assert isinstance(two.body, Tuning) and two.body.forces == forces
    assert [e.seq for e in log.ratings()] == [1]
    with pytest.raises(InputError, match="rating entries the log does not hold"):
        log.accept_tuning(Tuning(forces, "model:abc", (9,), (), "b"), by="x")
    with pytest.raises(InputError, match="C0-C4"):
        log.accept_tuning(Tuning(forces[:4], "model:abc", (), (), "b"), by="x")


def test_a_rating_of_another_persons_recording_is_refused(profiles_dir: Path) -> None:
    log = ComfortLog(profiles_dir, "demo")
    with pytest.raises(ComfortRecordError, match="recording of 'subject1', not of 'demo'"):
        log.rate(Rating(ref(1, "subject1"), 5), by="a")
    assert not log.path.exists()


@pytest.mark.parametrize(
    ("bad", "match"),
    [
        (rating(1, 11), "outside 0-10"),
        (rating(1, -1), "outside 0-10"),
        (rating(1, True), "outside 0-10"),
        (rating(1, chest={"C5-C6": "less"}), "phase"),
        (rating(1, armpit={"C1-C2": "harder"}), "less or more"),  # type: ignore[dict-item]
        (rating(1, note="x" * 3000), "note"),
    ],
)
def test_bad_ratings_are_refused(profiles_dir: Path, bad: Rating, match: str) -> None:
    with pytest.raises(InputError, match=match):
        ComfortLog(profiles_dir, "demo").rate(bad, by="a")


def test_who_must_be_named_and_the_profile_must_exist(profiles_dir: Path) -> None:
    with pytest.raises(InputError, match="not named"):
        ComfortLog(profiles_dir, "demo").rate(rating(), by="  ")
    with pytest.raises(InputError, match="one line"):
        ComfortLog(profiles_dir, "demo").rate(rating(), by="a\x1b[2Jb")
    with pytest.raises(ProfileNotFoundError):
        ComfortLog(profiles_dir, "nobody").rate(Rating(ref(1, "nobody"), 5), by="a")


def test_default_operator(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("LIFTCLI_OPERATOR", " nurse-a ")
    assert default_operator() == "nurse-a"
    monkeypatch.delenv("LIFTCLI_OPERATOR")
    assert default_operator()  # the login name


def test_parse_wants() -> None:
    assert parse_wants("c1-c2=less, C3-C4=MORE,", "chest") == {"C1-C2": "less", "C3-C4": "more"}
    assert parse_wants("all=less", "x") == dict.fromkeys(
        ("C0-C1", "C1-C2", "C2-C3", "C3-C4"), "less"
    )
    assert parse_wants("", "x") == {}
    for text, match in [
        ("C1-C2=less,c1-c2=more", "C1-C2 is given twice"),
        ("all=less,C0-C1=more", "C0-C1 is given twice"),
        ("C4-C5=less", "not one of C0-C1"),
        ("C1-C2=harder", "less or more, not 'harder'"),
        ("C1-C2", "not PHASE=less"),
    ]:
        with pytest.raises(InputError, match=match):
            parse_wants(text, "chest")


# -- damage ------------------------------------------------------------------------------------


@pytest.fixture
def three(profiles_dir: Path) -> ComfortLog:
    log = ComfortLog(profiles_dir, "demo")
    for n in (1, 2, 3):
        log.rate(rating(n, n), by="nurse-a")
    return log


def _refused(log: ComfortLog, match: str) -> str:
    with pytest.raises(ComfortRecordError, match=match) as caught:
        log.entries()
    message = str(caught.value)
    assert str(log.path) in message and "\n" not in message
    before = log.path.read_bytes()
    with pytest.raises(ComfortRecordError):  # nothing is added to a damaged log
        log.rate(rating(9), by="b")
    assert log.path.read_bytes() == before
    return message


def test_an_edited_line_is_found(three: ComfortLog) -> None:
    text = lines(three.path)
    text[1] = text[1].replace(b'"overall": 2', b'"overall": 9')
    three.path.write_bytes(b"".join(text))
    _refused(three, "line 2 was changed after it was written")


def test_an_edited_last_line_is_found(three: ComfortLog) -> None:
    text = lines(three.path)
    text[2] = text[2].replace(b'"by": "nurse-a"', b'"by": "nurse-z"')
    three.path.write_bytes(b"".join(text))
    _refused(three, "line 3 was changed")


def test_an_edit_that_recomputes_the_lines_own_hash_breaks_the_chain(three: ComfortLog) -> None:
    text = lines(three.path)
    line = text[0].rstrip(b"\n").replace(b'"overall": 1', b'"overall": 8')
    head = line[: line.rindex(b', "sha256"')] + b"}"
    fixed = head[:-1] + f', "sha256": "{hashlib.sha256(head).hexdigest()}"}}'.encode()
    three.path.write_bytes(b"".join([fixed + b"\n", *text[1:]]))
    _refused(three, "line 2 does not follow the line before it")


def test_a_deleted_line_is_found(three: ComfortLog) -> None:
    text = lines(three.path)
    three.path.write_bytes(text[0] + text[2])
    _refused(three, "line 2 holds entry 3 where entry 2 belongs")


def test_reordered_lines_are_found(three: ComfortLog) -> None:
    text = lines(three.path)
    three.path.write_bytes(text[0] + text[2] + text[1])
    _refused(three, "line 2 holds entry 3")


def test_a_line_not_a_record_is_found(three: ComfortLog) -> None:
    text = lines(three.path)
    three.path.write_bytes(text[0] + b"\n" + text[1] + text[2])
    _refused(three, "line 2 is not a comfort record")


def test_a_torn_last_line_is_reported_with_its_recovery(three: ComfortLog) -> None:
    """A crash in the middle of an append leaves a line without its end: reported (never
    dropped unseen), naming the intact lines and what to do."""
    data = three.path.read_bytes()
    three.path.write_bytes(data[:-40])
    message = _refused(three, "line 3 is cut short")
    assert "lines 1-2 are intact" in message and "remove the incomplete last line" in message


@pytest.mark.parametrize("fails", ["write", "fsync"])
def test_a_full_disk_in_the_middle_of_an_append_leaves_the_log_as_it_was(
    three: ComfortLog, monkeypatch: pytest.MonkeyPatch, fails: str
) -> None:
    """The disk takes part of the line, then is full (or the line is written and its fsync
    fails): the part is cut off again. The log is whole, and the next rating is written."""
    import errno
    import os

    from liftcli.comfort import records

    before = three.path.read_bytes()

    def half_then_full(fd: int, data: bytes) -> None:
        os.write(fd, data[: len(data) // 2])
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    def no_fsync(fd: int) -> None:
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    with monkeypatch.context() as m:
        if fails == "write":
            m.setattr(records, "_write_all", half_then_full)
        else:
            m.setattr(records.os, "fsync", no_fsync)
        with pytest.raises(FileAccessError, match="No space left on device"):
            three.rate(rating(4, 4), by="nurse-a")
    assert three.path.read_bytes() == before
    assert [e.seq for e in three.entries()] == [1, 2, 3]
    assert three.rate(rating(4, 4), by="nurse-a").seq == 4


def test_a_rating_of_another_person_in_the_log_is_found(three: ComfortLog) -> None:
    other = ComfortLog(three.folder, "subject1")
    other.rate(Rating(ref(5, "subject1"), 5), by="a")
    shutil.copy(other.path, three.path)  # subject1's log put in demo's place
    _refused(three, "line 1 rates a recording of 'subject1', not of 'demo'")


# -- two writers at once -------------------------------------------------------------------------

WRITERS = 4
EACH = 15


def _hammer(folder: str, writer: int) -> None:
    log = ComfortLog(Path(folder), "demo")
    for i in range(EACH):
        log.rate(rating(100 * writer + i, i % 11), by=f"nurse-{writer}")


def _check_all_landed(folder: Path) -> None:
    entries = ComfortLog(folder, "demo").entries()  # the chain holds
    assert len(entries) == WRITERS * EACH
    assert [e.seq for e in entries] == list(range(1, WRITERS * EACH + 1))
    by_writer = {w: [e for e in entries if e.by == f"nurse-{w}"] for w in range(WRITERS)}
    assert all(len(v) == EACH for v in by_writer.values())


def test_threads_rating_at_once_all_land(profiles_dir: Path) -> None:
    threads = [
        threading.Thread(target=_hammer, args=(str(profiles_dir), w)) for w in range(WRITERS)
    ]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    _check_all_landed(profiles_dir)


@pytest.mark.subprocess
def test_processes_rating_at_once_all_land(profiles_dir: Path) -> None:
    context = multiprocessing.get_context("spawn")
    procs = [context.Process(target=_hammer, args=(str(profiles_dir), w)) for w in range(WRITERS)]
    for p in procs:
        p.start()
    for p in procs:
        p.join(timeout=60)
        assert p.exitcode == 0
    _check_all_landed(profiles_dir)


# -- review rate ---------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One mock lift's recording (made once for the module)."""
    folder = tmp_path_factory.mktemp("recorded")
    shutil.copytree(BUNDLED_PROFILES, folder / "profiles")
    out = folder / "lift.mcap"
    result = CliRunner().invoke(
        app,
        [
            *("session", "run", "demo", "--robot", "mock", "--speed", "max", "--quiet"),
            *("--duration", "15", "--out", str(out), "--profiles-dir", str(folder / "profiles")),
        ],
    )
    assert result.exit_code == 0, result.stderr
    return out


@pytest.fixture
def lift(recorded: Path, tmp_path: Path) -> Path:
    copy = tmp_path / "lift.mcap"
    shutil.copy(recorded, copy)
    return copy


def _rate(*args: str, profiles: Path) -> Result:
    return CliRunner().invoke(app, ["review", "rate", *args, "--profiles-dir", str(profiles)])


@pytest.mark.slow
def test_review_rate_records_and_corrects_without_touching_the_recording(
    lift: Path, profiles_dir: Path
) -> None:
    before = lift.read_bytes()
    sha = hashlib.sha256(before).hexdigest()
    ref_ = recording_ref(lift)
    assert (ref_.sha256, ref_.profile_id, ref_.direction, ref_.outcome) == (
        sha,
        "demo",
        "lift",
        "completed",
    )
    result = _rate(
        str(lift), "--overall", "7", "--chest", "c1-c2=less", "--chest", "C3-C4=more",
        "--armpit", "all=less", "--by", "nurse-a", profiles=profiles_dir,
    )  # fmt: skip
    assert result.exit_code == 0, result.stderr
    out = result.stdout
    assert "recorded: comfort entry 1" in out and "by nurse-a" in out
    assert f"sha256 {sha[:12]}" in out
    assert "overall 7/10; chest: C1-C2 less, C3-C4 more; armpits: C0-C1 less" in out
    result = _rate(str(lift), "--overall", "8", "--note", "asked again", profiles=profiles_dir)
    assert result.exit_code == 0, result.stderr
    assert "supersedes entry 1" in result.stdout
    assert lift.read_bytes() == before  # the recording is never rewritten
    log = ComfortLog(profiles_dir, "demo")
    (current,) = log.ratings()
    assert isinstance(current.body, Rating) and current.body.recording.sha256 == sha
    assert current.body.overall == 8 and current.body.right_everywhere()
    assert current.by == default_operator() and len(log.entries()) == 2


@pytest.mark.slow
@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["--overall", "11"], "--overall 11 is outside 0-10"),
        (["--overall", "-1"], "--overall -1 is outside 0-10"),
        (["--overall", "5", "--chest", "C5=less"], "--chest: phase 'C5' is not one of"),
        (["--overall", "5", "--chest", "C1-C2=less,c1-c2=more"], "C1-C2 is given twice"),
        (["--overall", "5", "--armpit", "all=less", "--armpit", "c0-c1=more"], "given twice"),
        (["--overall", "5", "--armpit", "C1-C2=harder"], "less or more, not 'harder'"),
        (["--overall", "5", "--chest", "C1-C2"], "is not PHASE=less or PHASE=more"),
        (["--overall", "5", "--profile", "subject1"], "of 'demo', not of 'subject1'"),
        (["--overall", "5", "--by", ""], "not named"),
    ],
)
def test_review_rate_bad_input(lift: Path, profiles_dir: Path, args: list[str], words: str) -> None:
    line = assert_bad_input(_rate(str(lift), *args, profiles=profiles_dir))
    assert words in line
    assert not log_path(profiles_dir, "demo").exists()


def test_review_rate_refuses_what_is_not_a_session_recording(
    tmp_path: Path, profiles_dir: Path
) -> None:
    text = tmp_path / "x.mcap"
    text.write_text("not mcap")
    line = assert_bad_input(_rate(str(text), "--overall", "5", profiles=profiles_dir))
    assert "not an MCAP file" in line
    line = assert_bad_input(
        _rate(str(tmp_path / "none.mcap"), "--overall", "5", profiles=profiles_dir)
    )
    assert "no such file" in line
    plain = bare_mcap(tmp_path / "plain.mcap")
    line = assert_bad_input(_rate(str(plain), "--overall", "5", profiles=profiles_dir))
    assert "is not a liftcli session recording" in line


@pytest.mark.slow
def test_review_rate_refuses_a_missing_profile_and_a_damaged_log(
    lift: Path, profiles_dir: Path, tmp_path: Path
) -> None:
    empty = tmp_path / "empty"
    empty.mkdir()
    line = assert_bad_input(_rate(str(lift), "--overall", "5", profiles=empty))
    assert "profile 'demo' not found" in line
    assert _rate(str(lift), "--overall", "5", profiles=profiles_dir).exit_code == 0
    path = log_path(profiles_dir, "demo")
    path.write_bytes(path.read_bytes().replace(b'"overall": 5', b'"overall": 6'))
    line = assert_bad_input(_rate(str(lift), "--overall", "5", profiles=profiles_dir))
    assert f"{path}: line 1 was changed after it was written" in line


def test_the_phases_a_stopped_lift_went_through() -> None:
    from liftcli.comfort.phases import PHASES, phases_reached

    knots = (0.0, 5.0, 10.0, 18.0, 26.0)
    assert phases_reached("lift", knots, None) == PHASES  # completed
    assert phases_reached("lift", knots, 12.0) == ("C0-C1", "C1-C2", "C2-C3")
    assert phases_reached("lift", knots, 10.0) == ("C0-C1", "C1-C2")  # C2-C3 not begun
    assert phases_reached("lift", knots, 0.01) == ("C0-C1",)
    assert phases_reached("lift", knots, -math.inf) == ()  # in the approach or the go
    lowering = (0.0, 8.0, 16.0, 21.0, 26.0)  # C4 -> C0: C3-C4 first
    assert phases_reached("lower", lowering, 12.0) == ("C2-C3", "C3-C4")


@pytest.mark.slow  # two whole sessions
@pytest.mark.parametrize("lower", [False, True], ids=["lift", "lowering"])
def test_a_stopped_lift_is_rated_only_on_the_phases_it_went_through(
    lower: bool, profiles_dir: Path, tmp_path: Path
) -> None:
    """A lift stopped at 12 s (in C2-C3) never reached C3-C4: a rating of it there was taken,
    and `profile tune` then proposed -11.9 % of chest in C3-C4 from it."""
    out = tmp_path / "stopped.mcap"
    extra = ("--lower",) if lower else ()
    ran = CliRunner().invoke(
        app,
        [*("session", "run", "demo", "--robot", "mock", "--speed", "max", "--quiet"),
         *("--fault", "chest-spike@12", "--out", str(out), "--profiles-dir", str(profiles_dir)),
         *extra],
    )  # fmt: skip
    assert ran.exit_code == 3, ran.stderr
    what, never, went = (
        ("lowering", "C0-C1", "C2-C3, C3-C4") if lower else ("lift", "C3-C4", "C0-C1, C1-C2, C2-C3")
    )
    line = assert_bad_input(_rate(str(out), "--overall", "2", "--chest", f"{never}=less",
                                  profiles=profiles_dir))  # fmt: skip
    assert line == (
        f"liftcli: error: chest {never}: the {what} stopped at t = 12.00 s, before that phase; "
        f"a rating names only the phases the person went through ({went})"
    )
    assert not (profiles_dir / "demo.comfort.jsonl").exists()
    line = assert_bad_input(_rate(str(out), "--overall", "2", "--chest", "all=less",
                                  profiles=profiles_dir))  # fmt: skip
    missed = [p for p in ("C0-C1", "C1-C2", "C2-C3", "C3-C4") if p not in went.split(", ")]
    those = "that phase" if len(missed) == 1 else "those phases"
    assert line == (
        f"liftcli: error: chest all: it names {', '.join(missed)} too, and the {what} stopped "
        f"at t = 12.00 s, before {those}; name the phases the person went through ({went})"
    )
    felt = went.split(", ")[0]
    rated = _rate(str(out), "--overall", "2", "--armpit", f"{felt}=more", profiles=profiles_dir)
    assert rated.exit_code == 0, rated.stderr


@pytest.mark.slow
def test_a_killed_lift_recovered_is_rated_only_on_the_phases_its_samples_reach(
    profiles_dir: Path, tmp_path: Path
) -> None:
    """A killed session's file, recovered, ends "interrupted" with no stop time: every phase
    was taken (a C3-C4 of a lift killed 11 s in was recorded). Its last state sample says how
    far it got; cut in the approach, not even the leaning on is rated."""
    import functools

    import liftcli.recording.writer as writer
    from liftcli.comfort.phases import PHASES
    from liftcli.recording.recovery import recover

    out = tmp_path / "raw.mcap"
    with pytest.MonkeyPatch.context() as mp:  # the file as the recorder writes it, crash-safe
        mp.setattr(writer, "SessionRecorder", functools.partial(writer.SessionRecorder,
                                                                compact=False))  # fmt: skip
        ran = CliRunner().invoke(app, [
            *("session", "run", "demo", "--robot", "mock", "--speed", "max", "--quiet"),
            *("--out", str(out), "--profiles-dir", str(profiles_dir)),
        ])  # fmt: skip
    assert ran.exit_code == 0, ran.stderr
    data = out.read_bytes()
    for share in (0.65, 0.15):  # in the lift, past C1; in the approach
        cut = tmp_path / f"cut-{share}.mcap"
        cut.write_bytes(data[: int(len(data) * share)])
        whole = recover(cut).out
        ref = recording_ref(whole)
        assert ref.outcome == "interrupted", ref
        if share > 0.5:
            assert ref.stopped_at_s is not None and 5.0 < ref.stopped_at_s < 18.0, ref
            assert ref.reached in (PHASES[:2], PHASES[:3]), ref
        else:
            assert ref.reached == () and not ref.lean_reached, ref
        never = "C3-C4" if ref.reached else "C0-C1"
        line = assert_bad_input(_rate(str(whole), "--overall", "4", "--chest", f"{never}=less",
                                      profiles=profiles_dir))  # fmt: skip
        assert f"chest {never}: " in line and "a rating names only the phases" in line
    line = assert_bad_input(_rate(str(whole), "--overall", "4", "--lean", "rushed",
                                  profiles=profiles_dir))  # fmt: skip
    assert "leaning on: the session ended before the person was asked to lean on" in line


@pytest.mark.slow
def test_an_incomplete_recording_is_not_rated(recorded: Path, tmp_path: Path) -> None:
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(recorded.read_bytes()[: recorded.stat().st_size // 2])
    with pytest.raises(InputError, match=r"is incomplete.*liftcli logs recover"):
        recording_ref(cut)


# -- the session's question ------------------------------------------------------------------------


def _session(
    profiles: Path,
    out: Path,
    answers: str,
    *extra: str,
    monkeypatch: pytest.MonkeyPatch,
    terminal: bool = True,
) -> Result:
    import liftcli.cli.session as cli_session

    monkeypatch.setattr(cli_session, "person_at_terminal", lambda: terminal)
    monkeypatch.setenv("LIFTCLI_OPERATOR", "nurse-a")
    return CliRunner().invoke(
        app,
        [
            *("session", "run", "demo", "--robot", "mock", "--speed", "max", "--duration", "15"),
            *("--profiles-dir", str(profiles), "--out", str(out), *extra),
        ],
        input=answers,
    )


@pytest.mark.slow
def test_the_session_asks_the_persons_comfort(
    profiles_dir: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    out = tmp_path / "lift.mcap"
    # overall 7; leaning on: rushed; chest: rising (2) and C3-C4, less there, a wrong word,
    # then more; armpits: right
    result = _session(
        profiles_dir, out, "7\nr\n2, c3-c4\nl\nmaybe\nm\n\n", "--quiet", monkeypatch=monkeypatch
    )
    assert result.exit_code == 0, result.stderr
    err = result.stderr
    assert "How did the lift feel to demo?" in err
    assert (
        "Overall, from 0 (worst imaginable) to 10 (could not be better)? (Enter: not given):" in err
    )
    assert "2 C1-C2 rising" in err and "4 C3-C4 putting on the saddle" in err
    assert "'maybe' is neither less (l) nor more (m)" in err
    assert "recorded: comfort entry 1" in err and "by nurse-a" in err
    (entry,) = ComfortLog(profiles_dir, "demo").entries()
    assert isinstance(entry.body, Rating)
    assert entry.body.overall == 7 and entry.body.armpit == {}
    assert entry.body.chest == {"C1-C2": "less", "C3-C4": "more"}
    assert entry.body.lean == "rushed"
    assert "Leaning on, before the lift:" in err
    assert "leaning on: rushed" in err
    assert entry.body.recording.sha256 == hashlib.sha256(out.read_bytes()).hexdigest()
    assert "completed: demo" in result.stdout
    assert "How did" not in result.stdout


@pytest.mark.slow
def test_a_lowering_is_asked_in_its_own_words_and_order(
    profiles_dir: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    result = _session(
        profiles_dir, tmp_path / "l.mcap", "\n\nC4-C3=less\nall\nm\nl\n\n\n", "--lower", "--quiet",
        monkeypatch=monkeypatch,
    )  # fmt: skip
    assert result.exit_code == 0, result.stderr
    err = result.stderr
    assert "How did the lowering feel to demo?" in err
    assert err.index("4 C3-C4 lifting off the saddle") < err.index("1 C0-C1 putting down")
    (entry,) = ComfortLog(profiles_dir, "demo").entries()
    assert isinstance(entry.body, Rating) and entry.body.recording.direction == "lower"
    assert entry.body.overall is None and entry.body.chest == {"C3-C4": "less"}
    assert entry.body.lean == "right"  # Enter at the leaning on: right
    # asked in the lowering's order: C3-C4 first (more), C2-C3 (less), the rest skipped
    assert entry.body.armpit == {"C2-C3": "less", "C3-C4": "more"}


@pytest.mark.slow
@pytest.mark.parametrize(
    ("answers", "extra", "terminal", "said"),
    [
        ("\n\n\n\n", (), True, "nothing recorded (every question skipped)"),
        ("7\n", (), True, "not recorded (no answer)"),  # the end of input halfway
        ("7\n\n\n", ("--json",), True, None),  # --json: a program reads the output
        ("7\n\n\n", (), False, None),  # no terminal
        ("7\n\n\n", ("--fault", "chest-spike:400@3"), True, None),  # a protective stop
    ],
)
def test_when_nothing_is_recorded(
    profiles_dir: Path,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    answers: str,
    extra: tuple[str, ...],
    terminal: bool,
    said: str | None,
) -> None:
    result = _session(
        profiles_dir, tmp_path / "n.mcap", answers, "--quiet", *extra, terminal=terminal,
        monkeypatch=monkeypatch,
    )  # fmt: skip
    err = result.stderr
    assert result.exit_code == (3 if "--fault" in extra else 0), err
    assert not log_path(profiles_dir, "demo").exists()
    if said is None:
        assert "How did" not in err
    else:
        assert said in err and "liftcli review rate" in err


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP], ids=["SIGTERM", "SIGHUP"])
def test_a_signal_during_the_questions_ends_them_as_ctrl_c_does(
    profiles_dir: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, sig: signal.Signals
) -> None:
    """The lift is over when the questions are asked: SIGTERM or SIGHUP (the terminal closing)
    then records nothing and keeps the session's exit 0, as Ctrl-C does; it had killed the
    process without a word. The signals are the session's again afterwards."""
    import os

    import liftcli.cli.session as cli_session

    real = cli_session._overall

    def signalled(text: str) -> int:
        os.kill(os.getpid(), sig)  # the signal arrives while the first answer is read
        return real(text)

    monkeypatch.setattr(cli_session, "_overall", signalled)
    before = signal.getsignal(sig)
    result = _session(profiles_dir, tmp_path / "s.mcap", "7\n", "--quiet", monkeypatch=monkeypatch)
    assert result.exit_code == 0, result.stderr
    assert "comfort: not recorded (no answer); rate it later: liftcli review rate" in result.stderr
    assert not log_path(profiles_dir, "demo").exists()
    assert signal.getsignal(sig) == before


def _damage_after_the_lift(monkeypatch: pytest.MonkeyPatch, path: Path, data: bytes) -> None:
    """The log is damaged while the lift runs (another process, a disk): the plan read it
    whole before the lift, the question finds it damaged after."""
    import liftcli.cli.session as cli_session

    real = cli_session.comfort_is_asked

    def damaged_then_asked(*args: Any, **kw: Any) -> bool:
        path.write_bytes(data)
        return real(*args, **kw)

    monkeypatch.setattr(cli_session, "comfort_is_asked", damaged_then_asked)


@pytest.mark.slow
def test_a_damaged_log_is_said_before_any_question(
    profiles_dir: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = log_path(profiles_dir, "demo")
    _damage_after_the_lift(monkeypatch, path, b'{"seq": 1}')
    result = _session(
        profiles_dir, tmp_path / "d.mcap", "7\n\n\n", "--quiet", monkeypatch=monkeypatch
    )
    assert result.exit_code == 0, result.stderr  # the lift itself completed
    err = result.stderr
    assert "liftcli: warning: the person's comfort is not asked" in err
    assert f"{path}: line 1 is cut short" in err and "How did" not in err
    assert path.read_bytes() == b'{"seq": 1}'  # left as found


@pytest.mark.slow
def test_answers_that_could_not_be_written_are_said_as_a_command(
    profiles_dir: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    def refused(self: ComfortLog, rating: Rating, *, by: str) -> None:
        raise ComfortRecordError(f"{self.path}: line 1 was changed after it was written")

    monkeypatch.setattr(ComfortLog, "rate", refused)
    out = tmp_path / "w.mcap"
    result = _session(profiles_dir, out, "6\n\n2=less\n\n", "--quiet", monkeypatch=monkeypatch)
    assert result.exit_code == 0, result.stderr
    assert "liftcli: warning: the comfort rating was not recorded" in result.stderr
    assert (
        f"record it with: liftcli review rate {out} --overall 6 --chest C1-C2=less "
        f"--lean right --profiles-dir {profiles_dir}"
    ) in " ".join(result.stderr.split())


def test_a_question_is_asked_only_where_a_person_sees_and_answers_it(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    # stdin a terminal and stderr sent to a file (``2>&1 | tail``): the questions, on stderr,
    # would wait for an answer nobody was shown a question for
    import os

    import liftcli.cli.session as cli_session

    primary, secondary = os.openpty()
    with (
        open(secondary, closefd=False) as tty_in,
        open(secondary, "w", closefd=False) as tty_err,
        open(tmp_path / "err.txt", "w") as file_err,
    ):
        monkeypatch.setattr("sys.stdin", tty_in)
        monkeypatch.setattr("sys.stderr", tty_err)
        assert cli_session.person_at_terminal()
        monkeypatch.setattr("sys.stderr", file_err)
        assert not cli_session.person_at_terminal()
        with open(os.devnull) as null:
            monkeypatch.setattr("sys.stdin", null)
            monkeypatch.setattr("sys.stderr", tty_err)
            assert not cli_session.person_at_terminal()
            monkeypatch.undo()
    os.close(primary)
    os.close(secondary)
