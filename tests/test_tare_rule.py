"""The tare rule (issue 21 point 3, docs/hardware-link.md §4.4): the robot tares only with every
sensor within 3 N of its factory zero, says which it found loaded, and keeps its zero across
sessions (TARED: since power-up); the host tares only with the holder clear of the person and
otherwise keeps the robot's zero from this power cycle, so a lowering right after a lift runs
on the same robot."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from conftest import BUNDLED_PROFILES, demo_plan
from test_simlink_rig import SimEmulator
from typer.testing import CliRunner

from liftcli.cli.app import app
from liftcli.link import protocol as p
from liftcli.link.emulator import (
    TARE_MAX_LOAD_N,
    EndpointFactory,
    mock_endpoint_factory,
    parse_emulator_faults,
)
from liftcli.mechanics.statics import ComfortForces
from liftcli.recording.reader import read_info
from liftcli.robot.mock import MockConfig, MockRobot
from liftcli.robot.person import PersonModel

RUN = ["session", "run", "demo", "--robot", "emulator", "--profiles-dir", str(BUNDLED_PROFILES)]
SENSORS = ("chest", "armpit", "foot x", "foot y")
LOADED = {
    "chest": p.StateFlag.CHEST_LOADED,
    "armpit": p.StateFlag.ARMPIT_LOADED,
    "foot x": p.StateFlag.FOOT_X_LOADED,
    "foot y": p.StateFlag.FOOT_Y_LOADED,
}


def session(out: Path, *extra: str) -> Any:
    args = [*RUN, "--speed", "max", "--yes", "--quiet", "--out", str(out), *extra]
    return CliRunner().invoke(app, args)


def events(path: Path) -> list[str]:
    from liftcli.recording import schemas
    from liftcli.recording.mcapio import scan
    from liftcli.recording.reader import decoded

    return [m.message for _, m in decoded(scan(path), schemas.TOPIC_EVENTS)]


class _Pressing(PersonModel):
    """The demo person, with a load of their own on the sensors (a hand on the holder, a foot
    on the pedal) wherever the holder is: the sensors carry it, before bias, tare and noise."""

    extra_n = (0.0, 0.0, 0.0, 0.0)

    def load(self, *args: Any, **kwargs: Any) -> Any:
        sample = super().load(*args, **kwargs)
        f = sample.forces
        carried = (f.chest_n, f.armpit_n, f.foot_x_n, f.foot_y_n)
        forces = ComfortForces(*(v + e for v, e in zip(carried, self.extra_n, strict=True)))
        return dataclasses.replace(sample, forces=forces)


def pressed_factory(sensor: str, load_n: float) -> EndpointFactory:
    """The emulator's endpoints over a mock whose ``sensor`` carries ``load_n`` at home."""
    demo = demo_plan()

    def make_robot(clock_s: Callable[[], float], msg: Any = None, start: Any = None) -> MockRobot:
        person = _Pressing(demo.trajectory, demo.robot)
        person.extra_n = tuple(load_n if s == sensor else 0.0 for s in SENSORS)  # type: ignore[assignment]
        return MockRobot(demo.robot, person, clock_s, start=start)

    return EndpointFactory(make_robot, demo.robot, TARE_MAX_LOAD_N, needs_plan=False)


class Host:
    """One host session's frames, answered by the endpoint (no line): HELLO, then commands."""

    def __init__(self, make: Any) -> None:
        self.endpoint = make()
        self.seq = 0
        self.request = 0
        self.answer(p.Hello(rate_hz=100, nonce=1))

    def answer(self, msg: p.Message) -> Any:
        self.seq += 1
        if isinstance(msg, p.Tare):
            self.request += 1
            msg = p.Tare(self.request)
        if isinstance(msg, p.Heartbeat):
            msg = p.Heartbeat(round(-15.0 * 1e6))  # before the leaning-on phase
        answer = self.endpoint.on_frame(p.Frame(self.seq, self.seq * 1000, msg))
        assert answer is not None
        return answer[0]


def test_the_limit_lies_below_the_lowest_preload() -> None:
    ap = demo_plan().robot.approach
    assert TARE_MAX_LOAD_N == 3.0
    assert ap.preload_n - ap.preload_tolerance_n > TARE_MAX_LOAD_N
    # ... and far above the residue of a tare's averaged noise (4 sigma of 50 samples)
    assert 4 * MockConfig().force_noise_n / 50**0.5 < TARE_MAX_LOAD_N


@pytest.mark.parametrize("sensor", SENSORS)
def test_a_tare_with_any_one_sensor_loaded_is_refused_and_names_it(sensor: str) -> None:
    make = pressed_factory(sensor, 4.0)  # above 3 N; under the old 20 N, the feet unchecked
    host = Host(make)
    refused = host.answer(p.Tare(0))
    assert refused.ack_result == p.Ack.NOT_ALLOWED
    assert refused.flags & (LOADED[sensor] | p.StateFlag.TARED) == LOADED[sensor]
    others = [LOADED[s] for s in SENSORS if s != sensor]
    assert not any(refused.flags & f for f in others)
    assert make.machine.tares_done == 0
    assert f"TARE refused (not-allowed): loaded ({sensor} " in (host.endpoint.note or "")


@pytest.mark.parametrize("sensor", SENSORS)
def test_a_tare_under_the_limit_is_carried_out(sensor: str) -> None:
    make = pressed_factory(sensor, 2.0)  # a load below the limit: unloaded by the rule
    tared = Host(make).answer(p.Tare(0))
    assert tared.ack_result == p.Ack.OK and tared.flags & p.StateFlag.TARED
    assert not tared.flags & LOADED[sensor]


def test_a_person_pressing_the_preload_at_power_up_is_not_tared_in() -> None:
    """The holder powered up at the lift's start pose, on the seated person's chest at the
    approach's preload (15 N): refused, every loaded sensor named."""
    demo = demo_plan()
    x, y, a = (float(v) for v in demo.trajectory.evaluate(0.0)[0])
    make = mock_endpoint_factory(demo, power_up=(x, y, a))
    refused = Host(make).answer(p.Tare(0))
    assert refused.ack_result == p.Ack.NOT_ALLOWED and refused.flags & p.StateFlag.CHEST_LOADED
    assert make.machine.tares_done == 0


@pytest.mark.parametrize("sensor", ["chest", "foot y"])
def test_the_session_is_refused_before_motion_naming_the_loaded_sensor(
    sensor: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    make = pressed_factory(sensor, 4.0)
    SimEmulator(make).install(monkeypatch)
    out = tmp_path / "x.mcap"
    result = session(out)
    assert result.exit_code == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, lines
    assert "refused TARE (not-allowed" in lines[0] and f"the {sensor} sensor loaded" in lines[0]
    assert make.machine.tares_done == 0 and "SETPOINT" not in make.machine.received
    assert not out.exists()


def test_a_person_closer_than_planned_pressing_at_the_standoff_refuses_the_session(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The holder powered up at the standoff (clear of the chest by the host's rule), the person
    sitting 40 mm closer than planned: the chest pressed by 15 N. The host sends its TARE; the
    robot refuses it (before 2.1 it tared the 15 N in, and the lift then read a broken
    sensor)."""
    demo = demo_plan()
    x, y, a = (float(v) for v in demo.trajectory.evaluate(0.0)[0])
    standoff = demo.robot.approach.standoff_m
    _, faults = parse_emulator_faults([f"early-contact:{standoff * 1000:g}"])
    make = mock_endpoint_factory(demo, faults, power_up=(x - standoff, y, a))
    SimEmulator(make).install(monkeypatch)
    result = session(tmp_path / "x.mcap")
    assert result.exit_code == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "the chest" in lines[0] and "refused TARE" in lines[0], lines
    assert make.machine.tares_done == 0 and "SETPOINT" not in make.machine.received


def lift_on_one_robot(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> tuple[EndpointFactory, Path, Path]:
    """The emulator with no profile of its own, installed, and a lift on it that completed: the
    emulator's factory, the lift's recording and where a lowering's is to go."""
    make = mock_endpoint_factory(None)
    SimEmulator(make).install(monkeypatch)
    lift, lower = tmp_path / "lift.mcap", tmp_path / "lower.mcap"
    first = session(lift)
    assert first.exit_code == 0, first.stderr
    return make, lift, lower


@pytest.mark.slow  # two whole sessions
def test_a_lift_then_a_lowering_on_one_robot_completes_on_the_lifts_zero(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    make, _, lower = lift_on_one_robot(tmp_path, monkeypatch)
    assert make.machine.tares_done == 1
    robot = make.machine.robot
    assert robot is not None
    second = session(lower, "--lower")
    assert second.exit_code == 0, second.stderr
    assert read_info(lower).end["outcome"] == "completed"
    # The lowering sent no TARE: it kept the zero the lift took at home, and said so.
    assert make.machine.tares_done == 1
    said = events(lower)
    assert any("kept the robot's zero from its earlier tare" in e for e in said), said
    assert not any("tared at the standoff" in e for e in said)


def test_tared_means_a_zero_since_power_up_and_outlives_the_session() -> None:
    make = mock_endpoint_factory(demo_plan())
    first = Host(make)
    assert not first.answer(p.Heartbeat(0)).flags & p.StateFlag.TARED  # powered up untared
    assert first.answer(p.Tare(0)).flags & p.StateFlag.TARED
    first.endpoint.close()
    second = Host(make)  # the next host's session: the robot still holds that zero
    assert second.answer(p.Heartbeat(0)).flags & p.StateFlag.TARED


@pytest.mark.slow  # a whole session
def test_a_host_that_enabled_nothing_leaves_the_person_as_they_were(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A host that says HELLO and sends HEARTBEATs at a session time just before its lift's
    start, and leaves: it never enabled the robot, so it held nobody, and the person is as
    before it (seated, not leaning on). Found by a hostile host: the person had been left
    leaning on fully, and the next, sound session stopped in its approach at 63 N."""
    make = mock_endpoint_factory(None)
    SimEmulator(make).install(monkeypatch)
    bad = make()
    bad.on_frame(p.Frame(1, 1000, p.Hello(rate_hz=100, nonce=7)))
    for k in range(10):
        bad.on_frame(p.Frame(2 + k, 2000 + 1000 * k, p.Heartbeat(-1)))
    bad.close()
    assert "ENABLE" not in make.machine.received
    out = tmp_path / "after.mcap"
    result = session(out)
    assert result.exit_code == 0, result.stderr
    assert read_info(out).end["outcome"] == "completed"
