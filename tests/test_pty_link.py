"""The serial path: one whole transfer (the lift, then the lowering) over a pseudo-terminal
pair, the emulator on one end and the host opening the other as a serial device at 921600
baud through pyserial, as a robot wired over RS-485 or a USB-UART is (issue 20, point 4)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
from conftest import BUNDLED_PROFILES
from typer.testing import CliRunner

from liftcli.cli.app import app
from liftcli.link.emulator import PtyEmulator, mock_endpoint_factory
from liftcli.pipeline import plan
from liftcli.recording.reader import read_info


def invoke(args: list[str]) -> Any:
    return CliRunner().invoke(app, args)


@pytest.mark.slow
@pytest.mark.realtime
def test_a_whole_transfer_over_a_serial_device(tmp_path: Path) -> None:
    factory = mock_endpoint_factory(plan("demo", profiles_folder=BUNDLED_PROFILES), (), 0)
    with PtyEmulator(factory) as emu:
        port = f"{emu.device}@921600"
        common = ["session", "run", "demo", "--robot", "link", "--port", port, "--yes",
                  "--quiet", "--duration", "15",
                  "--profiles-dir", str(BUNDLED_PROFILES)]  # fmt: skip
        lift = invoke([*common, "--out", str(tmp_path / "lift.mcap")])
        assert lift.exit_code == 0, lift.stderr
        lower = invoke([*common, "--lower", "--out", str(tmp_path / "lower.mcap")])
        assert lower.exit_code == 0, lower.stderr
    for name in ("lift", "lower"):
        info = read_info(tmp_path / f"{name}.mcap")
        assert info.end["outcome"] == "completed"
        assert info.session["robot_link"].startswith(emu.device)
        assert "921600" in info.session["robot_link"]
        assert int(info.end["link_frames_lost"]) == 0
    assert emu.reports and emu.reports[0].frames_in > 2000


def test_the_pty_emulator_answers_a_hello_and_closes_cleanly() -> None:
    from liftcli.link.client import LinkRobot

    factory = mock_endpoint_factory(plan("demo", profiles_folder=BUNDLED_PROFILES), (), 0)
    with PtyEmulator(factory) as emu:
        robot = LinkRobot(f"{emu.device}@921600")
        info = robot.connect()
        assert info.firmware.startswith("liftcli-emu")
        robot.close()
