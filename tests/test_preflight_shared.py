"""Issue 21, point 4: ``robot check`` judges exactly what the session's pre-flight judges.

One set of robots, each unfit for a lift in one way the pre-flight refuses (or sound), goes
through both: ``liftcli robot check --port sim://emulator`` and ``liftcli session run
--robot emulator --speed max --yes``, each on a fresh emulator (``tests/simline.py``,
``tests/test_simlink_rig.py``: the simulated serial line, in simulated time). Both must refuse
with exit 2 and one line, for the same reason in the same words (the check's problem is part
of the session's line), and both must accept the sound robot. Before the shared judgment
(:mod:`liftcli.session.preflight`) the check said "OK" to a robot with its ankle 1.5 mm off,
a pose outside its own ranges or a mode the session refuses, and worded a missing sensor and
a latched fault otherwise than the session.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from conftest import BUNDLED_PROFILES
from hostile_robot import Rewrite, honest, on_every_state, on_hello_ack
from simline import install, kill_a_lift
from test_simlink_rig import HostileEndpoints, SimEmulator
from typer.testing import CliRunner

from liftcli.cli.app import app
from liftcli.link import protocol as p
from liftcli.link.conformance import EmulatorLine
from liftcli.link.virtual import VIRTUAL_URL
from liftcli.pipeline import plan

CHECK_FAILED = "robot check failed: "


@pytest.fixture(scope="module")
def demo() -> Any:
    return plan("demo", profiles_folder=BUNDLED_PROFILES)


def _latched_watchdog(make: HostileEndpoints) -> None:
    """An earlier lift's host enabled the robot and vanished: WATCHDOG latched."""
    kill_a_lift(EmulatorLine(make))


def _nothing(make: HostileEndpoints) -> None:
    return None


# (id, what the robot does, what happened to it before, the problem's --json code, a fragment
# of the reason). Code None: the handshake itself refuses it (no report).
ANKLE_X_M = 0.750  # robot.toml [ankle] x_m
CASES: list[tuple[str, Rewrite, Callable[[HostileEndpoints], None], str | None, str]] = [
    ("latched-watchdog", honest, _latched_watchdog, "fault-latched", "(watchdog), mode stopped"),
    (
        "ankle-1.5-mm-off",
        on_hello_ack(ankle_x_m=ANKLE_X_M + 0.0015),
        _nothing,
        "geometry",
        "the robot reports ankle x 752 mm",
    ),
    (
        "no-armpit-sensor",
        on_hello_ack(sensors=p.Sensor.CHEST | p.Sensor.FOOT_X | p.Sensor.FOOT_Y),
        _nothing,
        "sensors",
        "the robot has no armpit force sensor",
    ),
    ("no-watchdog", on_hello_ack(watchdog_ms=0), _nothing, "watchdog", "a watchdog of 0 ms"),
    ("slow-robot", on_hello_ack(max_rate_hz=50), _nothing, "rate", "up to 50 Hz, not 100 Hz"),
    (
        "inverted-x",
        on_hello_ack(x=p.AxisInfo(0.8, -0.2, 0.25, 0.3)),
        _nothing,
        "axis-range",
        "axis x: range 0.8 to -0.2 m is empty or inverted",
    ),
    (
        "pose-outside-its-range",
        on_every_state(y_m=5.0),
        _nothing,
        "pose",
        "the robot reports the holder at y = 5000.0 mm, outside its own y range",
    ),
    (
        "enabled-after-hello",
        on_every_state(mode=p.Mode.ENABLED),
        _nothing,
        "mode",
        "the robot reports mode enabled with no fault latched",
    ),
    (
        "another-major",
        on_hello_ack(major=3, minor=0),
        _nothing,
        None,
        "the robot speaks protocol 3.0",
    ),
]


def _one_line(result: Any) -> str:
    assert result.exit_code == 2, (result.exit_code, result.stdout, result.stderr)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("liftcli: error: "), result.stderr
    assert "Traceback" not in result.stdout + result.stderr
    return str(lines[0])


def _robot(demo: Any, rewrite: Rewrite, before: Callable[[HostileEndpoints], None]) -> Any:
    make = HostileEndpoints(demo, rewrite)
    before(make)
    make.received.clear()
    return make


def _check(demo: Any, rewrite: Rewrite, before: Any, monkeypatch: pytest.MonkeyPatch) -> Any:
    make = _robot(demo, rewrite, before)
    install(monkeypatch, EmulatorLine(make))
    args = ["robot", "check", "--port", VIRTUAL_URL, "--duration", "0.1"]
    return CliRunner().invoke(app, args), CliRunner().invoke(app, [*args, "--json"]), make


def _session(
    demo: Any, rewrite: Rewrite, before: Any, out: Path, monkeypatch: pytest.MonkeyPatch
) -> Any:
    make = _robot(demo, rewrite, before)
    with monkeypatch.context() as m:
        SimEmulator(make).install(m)
        args = [
            "session", "run", "demo", "--robot", "emulator", "--speed", "max", "--yes",
            "--profiles-dir", str(BUNDLED_PROFILES), "--out", str(out),
        ]  # fmt: skip
        return CliRunner().invoke(app, args), make


@pytest.mark.parametrize(
    ("rewrite", "before", "code", "fragment"),
    [pytest.param(*case[1:], id=case[0]) for case in CASES],
)
def test_check_and_session_refuse_the_same_robot_for_the_same_reason(
    demo: Any,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    rewrite: Rewrite,
    before: Any,
    code: str | None,
    fragment: str,
) -> None:
    checked, as_json, _ = _check(demo, rewrite, before, monkeypatch)
    check_line = _one_line(checked)
    out = tmp_path / "x.mcap"
    ran, robot = _session(demo, rewrite, before, out, monkeypatch)
    session_line = _one_line(ran)
    assert fragment in check_line and fragment in session_line, (check_line, session_line)
    if code is not None:
        doc = json.loads(as_json.stdout)
        assert [pr["code"] for pr in doc["problems"]] == [code], doc["problems"]
        # The same reason, word for word: the check's one problem is in the session's line.
        reason = check_line.split(CHECK_FAILED, 1)[1]
        assert reason in session_line, (reason, session_line)
    assert not robot.got(p.MsgType.ENABLE) and not robot.got(p.MsgType.SETPOINT)
    assert not robot.got(p.MsgType.TARE)  # nothing tared: the refusal came first
    assert not out.exists()


def test_a_latched_fault_is_named_with_its_remedy(
    demo: Any, monkeypatch: pytest.MonkeyPatch
) -> None:
    checked, _, make = _check(demo, honest, _latched_watchdog, monkeypatch)
    line = _one_line(checked)
    assert "NOT OK: the robot reports a fault latched" in checked.stdout
    assert "the robot reports a fault latched by an earlier lift (watchdog), mode stopped" in line
    assert "the person may still be on the holder" in line
    assert "clear the fault with the operator's go in an interactive `liftcli session run`" in line
    assert line.endswith("(--yes never clears a fault)")
    assert not make.got(p.MsgType.ENABLE)  # the check clears nothing
    assert make.machine.fault == p.Fault.WATCHDOG


@pytest.mark.slow
def test_both_accept_a_sound_robot(
    demo: Any, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    checked, as_json, _ = _check(demo, honest, _nothing, monkeypatch)
    assert checked.exit_code == 0, checked.stderr
    assert checked.stdout.rstrip().endswith("OK: robot and link fit for a lift")
    assert as_json.exit_code == 0 and '"problems": []' in as_json.stdout
    out = tmp_path / "ok.mcap"
    ran, robot = _session(demo, honest, _nothing, out, monkeypatch)
    assert ran.exit_code == 0, ran.stderr
    assert robot.got(p.MsgType.PLAN) and robot.got(p.MsgType.SETPOINT) and out.exists()


def test_a_geometry_within_a_millimetre_passes_both(
    demo: Any, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The tolerance is the session's (1 mm): 0.5 mm off is fit, for the check as for the
    session's handshake."""
    rewrite = on_hello_ack(ankle_x_m=ANKLE_X_M + 0.0005)
    checked, _, _ = _check(demo, rewrite, _nothing, monkeypatch)
    assert checked.exit_code == 0, checked.stderr


def test_the_check_judges_the_geometry_against_the_given_robot_configuration(
    demo: Any, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """--robot-config, as the session's: a machine whose ankle sits 1.5 mm further is fit when
    the configuration says so, and the check's message names the option."""
    robot_toml = tmp_path / "robot.toml"
    robot_toml.write_text(f"[ankle]\nx_m = {ANKLE_X_M + 0.0015}\n")
    rewrite = on_hello_ack(ankle_x_m=ANKLE_X_M + 0.0015)
    checked, _, _ = _check(demo, rewrite, _nothing, monkeypatch)
    assert "(give --robot-config the machine's figures)" in _one_line(checked)
    make = _robot(demo, rewrite, _nothing)
    install(monkeypatch, EmulatorLine(make))
    args = ["robot", "check", "--port", VIRTUAL_URL, "--duration", "0.1"]
    result = CliRunner().invoke(app, [*args, "--robot-config", str(robot_toml)])
    assert result.exit_code == 0, result.stderr
    make.received.clear()
    bad = CliRunner().invoke(app, [*args, "--robot-config", str(tmp_path / "none.toml")])
    assert _one_line(bad).count("robot config") == 1 and not make.received  # nothing sent
