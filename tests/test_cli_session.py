"""``liftcli session`` and ``liftcli logs`` at the command line: exit codes, one-line errors,
plain and live output, nothing written on bad input."""

from __future__ import annotations

import io
import math
import re
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
from conftest import SESSION_RUN
from typer.testing import CliRunner

from liftcli.cli.app import app
from liftcli.recording.writer import SessionRecorder
from liftcli.replay.foxglove_view import scene_from_recording
from liftcli.robot.interface import RobotState

BASE = [*SESSION_RUN, "--speed", "max"]


def invoke(args: list[str]) -> Any:
    return CliRunner().invoke(app, args)


def one_error_line(result: Any) -> str:
    lines = result.stderr.strip().splitlines()
    errors = [ln for ln in lines if ln.startswith("liftcli: error:")]
    assert len(errors) == 1, result.stderr
    assert all(ln.startswith("liftcli: ") for ln in lines), result.stderr
    return errors[0]


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--fault", "chest-spike:lots@8"], "force 'lots' is not a number"),
        (["--fault", "meltdown@3"], "fault kind 'meltdown' is not one of"),
        (["--fault", "axis-fault:z"], "axis 'z' is not one of: x, y, alpha"),
        (["--fault", "sensor-freeze:3@1"], "sensor-freeze takes no value"),
        (["--fault", "io-error@-1"], "must not be negative"),
        (["--rate", "0"], "rate 0.0 Hz is outside the accepted range"),
        (["--duration", "2"], "duration 2.0 s is outside the accepted range"),
        (["--duration", "6"], "breaks the robot's limit"),
        (["--chest-limit", "100"], "chest limit 100 N is not above the largest predicted"),
        (["--out", "lift.json"], "a recording's name must end in .mcap"),
        (["--control", "gentle"], "'gentle' is not one of"),
        (["--port", "/dev/ttyUSB0"], "--robot mock takes no --port"),
    ],
)
def test_bad_input_is_one_line_exit_2_and_writes_nothing(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, extra: list[str], message: str
) -> None:
    monkeypatch.chdir(tmp_path)
    result = invoke([*BASE, *extra])
    assert result.exit_code == 2
    assert message in one_error_line(result)
    assert not (tmp_path / "logs").exists()


def test_unknown_robot_and_profile(tmp_path: Path) -> None:
    result = invoke([*BASE[:3], "--robot", "forklift", *BASE[5:]])
    assert result.exit_code == 2
    assert "'forklift' is not one of 'mock', 'link'" in one_error_line(result)
    result = invoke(["session", "run", "nobody", *SESSION_RUN[3:]])
    assert result.exit_code == 2
    assert "profile 'nobody' not found" in one_error_line(result)
    result = invoke(
        [
            "session",
            "run",
            "demo",
        ]
    )
    assert result.exit_code == 2 and "--robot" in one_error_line(result)


def test_an_existing_out_file_is_refused(tmp_path: Path) -> None:
    out = tmp_path / "taken.mcap"
    out.write_bytes(b"keep me")
    result = invoke([*BASE, "--out", str(out)])
    assert result.exit_code == 2
    assert "already exists; recordings are never overwritten" in one_error_line(result)
    assert out.read_bytes() == b"keep me"


@pytest.mark.slow
def test_plain_lines_without_a_terminal(tmp_path: Path) -> None:
    result = invoke([*BASE, "--duration", "15", "--out", str(tmp_path / "a.mcap")])
    assert result.exit_code == 0, result.stderr
    out = result.stdout
    assert "s] start: profile demo" in out
    assert "phase: approach: contact search" in out
    assert "[   0.00 s] phase: beginning of lifting (C0-C1)" in out
    assert "phase: rising (C1-C2)" in out
    status = [ln for ln in out.splitlines() if "% " in ln and "chest " in ln]
    assert len(status) >= 10  # one per second of lift
    assert "completed: demo, 15 s lift; recorded" in out
    assert "loop (simulated clock)" in out
    quiet = invoke([*BASE, "--duration", "15", "--quiet", "--out", str(tmp_path / "b.mcap")])
    assert quiet.exit_code == 0
    assert not [ln for ln in quiet.stdout.splitlines() if "% " in ln and "chest " in ln]
    assert "phase: rising (C1-C2)" in quiet.stdout


@pytest.mark.slow
def test_the_live_display_on_a_terminal(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from rich.console import Console

    import liftcli.cli.session as session_cli

    buf = io.StringIO()
    console = Console(file=buf, force_terminal=True, width=100, color_system=None)
    monkeypatch.setattr(session_cli, "out_console", lambda: console)
    result = invoke(
        [
            *BASE,
            "--duration",
            "15",
            "--fault",
            "chest-spike:300@5",
            "--out",
            str(tmp_path / "live.mcap"),
        ]
    )
    assert result.exit_code == 3
    text = buf.getvalue()
    for expected in (
        "force",
        "limit",
        "chest",
        "armpit",
        "foot y",
        "predicted chest",
        "t =",
        "STOPPING",
        "protective stop: chest force",
    ):
        assert expected in text, expected
    assert "compliant offset" not in text  # position control: there is none to show
    stopping = text[text.rindex("STOPPING") :]  # the last frame: the stop's, not the approach's
    assert "protective stop: the holder brings the person to rest and holds them" in stopping
    assert "slow, limited, monitored" not in stopping


@pytest.mark.parametrize(
    ("stamp", "shown"),
    [
        ("2026-12-24T08:57:20.163910+00:00", "2026-12-24 08:57:20 UTC"),  # a session's start
        ("2026-12-24T08:35:42Z", "2026-12-24 08:35:42 UTC"),  # a comfort entry's
        ("2026-12-24T09:57:20+01:00", "2026-12-24 08:57:20 UTC"),  # another zone, in UTC
        ("yesterday\x1b[2J", "yesterday\\x1b[2J"),  # not a time: shown, never obeyed
    ],
)
def test_every_command_shows_a_time_one_way(stamp: str, shown: str) -> None:
    """logs info, review and review history had shown four spellings of a time."""
    from liftcli.cli.common import utc_time

    assert utc_time(stamp) == shown


def test_a_force_line_says_each_force_once_with_its_unit() -> None:
    """chest and armpit with their limits, the foot's two components named (it read
    "foot 42/278 N", like a value over its limit), and never "-0"."""
    from types import SimpleNamespace

    import liftcli.cli.session as session_cli

    state = SimpleNamespace(chest_n=263.4, armpit_n=-0.3, foot_x_n=42.2, foot_y_n=float("nan"))
    limits = SimpleNamespace(chest_n=480.0, armpit_n=52.0)
    line = session_cli._force_line(SimpleNamespace(state=state, limits=limits))  # type: ignore[arg-type]
    assert line == "chest 263 N (limit 480), armpit 0 N (limit 52), foot x 42 N, y nan N"


@pytest.mark.slow
def test_protective_stop_message_names_reason_and_recording(tmp_path: Path) -> None:
    out = tmp_path / "stop.mcap"
    result = invoke(
        [*BASE, "--duration", "15", "--quiet", "--fault", "chest-spike@5", "--out", str(out)]
    )
    assert result.exit_code == 3
    line = one_error_line(result)
    assert line.startswith("liftcli: error: protective stop at t = 5.00 s: chest force ")
    assert line.endswith(f"recorded to {out}")
    assert "protective stop at t = 5.00 s" in result.stdout


@pytest.mark.slow
def test_logs_info_and_recover(tmp_path: Path) -> None:
    out = tmp_path / "s.mcap"
    assert (
        invoke(
            [*BASE, "--duration", "15", "--quiet", "--fault", "axis-fault:x@4", "--out", str(out)]
        ).exit_code
        == 3
    )
    info = invoke(["logs", "info", str(out)])
    assert info.exit_code == 0, info.stderr
    text = info.stdout
    assert f"{out}: complete, indexed" in text
    assert "profile demo (1740 mm, 70 kg); forces model:" in text
    assert "; model " not in text  # the model's own forces name it once
    assert re.search(r"limits: chest \d+ N, chest floor \d+ N, armpit \d+ N", text), text
    assert "robot mock (in-process); position control at 100 Hz, max speed" in text
    assert "faults: axis-fault:x@4" in text
    assert "outcome: protective-stop at t = " in text and "axis x is" in text
    assert "loop (simulated clock)" in text
    assert "error: protective stop: axis x is" in text

    # A file cut short, as a killed session leaves it.
    cut = tmp_path / "cut.mcap"
    data = out.read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    info = invoke(["logs", "info", str(cut)])
    assert info.exit_code == 0
    assert "TRUNCATED" in info.stdout and f"liftcli logs recover {cut}" in info.stdout
    rec = invoke(["logs", "recover", str(cut), "--out", str(tmp_path / "fixed.mcap")])
    assert rec.exit_code == 0, rec.stderr
    assert "was truncated" in rec.stdout and "kept " in rec.stdout
    assert "complete, indexed" in invoke(["logs", "info", str(tmp_path / "fixed.mcap")]).stdout
    again = invoke(["logs", "recover", str(cut), "--out", str(tmp_path / "fixed.mcap")])
    assert again.exit_code == 2
    assert "already exists" in one_error_line(again)


def test_logs_refuse_what_is_not_a_recording(tmp_path: Path) -> None:
    bogus = tmp_path / "bogus.mcap"
    bogus.write_text("not a recording")
    for cmd in (
        ["logs", "info", str(bogus)],
        ["logs", "recover", str(bogus)],
        ["logs", "info", str(tmp_path / "missing.mcap")],
    ):
        result = invoke(cmd)
        assert result.exit_code == 2
        one_error_line(result)


def test_logs_info_on_a_recording_without_its_end(tmp_path: Path) -> None:
    path = tmp_path / "open.mcap"
    rec = SessionRecorder(path, scene=scene_from_recording)
    rec.begin(1_700_000_000_000_000_000, {"profile_id": "demo"})
    rec.state(0, RobotState(1, 0.0, 0.5, 1.2, 0.4, 0, 0, 0, 260, 15, 5, 80, 7), True)
    rec.flush(0)
    result = invoke(["logs", "info", str(path)])
    rec.finish({"outcome": "completed"})
    assert result.exit_code == 0
    assert "outcome: unknown" in result.stdout


@pytest.mark.subprocess
def test_the_command_modules_import_nothing_heavy() -> None:
    code = (
        "import sys; import liftcli.cli.session, liftcli.cli.logs; "
        "heavy = [m for m in ('numpy', 'mcap', 'google.protobuf', 'scipy', 'torch') "
        "if m in sys.modules]; print(heavy)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


@pytest.mark.parametrize(("offset_rad", "shown"), [(math.nan, False), (0.0175, True)])
def test_the_compliant_offset_is_shown_under_compliant_control_only(
    offset_rad: float, shown: bool
) -> None:
    """Under position control the panel said "compliant offset +0.0 deg" all lift long."""
    from types import SimpleNamespace

    from liftcli.cli.session import _LiveDisplay
    from liftcli.session.result import Snapshot

    state = SimpleNamespace(chest_n=200.0, armpit_n=10.0, foot_x_n=40.0, foot_y_n=300.0)
    limits = SimpleNamespace(chest_n=480.0, armpit_n=52.0, chest_floor_n=71.0)
    snap = Snapshot(5.0, 26.0, "rising (C1-C2)", state, limits, 210.0, offset_rad, False)  # type: ignore[arg-type]
    text = _LiveDisplay._render(snap).plain
    assert "predicted chest 210 N" in text
    assert ("compliant offset +1.0 deg" in text) is shown
    # the chest's floor beside its limit (a stop below it was a surprise on the panel)
    rows = {line.split()[0]: line.split() for line in text.splitlines() if line.strip()}
    assert rows["force"][-2:] == ["limit", "floor"]
    assert rows["chest"][1:4] == ["200", "480", "71"] and rows["armpit"][1:4] == ["10", "52", "-"]


@pytest.mark.parametrize("what", ["lift", "lowering"])
def test_the_panel_names_the_approach_before_the_transfer_only(what: str) -> None:
    """A lowering's panel said "the lift starts at t = 0" while the person sat back, after
    the lowering had ended."""
    from types import SimpleNamespace

    from liftcli.cli.session import _LiveDisplay
    from liftcli.session.result import Snapshot

    state = SimpleNamespace(chest_n=20.0, armpit_n=1.0, foot_x_n=4.0, foot_y_n=30.0)
    limits = SimpleNamespace(chest_n=60.0, armpit_n=40.0, chest_floor_n=0.0)
    nan = math.nan
    before = Snapshot(-9.0, 26.0, "approach: contact search", state, limits, nan, nan, False)  # type: ignore[arg-type]
    after = Snapshot(27.0, 26.0, "sitting back", state, limits, nan, nan, False)  # type: ignore[arg-type]
    said = f"approach: slow, limited, monitored; the {what} starts at t = 0"
    assert _LiveDisplay._render(before, what).plain.rstrip().endswith(said)
    assert "approach" not in _LiveDisplay._render(after, what).plain
    # at 50 columns every line of the panel fits (the bars wrapped onto lines of their own)
    narrow = _LiveDisplay._render(before, what, 50).plain.splitlines()
    assert max(len(line) for line in narrow[:7]) <= 50, narrow


def test_a_question_on_a_terminal_folds_at_words(monkeypatch: pytest.MonkeyPatch) -> None:
    """The comfort questions were cut mid-word at 100 columns ("noth|ing"); in a pipe a
    question stays one line."""
    import os

    import liftcli.cli.common as common

    prompt = (
        "  Chest: where was the force not right? (2 or C1-C2,C3-C4; all; Enter: right throughout): "
    )
    monkeypatch.setattr(common.sys.stderr, "isatty", lambda: True, raising=False)
    monkeypatch.setattr(common.sys.stderr, "fileno", lambda: 2, raising=False)
    monkeypatch.setattr(common.os, "get_terminal_size", lambda fd: os.terminal_size((40, 20)))
    folded = common.fold_for_stderr(prompt)
    lines = folded.split("\n")
    assert len(lines) > 1 and all(len(line) <= 40 for line in lines), lines
    assert " ".join(folded.split()) == " ".join(prompt.split())  # no word cut, none lost
    assert folded.endswith(": ") and lines[1].startswith("    ")
    # its own line breaks kept; a command to copy never folded
    said = "\ncomfort: not recorded (no answer); rate it later: liftcli review rate a.mcap"
    assert common.fold_for_stderr(said) == said
    monkeypatch.setattr(common.os, "get_terminal_size", lambda fd: os.terminal_size((1, 20)))
    assert common.fold_for_stderr(prompt).split("\n")[0] == prompt[:19].rstrip()
    monkeypatch.setattr(common.sys.stderr, "isatty", lambda: False, raising=False)
    assert common.fold_for_stderr(prompt) == prompt


def test_a_reports_line_on_a_terminal_wraps_at_words(monkeypatch: pytest.MonkeyPatch) -> None:
    """The closing lines of a session were cut mid-word by the terminal ("0 over|runs");
    piped, a line stays one line."""
    from rich.console import Console

    import liftcli.cli.common as common

    line = "loop (realtime clock): 4132 cycles, jitter p99 0.013 ms, 0 overruns; work 1.2 ms mean"
    buf = io.StringIO()
    terminal = Console(file=buf, force_terminal=True, width=40, color_system=None)
    monkeypatch.setattr(common, "out_console", lambda: terminal)
    common.say(line)
    shown = buf.getvalue().splitlines()
    assert len(shown) > 1 and all(len(row) <= 40 for row in shown)
    assert " ".join(row.strip() for row in shown) == line  # every break at a space
    piped = Console(file=io.StringIO(), force_terminal=False, width=40)
    monkeypatch.setattr(common, "out_console", lambda: piped)
    result = CliRunner().invoke(typer_app_printing(common.say, line))
    assert result.stdout == line + "\n"


def typer_app_printing(say: Any, line: str) -> Any:
    import typer

    app = typer.Typer()

    @app.command()
    def main() -> None:
        say(line)

    return app
