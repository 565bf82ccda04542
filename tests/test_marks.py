"""The marks say what they mark (issue 22 point 5): ``realtime`` waits for the wall clock,
``subprocess`` starts a process, ``slow`` takes over about 0.3 s of CPU (pyproject.toml says why
not 1 s), each given per test, and per case of a parametrized test. The quick loop,
``-m "not slow"``, is left with neither (``conftest.py`` gives every ``realtime`` and
``subprocess`` test ``slow`` as well), and a test that starts a process without its mark fails
(``conftest.py`` holds every way of starting one for each test that lacks it)."""

from __future__ import annotations

import multiprocessing
import os
import pty
import re
import subprocess
from collections.abc import Callable
from pathlib import Path

import pytest
from conftest import REPO, StartedAProcess

MARKS = ("realtime", "subprocess", "slow")
TESTS = Path(__file__).resolve().parent


def test_the_three_marks_are_registered_and_strict(pytestconfig: pytest.Config) -> None:
    registered = {line.split(":", 1)[0].strip() for line in pytestconfig.getini("markers")}
    assert set(MARKS) <= registered
    assert "--strict-markers" in pytestconfig.getini("addopts")  # a misspelt mark is an error


def test_the_quick_loop_neither_waits_for_the_clock_nor_starts_a_process(
    request: pytest.FixtureRequest,
) -> None:
    """Every test this run selected: in the quick loop none is realtime or subprocess; in the
    whole suite each of those is slow as well, by conftest alone (one `slow`, not given by hand:
    `slow` by hand says a test is heavy on CPU in its own process, and nothing else)."""
    items = request.session.items
    assert items
    for item in items:
        if any(item.get_closest_marker(name) for name in ("realtime", "subprocess")):
            assert len(list(item.iter_markers("slow"))) == 1, item.nodeid


def test_no_module_marks_all_its_tests_at_once() -> None:
    """A module's ``pytestmark`` would leave a quick test of it out of the quick loop, or give
    the wrong reason for leaving it out: the three marks go on each test."""
    statement = re.compile(r"^pytestmark\b.*?(?=^\S|\Z)", re.MULTILINE | re.DOTALL)
    found = []
    for path in sorted(TESTS.glob("test_*.py")):
        for match in statement.finditer(path.read_text(encoding="utf-8")):
            for name in MARKS:
                if re.search(rf"\bmark\.{name}\b", match.group(0)):
                    found.append(f"{path.relative_to(REPO)}: pytestmark {name}")
    assert found == []


def _fork() -> None:
    pid = os.fork()
    if pid == 0:  # only if the guard failed: the child leaves at once
        os._exit(0)
    os.waitpid(pid, 0)


def _pty_fork() -> None:
    pid, fd = pty.fork()
    if pid == 0:
        os._exit(0)
    os.close(fd)
    os.waitpid(pid, 0)


def _spawn() -> None:
    pid = os.posix_spawn("/bin/true", ["true"], {})
    os.waitpid(pid, 0)


def _process_pool_worker() -> None:
    process = multiprocessing.get_context("fork").Process(target=os._exit, args=(0,))
    process.start()
    process.join()


STARTERS: dict[str, Callable[[], object]] = {
    "subprocess.run": lambda: subprocess.run(["true"], check=True),
    "subprocess.Popen": lambda: subprocess.Popen(["true"]).wait(),
    "os.fork": _fork,
    "pty.fork": _pty_fork,
    "os.posix_spawn": _spawn,
    "os.system": lambda: os.system("true"),
    "multiprocessing": _process_pool_worker,
}


@pytest.mark.parametrize("start", STARTERS.values(), ids=STARTERS.keys())
def test_a_test_without_the_mark_cannot_start_a_process(start: Callable[[], object]) -> None:
    with pytest.raises(StartedAProcess, match=r"mark it @pytest\.mark\.subprocess"):
        start()


@pytest.mark.subprocess
def test_a_test_with_the_mark_starts_its_process() -> None:
    assert subprocess.run(["true"], check=True).returncode == 0
