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
import itertools
import json
import math
import time
from collections.abc import Callable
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
from liftcli.link.conformance import ConformanceRefused, EmulatorLine, run_conformance
from liftcli.link.emulator import (
    BackgroundEmulator,
    EndpointFactory,
    RobotEndpoint,
    mock_endpoint_factory,
    parse_emulator_faults,
)
from liftcli.link.virtual import VIRTUAL_URL, VirtualLink
from liftcli.pipeline import plan
from liftcli.robot.interface import Flag
from liftcli.robot.interface import Setpoint as RobotSetpoint

CLAUSES = (
    "no-session", "vectors", "handshake", "one-answer-each", "corrupt-dropped", "busy",
    "setpoint-disabled", "unsupported", "plan-invalid", "plan", "tare", "tare-copy", "enable",
    "tare-enabled", "plan-enabled", "setpoint", "motion", "watchdog-fed", "watchdog-not-early",
    "watchdog", "setpoint-latched", "disable-stopped", "tare-latched", "plan-latched",
    "enable-clears", "stop", "stop-holds", "setpoint-after-stop", "enable-after-stop", "disable",
    "enable-copy", "disable-copy", "hello-while-moving", "enable-stopping", "disable-stopping",
    "idle-timeout", "handshake-timeout", "stop-before-hello", "left-disabled",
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
    cpu_started = time.process_time()
    report = conform(line)
    cpu_s = time.process_time() - cpu_started
    assert cpu_s < 1.0, cpu_s  # about 0.1 s here
    assert [c.name for c in report.clauses] == list(CLAUSES)
    assert report.ok, [c for c in report.clauses if not c.ok]
    assert report.port == VIRTUAL_URL
    watchdog = next(c for c in report.clauses if c.name == "watchdog")
    assert "fault WATCHDOG" in watchdog.detail
    # PLANs: one it cannot simulate (INVALID), the session's (OK), and the session's again
    # while ENABLED and with a fault latched (both NOT_ALLOWED).
    assert make.machine.received.get("PLAN") == 4
    # Its waits passed in simulated time: a run's 4.7 s (the move, the watchdog's silences,
    # the 2 s timeouts, waited out together).
    assert 4.0 < line.sim.now_s() < 6.0, line.sim.now_s()
    # Five connections: no-session's, the session's (from the vectors on), the one told BUSY,
    # the one left without HELLO, stop-before-hello's. The robot closed three (the session
    # left silent, the one told BUSY, the one without HELLO), the host the other two.
    assert len(line.links) == 5 and not any(link.open for link in line.links)
    assert [link.report.ended for link in line.links] == [
        "the host closed the connection",
        "no valid frame from the host for 2 s: closed as half-open",
        "answered BUSY: another session is running",
        "no HELLO within 2 s",
        "the host closed the connection",
    ]
    # §13 (left-disabled): it leaves the robot disabled, the HOST_STOP of its last clause
    # cleared by itself.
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
    assert doc["ok"] is True and doc["protocol"] == "2.1" and doc["failed"] == 0
    assert doc["port"] == VIRTUAL_URL and doc["passed"] == len(CLAUSES)
    assert [c["clause"] for c in doc["clauses"]] == list(CLAUSES)
    assert took_s < 2.0, took_s  # 4.7 s of the robot's time, not waited for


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
        assert took_s < 8.0, took_s  # 4.7 s of clauses, and the emulator's BUSY linger
        assert make.machine.received.get("PLAN") == 4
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


@pytest.mark.parametrize(
    ("changes", "words"),
    [
        ({"x": p.AxisInfo(0.0, 0.0, 0.4, 1.0)}, "axis x: range 0 to 0 m is empty or inverted"),
        ({"sensors": p.Sensor(0)}, "sensor"),
    ],
    ids=["empty x range", "no sensors"],
)
def test_a_failed_handshake_ends_the_run_before_anything_moves(
    make: EndpointFactory, changes: dict[str, Any], words: str
) -> None:
    """§13: the handshake is a clause the rest depend on. A robot it judges unfit is sent no
    PLAN, TARE or ENABLE (found by a hostile robot: the run went on, enabled it and moved)."""

    def unfit(request: p.Frame, answer: p.Message) -> p.Message | bytes | None:
        if isinstance(answer, p.HelloAck):
            return dataclasses.replace(answer, **changes)
        return answer

    report = conform(rewritten(make, unfit))
    assert report.clauses[-1].name == "handshake" and not report.clauses[-1].ok
    assert words in report.clauses[-1].detail
    for kind in ("PLAN", "TARE", "ENABLE", "SETPOINT"):
        assert make.machine.received.get(kind, 0) == 0, kind


# -- issue 18, finding 9: a robot that cannot run a session cannot pass -----------------------


def test_a_robot_answering_plan_unsupported_fails_the_plan_clause(make: EndpointFactory) -> None:
    unsupported = on_answer_to(p.MsgType.PLAN, ack_result=int(p.Ack.UNSUPPORTED))
    report = conform(rewritten(make, unsupported))
    # Every PLAN clause: a session's PLAN, and the refusals (INVALID, NOT_ALLOWED) of the rest.
    assert failed(report) == ["plan-invalid", "plan", "plan-enabled", "plan-latched"]
    clause = next(c for c in report.failed() if c.name == "plan")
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


# -- issue 21: the clauses a clean-room robot showed missing ---------------------------------
# Each robot below breaks one clause's rule, and that clause fails (and the ones that cannot
# run without it, saying so); the rest hold.


class _Line(EmulatorLine):
    """The emulator's line with its connections changed: ``timeouts`` sets the conversation's
    handshake and idle timeouts, ``busy=False`` takes every HELLO (no BUSY: a session per
    connection, on one robot)."""

    def __init__(self, make: EndpointFactory, *, busy: bool = True, **timeouts: float) -> None:
        super().__init__(make)
        self.busy = busy
        self.timeouts = timeouts

    def open_port(self, url: str) -> Any:
        if self.busy:
            port = super().open_port(url)
            link = self.links[-1]
        else:
            endpoint = self.make(monotonic=self.sim.now_s, sleep=lambda seconds: None)
            link = VirtualLink(self.sim, endpoint)
            self.links.append(link)
            port = link.port
        for name, seconds in self.timeouts.items():
            setattr(link.conversation, name, seconds)
        return port


def _answers(when: Callable[[p.Message, p.State], bool], **changes: Any) -> Rewrite:
    """The STATEs answering host frames for which ``when(request, answer)`` holds, changed."""

    def rewrite(request: p.Frame, answer: p.Message) -> p.Message | bytes | None:
        if isinstance(answer, p.State) and when(request.message, answer):
            return dataclasses.replace(answer, **changes)
        return answer

    return rewrite


def test_every_connections_frames_are_numbered_from_1(make: EndpointFactory) -> None:
    # §3: 1 for the first frame after the port was opened, +1 for every frame after. The
    # vectors clause's HELLO is seq 1: it opens a connection of its own (it used to follow
    # no-session's HEARTBEAT, also seq 1, on the same one).
    received: list[list[tuple[str, int]]] = []

    class Numbering(RobotEndpoint):
        def __init__(self, *args: Any, **kwargs: Any) -> None:
            super().__init__(*args, **kwargs)
            self.frames: list[tuple[str, int]] = []
            received.append(self.frames)

        def on_frame(self, frame: p.Frame) -> tuple[p.Message, int] | None:
            self.frames.append((type(frame.message).__name__, frame.seq))
            return super().on_frame(frame)

    report = conform(EmulatorLine(endpoints_of(make, Numbering)))
    assert report.ok, report.failed()
    no_session, session, *_ = received
    assert no_session == [("Heartbeat", 1)]
    assert session[0] == ("Hello", 1)  # the document's vector
    for frames in received:
        seqs = [seq for _, seq in frames]
        steps = [b - a for a, b in itertools.pairwise(seqs)]
        assert seqs[:1] in ([], [1]) and all(step >= 1 for step in steps), frames
    # One frame missing, on the session's connection: corrupt-dropped's, sent corrupt.
    gaps = [b - a for frames in received for (_, a), (_, b) in itertools.pairwise(frames)]
    assert sorted(set(gaps)) == [1, 2] and gaps.count(2) == 1


def test_a_robot_that_takes_a_second_hello_fails_busy(make: EndpointFactory) -> None:
    report = conform(_Line(make, busy=False))
    assert failed(report) == ["busy"]
    [clause] = report.failed()
    assert "a HELLO on a second connection: HelloAck" in clause.detail
    assert "expected BUSY" in clause.detail
    assert "did not close that connection" in clause.detail


@pytest.mark.parametrize(
    ("clause", "timeouts", "said"),
    [
        (
            "idle-timeout",
            {"idle_timeout_s": math.inf},
            "this session silent: still open after 2.5 s",
        ),
        (
            "idle-timeout",
            {"idle_timeout_s": 1.0},
            "this session silent: closed by the robot after 1.0",
        ),
        (
            "handshake-timeout",
            {"handshake_timeout_s": math.inf},  # as a serial line's emulator (a pty) waits
            "a new connection without HELLO: still open after 2.5 s",
        ),
        (
            "handshake-timeout",
            {"handshake_timeout_s": 1.0},
            "a new connection without HELLO: closed by the robot after 1.0",
        ),
    ],
)
def test_a_robot_that_keeps_or_drops_a_silent_connection_fails_its_timeout(
    make: EndpointFactory, clause: str, timeouts: dict[str, float], said: str
) -> None:
    report = conform(_Line(make, **timeouts))
    assert failed(report) == [clause]
    [failure] = report.failed()
    assert failure.detail.startswith(said), failure.detail
    assert "expected closed after 2 s, between 1.5 and 2.5 s" in failure.detail


def test_on_a_serial_line_the_connection_clauses_are_skipped_saying_why(
    line: EmulatorLine,
) -> None:
    # A serial line has no second connection, and none for the robot to close (§1).
    report = run_conformance(
        "/dev/ttyUSB7", open_port=line.open_port, monotonic=line.monotonic, sleep=line.sleep
    )
    assert [c.name for c in report.clauses] == list(CLAUSES)
    skipped = [c for c in report.clauses if c.skipped]
    assert [c.name for c in skipped] == ["busy", "idle-timeout", "handshake-timeout"]
    assert all(
        c.ok and c.detail.startswith("skipped: /dev/ttyUSB7 is a serial line") for c in skipped
    )
    assert report.ok
    doc = report.to_dict()
    assert (doc["passed"], doc["failed"], doc["skipped"]) == (len(CLAUSES) - 3, 0, 3)
    assert line.sim.now_s() < 3.0  # nothing waited out


def test_the_cli_prints_skip_for_a_clause_the_line_cannot_carry(
    line: EmulatorLine, monkeypatch: pytest.MonkeyPatch
) -> None:
    import liftcli.cli.robot as robot_cli

    monkeypatch.setattr(
        robot_cli,
        "_line_for",
        lambda port: {
            "open_port": line.open_port,
            "monotonic": line.monotonic,
            "sleep": line.sleep,
        },
    )
    result = CliRunner().invoke(app, ["robot", "conformance", "--port", "/dev/ttyUSB7"])
    assert result.exit_code == 0, result.output
    lines = result.stdout.splitlines()
    skipped = [ln.split()[1] for ln in lines if ln.startswith("SKIP")]
    assert skipped == ["busy", "idle-timeout", "handshake-timeout"]
    assert not any(ln.startswith("PASS") and "skipped:" in ln for ln in lines)
    run = len(CLAUSES) - 3
    assert lines[-1] == f"{run} of {run} clauses pass (3 skipped: this line cannot carry them)"


def _is_plan(msg: p.Message) -> bool:
    return isinstance(msg, p.PlanMsg)


@pytest.mark.parametrize(
    ("clause", "rewrite", "said"),
    [
        (
            "plan-invalid",  # a 3 m person, whom no robot can lift: refused, but not INVALID
            _answers(
                lambda m, a: _is_plan(m) and a.ack_result == p.Ack.INVALID,
                ack_result=int(p.Ack.NOT_ALLOWED),
            ),
            "answered NOT_ALLOWED, mode DISABLED, fault NONE "
            "(expected INVALID or OK, mode DISABLED)",
        ),
        (
            "plan-enabled",
            _answers(lambda m, a: _is_plan(m) and a.mode == p.Mode.ENABLED, ack_result=0),
            "answered OK, mode ENABLED, fault NONE (expected NOT_ALLOWED, mode ENABLED)",
        ),
        (
            "plan-latched",
            _answers(lambda m, a: _is_plan(m) and a.fault != p.Fault.NONE, ack_result=0),
            "answered OK, mode STOPPED, fault WATCHDOG (expected NOT_ALLOWED)",
        ),
        (
            "enable-stopping",  # takes ENABLE while the stop runs
            _answers(
                lambda m, a: isinstance(m, p.Enable) and a.mode == p.Mode.STOPPING, ack_result=0
            ),
            "answered OK, mode STOPPING, fault HOST_STOP (expected FAULT_LATCHED",
        ),
        (
            "disable-stopping",  # a DISABLE that cuts the stop short
            _answers(
                lambda m, a: isinstance(m, p.Disable) and a.mode == p.Mode.STOPPING,
                mode=p.Mode.DISABLED,
            ),
            "answered OK, mode DISABLED, fault HOST_STOP (expected OK, mode STOPPING or STOPPED",
        ),
    ],
)
def test_a_robot_answering_a_command_out_of_the_state_table_fails_its_clause(
    make: EndpointFactory, clause: str, rewrite: Rewrite, said: str
) -> None:
    report = conform(rewritten(make, rewrite))
    assert failed(report) == [clause]
    [failure] = report.failed()
    assert said in failure.detail, failure.detail


class _CarriesOutCopies(RobotEndpoint):
    """Forgets the last request of one command type: every copy is carried out again."""

    kind: p.MsgType

    def _apply(self, msg: p.Message) -> p.Ack:
        self._done.pop(int(self.kind), None)
        return super()._apply(msg)


@pytest.mark.parametrize(
    ("kind", "clause", "said"),
    [
        (p.MsgType.ENABLE, "enable-copy", "answered OK, mode ENABLED"),
        (p.MsgType.DISABLE, "disable-copy", "answered OK, mode DISABLED"),
    ],
)
def test_a_robot_that_carries_out_a_copy_again_fails(
    make: EndpointFactory, kind: p.MsgType, clause: str, said: str
) -> None:
    endpoint = type("CarriesOut", (_CarriesOutCopies,), {"kind": kind})
    report = conform(EmulatorLine(endpoints_of(make, endpoint)))
    assert failed(report) == [clause]
    [failure] = report.failed()
    assert f"{said}, fault NONE (expected OK, mode" in failure.detail


class _HelloDoesNotStop(RobotEndpoint):
    """Starts the new session without the protective stop a HELLO while moving makes."""

    def _moving(self) -> bool:
        return False


def test_a_robot_that_moves_on_through_a_hello_fails_and_its_stop_is_not_commanded(
    make: EndpointFactory,
) -> None:
    report = conform(EmulatorLine(endpoints_of(make, _HelloDoesNotStop)))
    assert failed(report) == ["hello-while-moving", "enable-stopping", "disable-stopping"]
    hello, enable, disable = report.failed()
    assert "HELLO_ACK with its nonce; then HEARTBEAT answered OK, mode ENABLED" in hello.detail
    assert "(expected fault HOST_STOP, mode STOPPING or STOPPED)" in hello.detail
    assert enable.detail == disable.detail
    assert enable.detail.startswith("not run: the robot was not STOPPING with HOST_STOP")
    # And it is still left disabled (left-disabled held): from ENABLED, by DISABLE.
    assert make.machine.fault == p.Fault.NONE


class _StopNeedsASession(RobotEndpoint):
    """Takes §4.9's "stops if moving" for STOP before HELLO: at rest it carries nothing out."""

    def on_frame(self, frame: p.Frame) -> tuple[p.Message, int] | None:
        if not self.in_session and isinstance(frame.message, p.Stop):
            return self._state(frame.seq, p.Ack.NO_SESSION)
        return super().on_frame(frame)


def test_a_robot_that_does_not_stop_before_hello_fails_stop_before_hello(
    make: EndpointFactory,
) -> None:
    report = conform(EmulatorLine(endpoints_of(make, _StopNeedsASession)))
    assert failed(report) == ["stop-before-hello"]
    [failure] = report.failed()
    assert "answered NO_SESSION, mode DISABLED, fault NONE" in failure.detail
    assert "(expected NO_SESSION, mode STOPPED, fault HOST_STOP)" in failure.detail


class _KeepsAStopFromBeforeTheSession(RobotEndpoint):
    """Refuses to clear, with ENABLE, a HOST_STOP it took before its session's HELLO."""

    stopped_outside = False

    def on_frame(self, frame: p.Frame) -> tuple[p.Message, int] | None:
        if not self.in_session and isinstance(frame.message, p.Stop):
            self.stopped_outside = True
        return super().on_frame(frame)

    def _command(self, msg: p.Enable | p.Disable | p.Tare | p.PlanMsg) -> p.Ack:
        if isinstance(msg, p.Enable) and self.stopped_outside:
            return p.Ack.FAULT_LATCHED
        return super()._command(msg)


def test_a_robot_left_stopped_fails_left_disabled(make: EndpointFactory) -> None:
    report = conform(EmulatorLine(endpoints_of(make, _KeepsAStopFromBeforeTheSession)))
    assert failed(report) == ["left-disabled"]
    [failure] = report.failed()
    assert failure.detail.endswith(
        "the robot left answered OK, mode STOPPED, fault HOST_STOP "
        "(expected mode DISABLED, fault NONE)"
    )
    assert make.machine.fault == p.Fault.HOST_STOP
