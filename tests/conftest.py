"""Shared fixtures: the repository's bundled files, a private profiles folder, a CLI runner."""

from __future__ import annotations

import _posixsubprocess
import errno
import functools
import gc
import json
import os
import queue
import shutil
import subprocess
import sys
import threading
import time
from collections.abc import Generator, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pytest
import typer.testing
from hypothesis import settings
from typer.testing import CliRunner, Result

from liftcli.forces.table import read_forces_csv
from liftcli.mechanics.body import Body
from liftcli.mechanics.statics import ComfortForces
from liftcli.profiles import Profile, make_profile

# pytest rewrites each test module's asserts, and caches the result beside it unless bytecode is
# not to be written. Where the machine sets PYTHONDONTWRITEBYTECODE (this one does), every run
# and every worker would rewrite all of tests/ again: 3 of the quick loop's 18 s (measured
# 2026-12-24, collection 5.1 s against 2.1 s). The tests' own process writes its bytecode (to
# the __pycache__ folders git ignores); the processes the tests start keep the machine's setting.
sys.dont_write_bytecode = False

# CI (.ci/run sets CI) draws the same hypothesis examples every run: a red CI is a change's,
# never a new random draw's; a developer's run draws afresh and finds what CI would not.
settings.register_profile("ci", derandomize=True, print_blob=True)
if os.environ.get("CI"):
    settings.load_profile("ci")

if TYPE_CHECKING:
    from liftcli.pipeline import Plan

REPO = Path(__file__).resolve().parents[1]
EXAMPLES = REPO / "examples"
BUNDLED_PROFILES = REPO / "profiles"

# The README's lift: the demo profile on the mock robot with the force model's own forces.
SESSION_RUN = [
    "session",
    "run",
    "demo",
    "--robot",
    "mock",
    "--profiles-dir",
    str(BUNDLED_PROFILES),
]

# Table 4: the paper's three verification subjects (height mm, weight kg).
# Faster axes than the default robot, so that the demo lift's 15 s (the link tests' real-time
# lifts) has room to spare.
FAST_AXES_TOML = """\
[axes.x]
max_speed_m_s = 0.40
max_accel_m_s2 = 1.0
[axes.y]
max_speed_m_s = 0.60
max_accel_m_s2 = 2.0
[axes.alpha]
max_speed_deg_s = 40.0
max_accel_deg_s2 = 120.0
"""
# A quicker approach with the same rules (the move to the standoff, the contact search at
# contact speed, the settling, the preload's check), and a robot parked a few centimetres before
# the standoff: together about 2.5-4 s before the lift starts instead of 10-11 s. The axes, and
# so the lift and every stop, stay whatever the rest of the robot file says.
QUICK_APPROACH_TOML = """\
[approach]
max_speed_m_s = 0.15
max_speed_deg_s = 30.0
max_accel_m_s2 = 0.4
max_accel_deg_s2 = 60.0
contact_speed_m_s = 0.03
settle_s = 0.3
"""
NEAR_HOME_TOML = """\
[home]
x_m = 0.62
y_m = 0.98
alpha_deg = 37.0
"""
NEAR_ROBOT_TOML = NEAR_HOME_TOML + QUICK_APPROACH_TOML  # the default axes
QUICK_ROBOT_TOML = FAST_AXES_TOML + NEAR_ROBOT_TOML  # the fast axes

SUBJECTS = {1: (1727, 64.3), 2: (1736, 68.8), 3: (1610, 45.3)}


@pytest.fixture
def profiles_dir(tmp_path: Path) -> Path:
    """A copy of the bundled profiles in a temporary folder."""
    folder = tmp_path / "profiles"
    shutil.copytree(BUNDLED_PROFILES, folder)
    return folder


@pytest.fixture
def forces_file() -> Path:
    return EXAMPLES / "forces" / "subject3.csv"


def subject_profile(subject: int) -> Profile:
    """Table 4's subject as a validated profile (id ``subjectN``)."""
    height_mm, weight_kg = SUBJECTS[subject]
    return make_profile(f"subject{subject}", height_mm, weight_kg)


def subject_forces(subject: int) -> tuple[ComfortForces, ...]:
    """Table 5's comfort forces for one subject, read from the bundled example file."""
    return read_forces_csv(EXAMPLES / "forces" / f"subject{subject}.csv")


@functools.cache
def demo_plan() -> Plan:
    """The demo's lift on the default robot (``plan("demo")`` on the bundled profiles), planned
    on first use and then shared: never at import, where every run would pay for it and a plan
    that fails would take its module's collection with it. A plan is frozen: share it freely."""
    from liftcli.pipeline import plan

    return plan("demo", profiles_folder=BUNDLED_PROFILES)


def demo_start() -> tuple[float, float, float]:
    """The demo lift's start pose (x m, y m, alpha rad)."""
    x, y, alpha = (float(v) for v in demo_plan().trajectory.evaluate(0.0)[0])
    return x, y, alpha


_build_command = typer.testing._get_command
_built: list[tuple[object, Any]] = []  # (liftcli's typer app, its click command)


def cli_command() -> Any:
    """liftcli's whole app as click's objects, built once per run (``typer.main.get_command``
    rebuilds all of it, about 35 ms, each time). click's commands are made to be invoked again
    and again: every invocation gets a fresh context."""
    from liftcli.cli.app import app

    if not _built or _built[0][0] is not app:
        _built[:] = [(app, _build_command(app))]
    return _built[0][1]


def _get_command(typer_app: Any) -> Any:
    cli_app = sys.modules.get("liftcli.cli.app")
    if cli_app is not None and typer_app is getattr(cli_app, "app", None):
        return cli_command()
    return _build_command(typer_app)  # app_for's one-command roots, a test's own app


# The modules whose tests wait longest on the wall clock or on subprocesses (measured: the
# 200 seeded schedules 63 s, the pty transfer 34 s, the e2e and hostile sessions 20-40 s each).
# They run first, whole (a module's fixtures stay once per worker), so that the two workers
# finish together instead of one waiting out a long test at the end.
LONG_FIRST = (
    "test_simulate.py",
    "test_pty_link.py",
    "test_safety_hostile.py",
    "test_session_e2e.py",
    "test_link_e2e.py",
)


# The marks, per test (pyproject.toml registers them): `realtime` waits for the wall clock,
# `subprocess` starts a process, `slow` by hand takes over about 0.3 s of CPU in the test's own
# process run on its own, its fixtures included (a fixture's recorded session counts for every test
# that asks for it), each parametrized case on its own (benchmarks/bench_marks.py audits them).
# The quick loop, -m "not slow", neither waits for the wall clock nor starts a process:
# every `realtime` and `subprocess` test is given `slow` here, before -m selects (tryfirst:
# pytest's own hook deselects after this one), and that is the only `slow` it has.
NOT_QUICK = ("realtime", "subprocess")


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        if any(item.get_closest_marker(name) is not None for name in NOT_QUICK):
            item.add_marker(pytest.mark.slow)  # the only `slow` such a test has (test_marks.py)

    def rank(item: pytest.Item) -> int:
        name = item.path.name
        return LONG_FIRST.index(name) if name in LONG_FIRST else len(LONG_FIRST)

    items.sort(key=rank)  # stable: each module keeps its own order


class StartedAProcess(BaseException):
    """A test without the `subprocess` mark started a process. A BaseException, so that no
    ``except Exception`` in the code under test takes it for a failure of its own."""


# Every way a Python process starts another: subprocess (Popen's fork and exec, or its
# posix_spawn), multiprocessing (os.fork, or fork and exec for spawn and forkserver), pty.fork
# and pexpect (os.forkpty), os.system. Held for each test's setup, call and teardown.
_PROCESS_STARTERS = (
    (subprocess, "_fork_exec"),
    (_posixsubprocess, "fork_exec"),
    (os, "fork"),
    (os, "forkpty"),
    (os, "posix_spawn"),
    (os, "posix_spawnp"),
    (os, "system"),
)
_test_may_start_processes = [True]  # outside a test (collection, xdist's own workers): yes


def _guarded(module: Any, name: str) -> Any:
    start = getattr(module, name)

    @functools.wraps(start)
    def guarded(*args: Any, **kwargs: Any) -> Any:
        if not _test_may_start_processes[0]:
            raise StartedAProcess(
                f"{module.__name__}.{name}: this test starts a process; mark it"
                " @pytest.mark.subprocess (the quick loop starts none)"
            )
        return start(*args, **kwargs)

    return guarded


for _module, _name in _PROCESS_STARTERS:
    if hasattr(_module, _name):
        setattr(_module, _name, _guarded(_module, _name))


@pytest.hookimpl(wrapper=True)
def pytest_runtest_protocol(
    item: pytest.Item, nextitem: pytest.Item | None
) -> Generator[None, object, object]:
    _test_may_start_processes[0] = item.get_closest_marker("subprocess") is not None
    try:
        return (yield)
    finally:
        _test_may_start_processes[0] = True
        if nextitem is None or nextitem.module is not item.module:
            _freeze_survivors()


def _freeze_survivors() -> None:
    """Once a module's tests and fixtures are done: collect, then move what survives (imported
    modules, collected tests, caches) out of the collector's reach. A worker that has run
    hundreds of tests otherwise traverses all of it in every full collection: measured on the
    slow tests (three workers), 7.3-8.0 s of full collections per worker, 2.1-2.5 s with this.
    A cycle among frozen objects that is dropped later is never freed; a test worker's life is
    minutes."""
    gc.collect()
    gc.freeze()


@pytest.hookimpl(trylast=True)
def pytest_collection_finish(session: pytest.Session) -> None:
    _freeze_survivors()  # the test modules and their items, before the first test


@pytest.fixture(scope="session", autouse=True)
def _one_click_command_for_the_app() -> Iterator[None]:
    """typer's CliRunner turns the app into click's objects on every invoke, several hundred
    times a run: it gets liftcli's whole app from ``cli_command`` instead. Any other app
    (``app_for``'s one-command roots, a test's own) is built afresh on every invoke as before."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(typer.testing, "_get_command", _get_command)
        yield


@pytest.fixture(scope="session")
def demo_session(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    """The README's lift (``SESSION_RUN``) recorded once per run at ``--speed max``, 15 s (the
    demo's shortest lift on the default robot is 14.7 s), and what ``session run --json`` said
    of it. The mock robot is seeded: every such run records the same lift, but for its session
    id and wall-clock stamps. Shared by every module that reads this lift: never change the
    file, take a copy (``copy_recording``)."""
    from liftcli.cli.app import app

    out = tmp_path_factory.mktemp("demo-session") / "demo.mcap"
    args = [*SESSION_RUN, "--speed", "max", "--duration", "15", "--json", "--out", str(out)]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.stderr
    doc = json.loads(result.stdout)
    assert doc["outcome"] == "completed" and doc["recording_ok"], doc
    assert out.is_file()
    return out, doc


# A test's own recording starts at 2023-11-14 22:13:20 UTC (SessionRecorder.begin's wall clock).
START_WALL_NS = 1_700_000_000_000_000_000


def demo_start_metadata(duration_s: float, **more: str) -> dict[str, str]:
    """The session metadata a test's own recording begins with (``SessionRecorder.begin``):
    the demo person as Table 4's third subject, started at :data:`START_WALL_NS`, a trajectory
    of ``duration_s``, and ``more``."""
    return {
        "profile_id": "demo",
        "profile_height_mm": "1610",
        "profile_weight_kg": "45.3",
        "started_utc": "2023-11-14T22:13:20+00:00",
        "trajectory": json.dumps({"duration_s": duration_s}),
        **more,
    }


# The one record that makes an MCAP file a liftcli session recording, with nothing recorded.
BARE_SESSION = {"liftcli.session": {"profile_id": "demo", "start_wall_ns": "0"}}


def bare_mcap(path: Path, metadata: dict[str, dict[str, str]] | None = None) -> Path:
    """An MCAP file written by mcap's own writer with no channel and no message: nothing but
    the ``metadata`` records (name: data), if any."""
    from mcap.writer import Writer

    with path.open("wb") as fh:
        writer = Writer(fh)
        writer.start()
        for name, data in (metadata or {}).items():
            writer.add_metadata(name, data)
        writer.finish()
    return path


def copy_recording(source: Path, dest: Path) -> Path:
    """A module's own copy of a shared recording, at the path it names (mode and times kept:
    the file as the recorder left it)."""
    dest.parent.mkdir(parents=True, exist_ok=True)
    shutil.copy2(source, dest)
    return dest


@pytest.fixture
def runner(monkeypatch: pytest.MonkeyPatch) -> CliRunner:
    """typer's CliRunner (stdout and stderr apart), with no profile folder from the environment."""
    monkeypatch.delenv("LIFTCLI_PROFILES", raising=False)
    return CliRunner()


def python_process(
    *args: str, env: dict[str, str] | None = None, check: bool = False, timeout: float | None = 60
) -> subprocess.CompletedProcess[str]:
    """``python ARGS`` with this interpreter, in a process of its own started in the
    repository's folder, its output captured as text (the test is marked ``subprocess``)."""
    return subprocess.run(
        [sys.executable, *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        check=check,
        env=env,
        cwd=REPO,
    )


class StdoutLines:
    """A process's stdout, line by line, read on a thread (select on a buffered pipe lies)."""

    def __init__(self, stream: Any) -> None:
        self._queue: queue.Queue[str] = queue.Queue()
        self.seen: list[str] = []
        threading.Thread(target=self._pump, args=(stream,), daemon=True).start()

    def _pump(self, stream: Any) -> None:
        for line in stream:
            self._queue.put(line)

    def wait_for(self, fragment: str, count: int = 1, timeout_s: float = 30.0) -> str:
        """The ``count``-th line holding ``fragment``, once it has come (AssertionError, with
        every line seen, after ``timeout_s``)."""
        deadline = time.monotonic() + timeout_s
        while sum(fragment in line for line in self.seen) < count:
            try:
                self.seen.append(self._queue.get(timeout=max(0.0, deadline - time.monotonic())))
            except queue.Empty:
                raise AssertionError(f"no {fragment!r} in {self.seen}") from None
        return [line for line in self.seen if fragment in line][count - 1]


def snapshot(root: Path) -> dict[str, bytes | None]:
    """Every file and folder under ``root`` with its content (None for a folder)."""
    return {
        str(p.relative_to(root)): (p.read_bytes() if p.is_file() else None)
        for p in sorted(root.rglob("*"))
    }


def assert_bad_input(result: Result) -> str:
    """Exit 2, exactly one stderr line ``liftcli: error: ...``, no traceback; returns the line."""
    stderr_lines = result.stderr.splitlines()
    assert result.exit_code == 2, (result.exit_code, result.stdout, result.stderr)
    assert len(stderr_lines) == 1, result.stderr
    assert stderr_lines[0].startswith("liftcli: error:"), result.stderr
    assert "Traceback" not in result.stdout + result.stderr
    assert result.stdout == ""
    return stderr_lines[0]


class FullFile:
    """A file object that takes ``room`` bytes, then fails like a full disk."""

    def __init__(self, fh: object, room: int) -> None:
        self._fh, self._room = fh, room

    def write(self, data: bytes) -> int:
        if len(data) > self._room:
            self._room = 0
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        self._room -= len(data)
        return self._fh.write(data)  # type: ignore[attr-defined,no-any-return]

    def __getattr__(self, name: str) -> object:
        return getattr(self._fh, name)

    def __enter__(self) -> FullFile:
        return self

    def __exit__(self, *exc: object) -> None:
        self._fh.close()  # type: ignore[attr-defined]


def thigh_balance_threshold_n(body: Body) -> float:
    """The vertical foot force at which the thigh's moment balance cancels (N2 = 0):
    G0 + G1 + (l22 / l2) G2. Near it the thigh's angle is poorly determined."""
    return (
        body.foot_weight_n
        + body.calf_weight_n
        + body.thigh_com_from_hip_m / body.thigh_length_m * body.thigh_weight_n
    )


def parse_command_line(argv: list[str], *, resilient: bool = False) -> tuple[list[str], Any]:
    """Resolve and parse a command line as ``liftcli`` does, without running it: the words of
    the command it runs (``review SESSION.mcap`` is ``review session``) and that command's
    parsed click context. A flag the command does not have, a bad choice or a missing argument
    raises click's UsageError (not with ``resilient``)."""
    from typer.core import TyperGroup

    command = cli_command()
    ctx = command.make_context("liftcli", list(argv), resilient_parsing=resilient)
    path: list[str] = []
    while isinstance(command, TyperGroup):
        rest = [*ctx._protected_args, *ctx.args]
        assert rest, f"'liftcli {' '.join(argv)}' names a group, not a command"
        name, sub, args = command.resolve_command(ctx, rest)
        assert name is not None and sub is not None, f"'liftcli {' '.join(argv)}': no such command"
        path.append(name)
        command = sub
        ctx = sub.make_context(name, args, parent=ctx, resilient_parsing=resilient)
    return path, ctx
