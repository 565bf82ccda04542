"""End-to-end sessions: real runs of ``liftcli session run`` against the mock robot.

Each fault kind, Ctrl-C and SIGTERM end in a protective stop: exit 3, the reason recorded,
a smooth deceleration, a complete recording. A SIGKILLed session's file is recovered with at
most 100 ms of samples lost. Faulted runs use ``--speed max`` in-process; signals need a real
process running in real time (kept short: a 10 s lift, signalled after about a second).
"""

from __future__ import annotations

import itertools
import math
import os
import select
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
from conftest import BUNDLED_PROFILES, EXAMPLES, REPO
from typer.testing import CliRunner

from liftcli.cli.app import app
from liftcli.recording import schemas
from liftcli.recording.mcapio import scan
from liftcli.recording.reader import decoded, read_info
from liftcli.robot.interface import Flag
from liftcli.robotconfig import load_robot_config

FORCES = EXAMPLES / "forces" / "subject3.csv"
ROBOT = load_robot_config()
BASE = [
    "session",
    "run",
    "demo",
    "--robot",
    "mock",
    "--forces",
    str(FORCES),
    "--profiles-dir",
    str(BUNDLED_PROFILES),
]


def invoke(args: list[str]) -> Any:
    return CliRunner().invoke(app, args)


def states_of(path: Path) -> list[Any]:
    return [m for _, m in decoded(scan(path), schemas.TOPIC_STATE)]


def assert_smooth(
    velocities: list[tuple[float, float, float, float]], fraction: float = 1.0
) -> None:
    """(t, vx, vy, valpha) samples: no jump in velocity, every change within the axis's
    acceleration limit, and at rest at the end."""
    for j, axis in enumerate((ROBOT.x, ROBOT.y, ROBOT.alpha), start=1):
        for a, b in itertools.pairwise(velocities):
            dt = b[0] - a[0]
            if dt <= 0:
                continue
            assert abs(b[j] - a[j]) <= fraction * axis.max_accel * dt * (1 + 1e-6) + 1e-12, (
                f"axis {axis.name}: velocity jumps {a[j]:.4f} -> {b[j]:.4f} between "
                f"t = {a[0]:.3f} and {b[0]:.3f} s"
            )
        assert velocities[-1][j] == 0.0


def assert_stopped_recording(path: Path, code: str) -> dict[str, str]:
    found = scan(path)
    assert found.complete, found.problem
    info = read_info(path)
    assert info.end["outcome"] == "protective-stop"
    assert info.end["reason_code"] == code
    assert any(e.message.startswith("protective stop: ") for e in info.events)
    assert info.events[-1].message.startswith("end: protective-stop")
    return info.end


def assert_one_error_line(result: Any, start: str) -> None:
    lines = [ln for ln in result.stderr.splitlines() if ln.startswith("liftcli: error:")]
    assert len(lines) == 1 and lines[0].startswith(start), result.stderr


# -- a complete lift ------------------------------------------------------------------------


def test_the_readme_command_records_a_complete_lift(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """README: ``liftcli session run demo --robot mock --forces examples/forces/subject3.csv``
    from the repository root (here a copy of it), at --speed max to keep the suite fast."""
    (tmp_path / "examples" / "forces").mkdir(parents=True)
    shutil.copy(FORCES, tmp_path / "examples" / "forces" / "subject3.csv")
    shutil.copytree(BUNDLED_PROFILES, tmp_path / "profiles")
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("LIFTCLI_PROFILES", raising=False)
    result = invoke(
        [
            "session",
            "run",
            "demo",
            "--robot",
            "mock",
            "--forces",
            "examples/forces/subject3.csv",
            "--speed",
            "max",
        ]
    )
    assert result.exit_code == 0, result.stderr
    files = list((tmp_path / "logs" / "demo").glob("*.mcap"))
    assert len(files) == 1
    assert files[0].name.endswith(".mcap") and "Z-" in files[0].name  # <UTC time>-<id>
    info = read_info(files[0])
    assert info.complete and info.end["outcome"] == "completed"
    assert info.counts["/setpoint"] == 2601 + 30
    assert "completed: demo, 26 s lift" in result.stdout
    states = states_of(files[0])
    assert not any(s.flags & int(Flag.POSE_INFEASIBLE) for s in states)
    assert max(s.chest_n for s in states) < float(info.session_json("safety_limits")["chest_n"])
    # A second run never overwrites the first.
    assert (
        invoke(
            [
                "session",
                "run",
                "demo",
                "--robot",
                "mock",
                "--forces",
                "examples/forces/subject3.csv",
                "--speed",
                "max",
                "--quiet",
            ]
        ).exit_code
        == 0
    )
    assert len(list((tmp_path / "logs" / "demo").glob("*.mcap"))) == 2


def test_a_compliant_lift_records_its_bounded_corrections(tmp_path: Path) -> None:
    out = tmp_path / "compliant.mcap"
    result = invoke(
        [
            *BASE,
            "--speed",
            "max",
            "--control",
            "compliant",
            "--duration",
            "13",
            "--quiet",
            "--out",
            str(out),
        ]
    )
    assert result.exit_code == 0, result.stderr
    offsets = [m.alpha_offset_deg for _, m in decoded(scan(out), schemas.TOPIC_SETPOINT)]
    assert max(abs(o) for o in offsets) > 0.1
    assert max(abs(o) for o in offsets) <= 5.0 + 1e-9
    assert read_info(out).session["control_mode"] == "compliant"


# -- faults -----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("fault", "code", "stop_near_s"),
    [
        ("chest-spike:400@4", "chest-force", 4.00),
        ("sensor-freeze@4", "stale-sensors", 4.02),  # the third cycle without a fresh sample
        ("axis-fault:y@3", "tracking-error", None),
        ("io-error@4", "io-error", None),
    ],
)
def test_each_fault_ends_in_a_smooth_protective_stop(
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    fault: str,
    code: str,
    stop_near_s: float | None,
) -> None:
    import liftcli.robot.factory as factory

    truth: list[tuple[float, float, float, float]] = []  # the simulation's own velocities
    original = factory.make_robot

    def watched(req: Any) -> Any:
        robot = original(req)
        read = robot.read_state

        def read_state() -> Any:
            state = read()
            truth.append((req.clock_s(), *robot.true_velocity()))
            return state

        robot.read_state = read_state
        return robot

    monkeypatch.setattr(factory, "make_robot", watched)
    out = tmp_path / "fault.mcap"
    result = invoke(
        [
            *BASE,
            "--speed",
            "max",
            "--duration",
            "10",
            "--quiet",
            "--fault",
            fault,
            "--out",
            str(out),
        ]
    )
    assert result.exit_code == 3, result.stderr
    assert_one_error_line(result, "liftcli: error: protective stop at t = ")
    end = assert_stopped_recording(out, code)
    stopped = float(end["stopped_at_s"])
    if stop_near_s is not None:
        assert stopped == pytest.approx(stop_near_s, abs=1e-6)
    assert 2.5 < stopped < 5.0
    assert_smooth(truth)
    # The stop itself, as recorded: held at rest, and every recorded sample accounted for.
    states = states_of(out)
    assert states[-1].flags & int(Flag.HELD) or code == "stale-sensors"
    assert all(b.t_s >= a.t_s for a, b in itertools.pairwise(states))
    if code != "stale-sensors":
        assert_smooth([(s.t_s, s.vx_m_s, s.vy_m_s, math.radians(s.valpha_deg_s)) for s in states])
    if code == "io-error":
        assert "rebuilt" in result.stdout
        assert read_info(out).end["recording_failure"].startswith("No space left on device")


def test_a_link_that_fails_mid_lift_is_a_protective_stop(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import liftcli.robot.factory as factory
    from liftcli.errors import LinkError

    original = factory.make_robot

    def failing(req: Any) -> Any:
        robot = original(req)
        read = robot.read_state

        def read_state() -> Any:
            if req.clock_s() >= 3.0:
                raise LinkError("no frame from the robot for 50 ms")
            return read()

        robot.read_state = read_state
        return robot

    monkeypatch.setattr(factory, "make_robot", failing)
    out = tmp_path / "link.mcap"
    result = invoke([*BASE, "--speed", "max", "--duration", "10", "--quiet", "--out", str(out)])
    assert result.exit_code == 3, result.stderr
    assert_one_error_line(result, "liftcli: error: protective stop at t = 3.00 s: the robot ")
    assert_stopped_recording(out, "robot-error")
    assert any(
        "no state from the robot during the stop" in e.message for e in read_info(out).events
    )


def test_a_plan_with_an_implausible_posture_is_refused_unless_allowed(tmp_path: Path) -> None:
    args = [
        "session",
        "run",
        "subject1",
        "--robot",
        "mock",
        "--forces",
        str(EXAMPLES / "forces" / "subject1.csv"),
        "--profiles-dir",
        str(BUNDLED_PROFILES),
        "--speed",
        "max",
        "--quiet",
    ]
    refused = invoke([*args, "--out", str(tmp_path / "no.mcap")])
    assert refused.exit_code == 2
    assert_one_error_line(refused, "liftcli: error: posture 0: knee flexion")
    assert "--allow-implausible" in refused.stderr
    assert not (tmp_path / "no.mcap").exists()  # nothing moved, nothing written
    allowed = invoke([*args, "--allow-implausible", "--out", str(tmp_path / "yes.mcap")])
    assert allowed.exit_code == 0, allowed.stderr
    warnings = [e for e in read_info(tmp_path / "yes.mcap").events if e.level == "warning"]
    assert any("allowed with --allow-implausible" in e.message for e in warnings)


# -- signals: a real process in real time ---------------------------------------------------------


def _spawn(out: Path) -> subprocess.Popen[str]:
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    return subprocess.Popen(
        [sys.executable, "-m", "liftcli", *BASE, "--duration", "10", "--quiet", "--out", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        cwd=REPO,
    )


def _wait_for_start(proc: subprocess.Popen[str], timeout_s: float = 30.0) -> None:
    assert proc.stdout is not None
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        ready, _, _ = select.select([proc.stdout], [], [], 0.1)
        if ready:
            line = proc.stdout.readline()
            if "start:" in line:
                return
            if not line and proc.poll() is not None:
                break
    proc.kill()
    raise AssertionError(f"the session did not start: {proc.stderr.read() if proc.stderr else ''}")


@pytest.mark.parametrize(("sig", "name"), [(signal.SIGINT, "Ctrl-C"), (signal.SIGTERM, "SIGTERM")])
def test_an_operator_abort_is_a_protective_stop(tmp_path: Path, sig: int, name: str) -> None:
    out = tmp_path / "abort.mcap"
    proc = _spawn(out)
    _wait_for_start(proc)
    time.sleep(0.8)
    proc.send_signal(sig)
    _, stderr = proc.communicate(timeout=30)
    assert proc.returncode == 3, stderr
    assert f"operator abort ({name})" in stderr
    end = assert_stopped_recording(out, "operator-abort")
    assert float(end["stopped_at_s"]) > 0.5
    assert end["clock"] == "realtime"
    states = states_of(out)
    assert states[-1].flags & int(Flag.HELD)
    assert_smooth([(s.t_s, s.vx_m_s, s.vy_m_s, math.radians(s.valpha_deg_s)) for s in states])


def test_a_killed_session_is_recovered_with_at_most_100_ms_lost(tmp_path: Path) -> None:
    out = tmp_path / "killed.mcap"
    proc = _spawn(out)
    _wait_for_start(proc)
    time.sleep(1.0)
    killed_ns = time.time_ns()
    proc.send_signal(signal.SIGKILL)
    proc.communicate(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    assert not scan(out).complete
    result = invoke(["logs", "recover", str(out)])
    assert result.exit_code == 0, result.stderr
    recovered = out.with_name("killed.recovered.mcap")
    assert f"wrote {recovered}" in result.stdout
    found = scan(recovered)
    assert found.complete
    state_times = [m.log_time_ns for m in found.messages if m.topic == "/state"]
    lost_ms = (killed_ns - state_times[-1]) * 1e-6
    assert 0.0 <= lost_ms <= 100.0, f"{lost_ms:.1f} ms of samples lost"
    # Nothing missing before that: one /state per 10 ms cycle from the start.
    span_ms = (state_times[-1] - state_times[0]) * 1e-6
    assert len(state_times) == pytest.approx(span_ms / 10.0 + 1, abs=2)
    info = read_info(recovered)
    assert info.end["outcome"] == "interrupted" and info.recovery["source_complete"] == "false"
