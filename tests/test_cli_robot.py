"""``liftcli robot check`` and ``liftcli robot emulate``: reports, exit codes, bad input.

The checks run on the emulator's robot over the simulated serial line in simulated time
(``--port sim://emulator``, a robot of the test's own installed: ``tests/simline.py``); a real
port's check is what ``tests/test_link_hostile.py``'s abuse of the emulator's TCP server runs,
and the emulator's own process below.
"""

from __future__ import annotations

import json
import math
import re
import socket
import subprocess
import sys
from typing import Any

import pytest
from conftest import BUNDLED_PROFILES, REPO, StdoutLines
from hostile_robot import on_answer_to
from simline import NoWallClock, check_on, endpoints_of, install, kill_a_lift
from test_simlink_rig import HostileEndpoints
from typer.testing import CliRunner

import liftcli.link.check as check_module
from liftcli.cli.app import app
from liftcli.link import protocol as p
from liftcli.link.conformance import EmulatorLine
from liftcli.link.emulator import LinkFault, RobotEndpoint, mock_endpoint_factory
from liftcli.link.virtual import VIRTUAL_URL
from liftcli.pipeline import plan

SIM_PORT = f"{VIRTUAL_URL} (921600 baud, simulated)"  # how the check names the line it read


def invoke(args: list[str]) -> Any:
    return CliRunner().invoke(app, args)


def assert_one_error_line(result: Any, *fragments: str) -> str:
    assert result.exit_code == 2, (result.stdout, result.stderr)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("liftcli: error: "), result.stderr
    for fragment in fragments:
        assert fragment in lines[0]
    return str(lines[0])


@pytest.fixture(scope="module")
def demo_plan() -> Any:
    return plan("demo", profiles_folder=BUNDLED_PROFILES, duration_s=15.0)


@pytest.fixture
def line(demo_plan: Any, monkeypatch: pytest.MonkeyPatch) -> EmulatorLine:
    """The robot of ``--port sim://emulator``: the emulator's, simulating the demo lift."""
    return install(monkeypatch, EmulatorLine(mock_endpoint_factory(demo_plan)))


def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_robot_group_lists_its_commands() -> None:
    result = invoke(["robot", "--help"])
    assert result.exit_code == 0
    assert "check" in result.stdout and "emulate" in result.stdout


def test_check_reports_identity_limits_sensors_and_link(line: EmulatorLine, demo_plan: Any) -> None:
    result = invoke(["robot", "check", "--port", VIRTUAL_URL, "--duration", "0.3"])
    assert result.exit_code == 0, result.stderr
    out = "\n".join(" ".join(text.split()) for text in result.stdout.splitlines())
    assert "robot default piggyback robot, firmware liftcli-emu 1, protocol 2.1" in out
    assert f"port {SIM_PORT}" in out
    assert "watchdog 100 ms; setpoints up to 1000 Hz" in out
    assert "sensors chest, armpit, foot x, foot y" in out
    assert "mode disabled, no fault" in out
    # The emulated robot is the default one, powered up at its home pose (robot.toml [home]);
    # the readings carry the mock's encoder noise (0.05 mm, 0.01 deg).
    x_axis, home = demo_plan.robot.x, demo_plan.robot.home
    limits = {
        "x": f"{x_axis.min * 1000:.0f} to {x_axis.max * 1000:.0f} mm, 250 mm/s, 300 mm/s^2",
        "y": "300 to 1700 mm, 200 mm/s, 300 mm/s^2",
        "alpha": "0.0 to 80.0 deg, 15.0 deg/s, 30.0 deg/s^2",
    }
    for axis, want, tol in (
        ("x", home.x_m * 1000, 0.5),
        ("y", home.y_m * 1000, 0.5),
        ("alpha", math.degrees(home.alpha_rad), 0.1),
    ):
        found = re.search(rf"axis {axis} {re.escape(limits[axis])}; now (-?[\d.]+) (mm|deg)", out)
        assert found is not None, (axis, out)
        assert float(found.group(1)) == pytest.approx(want, abs=tol), axis
    assert "geometry ankle at (750, 80) mm, saddle 620 mm" in out
    assert "(not tared)" in out
    # 30 reads 10 ms apart, each answered within its wait on the simulated line: each fresh.
    assert "samples 30 read in 0.29 s at 100 Hz, 30 fresh" in out
    assert "32 frames sent, 32 received, 0 lost, 0 corrupt; round trip p50 " in out
    assert "not tried PLAN, TARE, ENABLE and motion (the check only reads); robot " in out
    assert out.endswith("verdict OK: robot and link fit for a lift")
    assert result.stderr == ""


def test_check_reads_the_given_clock_only(
    line: EmulatorLine, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(check_module, "time", NoWallClock())
    report = check_on(line, duration_s=0.5)
    assert report.ok, report.verdict()
    assert (report.samples, report.fresh) == (50, 50)
    # The reads were paced on the line's time: 49 periods of 10 ms and the last round trip.
    assert report.duration_s == pytest.approx(0.49 + report.stats.rtt_max_ms / 1000, abs=1e-6)
    assert 0.49 < line.sim.now_s() < 0.6


def test_check_never_moves_or_tares_the_robot(line: EmulatorLine) -> None:
    assert invoke(["robot", "check", "--port", VIRTUAL_URL, "--duration", "0.2"]).exit_code == 0
    [link] = line.links
    assert not link.open and link.report.ended == "the host closed the connection"
    # HELLO, the first HEARTBEAT, then only HEARTBEATs: nothing but reading.
    assert link.report.frames_in == link.report.frames_out == 2 + 20
    assert line.make.machine.received == {"HELLO": 1, "HEARTBEAT": 21}  # type: ignore[attr-defined]


def test_check_fails_a_robot_with_a_latched_fault_and_leaves_it_latched(
    line: EmulatorLine,
) -> None:
    # Issue 18: "stopped, fault watchdog" before, the fault still there after: the next session
    # must still ask whether anyone is on the holder.
    kill_a_lift(line)
    machine = line.make.machine  # type: ignore[attr-defined]
    enables = machine.received.get("ENABLE", 0)
    result = invoke(["robot", "check", "--port", VIRTUAL_URL, "--duration", "0.2"])
    error = assert_one_error_line(
        result,
        "robot check failed: the robot reports a fault latched by an earlier lift (watchdog), "
        "mode stopped",
    )
    assert error.startswith(f"liftcli: error: {SIM_PORT}: robot check failed: ")
    assert "may still be on the holder" in error and "interactive `liftcli session run`" in error
    assert error.endswith("(--yes never clears a fault)")  # the remedy, in the CLI's flags
    assert re.search(r"^mode +stopped, fault latched: watchdog$", result.stdout, re.M)
    assert re.search(
        r"^verdict +NOT OK: the robot reports a fault latched by an earlier lift \(watchdog",
        result.stdout,
        re.M,
    )
    assert machine.received.get("ENABLE", 0) == enables  # nothing cleared it
    again = invoke(["robot", "check", "--port", VIRTUAL_URL, "--duration", "0.1", "--json"])
    assert again.exit_code == 2
    doc = json.loads(again.stdout)
    assert (doc["mode"], doc["fault"]) == ("stopped", "watchdog")
    assert [pr["code"] for pr in doc["problems"]] == ["fault-latched"]


def test_check_says_it_does_not_try_a_plan(demo_plan: Any, monkeypatch: pytest.MonkeyPatch) -> None:
    # A robot answering every PLAN with UNSUPPORTED cannot run a session. The check only reads
    # (it has no person to plan for), so it cannot find that out: it says what it left to
    # robot conformance, which fails such a robot (tests/test_link_conformance.py).
    no_plan = on_answer_to(p.MsgType.PLAN, ack_result=int(p.Ack.UNSUPPORTED))
    robot = HostileEndpoints(demo_plan, no_plan)
    install(monkeypatch, EmulatorLine(robot))
    result = invoke(["robot", "check", "--port", VIRTUAL_URL, "--duration", "0.2"])
    assert result.exit_code == 0, result.stderr
    [line] = [ln for ln in result.stdout.splitlines() if ln.startswith("not tried")]
    assert "PLAN" in line and "robot conformance tries them" in line
    assert set(robot.received) <= {p.MsgType.HELLO, p.MsgType.HEARTBEAT}


def test_check_fails_a_lossy_link_with_exit_2(
    demo_plan: Any, monkeypatch: pytest.MonkeyPatch
) -> None:
    faults = (LinkFault("drop", -math.inf, 0.5),)  # robot check runs before any lift
    install(monkeypatch, EmulatorLine(mock_endpoint_factory(demo_plan), faults=faults, seed=3))
    result = invoke(["robot", "check", "--port", VIRTUAL_URL, "--duration", "1"])
    # (Seed 3's losses spare the handshake, the same every run: simulated time.)
    line = assert_one_error_line(result, "frames went unanswered (budget 12 in 100)")
    assert line.startswith(f"liftcli: error: {SIM_PORT}: ")
    assert re.search(r"^verdict +NOT OK: \d+ of the last", result.stdout, re.M)
    assert "link: " not in result.stdout


def test_check_without_a_robot_is_one_error_line() -> None:
    port = _closed_port()
    result = invoke(["robot", "check", "--port", f"socket://127.0.0.1:{port}"])
    assert_one_error_line(result, f"cannot open socket://127.0.0.1:{port}", "refused")


@pytest.mark.parametrize(
    ("args", "fragment"),
    [
        (["--port", "tcp://127.0.0.1:5757"], "write socket://HOST:PORT"),
        (["--port", "/dev/ttyUSB0@fast"], "baud rate 'fast'"),
        (["--port", "socket://127.0.0.1:1", "--duration", "0"], "--duration 0 s is outside"),
        (["--port", "socket://127.0.0.1:1", "--rate", "5000"], "--rate 5000 Hz is outside 20-1000"),
        (["--port", "socket://127.0.0.1:1", "--rate", "5"], "--rate 5 Hz is outside 20-1000"),
        ([], "Missing option '--port'"),
    ],
)
def test_check_bad_input(args: list[str], fragment: str) -> None:
    assert_one_error_line(invoke(["robot", "check", *args]), fragment)


def test_check_of_a_port_with_no_robot_on_it_times_out(
    demo_plan: Any, monkeypatch: pytest.MonkeyPatch
) -> None:
    # A line whose robot never says a word: the handshake's 2 s pass in simulated time.
    line = install(monkeypatch, EmulatorLine(HostileEndpoints(demo_plan, lambda frame, a: None)))
    result = invoke(["robot", "check", "--port", VIRTUAL_URL])
    assert_one_error_line(result, f"{VIRTUAL_URL}: no answer to the handshake within 2 s")
    assert 2.0 <= line.sim.now_s() < 2.5


class _FutureEndpoint(RobotEndpoint):
    """A robot of protocol 2.0."""

    def on_frame(self, frame: p.Frame) -> tuple[p.Message, int] | None:
        answer = super().on_frame(frame)
        if answer is not None and isinstance(answer[0], p.HelloAck):
            ack = answer[0]
            return p.HelloAck(**{**ack.__dict__, "major": 3, "minor": 1}), answer[1]
        return answer


def test_check_refuses_a_robot_of_another_major_version(
    demo_plan: Any, monkeypatch: pytest.MonkeyPatch
) -> None:
    future = endpoints_of(mock_endpoint_factory(demo_plan), _FutureEndpoint)
    install(monkeypatch, EmulatorLine(future))
    result = invoke(["robot", "check", "--port", VIRTUAL_URL])
    assert_one_error_line(result, "the robot speaks protocol 3.1, liftcli 2.1")


def test_check_of_the_emulator_in_simulated_time() -> None:
    # --port sim://emulator, nothing installed: the command's own emulator (simulating
    # conformance's reference person until a PLAN, which the check never sends).
    result = invoke(["robot", "check", "--port", VIRTUAL_URL, "--duration", "0.5"])
    assert result.exit_code == 0, result.stderr
    assert re.search(rf"^port +{re.escape(SIM_PORT)}$", result.stdout, re.M)
    assert re.search(r"^samples +50 read in 0\.49 s at 100 Hz, 50 fresh$", result.stdout, re.M)
    assert result.stdout.rstrip().endswith("verdict     OK: robot and link fit for a lift")
    assert result.stderr == ""


@pytest.mark.parametrize(
    ("args", "fragment"),
    [
        (["--listen", "tcp://192.0.2.1:5757"], "loopback only"),
        (["--listen", "127.0.0.1:5757"], "write tcp://HOST:PORT"),
        (["--fault", "jam@1"], "fault kind 'jam' is not one of: drop, corrupt, delay"),
        (["--fault", "io-error@1"], "belongs to the recording"),
        (["--fault", "drop:2"], "fraction 2 is outside 0-1"),
        (["--profile", "nobody", "--profiles-dir", str(BUNDLED_PROFILES)], "'nobody' not found"),
    ],
)
def test_emulate_bad_input(args: list[str], fragment: str) -> None:
    result = invoke(["robot", "emulate", "--listen", "tcp://127.0.0.1:0", *args])
    assert_one_error_line(result, fragment)


@pytest.mark.realtime
@pytest.mark.subprocess
def test_emulate_serves_until_sigterm_and_keeps_listening() -> None:
    """The emulator as users run it: a process that serves session after session."""
    cmd = [
        sys.executable, "-m", "liftcli", "robot", "emulate", "--listen", "tcp://127.0.0.1:0",
        "--profile", "demo", "--profiles-dir", str(BUNDLED_PROFILES), "--duration", "15",
    ]  # fmt: skip
    proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)  # fmt: skip
    try:
        lines = StdoutLines(proc.stdout)
        first = lines.wait_for("listening on tcp://127.0.0.1:")
        port = int(first.split("tcp://127.0.0.1:")[1].split(":")[0])
        for i in range(2):  # one session per connection, and the next
            result = invoke(
                ["robot", "check", "--port", f"socket://127.0.0.1:{port}", "--duration", "0.1"]
            )
            assert result.exit_code == 0, result.stderr
            # The emulator logs the end of a session before it takes the next one.
            lines.wait_for("ended (the host closed the connection)", count=i + 1)
        proc.terminate()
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
