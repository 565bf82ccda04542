"""The robot contract, checked on every implementation (the hardware link joins ``ROBOTS``).

Each entry builds a connected-but-not-enabled robot for the demo lift and a function that
lets time pass (a simulated clock for the mock; a real wait for a robot that runs in real
time). The tests only use the :class:`liftcli.robot.interface.Robot` interface.
"""

from __future__ import annotations

import contextlib
import gc
import itertools
import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import pytest
from conftest import BUNDLED_PROFILES

from liftcli.errors import RobotStateError
from liftcli.pipeline import plan
from liftcli.robot.interface import Flag, Robot, RobotState, Setpoint
from liftcli.session.clock import collector_held

DT_S = 0.01


@dataclass
class Rig:
    robot: Robot
    wait: Callable[[float], None]  # let this much time pass (s)


def _demo_plan():  # type: ignore[no-untyped-def]
    return plan(
        "demo",
        profiles_folder=BUNDLED_PROFILES,
    )


def _mock_rig() -> Rig:
    from liftcli.robot.mock import MockRobot
    from liftcli.robot.person import PersonModel
    from liftcli.session.clock import SimulatedClock

    p = _demo_plan()
    clock = SimulatedClock()
    robot = MockRobot(p.robot, PersonModel(p.trajectory, p.robot), clock.now_s)
    return Rig(robot, clock.advance_s)


def _link_rig() -> Rig:
    """The hardware link's client against the emulator (the mock's physics) over TCP."""
    import time
    import weakref

    from liftcli.link.client import LinkRobot
    from liftcli.link.emulator import BackgroundEmulator, mock_endpoint_factory
    from liftcli.session.clock import SimulatedClock

    emulator = BackgroundEmulator(mock_endpoint_factory(_demo_plan(), (), 0))
    clock = SimulatedClock()  # the host's session clock, stepped with real time

    def wait(seconds: float) -> None:
        clock.advance_s(seconds)
        time.sleep(seconds)

    robot = LinkRobot(emulator.socket_url, clock.now_s)
    weakref.finalize(robot, emulator.close)
    return Rig(robot, wait)


def _simulated_link_rig() -> Rig:
    """The same client against the same emulator over a simulated serial line (921600 baud),
    on one simulated clock: the host's waits for answers run the robot's side."""
    from liftcli.link.virtual import emulated_robot
    from liftcli.session.clock import SimulatedClock

    clock = SimulatedClock()
    robot = emulated_robot(_demo_plan(), clock.now_s, rate_hz=100.0, sim=clock.sim)
    return Rig(robot, clock.advance_s)


ROBOTS: dict[str, Callable[[], Rig]] = {
    "mock": _mock_rig,
    "link": _link_rig,
    "simulated-link": _simulated_link_rig,
}


@pytest.fixture(
    params=[
        # The link runs in real time against the emulator on a socket.
        pytest.param(name, marks=[pytest.mark.realtime] if name == "link" else [])
        for name in sorted(ROBOTS)
    ]
)
def rig(request: pytest.FixtureRequest) -> Iterator[Rig]:
    r = ROBOTS[request.param]()
    # In real time, the collector held, as a real-time session holds it
    # (session.clock.collector_held): a full collection in a test worker that has run hundreds
    # of tests stops the in-process emulator and the host together, for longer than the link's
    # 4 ms wait for an answer. In simulated time a collection only takes longer.
    real_time = request.param == "link"
    if real_time:
        gc.collect()
    with collector_held() if real_time else contextlib.nullcontext():
        yield r
    r.robot.close()


def _stream(rig: Rig, target: tuple[float, float, float], seconds: float) -> list[RobotState]:
    """Command ``target`` every cycle for ``seconds``; the states read along the way."""
    states = []
    for _ in range(round(seconds / DT_S)):
        rig.robot.command(Setpoint(0.0, *target))
        rig.wait(DT_S)
        states.append(rig.robot.read_state())
    return states


def _offset(state: RobotState, dx: float, dy: float, da: float) -> tuple[float, float, float]:
    return (state.x_m + dx, state.y_m + dy, state.alpha_rad + da)


def test_handshake_reports_three_axes_and_their_limits(rig: Rig) -> None:
    info = rig.robot.connect()
    assert [a.name for a in info.axes] == ["x", "y", "alpha"]
    for axis in info.axes:
        assert axis.min < axis.max and axis.max_speed > 0 and axis.max_accel > 0
    assert info.kind and info.link and info.firmware
    assert rig.robot.read_state().has(Flag.CONNECTED)


def test_no_motion_before_enable(rig: Rig) -> None:
    rig.robot.connect()
    before = rig.robot.read_state()
    with pytest.raises(RobotStateError):
        rig.robot.command(Setpoint(0.0, *_offset(before, 0.05, 0.05, 0.1)))
    rig.wait(0.5)
    after = rig.robot.read_state()
    assert after.position() == pytest.approx(before.position(), abs=1e-3)
    assert not after.has(Flag.ENABLED)


def test_fresh_samples_advance_seq(rig: Rig) -> None:
    rig.robot.connect()
    seqs = []
    for _ in range(5):
        rig.wait(DT_S)
        seqs.append(rig.robot.read_state().seq)
    assert seqs == sorted(seqs) and len(set(seqs)) == 5


def test_tare_sets_the_flag(rig: Rig) -> None:
    rig.robot.connect()
    assert not rig.robot.read_state().has(Flag.TARED)
    rig.robot.tare()
    assert rig.robot.read_state().has(Flag.TARED)


def test_enabled_motion_follows_within_the_axis_limits(rig: Rig) -> None:
    info = rig.robot.connect()
    rig.robot.tare()
    rig.robot.enable()
    start = rig.robot.read_state()
    target = _offset(start, 0.06, 0.06, math.radians(4))
    states = _stream(rig, target, 2.0)
    end = states[-1]
    assert end.position() == pytest.approx(target, abs=2e-3)
    for j, axis in enumerate(info.axes):
        assert max(abs(s.velocity()[j]) for s in states) <= axis.max_speed * 1.001
        assert _max_accel(states, j) <= axis.max_accel * 1.001


def _max_accel(states: list[RobotState], j: int) -> float:
    """Largest velocity change per second between fresh samples, on the robot's own clock
    (a robot in real time does not sample exactly every DT_S)."""
    fresh = [s for a, s in itertools.pairwise(states) if s.seq != a.seq]
    fresh = states[:1] + fresh
    return max(
        abs(b.velocity()[j] - a.velocity()[j]) / (b.t_s - a.t_s)
        for a, b in itertools.pairwise(fresh)
        if b.t_s > a.t_s
    )


def _stop_from_motion(rig: Rig) -> tuple[list[RobotState], list[RobotState]]:
    rig.robot.connect()
    rig.robot.tare()
    rig.robot.enable()
    start = rig.robot.read_state()
    # Toward the workspace's inside: the lift starts near the x range's far end.
    moving = _stream(rig, _offset(start, -0.2, -0.2, math.radians(20)), 0.6)
    rig.robot.protective_stop()
    stopping = []
    for _ in range(200):
        rig.wait(DT_S)
        stopping.append(rig.robot.read_state())
        if stopping[-1].has(Flag.HELD):
            break
    return moving, stopping


def test_protective_stop_decelerates_smoothly_then_holds(rig: Rig) -> None:
    info = rig.robot.connect()
    moving, stopping = _stop_from_motion(rig)
    assert any(abs(v) > 0.01 for v in moving[-1].velocity()), "the robot was not moving"
    assert stopping[-1].has(Flag.HELD) and stopping[-1].has(Flag.FAULT)
    assert stopping[-1].at_rest()
    trace = [moving[-1], *stopping]
    for j, axis in enumerate(info.axes):
        # No jump in velocity: every change is within what the acceleration limit allows.
        assert _max_accel(trace, j) <= axis.max_accel * 1.001
        for a, b in itertools.pairwise(trace):  # no jump in position
            dt = max(b.t_s - a.t_s, 0.0)
            # + 1e-3: encoder noise (the mock's alpha noise makes a step's sigma 0.25 mrad)
            assert abs(b.position()[j] - a.position()[j]) <= axis.max_speed * dt * 1.01 + 1e-3
    held = rig.robot.read_state()
    rig.wait(0.5)
    assert rig.robot.read_state().position() == pytest.approx(held.position(), abs=1e-3)


def test_a_stop_latches_until_enable(rig: Rig) -> None:
    rig.robot.connect()
    _, stopping = _stop_from_motion(rig)
    held = stopping[-1]
    with pytest.raises(RobotStateError):
        rig.robot.command(Setpoint(0.0, *_offset(held, 0.01, 0.0, 0.0)))
    rig.robot.protective_stop()  # again: harmless
    rig.robot.acknowledge_fault()  # the operator's word: the next enable clears this fault
    rig.robot.enable()
    state = rig.robot.read_state()
    assert not state.has(Flag.FAULT) and state.has(Flag.ENABLED)
    target = _offset(state, 0.02, 0.0, 0.0)
    assert _stream(rig, target, 1.5)[-1].x_m == pytest.approx(target[0], abs=2e-3)


def test_disable_ends_motion(rig: Rig) -> None:
    rig.robot.connect()
    rig.robot.enable()
    start = rig.robot.read_state()
    rig.robot.disable()
    with pytest.raises(RobotStateError):
        rig.robot.command(Setpoint(0.0, *_offset(start, 0.05, 0.0, 0.0)))
    rig.wait(0.3)
    assert rig.robot.read_state().position() == pytest.approx(start.position(), abs=1e-3)


def test_close_twice_is_harmless_and_leaves_it_closed(rig: Rig) -> None:
    rig.robot.connect()
    rig.robot.close()
    rig.robot.close()  # again: no error
    _assert_refuses_everything(rig.robot)


def test_a_closed_robot_refuses_commands_and_reads(rig: Rig) -> None:
    rig.robot.connect()
    rig.robot.tare()
    rig.robot.enable()
    setpoint = Setpoint(0.0, *rig.robot.read_state().position())
    rig.robot.command(setpoint)  # enabled and streaming: accepted
    rig.robot.close()
    _assert_refuses_everything(rig.robot, setpoint)


def _assert_refuses_everything(robot: Robot, setpoint: Setpoint | None = None) -> None:
    with pytest.raises(RobotStateError):
        robot.read_state()
    with pytest.raises(RobotStateError):
        robot.command(setpoint or Setpoint(0.0, 0.4, 1.2, 0.5))


def test_every_sample_is_well_formed_on_the_robots_own_clock(rig: Rig) -> None:
    """What the robot itself reports, while moving: finite numbers, only the documented
    flag bits, a clock that never runs back, ``seq`` that grows only with fresh samples."""
    rig.robot.connect()
    rig.robot.tare()
    rig.robot.enable()
    start = rig.robot.read_state()
    states = [start, *_stream(rig, _offset(start, 0.02, 0.02, 0.03), 0.5)]
    known = 0
    for flag in Flag:
        known |= flag
    for s in states:
        assert all(math.isfinite(float(v)) for v in s.as_tuple()), s
        assert s.flags & ~known == 0, f"undocumented flag bits in {s.flags:#x}"
        assert s.has(Flag.CONNECTED) and s.has(Flag.TARED) and s.has(Flag.ENABLED)
    for a, b in itertools.pairwise(states):
        assert b.seq >= a.seq and b.t_s >= a.t_s
        if b.seq == a.seq:  # not fresh: the same sample again
            assert b == a
    assert any(abs(v) > 0.0 for v in states[-1].velocity()), "the robot did not move"
    assert RobotState.from_tuple(states[-1].as_tuple()) == states[-1]
