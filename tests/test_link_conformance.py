"""``liftcli robot conformance`` against the emulator (CI runs it): every clause passes on a
sound robot, and a robot that breaks a clause fails it by name, exit 2, one line."""

from __future__ import annotations

import json
from collections.abc import Iterator
from typing import Any

import pytest
from conftest import BUNDLED_PROFILES
from typer.testing import CliRunner

from liftcli.cli.app import app
from liftcli.link.conformance import run_conformance
from liftcli.link.emulator import BackgroundEmulator, mock_endpoint_factory
from liftcli.pipeline import plan

# Slow: the conformance run against the emulator on a socket, in real time.
# `pytest -m "not slow"` leaves it out; CI runs everything.
pytestmark = pytest.mark.slow

CLAUSES = (
    "no-session", "vectors", "handshake", "one-answer-each", "corrupt-dropped",
    "setpoint-disabled", "unsupported", "tare", "tare-copy", "enable", "tare-enabled",
    "setpoint", "watchdog-fed", "watchdog-not-early", "watchdog", "setpoint-latched",
    "disable-stopped", "tare-latched", "enable-clears", "stop", "stop-holds",
    "enable-after-stop", "disable", "stop-before-hello",
)  # fmt: skip


@pytest.fixture(scope="module")
def demo() -> Any:
    return plan("demo", profiles_folder=BUNDLED_PROFILES)


@pytest.fixture
def emulator(demo: Any) -> Iterator[BackgroundEmulator]:
    # Powered up at home, nobody on the holder: as conformance is run.
    with BackgroundEmulator(mock_endpoint_factory(demo)) as emu:
        yield emu


def test_the_emulator_passes_every_clause(emulator: BackgroundEmulator) -> None:
    report = run_conformance(emulator.socket_url)
    assert [c.name for c in report.clauses] == list(CLAUSES)
    assert report.ok, [c for c in report.clauses if not c.ok]
    watchdog = next(c for c in report.clauses if c.name == "watchdog")
    assert "fault WATCHDOG" in watchdog.detail


def test_conformance_command_prints_a_line_per_clause_and_exits_0(
    emulator: BackgroundEmulator,
) -> None:
    result = CliRunner().invoke(app, ["robot", "conformance", "--port", emulator.socket_url])
    assert result.exit_code == 0, result.output
    lines = result.stdout.splitlines()
    assert sum(line.startswith("PASS  ") for line in lines) == len(CLAUSES)
    assert lines[-1] == f"{len(CLAUSES)} of {len(CLAUSES)} clauses pass"


def test_conformance_json(emulator: BackgroundEmulator) -> None:
    result = CliRunner().invoke(
        app, ["robot", "conformance", "--port", emulator.socket_url, "--json"]
    )
    assert result.exit_code == 0
    doc = json.loads(result.stdout)
    assert doc["ok"] is True and doc["protocol"] == "2.0" and doc["failed"] == 0
    assert [c["clause"] for c in doc["clauses"]] == list(CLAUSES)


def test_a_robot_that_breaks_a_clause_fails_it_by_name_exit_2(demo: Any) -> None:
    # An emulator powered up pressed into the seated person's chest refuses the tare, as it
    # must: conformance reports the clauses that need one.
    x, y, a = (float(v) for v in demo.trajectory.evaluate(0.0)[0])
    pressed = mock_endpoint_factory(demo, power_up=(x + 0.03, y, a))
    with BackgroundEmulator(pressed) as emu:
        result = CliRunner().invoke(app, ["robot", "conformance", "--port", emu.socket_url])
    assert result.exit_code == 2
    assert "FAIL  tare " in result.stdout
    err = result.stderr.strip().splitlines()
    assert len(err) == 1 and "robot conformance failed:" in err[0] and "tare" in err[0]


def test_no_robot_on_the_port_fails_in_one_line() -> None:
    result = CliRunner().invoke(app, ["robot", "conformance", "--port", "socket://127.0.0.1:9"])
    assert result.exit_code == 2
    assert len(result.stderr.strip().splitlines()) == 1
