"""The hardware link end to end: the robot's side of the protocol, the client's judgement of the
link, and whole sessions over it, one per fault.

Most run over the simulated serial line in simulated time (``liftcli.link.virtual``, issue 20;
``tests/test_simlink_rig.py``): the emulator's own per-connection logic and link faults, the
same LinkRobot, the session at ``--robot emulator --speed max``, so that a 15 s lift takes a
few seconds of CPU and every run is the same. What stays in real time is what the wall clock
is the point of (marked ``realtime``): one lift over TCP against ``liftcli robot emulate`` in
its own process with its round-trip figures, a lost TCP connection, the host killed mid-lift
(the robot's watchdog latches), and the refusals only a socket gives.

Sessions run on a fast robot configuration (faster axes, both for the emulator and the
session), so that a complete lift takes 15 s with its tracking well inside the safety
monitor's limit; faulted ones stop a second or two in. The real-time sessions over TCP are
shorter still (``QUICK_ROBOT``): the same robot parked a few centimetres before the standoff
(an approach of about 2.5 s), and the one complete lift 12 s (the mock tracks it within about
11.5 mm of the monitor's 15 mm).
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import os
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pytest
from conftest import (
    BUNDLED_PROFILES,
    FAST_AXES_TOML,
    QUICK_APPROACH_TOML,
    QUICK_ROBOT_TOML,
    REPO,
    StdoutLines,
)
from test_simlink_rig import SimEmulator
from typer.testing import CliRunner

from liftcli.cli.app import app
from liftcli.errors import LinkError
from liftcli.link import protocol as p
from liftcli.link.client import LinkRobot
from liftcli.link.emulator import (
    BackgroundEmulator,
    LinkFault,
    Machine,
    RobotEndpoint,
    mock_endpoint_factory,
)
from liftcli.pipeline import plan
from liftcli.recording import schemas
from liftcli.recording.mcapio import scan
from liftcli.recording.reader import decoded, read_info
from liftcli.robot.interface import Flag, Setpoint
from liftcli.robot.kinds import RobotKind
from liftcli.session.vocabulary import Speed
from liftcli.simtime import SimTime

# Marks are per test: the robot's side and the refusals before any robot are instant; a session
# over the simulated link takes seconds of CPU (`slow`); real time is `realtime`, and a process
# started (the emulator, a killed host) is `subprocess`.
LIFT_S = 15.0
# A quicker approach (about 5 s instead of 10 s from home), so that the sessions of this file
# (once real-time, now mostly simulated) fit the suite's time; its rules are the same.
FAST_ROBOT = FAST_AXES_TOML + QUICK_APPROACH_TOML


# For the real-time sessions: the fast robot parked near the person (the approach still moves
# to the standoff, searches for the chest at contact speed, settles and checks the preload).
QUICK_ROBOT = QUICK_ROBOT_TOML
REALTIME_LIFT_S = 12.0


@pytest.fixture(scope="module")
def fast_robot(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("robot") / "fast.toml"
    path.write_text(FAST_ROBOT, encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def quick_robot(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("robot") / "quick.toml"
    path.write_text(QUICK_ROBOT, encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def lift(fast_robot: Path) -> Any:
    return plan(
        "demo",
        profiles_folder=BUNDLED_PROFILES,
        robot_config=fast_robot,
        duration_s=LIFT_S,
    )


# -- the robot's side: one frame in, one answer out -----------------------------------------


def stamped(message: p.Message, seq: int, t_s: float) -> p.Message:
    """The message as a host sends it: its session clock, a fresh request id per command."""
    if isinstance(message, p.Heartbeat | p.Setpoint):
        return dataclasses.replace(message, session_t_us=round(t_s * 1e6))
    if isinstance(message, p.Enable | p.Disable | p.Tare | p.PlanMsg) and message.request == 0:
        return dataclasses.replace(message, request=seq)
    return message


class _Host:
    """Frames to a RobotEndpoint, as a host would send them (no sockets)."""

    def __init__(self, endpoint: RobotEndpoint) -> None:
        self.endpoint = endpoint
        self.seq = 0
        self.t_s = 0.0

    def send(self, message: p.Message) -> p.Message:
        self.seq += 1
        message = stamped(message, self.seq, self.t_s)
        t_us = round((self.t_s + 10.0) * 1e6)  # the link clock: never the session's
        answer = self.endpoint.on_frame(p.Frame(self.seq, t_us, message))
        assert answer is not None
        return answer[0]

    def state(self, message: p.Message) -> p.State:
        answer = self.send(message)
        assert isinstance(answer, p.State)
        assert answer.ack_seq == self.seq
        return answer


def test_every_frame_before_hello_is_refused(lift: Any) -> None:
    host = _Host(mock_endpoint_factory(lift)())
    for message in (p.Heartbeat(), p.Enable(), p.Setpoint(0.4, 1.2, 0.5, 0, 0, 0)):
        state = host.state(message)
        assert state.ack_result == p.Ack.NO_SESSION and state.mode == p.Mode.DISABLED


def test_hello_reports_the_robot_and_echoes_the_nonce(lift: Any) -> None:
    host = _Host(mock_endpoint_factory(lift)())
    ack = host.send(p.Hello(rate_hz=100, nonce=0xABCDEF01))
    assert isinstance(ack, p.HelloAck)
    assert ack.nonce == 0xABCDEF01 and (ack.major, ack.minor) == (
        p.PROTOCOL_MAJOR,
        p.PROTOCOL_MINOR,
    )
    assert ack.watchdog_ms == 100 and ack.max_rate_hz == 1000
    assert ack.sensors == p.Sensor.CHEST | p.Sensor.ARMPIT | p.Sensor.FOOT_X | p.Sensor.FOOT_Y
    assert ack.x.max_speed == pytest.approx(0.40) and ack.alpha.max == pytest.approx(
        math.radians(80)
    )
    assert ack.ankle_x_m == lift.robot.ankle_x_m


def test_the_robots_state_machine_answers_each_command(lift: Any) -> None:
    # Powered up pressed into the seated person's chest (before the lift): loaded, the robot
    # refuses to tare.
    loaded = _Host(mock_endpoint_factory(lift, power_up=_pressed_in(lift))())
    loaded.t_s = -15.0  # before the leaning-on phase
    loaded.send(p.Hello(rate_hz=100, nonce=1))
    assert loaded.state(p.Heartbeat()).chest_n > 40
    refused = loaded.state(p.Tare())
    assert refused.ack_result == p.Ack.NOT_ALLOWED and not refused.flags & p.StateFlag.TARED
    # Powered up at home, clear of the person, before the lift: tared.
    host = _Host(mock_endpoint_factory(lift)())
    host.t_s = -15.0
    host.send(p.Hello(rate_hz=100, nonce=1))
    start = host.state(p.Heartbeat())
    target = p.Setpoint(start.x_m + 0.01, start.y_m, start.alpha_rad, 0, 0, 0)
    assert host.state(target).ack_result == p.Ack.NOT_ENABLED
    tared = host.state(p.Tare())
    assert tared.ack_result == p.Ack.OK and tared.flags & p.StateFlag.TARED
    enabled = host.state(p.Enable())
    assert enabled.ack_result == p.Ack.OK and enabled.mode == p.Mode.ENABLED
    assert host.state(p.Tare()).ack_result == p.Ack.NOT_ALLOWED
    host.t_s = 0.01
    assert host.state(target).ack_result == p.Ack.OK
    assert host.state(p.Unknown(0x42, b"")).ack_result == p.Ack.UNSUPPORTED
    stopped = host.state(p.Stop(p.StopCause.OPERATOR))
    assert stopped.fault == p.Fault.HOST_STOP
    assert stopped.mode in (p.Mode.STOPPING, p.Mode.STOPPED)
    assert host.state(target).ack_result == p.Ack.FAULT_LATCHED
    host.t_s = 2.0  # long enough to come to rest
    held = host.state(p.Heartbeat())
    assert held.mode == p.Mode.STOPPED and held.fault == p.Fault.HOST_STOP
    assert held.vx_m_s == held.vy_m_s == held.valpha_rad_s == 0.0
    assert host.state(p.Disable()).mode == p.Mode.STOPPED  # the fault stays latched
    again = host.state(p.Enable())  # the only way out
    assert again.ack_result == p.Ack.OK and again.fault == p.Fault.NONE


def test_a_new_hello_never_inherits_motion(lift: Any) -> None:
    host = _Host(mock_endpoint_factory(lift)())
    host.send(p.Hello(rate_hz=100, nonce=1))
    host.state(p.Enable())
    host.send(p.Hello(rate_hz=100, nonce=2))
    state = host.state(p.Heartbeat())
    assert state.fault == p.Fault.HOST_STOP and state.mode != p.Mode.ENABLED


def test_the_robot_counts_gaps_in_the_hosts_seq(lift: Any) -> None:
    host = _Host(mock_endpoint_factory(lift)())
    host.send(p.Hello(rate_hz=100, nonce=1))
    host.seq += 3  # three frames lost on the way
    assert host.state(p.Heartbeat()).rx_lost == 3


def test_the_robot_stops_when_the_host_falls_silent(lift: Any) -> None:
    now = [100.0]
    make = mock_endpoint_factory(lift)
    proto = make()
    endpoint = RobotEndpoint(
        proto._make_robot, proto.robot_config, machine=Machine(), monotonic=lambda: now[0]
    )
    host = _Host(endpoint)
    host.send(p.Hello(rate_hz=100, nonce=1))
    host.state(p.Enable())
    now[0] += 0.099
    endpoint.tick()
    assert host.state(p.Heartbeat()).fault == p.Fault.NONE  # fed in time
    now[0] += 0.101
    endpoint.tick()
    state = host.state(p.Heartbeat())
    assert state.fault == p.Fault.WATCHDOG and state.mode in (p.Mode.STOPPING, p.Mode.STOPPED)


def test_the_watchdog_judges_the_silence_up_to_the_last_look_at_the_wire(lift: Any) -> None:
    """The emulator's thread held up for 150 ms between an empty look at the wire and the
    watchdog's judgement (a loaded machine, no real-time priority) while the host's frame
    waited unread: the host was not silent, and the robot must not stop (a pty transfer in
    CI stopped so, "the robot reports fault watchdog", at the lowering's end)."""
    import threading

    from liftcli.link.conversation import ConnectionReport, Conversation
    from liftcli.link.emulator_server import _converse, _Delayed, _faults

    now = [100.0]
    proto = mock_endpoint_factory(lift)()
    endpoint = RobotEndpoint(
        proto._make_robot, proto.robot_config, machine=Machine(), monotonic=lambda: now[0]
    )
    host = _Host(endpoint)
    host.send(p.Hello(rate_hz=100, nonce=1))
    assert host.state(p.Enable()).mode == p.Mode.ENABLED
    stopping = threading.Event()
    c = Conversation(
        endpoint,
        _faults((), 0, 1),
        ConnectionReport("test"),
        now=lambda: now[0],
        send=lambda wire: None,
        later=lambda due_s, wire: None,
    )
    looks = 0

    def receive(wait_s: float) -> bool:
        nonlocal looks
        looks += 1
        if looks == 1:
            now[0] += 0.150  # nothing on the wire yet; then the thread is held up
        else:
            host.send(p.Heartbeat())  # the frame that arrived meanwhile, read at last
            stopping.set()
        return True

    _converse(c, _Delayed(), stopping, receive, lambda wire: None)
    assert looks == 2
    assert host.state(p.Heartbeat()).fault == p.Fault.NONE


# -- the client's judgement of the link --------------------------------------------------------
# Over the simulated line, paced on its simulated clock; one twin over TCP (a BackgroundEmulator
# in a thread, paced on the wall clock) for the lost connection a socket reports.


class _Pace:
    """The clock a test's cycles run on: simulated (``sim``) or the wall's."""

    def __init__(self, sim: SimTime | None = None) -> None:
        self.sim = sim

    def now_s(self) -> float:
        return self.sim.now_s() if self.sim is not None else time.monotonic()

    def wait_until_s(self, t_s: float) -> None:
        if self.sim is not None:
            self.sim.run_until_ns(round(t_s * 1e9))
            return
        delay = t_s - time.monotonic()
        if delay > 0:
            time.sleep(delay)


@contextmanager
def linked(
    lift: Any, *faults: LinkFault, seed: int = 0, tcp: bool = False
) -> Iterator[tuple[LinkRobot, _Pace]]:
    """A connected LinkRobot to the emulator with these link faults, and the clock to pace
    its cycles on: the simulated line's, or (``tcp``) a socket's in real time."""
    with contextlib.ExitStack() as stack:
        if tcp:
            pace = _Pace()
            emu = stack.enter_context(
                BackgroundEmulator(mock_endpoint_factory(lift), faults=faults, seed=seed)
            )
            make: Any = lambda clock_s: LinkRobot(emu.socket_url, clock_s)  # noqa: E731
        else:
            sim = SimTime()
            pace = _Pace(sim)
            sim_emu = SimEmulator(mock_endpoint_factory(lift), faults, seed=seed)
            make = lambda clock_s: sim_emu.robot(sim, clock_s)  # noqa: E731
        origin = [pace.now_s()]
        robot = make(lambda: pace.now_s() - origin[0])
        try:
            robot.connect()
            # The session clock starts after the handshake (as a session's does at the lift),
            # so that faults at session time T come T after the test's own cycles start.
            origin[0] = pace.now_s()
            yield robot, pace
        finally:
            robot.close()


@dataclasses.dataclass(frozen=True)
class _Read:
    started_s: float  # on the test's clock (the session clock's origin), before the read
    ended_s: float  # after it
    error: str | None  # the LinkError's message, if the read raised


def _reads(robot: LinkRobot, pace: _Pace, seconds: float, rate_hz: float = 100.0) -> list[_Read]:
    """Read the robot every cycle for ``seconds``: each read, and whether it raised."""
    reads: list[_Read] = []
    start = pace.now_s()
    for k in range(round(seconds * rate_hz)):
        pace.wait_until_s(start + k / rate_hz)
        started = pace.now_s() - start
        error = None
        try:
            robot.read_state()
        except LinkError as exc:
            error = str(exc)
        reads.append(_Read(started, pace.now_s() - start, error))
    return reads


def _cycles(robot: LinkRobot, pace: _Pace, seconds: float, rate_hz: float = 100.0) -> list[float]:
    """Read the robot every cycle for ``seconds``; the times (s) of reads that raised."""
    return [r.ended_s for r in _reads(robot, pace, seconds, rate_hz) if r.error is not None]


def test_sporadic_loss_is_tolerated_and_counted(lift: Any) -> None:
    with linked(lift, LinkFault("drop", 0.0, 0.02), seed=1) as (robot, pace):
        assert _cycles(robot, pace, 2.0) == []
        assert robot.health() is None
        stats = robot.link_stats()
    assert stats.lost > 0
    assert stats.answered + stats.lost == stats.sent - 1  # all but HELLO are answered or lost
    assert stats.robot_rx_lost > 0  # the robot saw the host's losses in its seq too


def test_corrupt_frames_are_tolerated_and_counted_on_both_sides(lift: Any) -> None:
    with linked(lift, LinkFault("corrupt", 0.0, 0.03), seed=2) as (robot, pace):
        assert _cycles(robot, pace, 2.0) == []
        stats = robot.link_stats()
    assert stats.corrupt > 0 and stats.robot_rx_corrupt > 0
    assert stats.lost >= stats.corrupt  # a corrupt answer leaves its frame unanswered


def test_delay_within_the_watchdog_is_measured_not_fatal(lift: Any) -> None:
    # 25 ms: answers arrive between two reads (at a multiple of the cycle they would arrive
    # just as a read happens, and jitter would decide which read sees them).
    with linked(lift, LinkFault("delay", 0.0, 0.025)) as (robot, pace):
        seqs = []
        start = pace.now_s()
        for k in range(100):
            pace.wait_until_s(start + k * 0.01)
            seqs.append(robot.read_state().seq)
        stats = robot.link_stats()
        assert robot.health() is None
    # Measured on the link's clock (here the simulated line's): the delay, the wire's own time
    # each way, and the wait for the next cycle's read, which finds the answer.
    assert stats.rtt_p50_ms >= 25.0
    assert stats.rtt_p50_ms <= 25.0 + 10.0 + 1.0
    assert stats.lost == 0
    assert len(set(seqs)) > 90  # late states still arrive every cycle


def test_too_many_lost_frames_break_the_budget(lift: Any) -> None:
    with linked(lift, LinkFault("drop", 1.0, 0.5), seed=3) as (robot, pace):
        reads = _reads(robot, pace, 2.0)
        problem = robot.health()
    assert problem is not None and "frames went unanswered (budget 12 in 100)" in problem
    raised = [k for k, r in enumerate(reads) if r.error is not None]
    assert len(raised) == 1  # once: the session is stopping after that
    # After the losses begin, and within 50 of the client's own frames (half a second at
    # 100 Hz): counted, not timed.
    first_lossy = next(k for k, r in enumerate(reads) if r.started_s >= 1.0)
    assert first_lossy < raised[0] <= first_lossy + 50, (first_lossy, raised)


def test_a_silent_robot_is_found_within_the_watchdog_period(lift: Any) -> None:
    with linked(lift, LinkFault("silence", 1.0)) as (robot, pace):
        reads = _reads(robot, pace, 2.0)
    raised = [k for k, r in enumerate(reads) if r.error is not None]
    assert len(raised) == 1, [reads[k] for k in raised]  # once: the session stops after that
    k = raised[0]
    message = reads[k].error
    assert message is not None and message.startswith("link: no valid state from the robot for ")
    # The client's own measure of the silence when it found it (from the last valid state):
    # never early, and found by the first read after the watchdog period ran out. The read
    # before saw less than 100 ms; this one started one cycle later (the bound is the cycle's
    # own length, not a fixed slack).
    silent_ms = float(message.rsplit(" for ", 1)[1].removesuffix(" ms"))
    cycle_ms = (reads[k].ended_s - reads[k - 1].started_s) * 1e3
    assert 100.0 <= silent_ms <= 100.0 + cycle_ms + 1.0, (silent_ms, cycle_ms)
    assert reads[k].started_s >= 1.0  # the silence starts at session time 1.0


def _assert_lost_for_good(robot: LinkRobot, pace: _Pace) -> None:
    reads = _reads(robot, pace, 1.5)
    with pytest.raises(LinkError, match="connection lost"):
        robot.command(Setpoint(0.0, 0.4, 1.2, 0.5))
    robot.protective_stop()  # best effort, never raises
    robot.disable()
    first = next(k for k, r in enumerate(reads) if r.error is not None)
    # Never before the fault; and found as a lost connection, not by the 100 ms watchdog
    # (which would name the silence instead): the client saw the connection close.
    assert reads[first].ended_s >= 1.0
    assert reads[first].error is not None and "connection lost" in reads[first].error
    # Every read after it raises (nothing will come), with the same verdict.
    after = reads[first:]
    assert len(after) > 40 and all(r.error and "connection lost" in r.error for r in after)
    assert all(r.error is None for r in reads[:first])


def test_a_lost_connection_is_found_at_once_and_for_good(lift: Any) -> None:
    with linked(lift, LinkFault("disconnect", 1.0)) as (robot, pace):
        _assert_lost_for_good(robot, pace)


@pytest.mark.realtime
def test_a_closed_socket_is_found_at_once_and_for_good(lift: Any) -> None:
    """The same over TCP: the emulator closes the socket, and the client's port sees it."""
    with linked(lift, LinkFault("disconnect", 1.0), tcp=True) as (robot, pace):
        _assert_lost_for_good(robot, pace)


# -- sessions ---------------------------------------------------------------------------------
# Over the simulated line (``--robot emulator --speed max``, the emulator installed as that
# robot: tests/test_simlink_rig.py), unless real time is the point: then against
# ``liftcli robot emulate`` in its own process, over TCP.


@contextmanager
def emulator_process(
    fast_robot: Path, *faults: str, duration_s: float = LIFT_S, profile: str = "demo"
) -> Iterator[str]:
    """``liftcli robot emulate`` in its own process; yields the socket:// URL to use.

    ``profile`` and ``duration_s`` are whom the emulator simulates for a host that sends no
    plan; a session sends its own (PLAN), and the emulator simulates that."""
    with emulator_with_log(fast_robot, *faults, duration_s=duration_s, profile=profile) as (url, _):
        yield url


@contextmanager
def emulator_with_log(
    fast_robot: Path, *faults: str, duration_s: float = LIFT_S, profile: str = "demo"
) -> Iterator[tuple[str, StdoutLines]]:
    """:func:`emulator_process`, and the emulator's log lines (it logs when a link fault
    begins, on its own view of the session clock)."""
    cmd = [
        sys.executable, "-m", "liftcli", "robot", "emulate",
        "--listen", "tcp://127.0.0.1:0",
        "--profiles-dir", str(BUNDLED_PROFILES), "--robot-config", str(fast_robot),
        "--duration", f"{duration_s:g}", "--profile", profile,
        *(x for f in faults for x in ("--fault", f)),
    ]  # fmt: skip
    proc = subprocess.Popen(
        cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True
    )
    try:
        lines = StdoutLines(proc.stdout)
        first = lines.wait_for("listening on tcp://127.0.0.1:")
        port = int(first.split("tcp://127.0.0.1:")[1].split(":")[0])
        yield f"socket://127.0.0.1:{port}", lines
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:  # pragma: no cover - a hung emulator
            proc.kill()
            proc.wait()
        if proc.stdout is not None:
            proc.stdout.close()


def run_session(
    url: str, fast_robot: Path, out: Path, *extra: str, duration_s: float = LIFT_S
) -> Any:
    """``session run --robot link --port URL`` in real time (against an emulator process)."""
    args = [
        "session", "run", "demo", "--robot", "link", "--port", url,
        "--profiles-dir", str(BUNDLED_PROFILES),
        "--robot-config", str(fast_robot), "--duration", f"{duration_s:g}",
        "--out", str(out), "--quiet", "--yes", *extra,
    ]  # fmt: skip
    return CliRunner().invoke(app, args)


def sim_session(fast_robot: Path, out: Path, *extra: str) -> Any:
    """The same session over the simulated line: ``--robot emulator --speed max``, the robot
    being the emulator the test installed (:meth:`SimEmulator.install`)."""
    args = [
        "session", "run", "demo", "--robot", "emulator", "--speed", "max",
        "--profiles-dir", str(BUNDLED_PROFILES),
        "--robot-config", str(fast_robot), "--duration", f"{LIFT_S:g}",
        "--out", str(out), "--quiet", "--yes", *extra,
    ]  # fmt: skip
    return CliRunner().invoke(app, args)


def emulate(
    monkeypatch: pytest.MonkeyPatch,
    fast_robot: Path,
    *faults: str,
    duration_s: float = LIFT_S,
    robot_config: Path | None = None,
    **factory_kw: Any,
) -> SimEmulator:
    """``robot emulate --robot-config FAST --duration D --profile demo --fault F...`` as the
    simulated line's robot of this test's sessions."""
    own = plan(
        "demo",
        profiles_folder=BUNDLED_PROFILES,
        robot_config=robot_config or fast_robot,
        duration_s=duration_s,
    )
    return SimEmulator.of(own, *faults, **factory_kw).install(monkeypatch)


SOCKET, SIMULATED = "socket://127.0.0.1:", "sim://emulator"


def assert_complete(path: Path, over: str = SIMULATED) -> Any:
    found = scan(path)
    assert found.complete, found.problem
    info = read_info(path)
    for topic in (schemas.TOPIC_SETPOINT, schemas.TOPIC_STATE, schemas.TOPIC_EVENTS, "/tf"):
        assert info.counts.get(topic, 0) > 0, topic
    assert info.session["robot_kind"] == ("link" if over == SOCKET else "emulator")
    assert info.session["robot_link"].startswith(over)
    assert info.session["robot_firmware"] == "liftcli-emu 1"
    assert info.events[-1].message.startswith("end: ")
    for key in (
        "link_frames_sent", "link_frames_received", "link_frames_lost", "link_frames_corrupt",
        "link_rtt_p50_ms", "link_rtt_p99_ms", "link_rtt_max_ms",
    ):  # fmt: skip
        assert key in info.end, key
    return info


def stop_time_s(info: Any) -> float:
    return float(info.end["stopped_at_s"])


def _assert_lift_and_figures(out: Path, over: str, lift_s: float = LIFT_S) -> Any:
    info = assert_complete(out, over)
    assert info.end["outcome"] == "completed"
    end = info.end
    assert max(setpoint_times(out)) >= lift_s  # the whole lift
    assert int(end["link_frames_lost"]) == 0 and int(end["link_frames_corrupt"]) == 0
    assert int(end["link_frames_sent"]) >= 2 * lift_s * 100
    assert float(end["link_rtt_p99_ms"]) < 20.0
    states = [m for _, m in decoded(scan(out), schemas.TOPIC_STATE)]
    assert all(s.flags & int(Flag.CONNECTED) for s in states)
    return info


@pytest.mark.realtime
@pytest.mark.subprocess
def test_a_lift_over_the_link_completes_and_records_the_links_figures(
    quick_robot: Path, tmp_path: Path
) -> None:
    """The one whole lift over TCP, in real time: its round trips are a socket's (the robot
    parked near the person, a 12 s lift: about 1,700 round trips in all)."""
    out = tmp_path / "lift.mcap"
    with emulator_process(quick_robot, duration_s=REALTIME_LIFT_S) as url:
        result = run_session(url, quick_robot, out, duration_s=REALTIME_LIFT_S)
    assert result.exit_code == 0, result.stderr
    _assert_lift_and_figures(out, SOCKET, REALTIME_LIFT_S)


@pytest.mark.slow
def test_a_lift_over_the_simulated_link_records_the_links_figures(
    fast_robot: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    emulate(monkeypatch, fast_robot)
    out = tmp_path / "lift.mcap"
    result = sim_session(fast_robot, out)
    assert result.exit_code == 0, result.stderr
    info = _assert_lift_and_figures(out, SIMULATED)
    # The simulated wire's round trip: 0.5 ms of adapter latency each way and the frames'
    # bytes at 921600 baud, found by the session's next read.
    assert 1.0 <= float(info.end["link_rtt_p50_ms"]) <= float(info.end["link_rtt_p99_ms"])


@pytest.mark.slow
def test_the_emulator_lifts_whom_the_session_plans_not_its_own_flags(
    fast_robot: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # The emulator is started for another lift duration (in 1.x the session then stopped: "the
    # care-receiver's legs cannot follow the holder pose"): the session's PLAN is the one source
    # of truth, and the lift completes. (The same person: the holder powers up at the start
    # pose of the emulator's own plan, and no approach moves it yet.)
    emulate(monkeypatch, fast_robot, duration_s=26.0)
    out = tmp_path / "lift.mcap"
    result = sim_session(fast_robot, out)
    assert result.exit_code == 0, result.stderr
    info = assert_complete(out)
    assert info.end["outcome"] == "completed"
    states = [m for _, m in decoded(scan(out), schemas.TOPIC_STATE)]
    assert not any(s.flags & int(Flag.POSE_INFEASIBLE) for s in states)


@pytest.mark.slow
@pytest.mark.parametrize(
    ("fault", "figure"),
    [("drop:0.01", "link_frames_lost"), ("corrupt:0.01", "link_frames_corrupt")],
)
def test_sporadic_faults_within_the_budget_are_counted_and_ride_out(
    fast_robot: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, fault: str, figure: str
) -> None:
    emulate(monkeypatch, fast_robot, fault)
    out = tmp_path / "lift.mcap"
    result = sim_session(fast_robot, out)
    assert result.exit_code == 0, result.stderr
    info = assert_complete(out)
    assert info.end["outcome"] == "completed"
    assert int(info.end[figure]) + int(info.end["link_robot_rx_corrupt"]) > 0


@pytest.mark.slow
def test_latency_within_the_watchdog_is_ridden_out_and_measured(
    fast_robot: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    out = tmp_path / "lift.mcap"
    # 15 ms: between two reads, and short enough that the state's age keeps the tracking
    # error inside its limit.
    emulate(monkeypatch, fast_robot, "delay:0.015")
    result = sim_session(fast_robot, out)
    assert result.exit_code == 0, result.stderr
    info = assert_complete(out)
    assert info.end["outcome"] == "completed"
    assert float(info.end["link_rtt_p50_ms"]) >= 15.0  # on the simulated line's clock


# A robot whose samples freeze (or stop coming) is stopped as stale: a sample that is not fresh
# is not judged for tracking (it says where the holder was, not where it is).
FROZEN_STOPS = {"stale-sensors": "no fresh sensor sample"}


@pytest.mark.slow
@pytest.mark.parametrize(
    ("fault", "rate", "stops", "bound_s"),
    [
        # A closed connection is seen at the next read.
        ("disconnect@1.5", 100, {"robot-error": "connection lost"}, 0.0),
        # At 100 Hz the monitor catches a silent robot first: its stale-data check (50 ms
        # without a fresh sample) ...
        ("silence@1.5", 100, FROZEN_STOPS, 0.050),
        # ... at 20 Hz the link's 100 ms watchdog does (early in the lift, where the holder is
        # slow enough that the stale pose is not 15 mm behind the setpoints first).
        ("silence@0.5", 20, {"robot-error": "no valid state from the robot"}, 0.100),
        # Beyond the budget: 11 of the last 100 frames unanswered, some 40 frames in (15 %
        # lost each way: too few for 50 ms without a fresh sample to come first).
        ("drop:0.15@1.5", 100, {"robot-error": "frames went unanswered"}, 0.5),
        ("sensor-freeze@1.5", 100, FROZEN_STOPS, 0.050),
        ("axis-fault:y@1.5", 100, {"tracking-error": "axis y is"}, 0.5),
    ],
)
def test_each_link_fault_ends_in_a_protective_stop(
    fast_robot: Path,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    fault: str,
    rate: int,
    stops: dict[str, str],
    bound_s: float,
) -> None:
    out = tmp_path / "stop.mcap"
    emu = emulate(monkeypatch, fast_robot, fault)
    result = sim_session(fast_robot, out, "--rate", str(rate))
    # Where the emulator itself started a link fault (its view of the session clock, which
    # the host's frames set): the host cannot see it earlier.
    assert any(" ended (" in ln for ln in emu.log), emu.log  # the session's summary, logged last
    kind = fault.split("@")[0].split(":")[0]
    began = next((ln for ln in emu.log if f"fault {kind} at t = " in ln), "")
    if kind in ("disconnect", "silence"):
        assert began, emu.log  # the emulator logs the fault's start
    assert result.exit_code == 3, (result.stdout, result.stderr)
    errors = [ln for ln in result.stderr.splitlines() if ln.startswith("liftcli: error:")]
    assert len(errors) == 1 and errors[0].startswith("liftcli: error: protective stop at t = ")
    info = assert_complete(out)
    assert info.end["outcome"] == "protective-stop"
    assert info.end["reason_code"] in stops, info.end
    reason = stops[info.end["reason_code"]]
    assert reason in info.end["reason"]
    assert any(e.message.startswith("protective stop: ") and reason in e.message
               for e in info.events)  # fmt: skip
    # The stop is decided on the session's own clock (the emulator's clock is the host's
    # session clock): never before the fault, and within the bound counted in the session's
    # own cycles (the setpoints it recorded). The stop's time is its cycle's (k / rate): a
    # fault that begins during a cycle (the robot's 2 ms tick after that cycle's frames, as
    # the emulator logs it) is found by that cycle's read at the earliest, never by one before.
    t_fault = float(fault.rsplit("@", 1)[1])
    if began:
        t_fault = max(t_fault, float(began.split(" at t = ")[1].split()[0]))
    stopped = stop_time_s(info)
    fault_cycle_s = math.floor(t_fault * rate + 1e-6) / rate
    assert fault_cycle_s <= stopped, (t_fault, info.end)
    cycles = [t for t in setpoint_times(out) if t_fault <= t <= stopped]
    assert len(cycles) <= math.ceil(bound_s * rate - 1e-9) + 2, (cycles, info.end)


def test_robot_faults_go_to_the_emulator_not_the_session(fast_robot: Path, tmp_path: Path) -> None:
    result = run_session(
        "socket://127.0.0.1:1", fast_robot, tmp_path / "x.mcap", "--fault", "sensor-freeze@1"
    )
    assert result.exit_code == 2
    assert "never injected into a real lift" in result.stderr
    assert not (tmp_path / "x.mcap").exists()


@pytest.mark.realtime
@pytest.mark.subprocess
def test_a_link_session_runs_in_real_time_only(fast_robot: Path, tmp_path: Path) -> None:
    """A robot over a socket is never simulated: --speed max refused (the socket is the
    point)."""
    with emulator_process(fast_robot) as url:
        result = run_session(url, fast_robot, tmp_path / "x.mcap", "--speed", "max")
    assert result.exit_code == 2
    assert "--speed max needs a simulated robot" in result.stderr
    assert not (tmp_path / "x.mcap").exists()


@pytest.mark.realtime
@pytest.mark.subprocess
def test_no_robot_on_the_port_is_bad_input_and_nothing_is_recorded(
    fast_robot: Path, tmp_path: Path
) -> None:
    result = run_session(f"socket://127.0.0.1:{_closed_port()}", fast_robot, tmp_path / "x.mcap")
    assert result.exit_code == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("liftcli: error: cannot open socket://")
    assert not (tmp_path / "x.mcap").exists()


def _closed_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.mark.slow  # over 0.3 s of CPU
def test_a_lift_on_the_link_refuses_extrapolated_forces_unless_allowed(tmp_path: Path) -> None:
    from liftcli.profiles import make_profile, save_profile

    # 1640 mm, 70 kg: a plannable lift, but shorter than the model's training cohort (and
    # with postures the plausibility check flags, allowed here: that check comes first).
    save_profile(make_profile("short70", 1640, 70), tmp_path)
    args = [
        "session", "run", "short70", "--robot", "link",
        "--port", f"socket://127.0.0.1:{_closed_port()}", "--profiles-dir", str(tmp_path),
        "--out", str(tmp_path / "x.mcap"), "--quiet", "--allow-implausible", "--yes",
    ]  # fmt: skip
    refused = CliRunner().invoke(app, args)
    assert refused.exit_code == 2
    errors = [ln for ln in refused.stderr.splitlines() if ln.startswith("liftcli: error:")]
    assert len(errors) == 1
    assert "outside the force model's training cohort" in errors[0]
    assert "--forces FILE" in errors[0]  # what to do, not only the override
    assert "--allow-extrapolation lifts on the link robot anyway" in errors[0]
    # Allowed, it goes on to the robot (none here: the next refusal is the port's).
    allowed = CliRunner().invoke(app, [*args, "--allow-extrapolation"])
    assert allowed.exit_code == 2
    assert "liftcli: error: cannot open socket://127.0.0.1:" in allowed.stderr
    assert not (tmp_path / "x.mcap").exists()


@pytest.mark.slow
def test_a_link_session_below_20_hz_is_refused(fast_robot: Path, tmp_path: Path) -> None:
    result = run_session(f"socket://127.0.0.1:{_closed_port()}", fast_robot, tmp_path / "x.mcap",
                         "--rate", "10")  # fmt: skip
    assert result.exit_code == 2
    assert "--rate 10 Hz is too slow for the link" in result.stderr


# -- the whole transfer over the link (issue 12): approach, go, lift, lowering ----------------


def approach_of(info: Any) -> dict[str, Any]:
    report = json.loads(info.end["approach"])
    assert isinstance(report, dict), info.end
    return report


def setpoint_times(path: Path) -> list[float]:
    return [m.t_s for _, m in decoded(scan(path), schemas.TOPIC_SETPOINT)]


@pytest.mark.slow
def test_a_whole_transfer_over_the_link_approach_lift_and_lowering(
    fast_robot: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """From the robot's home pose: the approach into contact, the lift; then, on the same
    robot (it outlives the connection, the holder where the lift left it), the lowering."""
    lifted, lowered = tmp_path / "lift.mcap", tmp_path / "lower.mcap"
    emu = emulate(monkeypatch, fast_robot)
    lift_run = sim_session(fast_robot, lifted)
    lower_run = sim_session(fast_robot, lowered, "--lower")
    assert lift_run.exit_code == 0, lift_run.stderr
    assert lower_run.exit_code == 0, lower_run.stderr
    assert len(emu.links) == 2  # two connections to the one robot
    home = plan("demo", profiles_folder=BUNDLED_PROFILES, robot_config=fast_robot).robot.home
    for path, direction in ((lifted, "lift"), (lowered, "lower")):
        info = assert_complete(path)
        end = info.end
        assert end["outcome"] == "completed" and end["ended_in"] == "lift", end
        assert info.session["direction"] == direction
        assert end["go"] == "given in advance (--yes)"
        report = approach_of(info)
        ap = plan("demo", profiles_folder=BUNDLED_PROFILES).robot.approach
        assert report["outcome"] == "contact"
        if direction == "lift":
            assert abs(report["contact_chest_n"] - ap.preload_n) <= ap.preload_tolerance_n
            assert report["peak_chest_n"] <= ap.max_chest_n
        else:  # the person rests on the holder at C4, as the lift left them: no approach
            c4 = plan("demo", profiles_folder=BUNDLED_PROFILES, robot_config=fast_robot,
                      duration_s=LIFT_S, lower=True).trajectory.forces[0]  # fmt: skip
            assert report["duration_s"] == 0.0
            assert abs(report["contact_chest_n"] - c4.chest_n) <= 0.15 * c4.chest_n
        times = setpoint_times(path)
        assert times[0] < -1.0 and max(times) >= LIFT_S  # the approach, then the whole lift
        print(f"{direction}: approach {report}")  # the figures, with -s
    first = approach_of(read_info(lifted))["from_mm_deg"]
    assert first == pytest.approx(
        [home.x_m * 1000, home.y_m * 1000, math.degrees(home.alpha_rad)], abs=0.5
    )
    # The lowering began where the lift ended (its C4), not at home.
    lift_end = plan("demo", profiles_folder=BUNDLED_PROFILES, robot_config=fast_robot,
                    duration_s=LIFT_S).trajectory.evaluate(LIFT_S)[0]  # fmt: skip
    start = approach_of(read_info(lowered))["from_mm_deg"]
    assert start[:2] == pytest.approx([lift_end[0] * 1000, lift_end[1] * 1000], abs=5.0)


def test_a_robot_of_another_geometry_is_refused_before_anything_moves(
    fast_robot: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    other = tmp_path / "other.toml"
    other.write_text(FAST_ROBOT + "[ankle]\nx_m = 0.76\n", encoding="utf-8")
    out = tmp_path / "x.mcap"
    emu = emulate(monkeypatch, fast_robot, robot_config=other)
    result = sim_session(fast_robot, out)
    assert result.exit_code == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "the robot reports ankle x 760 mm" in lines[0], lines
    assert "has ankle x 750 mm" in lines[0]
    assert not out.exists()
    assert "SETPOINT" not in emu.machine.received and "ENABLE" not in emu.machine.received


def _pressed_in(lift: Any) -> tuple[float, float, float]:
    x, y, a = (float(v) for v in lift.trajectory.evaluate(0.0)[0])
    return (x + 0.03, y, a)  # 30 mm into the seated person's chest: about 60 N


def test_a_tare_under_load_refuses_the_session(
    lift: Any, fast_robot: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The robot powered up with the holder pressed into the person's chest: no TARE (it would
    blind the force monitor by that load) and no back-off through a force above the approach's
    limit: the session refused, nothing moved."""
    make = mock_endpoint_factory(lift, power_up=_pressed_in(lift))
    out = tmp_path / "x.mcap"
    SimEmulator(make).install(monkeypatch)
    result = sim_session(fast_robot, out)
    assert result.exit_code == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "pressing with a chest force of" in lines[0], lines
    assert "nothing was tared or moved" in lines[0]
    assert make.machine.tares_done == 0 and "SETPOINT" not in make.machine.received
    assert not out.exists()


def _link_request(url: str, fast_robot: Path, out: Path, **kw: Any) -> Any:
    from liftcli.session.request import SessionRequest

    return SessionRequest(
        "demo", robot_kind="link", link=url, profiles_folder=BUNDLED_PROFILES,
        robot_config=fast_robot, duration_s=LIFT_S, out=out, **kw,
    )  # fmt: skip


def _sim_request(fast_robot: Path, out: Path, **kw: Any) -> Any:
    """:func:`_link_request` over the simulated line (the installed emulator)."""
    from liftcli.session.request import SessionRequest

    return SessionRequest(
        "demo", robot_kind=RobotKind.EMULATOR, speed=Speed.MAX, profiles_folder=BUNDLED_PROFILES,
        robot_config=fast_robot, duration_s=LIFT_S, out=out, **kw,
    )  # fmt: skip


@pytest.mark.slow
def test_a_refused_go_over_the_link_lifts_nothing(
    fast_robot: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from liftcli.session.request import GoQuestion
    from liftcli.session.runner import run_session as session

    asked: list[GoQuestion] = []

    def refuse(question: GoQuestion) -> bool:
        asked.append(question)
        return False

    out = tmp_path / "refused.mcap"
    emulate(monkeypatch, fast_robot)
    result = session(_sim_request(fast_robot, out), confirm=refuse)
    assert result.outcome == "go-refused" and result.phase == "go", result.reason
    [question] = asked
    assert question.kind == "lift" and question.contact_chest_n is not None
    assert result.approach is not None and result.approach.outcome == "contact"
    assert not [t for t in setpoint_times(out) if t >= 0.0]  # nothing of the lift was sent
    info = assert_complete(out)
    assert info.end["go"] == "refused" and info.end["outcome"] == "go-refused"
    assert any("waiting for the operator's go" in e.message for e in info.events)


@pytest.mark.slow
def test_a_retry_after_a_refused_go_over_the_link_lifts(
    fast_robot: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The refused go leaves the holder resting on the chest; the emulated robot keeps it there
    for the next host, and its zero (TARED since power-up). The retry keeps that zero, backs off
    and lifts: its forces read as the first session's did."""
    from liftcli.session.runner import run_session as session

    emulate(monkeypatch, fast_robot)
    first = session(_sim_request(fast_robot, tmp_path / "refused.mcap"), confirm=lambda q: False)
    assert first.outcome == "go-refused", first.reason
    retry = session(_sim_request(fast_robot, tmp_path / "retry.mcap"), confirm=lambda q: True)
    assert retry.outcome == "completed", retry.reason
    info = assert_complete(tmp_path / "retry.mcap")
    # The robot still holds the first session's zero (taken at home, unloaded): kept, no TARE
    assert any("kept the robot's zero" in e.message for e in info.events)
    assert retry.approach is not None and retry.approach.contact_chest_n is not None
    assert first.approach is not None and first.approach.contact_chest_n is not None
    assert abs(retry.approach.contact_chest_n - first.approach.contact_chest_n) < 8.0


@pytest.mark.realtime
@pytest.mark.subprocess
def test_a_session_killed_mid_lift_leaves_watchdog_latched_cleared_only_by_the_go(
    quick_robot: Path, tmp_path: Path
) -> None:
    from liftcli.errors import PreflightError
    from liftcli.session.request import GoQuestion
    from liftcli.session.runner import run_session as session

    fast_robot = quick_robot  # parked near the person: the lift begins about 2.5 s sooner
    with emulator_with_log(fast_robot) as (url, log):
        killed = subprocess.Popen(
            [sys.executable, "-m", "liftcli", "session", "run", "demo", "--robot", "link",
             "--port", url, "--profiles-dir", str(BUNDLED_PROFILES),
             "--robot-config", str(fast_robot), "--duration", f"{LIFT_S:g}",
             "--out", str(tmp_path / "killed.mcap"), "--quiet", "--yes"],
            cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )  # fmt: skip
        try:
            # Mid-lift: the session says the lift has begun, and it runs half a second more
            # (enabled and moving).
            StdoutLines(killed.stdout).wait_for("phase: beginning of lifting")
            time.sleep(0.5)
            assert killed.poll() is None
        finally:
            killed.kill()  # no STOP, no DISABLE: the robot's watchdog stops it
            killed.wait()
            if killed.stdout is not None:
                killed.stdout.close()
        recorded = scan(tmp_path / "killed.mcap")  # what the killed host had sent: into the lift
        sent = [m.t_s for _, m in decoded(recorded, schemas.TOPIC_SETPOINT)]
        assert 0.3 < max(sent) < LIFT_S - 1.0, max(sent)
        log.wait_for(" ended (")  # the emulator has seen its host go (and latched the watchdog)
        # --yes never clears it: refused (exit 2), nothing tared or moved.
        yes = run_session(url, fast_robot, tmp_path / "yes.mcap")
        assert yes.exit_code == 2
        [line] = yes.stderr.strip().splitlines()
        assert "latched by an earlier lift (watchdog)" in line and "--yes never clears" in line
        assert not (tmp_path / "yes.mcap").exists()
        with pytest.raises(PreflightError, match=r"latched by an earlier lift \(watchdog\)"):
            session(_link_request(url, fast_robot, tmp_path / "y.mcap", assume_go=True))
        # The operator's go clears it; the approach runs; the lift's go is refused here.
        asked: list[GoQuestion] = []

        def answer(question: GoQuestion) -> bool:
            asked.append(question)
            if question.kind == "clear-fault":
                # The operator takes longer than the emulator's 2 s idle timeout: the link
                # keeps itself alive meanwhile (HEARTBEATs), and the ENABLE after it is answered.
                time.sleep(2.5)
            return question.kind == "clear-fault"

        out = tmp_path / "cleared.mcap"
        result = session(_link_request(url, fast_robot, out), confirm=answer)
    assert [q.kind for q in asked] == ["clear-fault", "lift"]
    assert asked[0].fault == "watchdog"
    assert result.outcome == "go-refused", result.reason
    assert result.approach is not None and result.approach.outcome == "contact"
