"""The serial path: one whole transfer (the lift, then the lowering) over a pseudo-terminal
pair, the emulator on one end and the host opening the other as a serial device at 921600
baud through pyserial, as a robot wired over RS-485 or a USB-UART is (issue 20, point 4).

Real time is the point (pyserial's port on the wall clock), so the transfer is kept short: a
robot with faster axes parked near the person (``QUICK_ROBOT``: an approach of about 2.5 s
instead of 10 s, the same rules) and a 12 s lift and lowering (the mock tracks a lift of that
speed within about 11 mm of its 15 mm limit; 10 s would leave barely 1 mm)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
from conftest import BUNDLED_PROFILES, QUICK_ROBOT_TOML
from typer.testing import CliRunner

from liftcli.cli.app import app
from liftcli.link.emulator import PtyEmulator, mock_endpoint_factory
from liftcli.pipeline import plan
from liftcli.recording.reader import read_info

LIFT_S = 12.0
# The fast axes, and a robot parked a few centimetres before the standoff with a quicker
# approach: the approach still moves to the standoff, searches for the chest at contact speed,
# settles and verifies the preload; it only starts nearer and moves faster.
QUICK_ROBOT = QUICK_ROBOT_TOML


def invoke(args: list[str]) -> Any:
    return CliRunner().invoke(app, args)


def _host_figures(path: Path) -> str:
    """What a failure needs said: whether the host kept its cycle (its scheduling, overruns,
    worst lateness and work) or the robot's side fell behind (the link's round trips)."""
    if not path.exists():
        return ""
    info = read_info(path)
    keys = ("overruns", "jitter_max_ms", "work_max_ms", "link_rtt_max_ms", "link_frames_lost")
    figures = ", ".join(f"{k} {info.end.get(k, '?')}" for k in keys)
    return f"\nhost: {info.session.get('scheduler', '?')}; {figures}"


@pytest.mark.realtime
@pytest.mark.subprocess
def test_a_whole_transfer_over_a_serial_device(tmp_path: Path) -> None:
    robot = tmp_path / "quick.toml"
    robot.write_text(QUICK_ROBOT, encoding="utf-8")
    own = plan("demo", profiles_folder=BUNDLED_PROFILES, robot_config=robot, duration_s=LIFT_S)
    factory = mock_endpoint_factory(own, (), 0)
    with PtyEmulator(factory) as emu:
        port = f"{emu.device}@921600"
        common = ["session", "run", "demo", "--robot", "link", "--port", port, "--yes",
                  "--quiet", "--duration", f"{LIFT_S:g}", "--robot-config", str(robot),
                  "--profiles-dir", str(BUNDLED_PROFILES)]  # fmt: skip
        lift = invoke([*common, "--out", str(tmp_path / "lift.mcap")])
        assert lift.exit_code == 0, lift.stderr + _host_figures(tmp_path / "lift.mcap")
        lower = invoke([*common, "--lower", "--out", str(tmp_path / "lower.mcap")])
        assert lower.exit_code == 0, lower.stderr + _host_figures(tmp_path / "lower.mcap")
    for name in ("lift", "lower"):
        info = read_info(tmp_path / f"{name}.mcap")
        assert info.end["outcome"] == "completed"
        assert info.session["direction"] == name
        assert info.session["robot_link"].startswith(emu.device)
        assert "921600" in info.session["robot_link"]
        assert int(info.end["link_frames_lost"]) == 0
        # The whole transfer: the approach from where the holder was, then the lift itself.
        assert json.loads(info.end["approach"])["outcome"] == "contact"
    # Both sessions went over the device, a frame every cycle (100 Hz): more than the lift's
    # and the lowering's own cycles, whose approaches came on top.
    assert emu.reports and all(r.session for r in emu.reports)
    assert sum(r.frames_in for r in emu.reports) > 2 * LIFT_S * 100, emu.reports


def test_the_pty_emulator_answers_a_hello_and_closes_cleanly() -> None:
    from liftcli.link.client import LinkRobot

    factory = mock_endpoint_factory(plan("demo", profiles_folder=BUNDLED_PROFILES), (), 0)
    with PtyEmulator(factory) as emu:
        robot = LinkRobot(f"{emu.device}@921600")
        info = robot.connect()
        assert info.firmware.startswith("liftcli-emu")
        robot.close()
