"""liftcli.fileio: race-free atomic creation, the --force rule, safe reads of small files, and
text made safe for a terminal."""

from __future__ import annotations

import errno
import os
import stat
import subprocess
import sys
import threading
import time
import tracemalloc
from pathlib import Path

import pytest
from conftest import FullFile
from hypothesis import given
from hypothesis import strategies as st

from liftcli import fileio
from liftcli.cli.flags import flag
from liftcli.errors import InputError
from liftcli.fileio import FileAccessError, OutputExistsError


def _leftovers(folder: Path) -> list[str]:
    """Temporary files or folders the helper may have left behind."""
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("."))


# -- creating -----------------------------------------------------------------------------------


def test_create_is_private_whole_and_leaves_no_temporary(tmp_path: Path) -> None:
    old = os.umask(0)  # a permissive umask must not make personal data readable
    try:
        path = fileio.create_file(tmp_path / "a.toml", "hello\n")
    finally:
        os.umask(old)
    assert path.read_text() == "hello\n"
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    assert _leftovers(tmp_path) == []
    shared = fileio.create_file(tmp_path / "grid.csv", b"x", private=False)
    assert stat.S_IMODE(shared.stat().st_mode) == 0o666 & ~old


def test_an_existing_file_is_replaced_only_with_force(tmp_path: Path) -> None:
    path = tmp_path / "a.json"
    path.write_text("kept")
    # The core names the setting in words; the CLI spells it as its flag (liftcli/cli/flags.py).
    with pytest.raises(OutputExistsError, match="already exists; pass the force option to") as info:
        fileio.create_file(path, "new")
    assert info.value.render(flag).endswith("already exists; pass --force to replace it")
    assert [r.option for r in info.value.remedies] == ["force"]
    assert path.read_text() == "kept"
    with pytest.raises(OutputExistsError, match="custom words"):
        fileio.create_file(path, "new", exists_message="custom words")
    fileio.create_file(path, "new", force=True)
    assert path.read_text() == "new"
    assert _leftovers(tmp_path) == []
    # a dangling symlink is a name that exists, too
    (tmp_path / "link.json").symlink_to(tmp_path / "nowhere")
    with pytest.raises(OutputExistsError):
        fileio.create_file(tmp_path / "link.json", "x")
    assert not (tmp_path / "nowhere").exists()


def test_a_folder_is_not_a_destination(tmp_path: Path) -> None:
    (tmp_path / "d.csv").mkdir()
    for force in (False, True):
        with pytest.raises(FileAccessError, match="it is a folder"):
            fileio.create_file(tmp_path / "d.csv", "x", force=force)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.csv"]


def test_force_never_replaces_what_is_not_a_regular_file(tmp_path: Path) -> None:
    """As root, os.replace would happily put a file where /dev/null or a FIFO was."""
    os.mkfifo(tmp_path / "pipe.csv")
    with pytest.raises(
        FileAccessError, match=r"it is a FIFO \(named pipe\); liftcli replaces only"
    ):
        fileio.create_file(tmp_path / "pipe.csv", "x", force=True)
    assert stat.S_ISFIFO(os.lstat(tmp_path / "pipe.csv").st_mode)
    (tmp_path / "link.csv").symlink_to(tmp_path / "pipe.csv")  # a link is replaced, not followed
    fileio.create_file(tmp_path / "link.csv", "x", force=True)
    assert (tmp_path / "link.csv").read_text() == "x" and not (tmp_path / "link.csv").is_symlink()
    assert stat.S_ISFIFO(os.lstat(tmp_path / "pipe.csv").st_mode)


def test_a_file_where_a_folder_should_be_is_one_line(tmp_path: Path) -> None:
    (tmp_path / "file").write_text("x")
    for make_folder in (False, True):
        with pytest.raises(FileAccessError, match="a file stands where a folder should be") as info:
            fileio.create_file(tmp_path / "file" / "sub" / "a.txt", "x", make_folder=make_folder)
        assert str(info.value).count("cannot write") == 1


def test_missing_folders_are_made_only_when_asked(tmp_path: Path) -> None:
    with pytest.raises(FileAccessError, match=r"cannot write .*/a/b/c\.txt: .*folder does not"):
        fileio.create_file(tmp_path / "a" / "b" / "c.txt", "x")
    assert not (tmp_path / "a").exists()
    fileio.create_file(tmp_path / "a" / "b" / "c.txt", "x", make_folder=True)
    assert (tmp_path / "a" / "b" / "c.txt").read_text() == "x"


FAILURES = {
    # where it fails: (os function, error) -> the phrase the message must hold
    "open ENOSPC": ("open", errno.ENOSPC, "No space left on device: free some space"),
    "open EROFS": ("open", errno.EROFS, "Read-only file system: choose a folder you can"),
    "open EACCES": ("open", errno.EACCES, "Permission denied: choose a folder you can write"),
    "fsync EIO": ("fsync", errno.EIO, "Input/output error: check the disk"),
    "fsync ENOSPC": ("fsync", errno.ENOSPC, "No space left on device"),
    "link ENOSPC": ("link", errno.ENOSPC, "No space left on device"),
    "replace EIO": ("replace", errno.EIO, "Input/output error"),
    "write ENOSPC": ("fdopen", errno.ENOSPC, "No space left on device: free some space"),
}


# os.link moves a new file into place, os.replace one that replaces (--force)
CASES = [
    pytest.param(case, force, id=f"{case}-{'force' if force else 'new'}")
    for case in sorted(FAILURES)
    for force in (False, True)
    if (FAILURES[case][0], force) not in (("link", True), ("replace", False))
]


@pytest.mark.parametrize(("case", "force"), CASES)
def test_every_failure_leaves_the_old_file_and_no_temporary(
    case: str, force: bool, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    name, code, phrase = FAILURES[case]
    path = tmp_path / "out.json"
    if force:
        path.write_text("old")
    real = getattr(os, name)

    def failing(*args: object, **kwargs: object) -> object:
        if name == "fdopen":
            return FullFile(real(*args, **kwargs), room=3)
        if name == "open" and not (int(args[1]) & os.O_CREAT):  # type: ignore[call-overload]
            return real(*args, **kwargs)
        raise OSError(code, os.strerror(code))

    monkeypatch.setattr(os, name, failing)
    with pytest.raises(FileAccessError) as info:
        fileio.create_file(path, "0123456789" * 100, force=force)
    monkeypatch.undo()
    line = str(info.value)
    assert line.startswith(f"cannot write {path}: ") and phrase in line, line
    assert "\n" not in line
    assert isinstance(info.value, InputError) and info.value.exit_code == 2
    assert _leftovers(tmp_path) == []
    assert (path.read_text() == "old") if force else not path.exists()


def test_an_interrupt_removes_the_temporary(tmp_path: Path) -> None:
    with pytest.raises(KeyboardInterrupt), fileio.creating(tmp_path / "x.bin") as fh:
        fh.write(b"half")
        raise KeyboardInterrupt
    assert list(tmp_path.iterdir()) == []


def test_without_hard_links_the_name_is_still_claimed_exclusively(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """FAT and some network file systems refuse os.link: claim the name with O_EXCL instead."""

    def no_links(*args: object, **kwargs: object) -> None:
        raise OSError(errno.EPERM, os.strerror(errno.EPERM))

    monkeypatch.setattr(os, "link", no_links)
    path = fileio.create_file(tmp_path / "a.txt", "one")
    assert path.read_text() == "one" and stat.S_IMODE(path.stat().st_mode) == 0o600
    with pytest.raises(OutputExistsError):
        fileio.create_file(tmp_path / "a.txt", "two")
    assert path.read_text() == "one" and _leftovers(tmp_path) == []


def test_the_folder_is_fsynced_after_the_move(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    synced: list[str] = []
    real = os.fsync

    def spy(fd: int) -> None:
        synced.append(os.readlink(f"/proc/self/fd/{fd}"))
        real(fd)

    if not Path("/proc/self/fd").is_dir():
        pytest.skip("no /proc to name the descriptors")
    monkeypatch.setattr(os, "fsync", spy)
    fileio.create_file(tmp_path / "a.txt", "x")
    assert len(synced) == 2 and synced[-1] == str(tmp_path)  # the file, then its folder


def test_threads_racing_to_create_one_file_have_exactly_one_winner(tmp_path: Path) -> None:
    for attempt in range(30):
        path = tmp_path / f"race{attempt}.toml"
        barrier = threading.Barrier(8)
        results: list[str] = []

        def create(
            i: int,
            path: Path = path,
            barrier: threading.Barrier = barrier,
            results: list[str] = results,
        ) -> None:
            barrier.wait()
            try:
                fileio.create_file(path, f"writer {i}\n")
                results.append(f"won {i}")
            except OutputExistsError:
                results.append("lost")

        threads = [threading.Thread(target=create, args=(i,)) for i in range(8)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        winners = [r for r in results if r.startswith("won")]
        assert len(winners) == 1 and results.count("lost") == 7, results
        assert path.read_text() == f"writer {winners[0].split()[1]}\n"  # the winner's, whole
    assert _leftovers(tmp_path) == []


RACER = """
import sys, time
from pathlib import Path
from liftcli import fileio
start = float(sys.argv[2])
while time.time() < start:
    pass
try:
    fileio.create_file(Path(sys.argv[1]), "process %s" % sys.argv[3])
except fileio.OutputExistsError:
    sys.exit(2)
"""


@pytest.mark.subprocess
def test_processes_racing_to_create_one_file_have_exactly_one_winner(tmp_path: Path) -> None:
    for attempt in range(2):
        path = tmp_path / f"race{attempt}.json"
        start = time.time() + 1.5  # after every interpreter has started
        procs = [
            subprocess.Popen([sys.executable, "-c", RACER, str(path), str(start), str(i)])
            for i in range(8)
        ]
        codes = sorted(p.wait(timeout=60) for p in procs)
        assert codes == [0] + [2] * 7
        assert path.read_text().startswith("process ")
    assert _leftovers(tmp_path) == []


def test_reserved_path_moves_what_the_writer_wrote(tmp_path: Path) -> None:
    dest = tmp_path / "view.rrd"
    with fileio.reserved_path(dest) as tmp:
        assert tmp.parent != tmp_path and stat.S_IMODE(tmp.parent.stat().st_mode) == 0o700
        tmp.write_bytes(b"rrd")  # the writer opens the file itself, with its own mode
        os.chmod(tmp, 0o644)
    assert dest.read_bytes() == b"rrd" and stat.S_IMODE(dest.stat().st_mode) == 0o600
    assert _leftovers(tmp_path) == []
    with pytest.raises(OutputExistsError), fileio.reserved_path(dest):
        pass
    with pytest.raises(RuntimeError), fileio.reserved_path(tmp_path / "b.rrd") as tmp:
        tmp.write_bytes(b"half")
        raise RuntimeError("the writer failed")
    with (
        pytest.raises(FileAccessError, match="cannot write"),
        fileio.reserved_path(tmp_path / "c.rrd"),
    ):
        pass  # the writer wrote nothing
    assert sorted(p.name for p in tmp_path.iterdir()) == ["view.rrd"]
    with fileio.reserved_path(dest, force=True) as tmp:
        tmp.write_bytes(b"new")
    assert dest.read_bytes() == b"new"


# -- reading ------------------------------------------------------------------------------------


def test_read_capped_reads_a_small_regular_file(tmp_path: Path) -> None:
    (tmp_path / "a.csv").write_bytes(b"\xef\xbb\xbfposture\n")
    assert fileio.read_text_capped(tmp_path / "a.csv", 100) == "posture\n"  # no BOM
    assert fileio.read_capped(tmp_path / "a.csv", 11) == b"\xef\xbb\xbfposture\n"


def test_read_capped_refuses_what_is_not_a_small_regular_file(tmp_path: Path) -> None:
    with pytest.raises(FileAccessError, match=r"missing\.toml: no such file"):
        fileio.read_capped(tmp_path / "missing.toml", 10)
    with pytest.raises(FileAccessError, match=r"cannot read .*: it is a folder, not a regular"):
        fileio.read_capped(tmp_path, 10)
    os.mkfifo(tmp_path / "pipe.toml")  # no writer: a blocking open would wait for ever
    with pytest.raises(FileAccessError, match=r"it is a FIFO \(named pipe\), not a regular file"):
        fileio.read_capped(tmp_path / "pipe.toml", 10)
    with pytest.raises(FileAccessError, match="a character device"):
        fileio.read_capped("/dev/zero", 10)
    (tmp_path / "b.bin").write_bytes(b"\xff\xfe")
    with pytest.raises(FileAccessError, match=r"cannot read .*b\.bin: not UTF-8 text \(byte 0\)"):
        fileio.read_text_capped(tmp_path / "b.bin", 10)


def test_a_huge_file_is_refused_before_it_is_read(tmp_path: Path) -> None:
    huge = tmp_path / "huge.toml"
    with huge.open("wb") as fh:
        fh.truncate(1 << 30)  # 1 GiB, sparse: no disk used
    tracemalloc.start()
    try:
        with pytest.raises(FileAccessError, match=r"1024 MiB is more than a profile may hold"):
            fileio.read_capped(huge, fileio.MIB, "profile")
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < fileio.MIB  # not a byte of it was read


def test_a_read_error_names_the_path_and_says_what_to_do(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = tmp_path / "a.toml"
    path.write_text("x")

    def forbidden(*args: object, **kwargs: object) -> int:
        raise OSError(errno.EACCES, os.strerror(errno.EACCES))

    monkeypatch.setattr(os, "open", forbidden)
    with pytest.raises(FileAccessError, match=rf"cannot read {path}: Permission denied: "):
        fileio.read_capped(path, 10)


# -- text for the terminal ----------------------------------------------------------------------


def test_printable_escapes_what_a_terminal_would_obey() -> None:
    assert fileio.printable("plain ünïcode [red]") == "plain ünïcode [red]"
    assert fileio.printable("\x1b[2J\r\n\t\x07\x7f\x9b") == "\\x1b[2J\\r\\n\\t\\x07\\x7f\\x9b"
    assert fileio.printable("abc\u202edef") == "abc\\u202edef"  # a bidirectional override
    assert not fileio.has_control_characters("ordinary text, 100 % (ok)")
    assert fileio.has_control_characters("bell\x07")


@given(st.text())
def test_printable_output_holds_no_control_character(text: str) -> None:
    shown = fileio.printable(text)
    assert not fileio.has_control_characters(shown)
    if not fileio.has_control_characters(text):
        assert shown == text
