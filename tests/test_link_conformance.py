"""``liftcli robot conformance`` against the emulator (CI runs it): every clause passes on a
sound robot, and a robot that breaks a clause fails it by name, exit 2, one line.

Issue 18: conformance never clears a fault it did not latch (a robot holding one is refused
before anything is sent but the handshake), and a robot that cannot run a session cannot
pass: it must take a session's PLAN, follow a short move and come to rest, and neither take
nor follow a SETPOINT after a STOP.
"""

from __future__ import annotations

import dataclasses
import json
import time
from collections.abc import Callable, Iterator
from typing import Any

import pytest
from conftest import BUNDLED_PROFILES
from hostile_robot import Rewrite, kill_a_lift, on_answer_to, on_every_state
from typer.testing import CliRunner

from liftcli.cli.app import app
from liftcli.link import protocol as p
from liftcli.link.client import LinkRobot
from liftcli.link.conformance import ConformanceRefused, run_conformance
from liftcli.link.emulator import (
    BackgroundEmulator,
    EndpointFactory,
    RobotEndpoint,
    mock_endpoint_factory,
)
from liftcli.pipeline import plan
from liftcli.robot.interface import Flag
from liftcli.robot.interface import Setpoint as RobotSetpoint

# Every test here is real time, marked `slow` and `realtime` one by one: conformance (and the
# CLI's `robot conformance`) opens its own port and paces its clauses on the wall clock (about
# 2 s a run), so it runs against the emulator on a socket. It has no hook for a simulated line
# (a port opener and a clock to run on); with one, all but the CLI's tests could run on it.

CLAUSES = (
    "no-session", "vectors", "handshake", "one-answer-each", "corrupt-dropped",
    "setpoint-disabled", "unsupported", "plan", "tare", "tare-copy", "enable", "tare-enabled",
    "setpoint", "motion", "watchdog-fed", "watchdog-not-early", "watchdog", "setpoint-latched",
    "disable-stopped", "tare-latched", "enable-clears", "stop", "stop-holds",
    "setpoint-after-stop", "enable-after-stop", "disable", "stop-before-hello",
)  # fmt: skip


@pytest.fixture(scope="module")
def demo() -> Any:
    return plan("demo", profiles_folder=BUNDLED_PROFILES)


@pytest.fixture
def make(demo: Any) -> EndpointFactory:
    # Powered up at home, nobody on the holder: as conformance is run.
    return mock_endpoint_factory(demo)


@pytest.fixture
def emulator(make: EndpointFactory) -> Iterator[BackgroundEmulator]:
    with BackgroundEmulator(make) as emu:
        yield emu


def failed(report: Any) -> list[str]:
    return [c.name for c in report.failed()]


def endpoints(make: EndpointFactory, kind: type[RobotEndpoint]) -> Callable[[], RobotEndpoint]:
    """``make``'s endpoints (its one machine), of the misbehaving subclass ``kind``."""

    def endpoint() -> RobotEndpoint:
        return kind(
            make._make_robot,
            make.robot_config,
            machine=make.machine,
            tare_max_load_n=make.tare_max_load_n,
        )

    return endpoint


def rewritten(make: EndpointFactory, rewrite: Rewrite) -> BackgroundEmulator:
    """The emulator (the whole server: it counts corrupt frames, as tests/hostile_robot.py's
    robot does not) with every answer passed through one of hostile_robot's rewrites."""

    class Rewriting(RobotEndpoint):
        def on_frame(self, frame: p.Frame) -> tuple[p.Message, int] | None:
            answer = super().on_frame(frame)
            if answer is None:
                return None
            out = rewrite(frame, answer[0])
            assert out is not None and not isinstance(out, bytes), "answers only, doctored"
            return out, answer[1]

    return BackgroundEmulator(endpoints(make, Rewriting))


def first_state(url: str) -> p.State:
    """The robot's mode and fault as a new session sees them (HELLO, one HEARTBEAT)."""
    robot = LinkRobot(url)
    try:
        robot.connect()
        assert robot.wire_state is not None
        return robot.wire_state
    finally:
        robot.close()


@pytest.mark.slow
@pytest.mark.realtime
def test_the_emulator_passes_every_clause(
    emulator: BackgroundEmulator, make: EndpointFactory
) -> None:
    started = time.monotonic()
    report = run_conformance(emulator.socket_url)
    took_s = time.monotonic() - started
    assert [c.name for c in report.clauses] == list(CLAUSES)
    assert report.ok, [c for c in report.clauses if not c.ok]
    watchdog = next(c for c in report.clauses if c.name == "watchdog")
    assert "fault WATCHDOG" in watchdog.detail
    assert make.machine.received.get("PLAN") == 1  # a session's PLAN, answered OK
    assert took_s < 5.0, took_s
    # §13: it leaves the robot disabled, the HOST_STOP of its last clause cleared by itself.
    state = first_state(emulator.socket_url)
    assert (state.mode, state.fault) == (p.Mode.DISABLED, p.Fault.NONE)


@pytest.mark.slow
@pytest.mark.realtime
def test_conformance_command_prints_a_line_per_clause_and_exits_0(
    emulator: BackgroundEmulator,
) -> None:
    result = CliRunner().invoke(app, ["robot", "conformance", "--port", emulator.socket_url])
    assert result.exit_code == 0, result.output
    lines = result.stdout.splitlines()
    assert sum(line.startswith("PASS  ") for line in lines) == len(CLAUSES)
    assert lines[-1] == f"{len(CLAUSES)} of {len(CLAUSES)} clauses pass"


@pytest.mark.slow
@pytest.mark.realtime
def test_conformance_json(emulator: BackgroundEmulator) -> None:
    result = CliRunner().invoke(
        app, ["robot", "conformance", "--port", emulator.socket_url, "--json"]
    )
    assert result.exit_code == 0
    doc = json.loads(result.stdout)
    assert doc["ok"] is True and doc["protocol"] == "2.0" and doc["failed"] == 0
    assert [c["clause"] for c in doc["clauses"]] == list(CLAUSES)


@pytest.mark.slow
@pytest.mark.realtime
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


@pytest.mark.slow
@pytest.mark.realtime
def test_no_robot_on_the_port_fails_in_one_line() -> None:
    result = CliRunner().invoke(app, ["robot", "conformance", "--port", "socket://127.0.0.1:9"])
    assert result.exit_code == 2
    assert len(result.stderr.strip().splitlines()) == 1


# -- issue 18, finding 2: a fault latched before conformance is never cleared by it ----------


@pytest.mark.slow
@pytest.mark.realtime
def test_conformance_refuses_a_robot_with_a_latched_fault_and_leaves_it_latched(
    emulator: BackgroundEmulator, make: EndpointFactory
) -> None:
    kill_a_lift(emulator.socket_url, make)
    sent = dict(make.machine.received)
    result = CliRunner().invoke(app, ["robot", "conformance", "--port", emulator.socket_url])
    assert result.exit_code == 2, result.output
    [line] = result.stderr.strip().splitlines()
    assert line.startswith(f"liftcli: error: {emulator.socket_url}: robot conformance not started")
    assert "fault watchdog latched" in line and "may still be on the holder" in line
    assert "interactive `liftcli session run`" in line
    assert result.stdout == ""
    # Nothing but the handshake and HEARTBEATs reached the robot, and the fault stands.
    new = {k: v - sent.get(k, 0) for k, v in make.machine.received.items() if v != sent.get(k)}
    assert set(new) <= {"HELLO", "HEARTBEAT"}, new
    state = first_state(emulator.socket_url)
    assert (state.mode, state.fault) == (p.Mode.STOPPED, p.Fault.WATCHDOG)
    with pytest.raises(ConformanceRefused):  # the core says so too, with no report
        run_conformance(emulator.socket_url)


@pytest.mark.slow
@pytest.mark.realtime
def test_conformance_sends_no_enable_over_a_fault_it_did_not_latch(make: EndpointFactory) -> None:
    # The robot's own emergency stop where the watchdog clause expects WATCHDOG: enable-clears
    # is not sent (ENABLE would clear it), and the run ends there.
    def estop(request: p.Frame, answer: p.Message) -> p.Message | bytes | None:
        if isinstance(answer, p.State) and answer.fault == p.Fault.WATCHDOG:
            return dataclasses.replace(answer, fault=int(p.Fault.EMERGENCY_STOP))
        return answer

    with rewritten(make, estop) as emu:
        report = run_conformance(emu.socket_url)
    assert failed(report) == ["watchdog", "enable-clears"]
    assert report.clauses[-1].name == "enable-clears"
    assert "not sent: the robot reports fault emergency-stop latched" in report.clauses[-1].detail
    assert make.machine.received.get("ENABLE") == 1  # the enable clause's, before the stop
    assert make.machine.fault == p.Fault.WATCHDOG  # (the emulator's own, behind the rewrite)


# -- issue 18, finding 9: a robot that cannot run a session cannot pass -----------------------


@pytest.mark.slow
@pytest.mark.realtime
def test_a_robot_answering_plan_unsupported_fails_the_plan_clause(make: EndpointFactory) -> None:
    unsupported = on_answer_to(p.MsgType.PLAN, ack_result=int(p.Ack.UNSUPPORTED))
    with rewritten(make, unsupported) as emu:
        report = run_conformance(emu.socket_url)
    assert failed(report) == ["plan"]
    [clause] = report.failed()
    assert "answered UNSUPPORTED" in clause.detail and "expected OK" in clause.detail


@pytest.mark.slow
@pytest.mark.realtime
def test_a_robot_that_does_not_move_fails_the_motion_clause(
    demo: Any, make: EndpointFactory
) -> None:
    # Every state reports the holder at home, at rest, whatever it is sent.
    home = demo.robot.home
    still = on_every_state(
        x_m=home.x_m, y_m=home.y_m, alpha_rad=home.alpha_rad, vx_m_s=0.0, vy_m_s=0.0,
        valpha_rad_s=0.0,
    )  # fmt: skip
    with rewritten(make, still) as emu:
        report = run_conformance(emu.socket_url)
    assert failed(report) == ["motion"]
    [clause] = report.failed()
    assert "x did not follow" in clause.detail and "not at the target" in clause.detail
    assert "reported velocity peaked at +0.0 mm/s" in clause.detail


class _FollowsAfterStop(RobotEndpoint):
    """Answers a SETPOINT after a STOP as it must (FAULT_LATCHED, mode STOPPED, HOST_STOP) and
    follows it anyway: the lie the answer codes alone cannot catch."""

    after_stop = False

    def _apply(self, msg: p.Message) -> p.Ack:
        robot = self.robot
        assert robot is not None
        if isinstance(msg, p.Stop):
            self.after_stop = True
        elif isinstance(msg, p.Enable):
            self.after_stop = False
        elif isinstance(msg, p.Setpoint) and self.after_stop:
            if not robot.read_state().flags & Flag.ENABLED:
                robot.enable()  # the mock's own: out of its hold, and follows
            t_s = msg.session_t_us * 1e-6
            robot.command(RobotSetpoint(t_s, msg.x_m, msg.y_m, msg.alpha_rad))
            return p.Ack.FAULT_LATCHED
        return super()._apply(msg)

    def _state(self, ack_seq: int, ack: p.Ack) -> tuple[p.State, int]:
        state, t_us = super()._state(ack_seq, ack)
        if self.after_stop:
            state = dataclasses.replace(state, mode=p.Mode.STOPPED, fault=int(p.Fault.HOST_STOP))
        return state, t_us


@pytest.mark.slow
@pytest.mark.realtime
def test_a_robot_that_follows_a_setpoint_after_stop_fails(make: EndpointFactory) -> None:
    with BackgroundEmulator(endpoints(make, _FollowsAfterStop)) as emu:
        report = run_conformance(emu.socket_url)
    assert failed(report) == ["setpoint-after-stop"]
    [clause] = report.failed()
    assert "x moved" in clause.detail and "toward them" in clause.detail


@pytest.mark.slow
@pytest.mark.realtime
def test_a_robot_that_takes_a_setpoint_after_stop_fails(make: EndpointFactory) -> None:
    # Answers OK where the protocol says FAULT_LATCHED (the honest robot behind it still holds).
    stopped = False

    def ok_after_stop(request: p.Frame, answer: p.Message) -> p.Message | bytes | None:
        nonlocal stopped
        kind = request.message
        stopped = (stopped or isinstance(kind, p.Stop)) and not isinstance(kind, p.Enable)
        if stopped and isinstance(kind, p.Setpoint) and isinstance(answer, p.State):
            return dataclasses.replace(answer, ack_result=int(p.Ack.OK))
        return answer

    with rewritten(make, ok_after_stop) as emu:
        report = run_conformance(emu.socket_url)
    assert failed(report) == ["setpoint-after-stop"]
    assert "SETPOINT 1 answered OK" in report.failed()[0].detail
