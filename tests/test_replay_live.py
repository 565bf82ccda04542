"""Live viewers: found without PATH, refused in one line without a display, listening on
loopback only, and nothing they start outlives ``replay`` on SIGTERM, SIGINT or SIGHUP.

``replay`` runs as a real subprocess in its own session (so its process group is its pid); the
test waits for the viewer's address line, sends the signal, then checks the exit status, that
the port is closed and that no process whose parent was ``replay`` or that shares its process
group is left.
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from conftest import BUNDLED_PROFILES, REPO, assert_bad_input, python_process
from typer.testing import CliRunner

from liftcli.cli.app import app
from liftcli.errors import ViewerUnavailableError
from liftcli.replay import rerun_view

SIGNALS = [signal.SIGTERM, signal.SIGINT, signal.SIGHUP]
START_S = 90.0  # a loaded 2-core machine: reading the session and starting the viewer


# Every test here starts a live viewer on its fixed port (meshcat 7000, rerun 9876): one worker
# runs them one after another, with the other server tests (tests/test_replay_meshcat.py), so
# that a port found open is this test's viewer and not another worker's.
pytestmark = pytest.mark.xdist_group("live-viewer-ports")


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("live") / "demo.mcap"
    result = CliRunner().invoke(
        app,
        ["session", "run", "demo", "--profiles-dir", str(BUNDLED_PROFILES), "--robot", "mock",
         "--speed", "max", "--duration", "15", "--out", str(path)],
    )  # fmt: skip
    assert result.exit_code == 0, result.stderr
    return path


def _stat(pid: int) -> tuple[int, int, str] | None:
    """(ppid, pgrp, state) of a live process, None if it is gone."""
    try:
        raw = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = raw[raw.rindex(")") + 2 :].split()  # after "pid (comm) "
    return int(fields[1]), int(fields[2]), fields[0]


def descendants(pid: int) -> set[int]:
    """Every live process whose parent is ``pid`` or one of its descendants, or that is in the
    process group ``pid`` (orphans are re-parented to init but keep their group)."""
    table: dict[int, tuple[int, int, str]] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit() and (st := _stat(int(entry.name))) is not None:
            table[int(entry.name)] = st
    found = {p for p, (_, pgrp, state) in table.items() if pgrp == pid and state != "Z"}
    grew = True
    while grew:
        more = {
            p for p, (ppid, _, state) in table.items() if ppid in found | {pid} and state != "Z"
        }
        grew = bool(more - found)
        found |= more
    found.discard(pid)
    return found


def alive(pid: int) -> bool:
    st = _stat(pid)
    return st is not None and st[2] != "Z"


def accepts(port: int) -> bool:
    try:
        with socket.create_connection(("127.0.0.1", port), timeout=0.5):
            return True
    except OSError:
        return False


def listening(pids: set[int]) -> set[tuple[str, int]]:
    """(address, port) of every TCP socket in LISTEN state held by ``pids`` (from /proc)."""
    inodes: set[str] = set()
    for pid in pids:
        try:
            for fd in Path(f"/proc/{pid}/fd").iterdir():
                target = os.readlink(fd)
                if target.startswith("socket:["):
                    inodes.add(target[8:-1])
        except OSError:
            continue
    out = set()
    for table, width in (("/proc/net/tcp", 8), ("/proc/net/tcp6", 32)):
        try:
            lines = Path(table).read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            f = line.split()
            if f[3] != "0A" or f[9] not in inodes:  # 0A: LISTEN
                continue
            addr_hex, port_hex = f[1].split(":")
            if width == 8:
                addr = socket.inet_ntoa(bytes.fromhex(addr_hex)[::-1])
            else:
                words = [bytes.fromhex(addr_hex[i : i + 8])[::-1] for i in range(0, 32, 8)]
                addr = socket.inet_ntop(socket.AF_INET6, b"".join(words))
            out.add((addr, int(port_hex, 16)))
    return out


class Replay:
    """``python -m liftcli replay`` in its own session; its stdout lines are collected."""

    def __init__(self, args: list[str], env: dict[str, str], command: str = "replay") -> None:
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "liftcli", *command.split(), *args],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=env,
            start_new_session=True,
        )
        self.lines: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.append(line)

    def wait_for(self, pattern: str, timeout_s: float = START_S) -> re.Match[str]:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for line in self.lines:
                if m := re.search(pattern, line):
                    return m
            if self.proc.poll() is not None:
                self._reader.join(5)
                assert self.proc.stderr is not None
                pytest.fail(f"replay ended early: {self.lines} {self.proc.stderr.read()}")
            time.sleep(0.1)
        pytest.fail(f"no {pattern!r} within {timeout_s} s: {self.lines}")

    def kill(self) -> None:
        """After a failed assertion: end replay and everything it started (meshcat starts its
        server in a session of its own, out of replay's process group)."""
        left = descendants(self.proc.pid) if self.proc.poll() is None else set()
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait()
        for pid in left:
            with contextlib.suppress(OSError):
                os.kill(pid, signal.SIGKILL)
        self._reader.join(5)
        for stream in (self.proc.stdout, self.proc.stderr):
            if stream is not None:
                stream.close()


def env_with(**extra: str) -> dict[str, str]:
    env = {**os.environ, "PYTHONPATH": str(REPO), **extra}
    env.pop("LIFTCLI_DEBUG", None)
    return env


def stop_and_check(replay: Replay, sig: signal.Signals, port: int) -> str:
    """Send ``sig`` to replay alone; assert exit 0, the port closed and no process left."""
    pid = replay.proc.pid
    started = descendants(pid)
    assert started, "the live viewer runs as a child process"
    os.kill(pid, sig)
    try:
        _, err = replay.proc.communicate(timeout=30)
    finally:
        replay.kill()
    assert replay.proc.returncode == 0, err
    assert not accepts(port)
    deadline = time.monotonic() + 5  # an orphan being reaped by init
    while time.monotonic() < deadline and (descendants(pid) or any(alive(p) for p in started)):
        time.sleep(0.1)
    assert not descendants(pid)
    assert not [p for p in started if alive(p)]
    return err


@pytest.mark.realtime
@pytest.mark.subprocess
@pytest.mark.parametrize("sig", SIGNALS, ids=lambda s: s.name)
def test_meshcat_viewer_ends_with_replay(recording: Path, sig: signal.Signals) -> None:
    replay = Replay([str(recording), "--viewer", "meshcat"], env_with())
    try:
        m = replay.wait_for(r"meshcat viewer at http://127\.0\.0\.1:(\d+)/")
        port = int(m.group(1))
        assert accepts(port)
        err = stop_and_check(replay, sig, port)
    finally:
        replay.kill()
    assert "stopped the meshcat viewer" in err
    assert "Traceback" not in err


@pytest.mark.realtime
@pytest.mark.subprocess
def test_preview_meshcat_viewer_ends_with_preview() -> None:
    """``trajectory preview`` holds and ends its viewer the same way (SIGTERM)."""
    args = ["demo", "--profiles-dir", str(BUNDLED_PROFILES), "--viewer", "meshcat"]
    replay = Replay(args, env_with(), command="trajectory preview")
    try:
        m = replay.wait_for(r"meshcat viewer at http://127\.0\.0\.1:(\d+)/")
        err = stop_and_check(replay, signal.SIGTERM, int(m.group(1)))
    finally:
        replay.kill()
    assert "stopped the meshcat viewer (SIGTERM)" in err


@pytest.mark.subprocess
def test_meshcat_viewer_listens_on_loopback_only(recording: Path) -> None:
    replay = Replay([str(recording), "--viewer", "meshcat"], env_with())
    try:
        replay.wait_for(r"meshcat viewer at http://127\.0\.0\.1:(\d+)/")
        sockets = listening(descendants(replay.proc.pid) | {replay.proc.pid})
        assert sockets  # the web server and the zmq socket
        assert {addr for addr, _ in sockets} == {"127.0.0.1"}, sockets
    finally:
        replay.kill()


# rerun ------------------------------------------------------------------------------------


def test_rerun_viewer_is_found_without_path(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("PATH", "")
    exe = rerun_view.viewer_executable()
    assert exe.is_file() and os.access(exe, os.X_OK)
    # the binary itself (rerun_cli's), not the launcher script that would run it as a grandchild
    assert exe.read_bytes()[:4] in (b"\x7fELF", b"\xcf\xfa\xed\xfe", b"MZ\x90\x00")


def test_rerun_viewer_missing_everywhere_is_bad_input(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    import importlib.util

    monkeypatch.setenv("PATH", "")
    monkeypatch.setattr(importlib.util, "find_spec", lambda name: None)
    monkeypatch.setattr(sys, "executable", str(tmp_path / "python"))
    with pytest.raises(ViewerUnavailableError, match=r"pip install 'liftcli\[viewer\]'"):
        rerun_view.viewer_executable()


# replay's case reads a recorded session (its fixture records one); preview's plans the demo only
@pytest.mark.parametrize("command", [pytest.param("replay", marks=pytest.mark.slow), "preview"])
def test_no_display_is_one_line_and_suggests_a_file(
    command: str, request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(sys, "platform", "linux")
    args = (
        ["replay", str(request.getfixturevalue("recording"))]
        if command == "replay"
        else ["trajectory", "preview", "demo", "--profiles-dir", str(BUNDLED_PROFILES)]
    )
    result = CliRunner().invoke(app, [*args, "--viewer", "rerun"])
    line = assert_bad_input(result)  # exit 2, one line, no traceback
    assert "no display" in line and "--out FILE.rrd" in line and "--save" in line
    assert result.stdout == ""


def _replay_refused(recording: Path, env: dict[str, str]) -> str:
    """``liftcli replay`` in a subprocess with ``env`` (no Wayland): exit 2 and its one line."""
    env.pop("WAYLAND_DISPLAY", None)
    out = python_process("-m", "liftcli", "replay", str(recording), env=env, timeout=120)
    assert out.returncode == 2, out.stderr
    (line,) = out.stderr.splitlines()
    return line


@pytest.mark.subprocess
def test_no_display_subprocess_without_path(recording: Path) -> None:
    """As README runs it: the venv not activated (PATH without it), no display."""
    env = env_with(PATH="")
    env.pop("DISPLAY", None)
    line = _replay_refused(recording, env)
    assert line.startswith("liftcli: error: no display for the rerun viewer")
    assert "--save" in line


@pytest.mark.subprocess
def test_a_viewer_that_cannot_open_is_bad_input(recording: Path) -> None:
    """A display that is not there: the viewer found without PATH, started, and its failure
    reported in one line (exit 2), nothing left running."""
    line = _replay_refused(recording, env_with(PATH="", DISPLAY=":1999"))  # no X server there
    assert "the rerun viewer could not start" in line and "--out FILE.rrd" in line
    assert "Failed to find Rerun Viewer executable" not in line


def _xvfb_display() -> Iterator[str]:
    xvfb = shutil.which("Xvfb")
    if xvfb is None:
        pytest.skip("Xvfb is not installed (apt-get install xvfb): no display for rerun")
    display = f":{200 + os.getpid() % 500}"
    proc = subprocess.Popen(
        [xvfb, display, "-screen", "0", "1280x800x24", "-nolisten", "tcp"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        sock = Path(f"/tmp/.X11-unix/X{display[1:]}")
        deadline = time.monotonic() + 10
        while not sock.exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        yield display
    finally:
        proc.terminate()
        proc.wait(5)


@pytest.fixture(scope="module")
def xvfb() -> Iterator[str]:
    yield from _xvfb_display()


@pytest.fixture(scope="module")
def rerun_opens(xvfb: str) -> str:
    """The Xvfb display, where the rerun viewer opens there; a skip with the viewer's reason
    where it cannot (Xvfb with only software OpenGL: no R32Float render target)."""
    try:
        rerun_view.probe({**os.environ, "DISPLAY": xvfb})
    except ViewerUnavailableError as exc:
        pytest.skip(f"the rerun viewer cannot open on Xvfb here: {exc}")
    return xvfb


@pytest.mark.realtime
@pytest.mark.subprocess
@pytest.mark.parametrize("sig", SIGNALS, ids=lambda s: s.name)
def test_rerun_viewer_ends_with_replay(
    recording: Path, rerun_opens: str, sig: signal.Signals
) -> None:
    xvfb = rerun_opens
    env = env_with(PATH="", DISPLAY=xvfb)
    env.pop("WAYLAND_DISPLAY", None)
    replay = Replay([str(recording), "--viewer", "rerun"], env)
    try:
        m = replay.wait_for(
            r"rerun viewer open, listening on rerun\+http://127\.0\.0\.1:(\d+)/proxy"
        )
        port = int(m.group(1))
        assert accepts(port)
        sockets = listening(descendants(replay.proc.pid))
        assert ("127.0.0.1", port) in sockets
        assert {addr for addr, _ in sockets} == {"127.0.0.1"}, sockets
        err = stop_and_check(replay, sig, port)
    finally:
        replay.kill()
    assert "stopped the rerun viewer" in err
    assert "Traceback" not in err


@pytest.mark.parametrize("sig", SIGNALS, ids=lambda s: s.name)
def test_stop_signals_raise_once_then_are_ignored(sig: signal.Signals) -> None:
    """A signal while the viewer starts unwinds the start (which closes what it began); a
    second one, while closing, does not interrupt the close. The handlers are restored."""
    from liftcli.replay.views import Stopped, stop_signals

    before = signal.getsignal(sig)
    closed = []
    with pytest.raises(Stopped) as info, stop_signals():
        try:
            os.kill(os.getpid(), sig)
            time.sleep(5)  # interrupted by the handler
        finally:
            os.kill(os.getpid(), sig)  # ignored: the close below completes
            time.sleep(0.05)
            closed.append(True)
    assert info.value.reason == {"SIGINT": "Ctrl-C"}.get(sig.name, sig.name)
    assert closed == [True]
    assert signal.getsignal(sig) == before
