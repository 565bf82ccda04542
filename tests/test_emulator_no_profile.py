"""Issue 21, point 4: the emulator needs no profile of its own.

Every liftcli host sends PLAN (``docs/hardware-link.md`` §4.10), so ``robot emulate`` started
anywhere (no ``./profiles``, no ``$LIFTCLI_PROFILES``) serves whole sessions; before, started
outside the clone it exited 2 ("profile 'demo' not found"). A host that sends no PLAN is
refused the motion: ENABLE from DISABLED, and a SETPOINT after a fault cleared, are answered
NOT_ALLOWED, the host says so in one line and the emulator's log says why. ``--profile``
still gives the emulator a person of its own, for a host that cannot send PLAN.

The emulator is the one ``robot emulate`` builds (:func:`liftcli.link.emulator.emulator_robot`
of its request), on the simulated serial line in simulated time where the point is the
protocol, and the real process over TCP once (``realtime``, ``subprocess``).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import BUNDLED_PROFILES, REPO, StdoutLines
from test_simlink_rig import SimEmulator
from typer.testing import CliRunner

from liftcli.cli.app import app
from liftcli.errors import LinkError
from liftcli.link.client import LinkRobot
from liftcli.link.conformance import EmulatorLine
from liftcli.link.emulator import EmulatorRequest, EndpointFactory, emulator_robot
from liftcli.link.virtual import VIRTUAL_URL
from liftcli.profiles import PROFILES_ENV
from liftcli.robot.interface import Setpoint

NO_PLAN = "the host sent no PLAN in this session"


@pytest.fixture
def elsewhere(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A working directory outside the clone, with no profiles anywhere to be found."""
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv(PROFILES_ENV, raising=False)
    return tmp_path


def _emulator(req: EmulatorRequest | None = None) -> EndpointFactory:
    """The robot ``robot emulate`` serves for ``req`` (default: no options at all)."""
    factory, _ = emulator_robot(req or EmulatorRequest())
    return factory


def _host(line: EmulatorLine) -> LinkRobot:
    """A host that sends no PLAN: a LinkRobot given no plan (as a 1.x host, or a tool)."""
    return LinkRobot(VIRTUAL_URL, monotonic=line.monotonic, open_port=line.open_port)


def test_the_emulator_with_no_options_needs_no_profile(elsewhere: Path) -> None:
    _, whom = emulator_robot(EmulatorRequest())
    assert whom == "a host that sends none is refused ENABLE"
    assert not (elsewhere / "profiles").exists()


@pytest.mark.slow
def test_it_serves_a_whole_session_from_its_plan_outside_the_clone(
    elsewhere: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    make = _emulator()
    SimEmulator(make).install(monkeypatch)
    out = elsewhere / "lift.mcap"
    args = [
        "session", "run", "demo", "--robot", "emulator", "--speed", "max", "--yes",
        "--profiles-dir", str(BUNDLED_PROFILES), "--duration", "15", "--out", str(out),
    ]  # fmt: skip
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.stderr
    machine = make.machine
    assert machine.received.get("PLAN", 0) >= 1 and machine.received.get("SETPOINT", 0) > 100
    assert out.exists()
    # The session's plan ended with it: the robot holds nobody's lift but its idle person.
    assert machine.plan is None


def test_a_host_that_sends_no_plan_is_refused_enable(elsewhere: Path) -> None:
    make = _emulator()
    log: list[str] = []
    line = EmulatorLine(make, log=log.append)
    robot = _host(line)
    robot.connect()
    robot.tare()  # reading and taring need no plan: nobody moves
    with pytest.raises(LinkError) as refused:
        robot.enable()
    robot.close()
    message = str(refused.value)
    assert message == f"{VIRTUAL_URL}: the robot refused ENABLE (not-allowed)"
    assert "\n" not in message
    [note] = [entry for entry in log if "refused" in entry]
    assert note.startswith(f"ENABLE refused (not-allowed): {NO_PLAN}")
    assert "a profile of its own" in note
    assert make.machine.received.get("ENABLE", 0) >= 1 and "SETPOINT" not in make.machine.received
    assert not make.machine.armed  # never enabled: nothing moved


def test_a_host_that_clears_a_fault_without_a_plan_still_cannot_move(elsewhere: Path) -> None:
    """ENABLE from STOPPED clears a fault (the host's clear-fault step comes before its PLAN);
    the setpoints that would follow are refused, and the holder stays where it held."""
    make = _emulator()
    log: list[str] = []
    line = EmulatorLine(make, log=log.append)
    robot = _host(line)
    robot.connect()
    robot.protective_stop()  # STOP latches HOST_STOP: the robot is STOPPED
    line.sleep(0.05)
    robot.read_state()
    robot.acknowledge_fault()
    robot.enable()  # clears the fault
    held = robot.read_state().position()
    x, y, a = held
    with pytest.raises(LinkError) as refused:
        for k in range(10):
            robot.command(Setpoint(-600.0 + k * 0.01, x + 0.001 * k, y, a))
            line.sleep(0.01)
            robot.read_state()
    assert "with not-allowed" in str(refused.value) and "SETPOINT" in str(refused.value)
    robot.close()
    assert any(entry.startswith(f"SETPOINT refused (not-allowed): {NO_PLAN}") for entry in log)
    assert sum("SETPOINT refused" in entry for entry in log) == 1  # once a session
    machine = make.machine
    assert machine.robot is not None
    assert machine.robot.read_state().position() == pytest.approx(held, abs=2e-3)


def test_with_a_profile_it_simulates_that_person_for_a_host_that_sends_none(
    elsewhere: Path,
) -> None:
    req = EmulatorRequest(profile_id="demo", profiles_folder=BUNDLED_PROFILES, duration_s=15.0)
    make, whom = emulator_robot(req)
    assert whom == "demo's 15 s lift for a host that sends none"
    robot = _host(EmulatorLine(make))
    robot.connect()
    robot.tare()
    robot.enable()  # the emulator's own person: a host without PLAN may move
    assert make.machine.armed
    robot.disable()
    robot.close()


@pytest.mark.parametrize(
    ("args", "named"),
    [
        (["--forces", "model"], "--forces"),
        (["--duration", "15"], "--duration"),
        (["--model", "somewhere"], "--model"),
        (["--profiles-dir", "somewhere"], "--profiles-dir"),
    ],
)
def test_a_lift_of_its_own_without_a_person_is_named_as_unused(
    elsewhere: Path, monkeypatch: pytest.MonkeyPatch, args: list[str], named: str
) -> None:
    """Scripts written for hosts that sent no PLAN pass these; they are not refused (every
    host sends its PLAN now) but named as unused, and the emulator starts as without them."""
    import liftcli.link.emulator as emulator

    started: list[EmulatorRequest] = []
    monkeypatch.setattr(emulator, "run_emulator", lambda req, *a, **k: started.append(req) or 0)
    result = CliRunner().invoke(app, ["robot", "emulate", "--listen", "tcp://127.0.0.1:0", *args])
    assert result.exit_code == 0, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"liftcli: warning: {named} is not used")
    assert "--profile ID" in lines[0]
    [req] = started
    assert req.profile_id is None
    assert emulator_robot(req)[1] == "a host that sends none is refused ENABLE"


@pytest.mark.realtime
@pytest.mark.subprocess
def test_robot_emulate_started_outside_the_clone_serves_and_refuses_a_planless_host(
    tmp_path: Path,
) -> None:
    """The process as users start it, in a folder with no profiles: it listens (before, exit 2
    at once), a check passes, a host without PLAN is refused ENABLE, SIGTERM ends it (exit 0)."""
    env = {k: v for k, v in os.environ.items() if k != PROFILES_ENV}
    env["PYTHONPATH"] = str(REPO)
    cmd = [sys.executable, "-m", "liftcli", "robot", "emulate", "--listen", "tcp://127.0.0.1:0"]
    proc = subprocess.Popen(
        cmd, cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    try:
        lines = StdoutLines(proc.stdout)
        first = lines.wait_for("listening on tcp://127.0.0.1:")
        assert "simulating each session's PLAN (a host that sends none is refused ENABLE)" in first
        port = int(first.split("tcp://127.0.0.1:")[1].split(":")[0])
        url = f"socket://127.0.0.1:{port}"
        assert first.rstrip().endswith(f"a host connects to {url}")  # what --port takes, said
        check = CliRunner().invoke(app, ["robot", "check", "--port", url, "--duration", "0.1"])
        assert check.exit_code == 0, check.stderr
        lines.wait_for("ended (the host closed the connection)")
        robot = LinkRobot(url)
        try:
            robot.connect()
            with pytest.raises(LinkError, match=r"the robot refused ENABLE \(not-allowed\)$"):
                robot.enable()
        finally:
            robot.close()
        lines.wait_for(f"ENABLE refused (not-allowed): {NO_PLAN}")
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=10) == 0
        lines.wait_for("stopped after 2 sessions")
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        assert proc.stderr is not None
        err = proc.stderr.read()
        proc.stderr.close()
        proc.stdout.close()  # type: ignore[union-attr]
    assert err == ""
    assert not (tmp_path / "profiles").exists()
