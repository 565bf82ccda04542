"""A compaction that fails says so, in the report and in the file; a killed one's temporary copy
is named by ``logs list``, refused by ``logs recover`` and removed when the next recorder opens
its folder (never while its compaction runs, never without its recording beside it); and the
crash-safe recording survives every failure (issue 18, finding 8)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
from conftest import BUNDLED_PROFILES, REPO, SESSION_RUN, FullFile, assert_bad_input
from typer.testing import CliRunner

import liftcli.recording.compaction as compaction
import liftcli.recording.leftovers as leftovers_module
from liftcli.cli.app import app
from liftcli.errors import RecordingError
from liftcli.recording.compaction import MARK, NOT_COMPACTED, TEMPORARY_SUFFIX, leftovers
from liftcli.recording.mcapio import scan
from liftcli.recording.metadata import METADATA_END, METADATA_START
from liftcli.recording.writer import FinishReport, SessionRecorder
from liftcli.replay.foxglove_view import scene_from_recording
from liftcli.robot.interface import RobotState, Setpoint
from liftcli.session.request import SessionRequest
from liftcli.session.runner import run_session

PERIOD_NS = 10_000_000
FULL = "No space left on device"


def invoke(*args: str) -> Any:
    return CliRunner().invoke(app, list(args), env={"COLUMNS": "200"})


def _record(path: Path, cycles: int = 60) -> tuple[SessionRecorder, FinishReport]:
    """A session driven by hand (its metadata too thin for the 3-D scene), finished."""
    rec = SessionRecorder(path, scene=scene_from_recording)
    rec.begin(1_700_000_000_000_000_000, {"profile_id": "demo"})
    for k in range(cycles):
        t_ns = k * PERIOD_NS
        rec.state(t_ns, RobotState(k, k * 0.01, 0.5, 1.2, 0.4, 0, 0, 0, 260, 15, 5, 80, 7), True)
        rec.setpoint(t_ns, Setpoint(k * 0.01, 0.5, 1.2, 0.4))
        rec.maybe_flush(t_ns)
    return rec, rec.finish({"outcome": "completed"})


def _session(out: Path) -> None:
    result = run_session(
        SessionRequest(
            "demo", profiles_folder=BUNDLED_PROFILES, duration_s=15.0, speed="max", out=out
        )
    )
    assert result.outcome == "completed" and result.recording_ok


def _full_for_compaction(monkeypatch: pytest.MonkeyPatch, room: int) -> None:
    """The compaction's copy takes ``room`` bytes, then the disk is full (the crash-safe file
    and every other file are written as usual)."""
    if not Path("/proc/self/fd").is_dir():
        pytest.skip("needs /proc to tell which file a descriptor is")
    real_fdopen = os.fdopen

    def fdopen(fd: int, *args: Any, **kwargs: Any) -> Any:
        fh = real_fdopen(fd, *args, **kwargs)
        copy = os.readlink(f"/proc/self/fd/{fd}").endswith(TEMPORARY_SUFFIX)
        return FullFile(fh, room) if copy else fh

    monkeypatch.setattr(os, "fdopen", fdopen)


def _leftover(
    recording: Path, data: bytes = b"\x89MCAP0\r\n partial copy", tag: str = "0123456789ab"
) -> Path:
    """A compaction's temporary copy of ``recording``, as a killed compaction leaves it."""
    path = recording.parent / f".{recording.name}.{tag}{TEMPORARY_SUFFIX}"
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    os.write(fd, data)
    os.close(fd)
    return path


# -- a failed compaction is said, and the file marked -------------------------------------------


def test_a_compaction_on_a_full_disk_is_reported_and_marked_in_the_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    _full_for_compaction(monkeypatch, room=4096)
    rec, report = _record(tmp_path / "s.mcap")
    monkeypatch.undo()
    assert report.ok and not report.rebuilt and report.compaction is not None
    assert not report.compaction.ok
    line = report.compaction_failure
    assert "\n" not in line
    assert line.startswith("s.mcap was not compacted and lacks the 3-D figure: ")
    assert FULL in line and "kept as written" in line
    found = scan(report.path)  # the crash-safe file, complete, every message in it
    assert found.complete and len(found.messages) == rec.count == report.messages
    assert found.metadata_named(METADATA_END) == {"outcome": "completed", MARK: NOT_COMPACTED}
    assert [p.name for p in tmp_path.iterdir()] == ["s.mcap"]  # no copy left
    shown = invoke("logs", "info", str(report.path))
    assert shown.exit_code == 0, shown.stderr
    assert f"compaction: {NOT_COMPACTED}\n" in shown.stdout
    doc = json.loads(invoke("logs", "info", str(report.path), "--json").stdout)
    assert doc["end"][MARK] == NOT_COMPACTED


@pytest.mark.slow
def test_a_full_session_on_a_full_disk_keeps_its_recording_marked_and_says_so(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """``session run --json`` (the README's lift) with the compaction's copy on a full disk:
    the crash-safe file stays, marked, and the failure is a warning on stderr and in the JSON
    (issue 18 point 8)."""
    out = tmp_path / "lift.mcap"
    _full_for_compaction(monkeypatch, room=64 * 1024)
    args = [*SESSION_RUN, "--speed", "max", "--duration", "15", "--out", str(out), "--json"]
    result = CliRunner().invoke(app, args)
    monkeypatch.undo()
    assert result.exit_code == 0, result.stderr
    data = json.loads(result.stdout)
    assert data["outcome"] == "completed" and data["recording_ok"] is True
    assert "was not compacted and lacks the 3-D figure" in data["compaction_failure"]
    assert data["compaction_failure"] in data["warnings"]
    [line] = [ln for ln in result.stderr.splitlines() if "not compacted" in ln]
    assert line.startswith("liftcli: warning: ") and "No space left on device" in line
    found = scan(out)
    assert found.complete and not any(t.startswith("/figure") for t in found.channels)
    end = found.metadata_named(METADATA_END)
    assert end["outcome"] == "completed" and end[MARK] == NOT_COMPACTED
    assert [p.name for p in tmp_path.iterdir()] == ["lift.mcap"]


@pytest.mark.slow
def test_a_whole_compaction_drops_the_mark_and_a_scene_less_one_says_what_it_lacks(
    tmp_path: Path,
) -> None:
    out = tmp_path / "lift.mcap"
    _session(out)
    assert MARK not in scan(out).metadata_named(METADATA_END)  # figure and all
    _, report = _record(tmp_path / "thin.mcap")  # compacted, but no scene to draw
    assert report.compaction is not None and report.compaction.ok
    assert report.compaction_failure == ""
    end = scan(report.path).metadata_named(METADATA_END)
    assert end[MARK].startswith("compacted without the 3-D figure (no 3-D scene: ")


# -- no failure of the compaction loses the crash-safe file -------------------------------------


def _fail_at(monkeypatch: pytest.MonkeyPatch, where: str) -> None:
    def error(code: int) -> OSError:
        return OSError(code, os.strerror(code))

    real_open, real_fsync, real_replace = os.open, os.fsync, os.replace
    real_fsync_folder = compaction.fileio.fsync_folder

    def is_copy(path: object) -> bool:
        return str(path).endswith(TEMPORARY_SUFFIX)

    def fake_open(path: Any, flags: int, *args: Any, **kwargs: Any) -> int:
        if where == "create" and is_copy(path):
            raise error(28)
        return real_open(path, flags, *args, **kwargs)

    def fake_fsync(fd: int) -> None:
        if where == "fsync" and os.readlink(f"/proc/self/fd/{fd}").endswith(TEMPORARY_SUFFIX):
            raise error(5)
        real_fsync(fd)

    renamed: list[object] = []

    def fake_replace(src: Any, dst: Any) -> None:
        if where == "rename" and is_copy(src):
            raise error(5)
        real_replace(src, dst)
        renamed.append(src)

    def fake_fsync_folder(folder: Path) -> None:
        if where == "folder-fsync" and renamed:
            raise error(5)
        real_fsync_folder(folder)

    def bad_copy(*args: Any) -> None:
        raise RecordingError("reads back 3 messages")

    if where in ("write-start", "write-middle"):
        _full_for_compaction(monkeypatch, room=0 if where == "write-start" else 4096)
    monkeypatch.setattr(os, "open", fake_open)
    monkeypatch.setattr(os, "fsync", fake_fsync)
    monkeypatch.setattr(os, "replace", fake_replace)
    monkeypatch.setattr(compaction.fileio, "fsync_folder", fake_fsync_folder)
    if where == "verify":
        monkeypatch.setattr(compaction, "verify", bad_copy)


@pytest.mark.parametrize(
    "where",
    ["create", "write-start", "write-middle", "fsync", "verify", "rename", "folder-fsync"],
)
def test_no_failure_of_the_compaction_loses_the_recording(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, where: str
) -> None:
    if not Path("/proc/self/fd").is_dir():
        pytest.skip("needs /proc to tell which file a descriptor is")
    path = tmp_path / "s.mcap"
    with monkeypatch.context() as mp:
        _fail_at(mp, where)
        rec, report = _record(path)
    found = scan(path)
    assert report.ok and found.complete
    assert len(found.messages) == rec.count  # the crash-safe file's every message
    assert found.has_metadata(METADATA_START)
    assert [p.name for p in tmp_path.iterdir()] == ["s.mcap"]
    end = found.metadata_named(METADATA_END)
    if where == "folder-fsync":  # after the rename: the compacted file is in place, and whole
        assert report.compaction is not None and report.compaction.ok
        assert report.compaction_failure == "" and not end[MARK].startswith("not done")
    else:
        assert report.compaction is not None and not report.compaction.ok
        assert report.compaction_failure.startswith("s.mcap was not compacted")
        assert end[MARK] == NOT_COMPACTED


# -- the leftovers of killed compactions --------------------------------------------------------


def test_a_recorder_removes_the_leftovers_of_killed_compactions_in_its_folder(
    tmp_path: Path,
) -> None:
    import fcntl

    _, first = _record(tmp_path / "a.mcap")
    _, second = _record(tmp_path / "b.mcap")
    kept_bytes = first.path.read_bytes()
    stale = _leftover(first.path)
    orphan = _leftover(tmp_path / "gone.mcap")  # its recording is not there: the only copy
    live = _leftover(second.path)  # a compaction running in another process holds its lock
    empty = _leftover(second.path, b"", tag="ba9876543210")
    (tmp_path / ".notes").write_bytes(b"not ours")
    holder = os.open(live, os.O_RDONLY)
    try:
        fcntl.flock(holder, fcntl.LOCK_EX)
        rec, _ = _record(tmp_path / "c.mcap")
        assert not stale.exists()
        assert rec.leftovers_removed == (stale,)
        assert orphan.exists() and live.exists()
        assert empty.exists()  # empty and new: its owner may not have locked it yet
        assert first.path.read_bytes() == kept_bytes  # recordings are never touched
    finally:
        os.close(holder)
    old = time.time() - 2 * leftovers_module.LEFTOVER_GRACE_S
    os.utime(empty, (old, old))
    rec, _ = _record(tmp_path / "d.mcap")
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        [".notes", orphan.name, "a.mcap", "b.mcap", "c.mcap", "d.mcap"]
    )
    assert sorted(rec.leftovers_removed) == sorted([live, empty])


def test_logs_list_names_the_leftovers(tmp_path: Path) -> None:
    _, report = _record(tmp_path / "sub" / "a.mcap")
    left = _leftover(report.path, b"\x89MCAP0\r\n" + b"\0" * 2000)
    orphan = _leftover(tmp_path / "gone.mcap")
    listed = invoke("logs", "list", str(tmp_path))
    assert listed.exit_code == 0, listed.stderr
    assert "a.mcap" in listed.stdout and TEMPORARY_SUFFIX not in listed.stdout
    lines = listed.stderr.splitlines()
    assert len(lines) == 2 and all(line.startswith("liftcli: warning: ") for line in lines)
    assert lines[0] == (
        f"liftcli: warning: {orphan}: the temporary copy (21 bytes, personal data) of a "
        "compaction of gone.mcap that did not finish, not a session; "
        f"{orphan.with_name('gone.mcap')} is not there, so it is kept: it may be the only copy "
        "left"
    )
    assert lines[1].startswith(f"liftcli: warning: {left}: the temporary copy (1.961 KiB, ")
    assert lines[1].endswith(
        "the next session recorded in its folder removes it, or delete it "
        f"({report.path} holds the whole session)"
    )


@pytest.mark.parametrize("recording_there", [True, False])
def test_logs_recover_refuses_a_compaction_temporary(tmp_path: Path, recording_there: bool) -> None:
    _, report = _record(tmp_path / "a.mcap")
    data = report.path.read_bytes()
    left = _leftover(report.path, data[: len(data) // 2])  # a valid MCAP start, cut off
    if not recording_there:
        report.path.unlink()
    line = assert_bad_input(invoke("logs", "recover", str(left)))
    assert line.startswith(
        f"liftcli: error: {left} is the temporary copy of a compaction of a.mcap that did not "
        "finish, not a recording; "
    )
    if recording_there:
        assert line.endswith(
            f"{report.path} holds the whole session: recover or replay that; this copy is "
            "removed when the next session starts in its folder"
        )
    else:
        assert "may be the only copy left" in line
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        [left.name, *(["a.mcap"] if recording_there else [])]
    )
    shown = invoke("logs", "info", str(left))  # it reads, without advice to recover it
    assert shown.exit_code == 0 and "logs recover" not in shown.stdout
    assert "the temporary copy of a compaction of a.mcap" in shown.stdout


_KILLED_MID_COMPACTION = """
import sys, time
from pathlib import Path
import liftcli.recording.compaction as compaction
from liftcli.session.request import SessionRequest
from liftcli.session.runner import run_session

def stalled(path, *args):  # the copy is written, locked, and being checked
    print(path, flush=True)
    time.sleep(120)

compaction.verify = stalled
run_session(SessionRequest("demo", profiles_folder=Path(sys.argv[2]), duration_s=15.0,
                           speed="max", out=Path(sys.argv[1])))
"""


@pytest.mark.subprocess
def test_a_compaction_killed_midway_leaves_a_marked_file_and_its_copy_goes_at_the_next_start(
    tmp_path: Path,
) -> None:
    out = tmp_path / "lift.mcap"
    with subprocess.Popen(
        [sys.executable, "-c", _KILLED_MID_COMPACTION, str(out), str(BUNDLED_PROFILES)],
        stdout=subprocess.PIPE,
        text=True,
        cwd=REPO,
    ) as proc:
        try:
            assert proc.stdout is not None
            copy = Path(proc.stdout.readline().strip())
            assert copy.parent == tmp_path and copy.name.startswith(".lift.mcap.")
            # while its compaction runs it is no leftover: a recorder opening the folder keeps it
            assert leftovers(tmp_path) == ()
            SessionRecorder(tmp_path / "other.mcap").discard()
            assert copy.exists()
        finally:
            proc.send_signal(signal.SIGKILL)
            proc.wait(timeout=30)
    assert oct(copy.stat().st_mode & 0o777) == "0o600"
    found = scan(out)  # the crash-safe file, complete, and saying it was not compacted
    assert found.complete and found.metadata_named(METADATA_END)[MARK] == NOT_COMPACTED
    assert [left.path for left in leftovers(tmp_path)] == [copy]
    assert str(copy) in invoke("logs", "list", str(tmp_path)).stderr
    assert_bad_input(invoke("logs", "recover", str(copy)))
    _session(tmp_path / "next.mcap")  # the next start removes it
    assert sorted(p.name for p in tmp_path.iterdir()) == ["lift.mcap", "next.mcap"]
