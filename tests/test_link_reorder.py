"""Frames out of order (issue 20): the emulator's ``reorder`` link fault, and what the robot and
the host do with a frame that arrives after a later one (``docs/hardware-link.md`` §3, §8).

A byte stream never reorders its bytes; something between the two ends that buffers whole
frames can. The fault holds a frame back until the next frame in its direction has passed,
either way. The robot answers a late host frame but moves nothing back (its clock, its
setpoint); the host takes no STATE older than one it has (by the robot's ``seq``), and a
request's answer is the STATE that answers one of its own copies.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import random
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pytest
from conftest import BUNDLED_PROFILES, FAST_AXES_TOML
from test_simlink_rig import SimEmulator, emulator_session

from liftcli.errors import InputError
from liftcli.link import protocol as p
from liftcli.link.client import LinkRobot
from liftcli.link.emulator import (
    ConnectionReport,
    Conversation,
    LinkFault,
    RobotEndpoint,
    mock_endpoint_factory,
    parse_emulator_fault,
)
from liftcli.link.link_faults import ConnectionFaults
from liftcli.link.virtual import VIRTUAL_URL, VirtualLink
from liftcli.pipeline import plan
from liftcli.robot.interface import Setpoint
from liftcli.simtime import SimTime

PERIOD_S = 0.02  # the loop of robot simulate (50 Hz)


@pytest.fixture(scope="module")
def lift(tmp_path_factory: pytest.TempPathFactory) -> Any:
    robot = tmp_path_factory.mktemp("robot") / "fast.toml"
    robot.write_text(FAST_AXES_TOML, encoding="utf-8")
    return plan("demo", profiles_folder=BUNDLED_PROFILES, robot_config=robot, duration_s=15)


# -- the fault: its grammar ------------------------------------------------------------------------


def test_reorder_is_written_as_drop_and_corrupt_are() -> None:
    fault = parse_emulator_fault("reorder:0.2@3")
    assert fault == LinkFault("reorder", 3.0, 0.2)
    assert parse_emulator_fault(fault.spec()) == fault  # recorded, read back
    everywhere = parse_emulator_fault("reorder")  # the default share, from the start
    assert everywhere == LinkFault("reorder", -math.inf, 0.1)
    assert isinstance(everywhere, LinkFault) and everywhere.active(-600.0)
    with pytest.raises(InputError, match=r"fraction 1\.5 is outside 0-1"):
        parse_emulator_fault("reorder:1.5")


# -- the fault: what it does to the frames -------------------------------------------------------


class _Numbered:
    """An endpoint stand-in: answers every host frame with a STATE naming it (ack_seq), its
    own frames numbered as a robot numbers them."""

    tare_delay_s = 0.0
    rx_corrupt = 0

    def __init__(self) -> None:
        self.received: list[int] = []  # the host frames' seq, in the order they arrived
        self.tx_seq = 0

    def session_time_s(self) -> float | None:
        return 0.0

    def on_frame(self, frame: p.Frame) -> tuple[p.Message, int]:
        self.received.append(frame.seq)
        state = p.State(frame.seq, 0, p.Mode.DISABLED, 0, 0, p.StateFlag(0), 0, 0, *[0.0] * 10)
        return state, frame.t_us

    def encode(self, message: p.Message, t_us: int) -> bytes:
        self.tx_seq += 1
        return p.encode(self.tx_seq, t_us, message)

    def close(self) -> None:
        pass


def _conversation(
    share: float, seed: int = 0
) -> tuple[Conversation, _Numbered, list[bytes], ConnectionReport]:
    endpoint = _Numbered()
    sent: list[bytes] = []
    report = ConnectionReport("test")
    faults = ConnectionFaults((LinkFault("reorder", -math.inf, share),), random.Random(seed))
    c = Conversation(
        endpoint,  # type: ignore[arg-type]
        faults,
        report,
        now=lambda: 0.0,
        send=sent.append,
        later=lambda due, wire: sent.append(wire),
    )
    return c, endpoint, sent, report


def _answers(sent: list[bytes]) -> list[tuple[int, int]]:
    """(the robot's seq, the host frame it answers) of every frame sent."""
    out = []
    for wire in sent:
        frame = p.decode(wire[1:-1])
        assert isinstance(frame.message, p.State)
        out.append((frame.seq, frame.message.ack_seq))
    return out


def test_a_reordered_frame_follows_the_next_one_either_way() -> None:
    c, endpoint, sent, report = _conversation(1.0)
    for seq in range(1, 6):
        assert c.feed(p.encode(seq, 0, p.Heartbeat()))
    # to the robot: every other frame is held and follows the next one; 5 waits for a 6th
    assert endpoint.received == [2, 1, 4, 3]
    assert report.reordered_in == 3  # 1, 3 and 5
    # back: the answer to 2 (the robot's first frame) is held and follows the answer to 1
    assert _answers(sent) == [(2, 1), (1, 2), (4, 3), (3, 4)]
    assert report.reordered_out == 2 and report.frames_out == 4


def test_reordering_loses_nothing_and_moves_a_frame_by_one_place() -> None:
    c, endpoint, sent, report = _conversation(0.3, seed=4)
    for seq in range(1, 401):
        c.feed(p.encode(seq, 0, p.Heartbeat()))
    got = endpoint.received
    assert report.reordered_in > 50 and report.reordered_out > 50
    assert sorted(got) == list(range(1, len(got) + 1)) and len(got) >= 399  # a last one held
    assert all(abs(seq - (i + 1)) <= 1 for i, seq in enumerate(got))
    robot_seqs = [robot for robot, _ in _answers(sent)]
    assert sorted(robot_seqs) == list(range(1, len(robot_seqs) + 1))
    assert all(abs(seq - (i + 1)) <= 1 for i, seq in enumerate(robot_seqs))
    # the same seed, the same frames: byte for byte
    again, _, sent_again, _ = _conversation(0.3, seed=4)
    for seq in range(1, 401):
        again.feed(p.encode(seq, 0, p.Heartbeat()))
    assert sent_again == sent
    other, _, sent_other, _ = _conversation(0.3, seed=5)
    for seq in range(1, 401):
        other.feed(p.encode(seq, 0, p.Heartbeat()))
    assert sent_other != sent


# -- the robot: a late host frame moves nothing back ------------------------------------------


class _Host:
    """Host frames straight to a RobotEndpoint, each with the seq the test gives it."""

    def __init__(self, endpoint: RobotEndpoint, clock: list[float]) -> None:
        self.endpoint = endpoint
        self.clock = clock  # the robot's monotonic clock, [s]

    def send(self, seq: int, message: p.Message, t_s: float) -> tuple[p.State, int]:
        """``message`` as host frame ``seq``, sent at session time ``t_s`` (the link clock
        runs 10 s ahead of it)."""
        if isinstance(message, p.Heartbeat | p.Setpoint):
            message = dataclasses.replace(message, session_t_us=round(t_s * 1e6))
        answer = self.endpoint.on_frame(p.Frame(seq, round((t_s + 10.0) * 1e6), message))
        assert answer is not None and isinstance(answer[0], p.State), answer
        return answer[0], answer[1]


@contextmanager
def _enabled(lift: Any) -> Iterator[tuple[_Host, RobotEndpoint, p.State]]:
    clock = [0.0]
    endpoint = mock_endpoint_factory(lift)(monotonic=lambda: clock[0])
    host = _Host(endpoint, clock)
    endpoint.on_frame(p.Frame(1, 0, p.Hello(rate_hz=50, nonce=1)))
    first, _ = host.send(2, p.Heartbeat(), -5.0)
    assert host.send(3, p.Enable(request=1), -5.0)[0].mode == p.Mode.ENABLED
    try:
        yield host, endpoint, first
    finally:
        endpoint.close()


def test_a_late_frame_does_not_turn_the_robots_clock_back(lift: Any) -> None:
    with _enabled(lift) as (host, endpoint, _):
        _, stamp_newer = host.send(5, p.Heartbeat(), -4.0)
        host.clock[0] += 0.001
        # frame 4, sent 20 ms before frame 5, arrives 1 ms after it
        late, stamp_late = host.send(4, p.Heartbeat(), -4.02)
        assert late.ack_seq == 4 and late.ack_result == p.Ack.OK  # answered all the same
        assert p.t_us_elapsed(stamp_newer, stamp_late) == 1000  # sampled 1 ms after frame 5
        assert endpoint.session_time_s() == pytest.approx(-3.999)  # not -4.02 + 0.001
        # a late frame is one frame missing from the host's seq when frame 5 came, not two
        assert endpoint.rx_lost == 1
        host.send(6, p.Heartbeat(), -3.98)
        assert endpoint.rx_lost == 1


def test_a_setpoint_older_than_the_one_followed_is_not_followed(lift: Any) -> None:
    with _enabled(lift) as (host, _, first):
        here = (first.x_m, first.y_m, first.alpha_rad)
        away = p.Setpoint(here[0] - 0.01, here[1], here[2], 0.0, 0.0, 0.0)
        stay = p.Setpoint(*here, 0.0, 0.0, 0.0)
        assert host.send(5, away, -4.0)[0].ack_result == p.Ack.OK
        # the setpoint sent before it, late: answered OK (the robot is enabled), not followed
        assert host.send(4, stay, -4.02)[0].ack_result == p.Ack.OK
        for k in range(1, 26):  # half a second
            host.clock[0] += PERIOD_S
            state, _ = host.send(5 + k, p.Heartbeat(), -4.0 + k * PERIOD_S)
        assert state.x_m == pytest.approx(here[0] - 0.01, abs=0.002)  # it went to the newer
        # a late setpoint while the robot is disabled is refused as any setpoint is
        host.send(40, p.Disable(request=2), -3.0)
        assert host.send(39, stay, -3.02)[0].ack_result == p.Ack.NOT_ENABLED


def test_a_hello_is_never_late(lift: Any) -> None:
    with _enabled(lift) as (host, endpoint, _):
        host.send(9, p.Heartbeat(), -4.0)
        # the host opened the port again: its frames are numbered from 1 again
        endpoint.on_frame(p.Frame(1, 0, p.Hello(rate_hz=50, nonce=2)))
        host.send(2, p.Heartbeat(), -3.9)
        assert endpoint.session_time_s() == pytest.approx(-3.9)
        assert endpoint.rx_lost == 0


# -- the host: no older STATE taken for a newer one -------------------------------------------


@contextmanager
def _reordered_line(
    lift: Any, share: float, seed: int
) -> Iterator[tuple[LinkRobot, VirtualLink, SimTime]]:
    """A host on the simulated serial line to the emulator, its frames reordered either way
    with ``share`` from 1 s on the line's time (the session clock runs from -10 s: before the
    lift, the holder clear of the person)."""
    sim = SimTime()
    emu = SimEmulator(mock_endpoint_factory(lift), (LinkFault("reorder", -9.0, share),), seed=seed)
    link = emu.connect(sim)
    robot = LinkRobot(
        VIRTUAL_URL,
        lambda: sim.now_s() - 10.0,
        monotonic=sim.now_s,
        open_port=lambda url: link.port,
        rate_hz=50,
    )
    try:
        yield robot, link, sim
    finally:
        robot.close()


def _cycles(robot: LinkRobot, sim: SimTime, n: int) -> list[Any]:
    """``n`` control cycles as the session runs them: read, then hold where the robot is."""
    states = []
    start_ns = sim.now_ns()
    for k in range(1, n + 1):
        state = robot.read_state()
        states.append(state)
        robot.command(Setpoint(sim.now_s(), state.x_m, state.y_m, state.alpha_rad))
        sim.run_until_ns(start_ns + round(k * PERIOD_S * 1e9))
    return states


def test_the_host_never_takes_an_older_state_for_a_newer_one(lift: Any) -> None:
    with _reordered_line(lift, 0.02, seed=3) as (robot, link, sim):
        robot.connect()
        robot.tare()
        robot.enable()
        states = _cycles(robot, sim, 350)  # 7 s at 50 Hz, reordered from 1 s on
        stats = robot.link_stats()
        report = link.report
    assert report.reordered_in > 5 and report.reordered_out > 5
    # each reordering costs one unanswered frame, at most (§8), and the robot counts a late
    # host frame once; its counters reach the host as they are, never wrapped back
    assert stats.robot_rx_lost == link.endpoint.rx_lost <= report.reordered_in
    assert 0 < stats.lost <= report.reordered_in + report.reordered_out
    assert robot.late_states > 5  # STATEs that came after a later one: not taken
    for before, after in itertools.pairwise(states):
        assert after.seq >= before.seq  # the robot's sample number never goes back
        assert after.t_s >= before.t_s  # nor its sample time
    assert robot.health() is None  # within the budget


def test_a_disable_that_overtakes_a_setpoint_is_no_refusal_of_the_lift(lift: Any) -> None:
    """Every frame held back behind the next, either way: the last SETPOINT reaches the robot
    after the DISABLE sent behind it, and is refused (the robot is disabled by then). The host
    sent that DISABLE itself: no refusal of the lift. The DISABLE's answer is the STATE that
    answers one of its own copies, not the newest STATE (which answers the SETPOINT)."""
    with _reordered_line(lift, 0.0, seed=0) as (robot, link, sim):
        robot.connect()
        robot.tare()
        robot.enable()
        state = robot.read_state()
        link.conversation.faults = ConnectionFaults(
            (LinkFault("reorder", -math.inf, 1.0),), random.Random(0)
        )
        robot.command(Setpoint(sim.now_s(), state.x_m, state.y_m, state.alpha_rad))  # held
        robot.disable()  # overtakes it, and is sent again until a copy's answer comes
        link.conversation.faults = ConnectionFaults((), random.Random(0))
        assert robot.wire_state is not None and robot.wire_state.mode == p.Mode.DISABLED
        robot.read_state()
        assert robot.health() is None  # no "refused SETPOINT": the robot did as told
    assert link.report.reordered_in >= 1 and robot.late_states >= 1
    assert link.endpoint.machine.received["SETPOINT"] == 1


@pytest.mark.slow  # a whole session over the simulated line: over 1 s of CPU
@pytest.mark.parametrize(("share", "completes"), [(0.02, True), (0.6, False)])
def test_a_lift_rides_out_light_reordering_and_stops_on_heavy(
    tmp_path: Path, share: float, completes: bool
) -> None:
    from liftcli.recording import schemas
    from liftcli.recording.mcapio import scan
    from liftcli.recording.reader import decoded, read_info

    out = tmp_path / "lift.mcap"
    result = emulator_session(
        "demo",
        "--profiles-dir",
        str(BUNDLED_PROFILES),
        "--duration",
        "15",
        "--out",
        str(out),
        "--fault",
        f"reorder:{share}@2",
    )
    info = read_info(out)
    if completes:
        assert result.exit_code == 0, result.stderr
        assert info.end["outcome"] == "completed"
    else:
        assert result.exit_code == 3, result.stderr
        assert "went unanswered" in info.end["reason"]
        assert 2.0 <= float(info.end["stopped_at_s"]) <= 2.5
    times = [s.t_s for _, s in decoded(scan(out), schemas.TOPIC_STATE)]
    assert times == sorted(times)  # no state recorded out of its time
