"""``liftcli robot conformance`` against the emulator (CI runs it): every clause passes on a
sound robot, and a robot that breaks a clause fails it by name, exit 2, one line.

Issue 18: conformance never clears a fault it did not latch (a robot holding one is refused
before anything is sent but the handshake), and a robot that cannot run a session cannot
pass: it must take a session's PLAN, follow a short move and come to rest, and neither take
nor follow a SETPOINT after a STOP.

Issue 20: conformance is given its clock and its port, so all but one test run over the
simulated serial line in simulated time (``tests/simline.py``; a run takes about 0.1 s of CPU
for 2.2 s of simulated time, the same report every run). One run stays on the emulator's
socket in real time (``realtime``): the wire's proof, through the CLI as a firmware team runs it.
"""

from __future__ import annotations

import dataclasses
import json
import time
from typing import Any

import pytest
from conftest import BUNDLED_PROFILES
from hostile_robot import Rewrite, on_answer_to, on_every_state
from simline import NoWallClock, conform, endpoints_of, first_state, install, kill_a_lift
from typer.testing import CliRunner

import liftcli.link.conformance as conformance
from liftcli.cli.app import app
from liftcli.link import protocol as p
from liftcli.link.client import LinkRobot
from liftcli.link.conformance import ConformanceRefused, EmulatorLine
from liftcli.link.emulator import (
    BackgroundEmulator,
    EndpointFactory,
    RobotEndpoint,
    mock_endpoint_factory,
    parse_emulator_faults,
)
from liftcli.link.virtual import VIRTUAL_URL
from liftcli.pipeline import plan
from liftcli.robot.interface import Flag
from liftcli.robot.interface import Setpoint as RobotSetpoint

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
def line(make: EndpointFactory) -> EmulatorLine:
    return EmulatorLine(make)


def failed(report: Any) -> list[str]:
    return [c.name for c in report.failed()]


def rewritten(make: EndpointFactory, rewrite: Rewrite) -> EmulatorLine:
    """The emulator on the simulated line (the whole conversation: it counts corrupt frames)
    with every answer passed through one of hostile_robot's rewrites."""

    class Rewriting(RobotEndpoint):
        def on_frame(self, frame: p.Frame) -> tuple[p.Message, int] | None:
            answer = super().on_frame(frame)
            if answer is None:
                return None
            out = rewrite(frame, answer[0])
            assert out is not None and not isinstance(out, bytes), "answers only, doctored"
            return out, answer[1]

    return EmulatorLine(endpoints_of(make, Rewriting))


def test_the_emulator_passes_every_clause_in_simulated_time(
    line: EmulatorLine, make: EndpointFactory, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(conformance, "time", NoWallClock())  # nothing but the given clock
    report = conform(line)
    assert [c.name for c in report.clauses] == list(CLAUSES)
    assert report.ok, [c for c in report.clauses if not c.ok]
    assert report.port == VIRTUAL_URL
    watchdog = next(c for c in report.clauses if c.name == "watchdog")
    assert "fault WATCHDOG" in watchdog.detail
    assert make.machine.received.get("PLAN") == 1  # a session's PLAN, answered OK
    # Its waits passed in simulated time: a run's 2.2 s (the move, the watchdog's silences).
    assert 1.5 < line.sim.now_s() < 5.0, line.sim.now_s()
    # Two connections (the last clause's is new), both closed by the host.
    assert len(line.links) == 2 and not any(link.open for link in line.links)
    # §13: it leaves the robot disabled, the HOST_STOP of its last clause cleared by itself.
    state = first_state(line)
    assert (state.mode, state.fault) == (p.Mode.DISABLED, p.Fault.NONE)


def test_a_run_in_simulated_time_is_the_same_every_time(demo: Any) -> None:
    # Seeded frame loss, so that the run is not all passes: the same seed, the same report,
    # to the clause, the detail and the simulated nanosecond.
    def run(seed: int) -> tuple[dict[str, object], int, dict[str, int]]:
        link_faults, mock_faults = parse_emulator_faults(["drop:0.05"])
        make = mock_endpoint_factory(demo, mock_faults, seed)
        line = EmulatorLine(make, faults=link_faults, seed=seed)
        report = conform(line)
        return report.to_dict(), line.sim.now_ns(), dict(make.machine.received)

    first = run(7)
    assert first[0]["ok"] is False and first[0]["failed"], first[0]  # the loss shows
    assert run(7) == first
    assert run(8) != first  # another seed, another schedule of losses


def test_a_slow_tare_fails_the_tare_clause_and_no_other(demo: Any) -> None:
    # The emulator's `--fault slow-tare:0.3`: a TARE answered after 300 ms, where a robot has
    # 50 ms (conformance waits 200). Its copy, sent after, is answered: tare-copy holds.
    link_faults, _ = parse_emulator_faults(["slow-tare:0.3"])
    line = EmulatorLine(mock_endpoint_factory(demo), faults=link_faults)
    report = conform(line)
    assert failed(report) == ["tare"]
    [clause] = report.failed()
    assert clause.detail == (
        "TARE while DISABLED, unloaded: no answer (expected OK, mode DISABLED)"
    )
    assert [c.name for c in report.clauses] == list(CLAUSES)  # the rest ran, and held


def test_the_cli_runs_it_on_the_emulator_in_simulated_time() -> None:
    # --port sim://emulator: the emulator's robot in this process (nothing installed: the
    # command's own), --json as over a real port.
    started = time.monotonic()
    result = CliRunner().invoke(app, ["robot", "conformance", "--port", VIRTUAL_URL, "--json"])
    took_s = time.monotonic() - started
    assert result.exit_code == 0, result.output
    doc = json.loads(result.stdout)
    assert doc["ok"] is True and doc["protocol"] == "2.0" and doc["failed"] == 0
    assert doc["port"] == VIRTUAL_URL and doc["passed"] == len(CLAUSES)
    assert [c["clause"] for c in doc["clauses"]] == list(CLAUSES)
    assert took_s < 2.0, took_s  # 2.2 s of the robot's time, not waited for


def test_the_cli_names_the_failed_clause_exit_2(demo: Any, monkeypatch: pytest.MonkeyPatch) -> None:
    # An emulator powered up pressed into the seated person's chest refuses the tare, as it
    # must: conformance reports the clauses that need one.
    x, y, a = (float(v) for v in demo.trajectory.evaluate(0.0)[0])
    install(monkeypatch, EmulatorLine(mock_endpoint_factory(demo, power_up=(x + 0.03, y, a))))
    result = CliRunner().invoke(app, ["robot", "conformance", "--port", VIRTUAL_URL])
    assert result.exit_code == 2
    assert "FAIL  tare " in result.stdout and "FAIL  tare-copy " in result.stdout
    assert result.stdout.splitlines()[-1] == f"{len(CLAUSES) - 2} of {len(CLAUSES)} clauses pass"
    err = result.stderr.strip().splitlines()
    assert err == [
        f"liftcli: error: {VIRTUAL_URL}: robot conformance failed: 2 of {len(CLAUSES)} clauses "
        "(tare, tare-copy)"
    ]


def test_another_simulated_address_is_refused_in_one_line() -> None:
    result = CliRunner().invoke(app, ["robot", "conformance", "--port", "sim://emulatr"])
    assert result.exit_code == 2
    assert result.stderr.strip().splitlines() == [
        "liftcli: error: cannot open sim://emulatr: invalid URL, protocol 'sim' not known"
    ]


@pytest.mark.slow
@pytest.mark.realtime
def test_over_the_emulators_socket_in_real_time(make: EndpointFactory) -> None:
    # The wire's proof: a real port (pyserial's socket://), the wall clock's pacing and
    # timeouts, the emulator's TCP server on its own thread; the CLI as a firmware team runs it.
    with BackgroundEmulator(make) as emulator:
        started = time.monotonic()
        args = ["robot", "conformance", "--port", emulator.socket_url]
        result = CliRunner().invoke(app, args)
        took_s = time.monotonic() - started
        assert result.exit_code == 0, result.output
        lines = result.stdout.splitlines()
        assert [line.split()[:2] for line in lines[:-1]] == [["PASS", c] for c in CLAUSES]
        assert lines[-1] == f"{len(CLAUSES)} of {len(CLAUSES)} clauses pass"
        assert took_s < 5.0, took_s
        assert make.machine.received.get("PLAN") == 1
        robot = LinkRobot(emulator.socket_url)
        try:
            robot.connect()
            assert robot.wire_state is not None
            state = robot.wire_state
        finally:
            robot.close()
    assert (state.mode, state.fault) == (p.Mode.DISABLED, p.Fault.NONE)


def test_no_robot_on_the_port_fails_in_one_line() -> None:
    result = CliRunner().invoke(app, ["robot", "conformance", "--port", "socket://127.0.0.1:9"])
    assert result.exit_code == 2
    assert len(result.stderr.strip().splitlines()) == 1


# -- issue 18, finding 2: a fault latched before conformance is never cleared by it ----------


def test_conformance_refuses_a_robot_with_a_latched_fault_and_leaves_it_latched(
    line: EmulatorLine, make: EndpointFactory, monkeypatch: pytest.MonkeyPatch
) -> None:
    kill_a_lift(line)
    sent = dict(make.machine.received)
    install(monkeypatch, line)
    result = CliRunner().invoke(app, ["robot", "conformance", "--port", VIRTUAL_URL])
    assert result.exit_code == 2, result.output
    [err] = result.stderr.strip().splitlines()
    assert err.startswith(f"liftcli: error: {VIRTUAL_URL}: robot conformance not started")
    assert "fault watchdog latched" in err and "may still be on the holder" in err
    assert "interactive `liftcli session run`" in err
    assert result.stdout == ""
    # Nothing but the handshake and HEARTBEATs reached the robot, and the fault stands.
    new = {k: v - sent.get(k, 0) for k, v in make.machine.received.items() if v != sent.get(k)}
    assert set(new) <= {"HELLO", "HEARTBEAT"}, new
    state = first_state(line)
    assert (state.mode, state.fault) == (p.Mode.STOPPED, p.Fault.WATCHDOG)
    with pytest.raises(ConformanceRefused):  # the core says so too, with no report
        conform(line)


def test_conformance_sends_no_enable_over_a_fault_it_did_not_latch(make: EndpointFactory) -> None:
    # The robot's own emergency stop where the watchdog clause expects WATCHDOG: enable-clears
    # is not sent (ENABLE would clear it), and the run ends there.
    def estop(request: p.Frame, answer: p.Message) -> p.Message | bytes | None:
        if isinstance(answer, p.State) and answer.fault == p.Fault.WATCHDOG:
            return dataclasses.replace(answer, fault=int(p.Fault.EMERGENCY_STOP))
        return answer

    report = conform(rewritten(make, estop))
    assert failed(report) == ["watchdog", "enable-clears"]
    assert report.clauses[-1].name == "enable-clears"
    assert "not sent: the robot reports fault emergency-stop latched" in report.clauses[-1].detail
    assert make.machine.received.get("ENABLE") == 1  # the enable clause's, before the stop
    assert make.machine.fault == p.Fault.WATCHDOG  # (the emulator's own, behind the rewrite)


# -- issue 18, finding 9: a robot that cannot run a session cannot pass -----------------------


def test_a_robot_answering_plan_unsupported_fails_the_plan_clause(make: EndpointFactory) -> None:
    unsupported = on_answer_to(p.MsgType.PLAN, ack_result=int(p.Ack.UNSUPPORTED))
    report = conform(rewritten(make, unsupported))
    assert failed(report) == ["plan"]
    [clause] = report.failed()
    assert "answered UNSUPPORTED" in clause.detail and "expected OK, mode DISABLED" in clause.detail


def test_a_robot_that_does_not_move_fails_the_motion_clause(
    demo: Any, make: EndpointFactory
) -> None:
    # Every state reports the holder at home, at rest, whatever it is sent.
    home = demo.robot.home
    still = on_every_state(
        x_m=home.x_m, y_m=home.y_m, alpha_rad=home.alpha_rad, vx_m_s=0.0, vy_m_s=0.0,
        valpha_rad_s=0.0,
    )  # fmt: skip
    report = conform(rewritten(make, still))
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


def test_a_robot_that_follows_a_setpoint_after_stop_fails(make: EndpointFactory) -> None:
    report = conform(EmulatorLine(endpoints_of(make, _FollowsAfterStop)))
    assert failed(report) == ["setpoint-after-stop"]
    [clause] = report.failed()
    assert "x moved" in clause.detail and "toward them" in clause.detail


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

    report = conform(rewritten(make, ok_after_stop))
    assert failed(report) == ["setpoint-after-stop"]
    assert "SETPOINT 1 answered OK" in report.failed()[0].detail
