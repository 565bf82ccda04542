"""Every I/O failure is exit 2 (3 during a session) with one line: which path, what to do.

Covers the --force rule across the commands that write files, concurrent creators (threads
and processes: exactly one wins), unwritable, read-only and full folders (simulated by
monkeypatching the os calls, which always runs; and for real on a tiny tmpfs where the machine
lets the tests mount one), unreadable inputs, a session that cannot start recording, and the
exact recover command that a disk-full stop prints.
"""

from __future__ import annotations

import contextlib
import errno
import os
import re
import shlex
import shutil
import stat
import subprocess
import sys
import threading
import tracemalloc
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import pytest
from conftest import BUNDLED_PROFILES, EXAMPLES, REPO, FullFile, copy_recording, snapshot
from typer.testing import CliRunner, Result

from liftcli.cli.app import app
from liftcli.recording.mcapio import scan

PLAN = ["demo", "--profiles-dir", str(BUNDLED_PROFILES)]
SESSION = ["session", "run", *PLAN, "--robot", "mock", "--speed", "max", "--duration", "15",
           "--quiet"]  # fmt: skip
CREATE = ["profile", "create", "p1", "--height-mm", "1700", "--weight-kg", "70"]


def invoke(*args: str) -> Result:
    return CliRunner().invoke(app, list(args), env={"COLUMNS": "200"})


def failed(result: Result, code: int = 2) -> str:
    """Exit ``code``, no traceback, stderr ending in one ``liftcli: error:`` line (any lines
    before it are warnings); returns that line."""
    lines = result.stderr.splitlines()
    assert result.exit_code == code, (result.exit_code, result.stdout, result.stderr)
    assert "Traceback" not in result.stdout + result.stderr
    assert lines and lines[-1].startswith("liftcli: error:"), result.stderr
    assert all(line.startswith("liftcli: warning:") for line in lines[:-1]), result.stderr
    return lines[-1]


@pytest.fixture(scope="module")
def recording(
    demo_session: tuple[Path, dict[str, Any]], tmp_path_factory: pytest.TempPathFactory
) -> Path:
    """SESSION's recording: the demo's 15 s session at --speed max (recorded once per run:
    conftest's demo_session)."""
    return copy_recording(demo_session[0], tmp_path_factory.mktemp("rec") / "demo.mcap")


@pytest.fixture
def cut(recording: Path, tmp_path: Path) -> Path:
    """A recording truncated mid-session (what a killed process leaves)."""
    path = tmp_path / "src" / "cut.mcap"
    path.parent.mkdir()
    data = recording.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    return path


# -- the --force rule ---------------------------------------------------------------------------

# name: (arguments with {out} for the existing file, the file's name)
WRITERS = {
    "profile create": ([*CREATE[:2], "demo", *CREATE[3:], "--profiles-dir", "{dir}"], "demo.toml"),
    "trajectory generate --out": (["trajectory", "generate", *PLAN, "--out", "{out}"], "lift.csv"),
    "trajectory envelope --out": (["trajectory", "envelope", "--height-mm", "1700:1750",
                                   "--weight-kg", "70:72", "--steps", "2", "--out", "{out}"],
                                  "grid.csv"),
    "trajectory preview --save": (["trajectory", "preview", *PLAN, "--viewer", "meshcat",
                                   "--save", "{out}"], "plan.html"),
    "replay --save .html": (["replay", "{rec}", "--viewer", "meshcat", "--save", "{out}"],
                            "replay.html"),
    "replay --save .rrd": (["replay", "{rec}", "--viewer", "rerun", "--save", "{out}"],
                           "replay.rrd"),
    "logs recover --out": (["logs", "recover", "{cut}", "--out", "{out}"], "recovered.mcap"),
}  # fmt: skip


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(WRITERS))
def test_an_existing_output_is_replaced_only_with_force(
    name: str, recording: Path, cut: Path, tmp_path: Path
) -> None:
    template, filename = WRITERS[name]
    folder = tmp_path / "out"
    folder.mkdir()
    out = folder / filename
    out.write_text("a file the technician kept\n")
    args = _filled(template, out=out, dir=folder, rec=recording, cut=cut)
    line = failed(invoke(*args))
    assert str(out) in line and "already exists" in line and "--force" in line, line
    assert snapshot(folder) == {filename: b"a file the technician kept\n"}
    result = invoke(*args, "--force")
    assert result.exit_code == 0, result.stderr
    assert out.read_bytes() != b"a file the technician kept\n"
    assert sorted(p.name for p in folder.iterdir()) == [filename]  # no temporary left


@pytest.mark.slow
def test_recordings_are_never_replaced_not_even_with_force(
    recording: Path, cut: Path, tmp_path: Path
) -> None:
    other = tmp_path / "other.mcap"
    other.write_bytes(recording.read_bytes())
    before = other.read_bytes()
    line = failed(invoke("logs", "recover", str(cut), "--out", str(other), "--force"))
    assert f"{other} is a recording; recordings are never overwritten, not even with --force" in (
        line
    )
    assert other.read_bytes() == before
    line = failed(invoke("logs", "recover", str(cut), "--out", str(cut), "--force"))
    assert f"--out {cut} is the recording being recovered" in line
    assert line.endswith("not even with --force: choose another --out"), line
    # an earlier recovered file is not a recording: --force may replace it
    first = invoke("logs", "recover", str(cut))
    assert first.exit_code == 0, first.stderr
    line = failed(invoke("logs", "recover", str(cut)))
    assert "already exists; choose another --out, or pass --force to replace it" in line
    again = invoke("logs", "recover", str(cut), "--force")
    assert again.exit_code == 0, again.stderr
    # a session's --out has no --force at all
    line = failed(invoke(*SESSION, "--out", str(other), "--force"))
    assert "No such option: --force" in line
    assert "never overwritten" in failed(invoke(*SESSION, "--out", str(other)))
    assert other.read_bytes() == before


def test_a_model_is_replaced_only_with_force(tmp_path: Path) -> None:
    from liftcli.fileio import OutputExistsError
    from liftcli.forces.model import load_model, save_model

    model = load_model()
    path = save_model(model, tmp_path / "m", force=False)
    path.write_text("{}")
    with pytest.raises(OutputExistsError, match="already exists; pass the force option") as info:
        save_model(model, tmp_path / "m", force=False)
    assert [r.option for r in info.value.remedies] == ["force"]
    assert path.read_text() == "{}"
    save_model(model, tmp_path / "m", force=True)
    assert load_model(tmp_path / "m").model_id == model.model_id
    assert stat.S_IMODE(path.stat().st_mode) == 0o600


# -- concurrent creators ------------------------------------------------------------------------

RACER = """
import sys
from liftcli.cli import main
import liftcli.cli.app, liftcli.cli.logs, liftcli.cli.profile, liftcli.profiles, liftcli.fileio
import liftcli.recording.recovery, liftcli.recording.reader, mcap.writer, mcap.stream_reader
print("ready", flush=True)
sys.stdin.readline()  # go: every racer has imported everything, so they start together
sys.exit(main(sys.argv[1:]))
"""


def race(args: list[str], n: int = 8) -> list[tuple[int, str]]:
    """Run ``n`` processes of ``liftcli ARGS`` released at the same instant: (code, stderr)."""
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", RACER, *args],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            cwd=REPO,
        )
        for _ in range(n)
    ]
    try:
        for p in procs:
            assert p.stdout is not None and p.stdout.readline() == "ready\n"
        for p in procs:
            assert p.stdin is not None
            p.stdin.write("go\n")
            p.stdin.flush()
        out = []
        for p in procs:
            _, err = p.communicate(timeout=60)
            out.append((p.returncode, err))
        return out
    finally:
        for p in procs:  # a racer that failed to start must not keep the others waiting
            if p.poll() is None:
                p.kill()
                p.wait()


def _one_winner(results: list[tuple[int, str]], phrase: str) -> None:
    codes = sorted(code for code, _ in results)
    assert codes == [0] + [2] * (len(results) - 1), results
    for code, err in results:
        if code:
            (line,) = err.splitlines()  # one line, no traceback
            assert line.startswith("liftcli: error:") and phrase in line, line


@pytest.mark.subprocess
def test_processes_racing_profile_create_have_exactly_one_winner(tmp_path: Path) -> None:
    folder = tmp_path / "profiles"
    _one_winner(race([*CREATE, "--profiles-dir", str(folder)]), "already exists")
    assert sorted(p.name for p in folder.iterdir()) == ["p1.toml"]  # and no temporary


@pytest.mark.subprocess
def test_processes_racing_logs_recover_have_exactly_one_winner(cut: Path, tmp_path: Path) -> None:
    out = tmp_path / "same.mcap"
    _one_winner(race(["logs", "recover", str(cut), "--out", str(out)]), "already exists")
    assert scan(out).complete
    assert sorted(p.name for p in tmp_path.iterdir()) == ["same.mcap", "src"]


def test_threads_racing_profile_create_have_exactly_one_winner(tmp_path: Path) -> None:
    from liftcli.errors import ProfileExistsError
    from liftcli.profiles import make_profile, save_profile

    for attempt in range(20):
        folder = tmp_path / f"p{attempt}"
        barrier = threading.Barrier(8)
        outcome: list[str] = []

        def create(
            weight: float,
            folder: Path = folder,
            barrier: threading.Barrier = barrier,
            outcome: list[str] = outcome,
        ) -> None:
            barrier.wait()
            try:
                save_profile(make_profile("p1", 1700, weight), folder)
                outcome.append("won")
            except ProfileExistsError:
                outcome.append("lost")

        threads = [threading.Thread(target=create, args=(60.0 + i,)) for i in range(8)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        assert sorted(outcome) == ["lost"] * 7 + ["won"], outcome


# -- writes that fail ---------------------------------------------------------------------------


def _filled(template: Sequence[str], **paths: Path) -> list[str]:
    """A command line from its template: ``{out}``, ``{dir}``, ... replaced by the paths."""
    args = list(template)
    for name, path in paths.items():
        args = [a.replace("{" + name + "}", str(path)) for a in args]
    return args


def _fd_path(fd: int) -> str:
    return os.readlink(f"/proc/self/fd/{fd}")


def break_disk(
    monkeypatch: pytest.MonkeyPatch, root: Path, code: int, how: str, room: int = 0
) -> None:
    """Make the OS fail under ``root``: ``how`` is "create" (opening a new file or folder),
    "write" (a file takes ``room`` bytes, then ENOSPC), "fsync" or "read"."""
    prefix = str(root)
    real_open, real_mkdir, real_fdopen, real_fsync = os.open, os.mkdir, os.fdopen, os.fsync

    def under(path: object) -> bool:
        return os.path.abspath(os.fspath(path)).startswith(prefix)  # type: ignore[arg-type]

    def error() -> OSError:
        return OSError(code, os.strerror(code))

    def fake_open(path: object, flags: int, *args: object, **kwargs: object) -> int:
        creating = bool(flags & os.O_CREAT)
        if under(path) and ((how == "create" and creating) or (how == "read" and not creating)):
            raise error()
        return real_open(path, flags, *args, **kwargs)  # type: ignore[arg-type]

    def fake_mkdir(path: object, *args: object, **kwargs: object) -> None:
        if how == "create" and under(path):
            raise error()
        real_mkdir(path, *args, **kwargs)  # type: ignore[arg-type]

    def fake_fdopen(fd: int, *args: object, **kwargs: object) -> object:
        fh = real_fdopen(fd, *args, **kwargs)  # type: ignore[call-overload]
        return FullFile(fh, room) if how == "write" and under(_fd_path(fd)) else fh

    def fake_fsync(fd: int) -> None:
        if how == "fsync" and under(_fd_path(fd)):
            raise error()
        real_fsync(fd)

    if not Path("/proc/self/fd").is_dir():
        pytest.skip("needs /proc to tell which file a descriptor is")
    monkeypatch.setattr(os, "open", fake_open)
    monkeypatch.setattr(os, "mkdir", fake_mkdir)
    monkeypatch.setattr(os, "fdopen", fake_fdopen)
    monkeypatch.setattr(os, "fsync", fake_fsync)


# name: (arguments with {out}, the output's name, ways of failing it supports)
OUTPUTS = {
    "profile create": ([*CREATE, "--profiles-dir", "{dir}"], "p1.toml", "create write fsync"),
    "trajectory generate --out": (["trajectory", "generate", *PLAN, "--out", "{out}"],
                                  "lift.json", "create write fsync"),
    "trajectory envelope --out": (["trajectory", "envelope", "--height-mm", "1700:1750",
                                   "--weight-kg", "70:72", "--steps", "2", "--out", "{out}"],
                                  "grid.csv", "write"),
    "trajectory preview --save": (["trajectory", "preview", *PLAN, "--viewer", "meshcat",
                                   "--save", "{out}"], "plan.html", "write"),
    "replay --save .html": (["replay", "{rec}", "--viewer", "meshcat", "--save", "{out}"],
                            "replay.html", "write"),
    "replay --save .rrd": (["replay", "{rec}", "--viewer", "rerun", "--save", "{out}"],
                           "replay.rrd", "create fsync"),  # rerun writes its file itself
    "logs recover --out": (["logs", "recover", "{cut}", "--out", "{out}"], "rec.mcap",
                           "create write fsync"),
}  # fmt: skip
FAILING = {
    "create": (errno.EROFS, "Read-only file system: choose a folder you can write to"),
    "write": (errno.ENOSPC, "No space left on device: free some space or choose another folder"),
    "fsync": (errno.EIO, "Input/output error: check the disk, then try again"),
}
OUTPUT_CASES = [
    pytest.param(name, how, id=f"{name}-{how}")
    for name, (_, _, hows) in sorted(OUTPUTS.items())
    for how in hows.split()
]


@pytest.mark.slow
@pytest.mark.parametrize(("name", "how"), OUTPUT_CASES)
def test_a_failed_write_is_one_line_and_leaves_nothing(
    name: str,
    how: str,
    recording: Path,
    cut: Path,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    template, filename = OUTPUTS[name][:2]
    folder = tmp_path / "out"
    folder.mkdir()
    out = folder / filename
    args = _filled(template, out=out, dir=folder, rec=recording, cut=cut)
    code, phrase = FAILING[how]
    break_disk(monkeypatch, folder, code, how)
    result = invoke(*args)
    monkeypatch.undo()
    line = failed(result)
    assert line.startswith(f"liftcli: error: cannot write {out}: {phrase}"), line
    assert list(folder.iterdir()) == []  # no output, no temporary file or folder


@pytest.mark.slow
def test_a_denied_folder_and_a_missing_one_are_one_line(
    cut: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    line = failed(invoke("logs", "recover", str(cut), "--out", str(tmp_path / "nope" / "r.mcap")))
    assert "No such file or directory: the folder does not exist: create it" in line
    save = tmp_path / "nope" / "v.html"
    line = failed(invoke("replay", str(cut), "--viewer", "meshcat", "--save", str(save)))
    assert f"folder {save.parent} does not exist" in line
    folder = tmp_path / "denied"
    folder.mkdir()
    break_disk(monkeypatch, folder, errno.EACCES, "create")
    result = invoke(*CREATE, "--profiles-dir", str(folder))
    monkeypatch.undo()
    assert "Permission denied: choose a folder you can write to, or fix its" in failed(result)


# -- reads that fail ----------------------------------------------------------------------------

READERS = {
    # name: (arguments, the file that cannot be read ({dir} is the profiles copy))
    "profile show": (["profile", "show", "demo", "--profiles-dir", "{dir}"], "{dir}/demo.toml"),
    "profile validate": (["profile", "validate", "{dir}/demo.toml"], "{dir}/demo.toml"),
    "trajectory generate --forces": (["trajectory", "generate", *PLAN, "--forces",
                                      "{dir}/forces.csv"], "{dir}/forces.csv"),
    "model evaluate": (["model", "evaluate", "{dir}/cohort.csv"], "{dir}/cohort.csv"),
    "logs info": (["logs", "info", "{dir}/rec.mcap"], "{dir}/rec.mcap"),
    "logs recover": (["logs", "recover", "{dir}/rec.mcap", "--out", "{dir}/r.mcap"],
                     "{dir}/rec.mcap"),
    "replay": (["replay", "{dir}/rec.mcap", "--viewer", "meshcat", "--save", "{dir}/v.html"],
               "{dir}/rec.mcap"),
    "review": (["review", "{dir}/rec.mcap"], "{dir}/rec.mcap"),
}  # fmt: skip


@pytest.fixture
def inputs(recording: Path, tmp_path: Path) -> Path:
    folder = tmp_path / "in"
    shutil.copytree(BUNDLED_PROFILES, folder)
    shutil.copy(EXAMPLES / "forces" / "subject3.csv", folder / "forces.csv")
    shutil.copy(REPO / "liftcli" / "data" / "cohort.csv", folder / "cohort.csv")
    shutil.copy(recording, folder / "rec.mcap")
    return folder


@pytest.mark.slow
@pytest.mark.parametrize("code", [errno.EACCES, errno.EIO], ids=["EACCES", "EIO"])
@pytest.mark.parametrize("name", sorted(READERS))
def test_an_unreadable_input_is_one_line_naming_it(
    name: str, code: int, inputs: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    template, target = READERS[name]
    args = _filled(template, dir=inputs)
    path = target.replace("{dir}", str(inputs))
    before = snapshot(inputs)
    monkeypatch.chdir(inputs)
    break_disk(monkeypatch, inputs, code, "read")
    result = invoke(*args)
    monkeypatch.undo()
    line = failed(result)
    assert f"cannot read {path}: {os.strerror(code)}" in line, line
    assert snapshot(inputs) == before


@pytest.mark.slow
def test_listings_go_on_past_an_unreadable_file(
    inputs: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    def unreadable(name: str) -> Callable[..., int]:
        real = os.open

        def fake(path: object, flags: int, *args: object, **kwargs: object) -> int:
            if os.fspath(path).endswith(name):  # type: ignore[call-overload]
                raise OSError(errno.EACCES, os.strerror(errno.EACCES))
            return real(path, flags, *args, **kwargs)  # type: ignore[arg-type]

        return fake

    monkeypatch.setattr(os, "open", unreadable("subject1.toml"))
    result = invoke("profile", "list", "--profiles-dir", str(inputs))
    assert result.exit_code == 0, result.stderr
    assert "demo" in result.stdout and "subject2" in result.stdout
    assert result.stderr.startswith("liftcli: warning: skipped subject1.toml: cannot read ")
    monkeypatch.setattr(os, "open", unreadable("rec.mcap"))
    result = invoke("logs", "list", str(inputs))
    monkeypatch.undo()
    assert result.exit_code == 0, result.stderr
    assert "unreadable: Permission denied" in result.stdout


def test_huge_input_files_are_refused_before_they_are_read(tmp_path: Path) -> None:
    from liftcli.errors import ForcesFileError, ModelError, ProfileError
    from liftcli.forces.cohort import read_cohort_csv
    from liftcli.forces.table import read_forces_csv
    from liftcli.profiles import load_profile_file
    from liftcli.recording.reader import read_info
    from liftcli.replay.session import read_session

    huge = tmp_path / "huge"
    with huge.open("wb") as fh:
        fh.truncate(1 << 30)  # 1 GiB of zeros, sparse: no disk used
    readers = [
        (load_profile_file, ProfileError, "more than a profile may hold (1 MiB)"),
        (read_forces_csv, ForcesFileError, "more than a comfort-forces file may hold (1 MiB)"),
        (read_cohort_csv, ModelError, "more than a cohort file may hold (8 MiB)"),
        (read_info, ValueError, "not an MCAP file (no MCAP magic at the start)"),
        (read_session, ValueError, "not an MCAP file (no MCAP magic at the start)"),
    ]
    for read, error, phrase in readers:
        tracemalloc.start()
        try:
            with pytest.raises(error, match=re.escape(phrase)):
                read(huge)
            _, peak = tracemalloc.get_traced_memory()
        finally:
            tracemalloc.stop()
        assert peak < 4 << 20, (read.__name__, peak)  # not read whole
    line = failed(invoke("profile", "validate", str(huge)))
    assert "1024 MiB is more than a profile may hold (1 MiB)" in line


# -- a real tiny file system --------------------------------------------------------------------


@contextlib.contextmanager
def tmpfs(where: Path, size: str) -> Iterator[Path]:
    """A tmpfs of ``size`` mounted at ``where``; the test is skipped where mounting is not
    allowed (not root, no mount namespace rights)."""
    where.mkdir()
    try:
        done = subprocess.run(
            ["mount", "-t", "tmpfs", "-o", f"size={size},mode=0755", "tmpfs", str(where)],
            capture_output=True,
            timeout=10,
            check=False,
        )
    except (OSError, subprocess.TimeoutExpired):
        pytest.skip("cannot run mount here")
    if done.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {done.stderr.decode().strip()}")
    try:
        yield where
    finally:
        subprocess.run(["umount", "-l", str(where)], capture_output=True, timeout=10, check=False)


def _fill(folder: Path) -> Path:
    """Fill the file system of ``folder`` to the last byte."""
    filler = folder / "filler"
    fd = os.open(filler, os.O_WRONLY | os.O_CREAT, 0o600)
    try:
        for size in (65536, 4096, 1):
            with contextlib.suppress(OSError):
                while True:
                    os.write(fd, b"\0" * size)
    finally:
        os.close(fd)
    return filler


@pytest.mark.subprocess
def test_a_really_full_disk(recording: Path, cut: Path, tmp_path: Path) -> None:
    with tmpfs(tmp_path / "mnt", "256k") as mnt:
        profiles, logs = mnt / "profiles", mnt / "logs"
        profiles.mkdir()
        logs.mkdir()
        _fill(mnt)
        full = "No space left on device: free some space or choose another folder"
        line = failed(invoke(*CREATE, "--profiles-dir", str(profiles)))
        assert line.startswith(f"liftcli: error: cannot write {profiles / 'p1.toml'}: {full}")
        line = failed(invoke("trajectory", "generate", *PLAN, "--out", str(mnt / "lift.json")))
        assert full in line
        line = failed(invoke("logs", "recover", str(cut), "--out", str(mnt / "r.mcap")))
        assert full in line
        for view in ("v.rrd", "v.html"):  # rerun writes its own file; meshcat's is liftcli's
            viewer = "rerun" if view.endswith(".rrd") else "meshcat"
            save = str(mnt / view)
            line = failed(invoke("replay", str(recording), "--viewer", viewer, "--save", save))
            assert line.startswith(f"liftcli: error: cannot write {save}: "), line
        # a session whose disk is full at the start: exit 2, and no file behind
        line = failed(invoke(*SESSION, "--out", str(logs / "s.mcap")))
        assert str(logs / "s.mcap") in line and "No space left on device" in line
        assert "nothing was recorded" in line
        assert list(logs.iterdir()) == [] and list(profiles.iterdir()) == []
        assert sorted(p.name for p in mnt.iterdir()) == ["filler", "logs", "profiles"]
        listed = invoke("logs", "list", str(logs))
        assert listed.stdout == f"no recordings yet in {logs}\n" and listed.stderr == ""


@pytest.mark.subprocess
def test_a_really_read_only_disk(recording: Path, cut: Path, tmp_path: Path) -> None:
    with tmpfs(tmp_path / "mnt", "4m") as mnt:
        shutil.copytree(BUNDLED_PROFILES, mnt / "profiles")
        shutil.copy(cut, mnt / "cut.mcap")
        done = subprocess.run(["mount", "-o", "remount,ro", str(mnt)], capture_output=True)
        if done.returncode != 0:
            pytest.skip("cannot remount read-only here")
        ro = "Read-only file system: choose a folder you can write to"
        line = failed(invoke(*CREATE, "--profiles-dir", str(mnt / "profiles")))
        assert ro in line
        assert (
            invoke("profile", "show", "demo", "--profiles-dir", str(mnt / "profiles")).exit_code
            == 0
        )
        line = failed(invoke("logs", "recover", str(mnt / "cut.mcap")))
        assert line.startswith(f"liftcli: error: cannot write {mnt / 'cut.recovered.mcap'}: {ro}")
        line = failed(invoke("replay", str(recording), "--viewer", "rerun", "--save",
                             str(mnt / "v.rrd")))  # fmt: skip
        assert ro in line
        line = failed(invoke(*SESSION, "--out", str(mnt / "s.mcap")))
        assert "Read-only file system" in line
        assert invoke("logs", "info", str(mnt / "cut.mcap")).exit_code == 0  # reading works


def _recover_command(stderr: str) -> list[str]:
    """The command a disk-full stop says to run, as arguments (without 'liftcli')."""
    found = re.search(r"recover it with liftcli logs recover (.+)$", stderr, re.MULTILINE)
    assert found, stderr
    return ["logs", "recover", shlex.split(found.group(1))[0]]  # as a shell would read it


@pytest.mark.slow
def test_the_recover_command_of_a_disk_full_stop_works_as_printed(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The disk fills during the lift (the io-error fault) and stays full for the rebuild."""
    import liftcli.recording.writer as writer

    def disk_still_full(*args: object, **kwargs: object) -> int:
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    out = tmp_path / "logs with spaces" / "it's a session.mcap"  # the command must quote it
    monkeypatch.setattr(writer, "write_indexed", disk_still_full)
    result = invoke(*SESSION, "--out", str(out), "--fault", "io-error@3")
    monkeypatch.undo()
    failed(result, code=3)
    command = _recover_command(result.stderr)
    assert command[2] == str(out)  # quoted right: spaces and a quote survive the shell
    done = invoke(*command)
    assert done.exit_code == 0, done.stderr
    recovered = out.with_name(f"{out.stem}.recovered.mcap")
    assert f"wrote {recovered}" in done.stdout and scan(recovered).complete


@pytest.mark.subprocess
def test_the_recover_command_after_a_really_full_disk(tmp_path: Path) -> None:
    with tmpfs(tmp_path / "mnt", "1m") as mnt:
        logs = mnt / "logs dir"
        logs.mkdir()
        filler = logs / "filler"
        filler.write_bytes(b"\0" * (700 * 1024))  # the 15 s session needs about 1.3 MB
        out = logs / "s.mcap"
        result = invoke(*SESSION, "--out", str(out))
        failed(result, code=3)
        assert "protective stop" in result.stderr and "No space left on device" in result.stderr
        command = _recover_command(result.stderr)
        assert command[2] == str(out)
        filler.unlink()  # what the user does first: free some space
        done = invoke(*command)
        assert done.exit_code == 0, done.stderr
        assert scan(logs / "s.recovered.mcap").complete


@pytest.mark.subprocess
def test_a_compaction_on_a_really_full_disk_keeps_the_recording_marked(tmp_path: Path) -> None:
    """The crash-safe file fits, its compacted copy does not (issue 18: a 600 s session into a
    24 MiB tmpfs; here 15 s, about 1.3 MB crash-safe and 0.6 MB compacted, into 1.5 MiB)."""
    from liftcli.recording.compaction import MARK, NOT_COMPACTED

    with tmpfs(tmp_path / "mnt", "1536k") as mnt:
        out = mnt / "s.mcap"
        result = invoke(*SESSION, "--out", str(out))
        assert result.exit_code == 0, result.stderr
        found = scan(out)
        assert found.complete and "/figure/scene" not in found.channels
        assert found.metadata_named("liftcli.session.end")[MARK] == NOT_COMPACTED
        assert [p.name for p in mnt.iterdir()] == ["s.mcap"]  # the copy is gone, not left
        shown = invoke("logs", "info", str(out))
        assert f"compaction: {NOT_COMPACTED}" in shown.stdout


# -- a session that cannot start recording ------------------------------------------------------


@pytest.mark.parametrize(
    ("how", "room", "phrase"),
    [
        ("fsync", 0, "cannot create {out}: Input/output error"),  # the header is not durable
        ("write", 0, "cannot create {out}: No space left on device"),  # not even the header
        ("write", 200, "cannot write {out}: No space left on device"),  # header, no metadata
    ],
    ids=["header-fsync", "header-write", "metadata-write"],
)
def test_a_session_that_cannot_start_recording_leaves_no_file(
    how: str, room: int, phrase: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    logs = tmp_path / "logs"
    out = logs / "demo" / "s.mcap"
    out.parent.mkdir(parents=True)
    code = errno.EIO if how == "fsync" else errno.ENOSPC
    break_disk(monkeypatch, logs, code, how, room=room)
    result = invoke(*SESSION, "--out", str(out))
    monkeypatch.undo()
    line = failed(result)
    assert phrase.format(out=out) in line and "nothing was recorded" in line, line
    assert list(out.parent.iterdir()) == []
    listed = invoke("logs", "list", str(logs))
    assert listed.exit_code == 0 and listed.stdout == f"no recordings yet in {logs}\n"


# -- what stays out of git and out of other folders ---------------------------------------------


@pytest.mark.subprocess
def test_profiles_made_in_a_checkout_are_ignored_by_git() -> None:
    if shutil.which("git") is None or not (REPO / ".git").exists():
        pytest.skip("not a git checkout")

    def ignored(path: str) -> bool:
        done = subprocess.run(
            ["git", "check-ignore", "--no-index", "-q", path], cwd=REPO, check=False
        )
        return done.returncode == 0

    for bundled in ("demo", "subject1", "subject2", "subject3"):
        assert not ignored(f"profiles/{bundled}.toml"), bundled
    for personal in ("p1.toml", "S-0042.toml", ".p1.toml.3f2a9c1e0b7d.tmp", "sub/x.toml"):
        assert ignored(f"profiles/{personal}"), personal
    assert ignored("logs/demo/20260101T120000Z-3f2a9c1e.mcap")


@pytest.mark.slow
def test_nothing_personal_is_written_outside_the_profile_and_log_folders(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A technician's day in a fresh folder: what lands where."""
    work = tmp_path / "clinic"
    work.mkdir()
    monkeypatch.chdir(work)
    monkeypatch.delenv("LIFTCLI_PROFILES", raising=False)
    shutil.copy(BUNDLED_PROFILES / "demo.toml", tmp_path / "demo.toml")
    steps = [
        [*CREATE[:2], "p1", "--height-mm", "1740", "--weight-kg", "70"],
        ["session", "run", "p1", "--robot", "mock", "--speed", "max", "--duration", "15",
         "--quiet"],
        ["profile", "list"],
    ]  # fmt: skip
    for args in steps:
        result = invoke(*args)
        assert result.exit_code == 0, (args, result.stderr)
    (recording,) = (work / "logs" / "p1").iterdir()
    assert invoke("logs", "recover", str(recording)).exit_code == 0
    files = sorted(str(p.relative_to(work)) for p in work.rglob("*") if p.is_file())
    assert files == [
        "logs/p1/" + recording.name,
        "logs/p1/" + recording.stem + ".recovered.mcap",
        "profiles/p1.toml",
    ]
    for name in files:
        assert stat.S_IMODE((work / name).stat().st_mode) == 0o600


@pytest.mark.subprocess
@pytest.mark.parametrize(
    "args",
    [
        ["logs", "info", "RECORDING"],
        ["logs", "info", "RECORDING", "--json"],
        ["profile", "list", "--profiles-dir", str(BUNDLED_PROFILES)],
        ["trajectory", "generate", *PLAN],
        ["--help"],
    ],
    ids=lambda a: " ".join(a[:2]),
)
def test_a_closed_stdout_is_exit_141_and_silent(args: list[str], recording: Path) -> None:
    """A reader that went away (``liftcli ... | head -1``): the status a shell gives a tool
    killed by SIGPIPE, not click's or rich's exit 1 (an internal error here), and nothing on
    stderr."""
    argv = [str(recording) if a == "RECORDING" else a for a in args]
    done = _with_stdout_closed(argv, REPO)
    assert (done.returncode, done.stderr) == (141, "")


def _with_stdout_closed(
    argv: list[str], cwd: Path, *, stream: str = "stdout"
) -> subprocess.CompletedProcess[str]:
    """``liftcli argv`` with ``stream`` a pipe whose reader is gone (the other one piped)."""
    read, write = os.pipe()
    os.close(read)  # every write to ``write`` now fails with EPIPE
    streams = {"stdout": subprocess.PIPE, "stderr": subprocess.PIPE, stream: write}
    try:
        return subprocess.run(
            [sys.executable, "-m", "liftcli", *argv], **streams, text=True, cwd=cwd,
            timeout=300, env={**os.environ, "PYTHONPATH": str(REPO)},
        )  # fmt: skip
    finally:
        os.close(write)


@pytest.mark.subprocess
def test_a_closed_stderr_keeps_the_exit_code(tmp_path: Path) -> None:
    """Bad input with nowhere to say it is still exit 2; a warning that cannot be shown
    (a person outside the cohort) fails nothing."""
    done = _with_stdout_closed(["logs", "info", str(tmp_path / "none.mcap")], REPO, stream="stderr")
    assert done.returncode == 2
    create = ["profile", "create", "far", "--height-mm", "1830", "--weight-kg", "84",
              "--profiles-dir", str(tmp_path)]  # fmt: skip
    assert _with_stdout_closed(create, REPO, stream="stderr").returncode == 0
    out = tmp_path / "t.csv"
    args = ["trajectory", "generate", "far", "--profiles-dir", str(tmp_path), "--out", str(out)]
    done = _with_stdout_closed(args, REPO, stream="stderr")
    assert done.returncode == 0 and out.exists()
    assert "wrote" in done.stdout  # the warnings went nowhere; the rest is said


@pytest.mark.subprocess
def test_a_closed_stdout_never_stops_a_lift(tmp_path: Path) -> None:
    """The session goes on to its end, with its own exit code and a complete recording."""
    assert SESSION[-1] == "--quiet"  # without it: the session's progress lines on stdout
    done = _with_stdout_closed([*SESSION[:-1], "--yes"], tmp_path)
    assert done.returncode == 0, done.stderr
    (path,) = (tmp_path / "logs").rglob("*.mcap")
    found = scan(path)
    assert found.complete and found.metadata_named("liftcli.session.end")["outcome"] == "completed"


@pytest.mark.subprocess
@pytest.mark.parametrize(
    "args",
    [
        ["logs", "list", "logs"],
        ["model", "info", "--json"],
        ["profile", "list"],
        ["trajectory", "generate", "demo", "--json"],
    ],
    ids=["logs list", "model info --json", "profile list", "trajectory generate --json"],
)
def test_a_full_stdout_is_one_line_and_exit_2(args: list[str]) -> None:
    """stdout on a full device (``>/dev/full``) is the environment, not a bug: exit 2 and
    one line that says so, never "internal error" and exit 1."""
    with open("/dev/full", "w") as full:
        proc = subprocess.run(
            [sys.executable, "-m", "liftcli", *args], stdout=full, stderr=subprocess.PIPE,
            text=True, timeout=60, cwd=REPO,
        )  # fmt: skip
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.splitlines() == [
        "liftcli: error: cannot write to stdout: No space left on device; what the command "
        "wrote to files before its report stays written"
    ]
