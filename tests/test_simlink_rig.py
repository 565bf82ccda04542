"""The simulated link as the link tests use it (issue 20): the emulator's robot, a hostile one,
and the sessions that drive them, over a :class:`liftcli.link.virtual.VirtualLink` in simulated
time instead of a socket in real time.

* :class:`SimEmulator` stands for ``liftcli robot emulate`` (or a ``BackgroundEmulator``): one
  endpoint factory (one robot, which outlives its connections), the emulator's link faults,
  and its log. Each connection is a new VirtualLink; :meth:`SimEmulator.install` makes it the
  ``--robot emulator`` robot of every session the test runs (``--speed max``: the session's
  own simulated clock drives the line).
* :class:`HostileEndpoints` is ``tests/hostile_robot.py``'s robot on that line: the emulator's
  honest endpoint behind a rewrite of its answers (the same rewrites), recording what the host
  sent.

The tests here check the rig itself: what its doubles do is what their socket twins do.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
from conftest import BUNDLED_PROFILES
from hostile_robot import Rewrite, honest, on_hello_ack, type_of
from typer.testing import CliRunner, Result

import liftcli.robot.factory as factory
from liftcli.cli.app import app
from liftcli.link import protocol as p
from liftcli.link.client import LinkRobot
from liftcli.link.emulator import (
    EndpointFactory,
    LinkFault,
    RobotEndpoint,
    mock_endpoint_factory,
    parse_emulator_faults,
)
from liftcli.link.virtual import VIRTUAL_URL, VirtualLink
from liftcli.pipeline import plan
from liftcli.robot.interface import Robot
from liftcli.robot.kinds import RobotKind
from liftcli.simtime import SimTime

MakeEndpoint = Callable[..., RobotEndpoint]  # (monotonic=, sleep=) -> RobotEndpoint


class SimEmulator:
    """``robot emulate`` on a simulated serial line: every connection a VirtualLink to an
    endpoint of ``make`` (one machine: the robot outlives its connections)."""

    def __init__(
        self, make: MakeEndpoint, faults: tuple[LinkFault, ...] = (), *, seed: int = 0
    ) -> None:
        self.make = make
        self.faults = tuple(faults)
        self.seed = seed
        self.log: list[str] = []  # the emulator's log: a link fault begins, a session ends
        self.links: list[VirtualLink] = []

    @classmethod
    def of(cls, lift: Any, *specs: str, seed: int = 0, **factory_kw: Any) -> SimEmulator:
        """As ``robot emulate --fault SPEC ...`` simulating ``lift``: the link's faults on the
        line, the robot's in its mock."""
        link_faults, mock_faults = parse_emulator_faults(list(specs))
        make = mock_endpoint_factory(lift, mock_faults, seed, **factory_kw)
        return cls(make, link_faults, seed=seed)

    @property
    def machine(self) -> Any:
        return self.make.machine  # type: ignore[attr-defined]

    def connect(self, sim: SimTime) -> VirtualLink:
        endpoint = self.make(monotonic=sim.now_s, sleep=lambda seconds: None)
        link = VirtualLink(sim, endpoint, faults=self.faults, seed=self.seed, log=self.log.append)
        self.links.append(link)
        return link

    def robot(
        self, sim: SimTime, clock_s: Callable[[], float] | None = None, **kwargs: Any
    ) -> LinkRobot:
        """A host's LinkRobot on a new connection (not yet connected)."""
        link = self.connect(sim)
        return LinkRobot(
            VIRTUAL_URL, clock_s, monotonic=sim.now_s, open_port=lambda url: link.port, **kwargs
        )

    def build(self, req: factory.RobotRequest) -> Robot:
        """The session's ``--robot emulator`` robot: this emulator, on the session's clock."""
        assert req.sim is not None, "a simulated link runs at --speed max"
        return self.robot(req.sim, req.clock_s, rate_hz=req.rate_hz, plan=req.lift)

    def install(self, monkeypatch: pytest.MonkeyPatch) -> SimEmulator:
        monkeypatch.setitem(factory.BUILDERS, RobotKind.EMULATOR, self.build)
        return self


@dataclass(frozen=True)
class _Raw:
    """Bytes a hostile robot sends as they are, in place of an answer."""

    wire: bytes


class HostileEndpoints:
    """``tests/hostile_robot.py``'s robot as endpoints for :class:`SimEmulator`: every answer
    of the honest endpoint through ``rewrite`` (a message, ``bytes`` sent as they are, or None:
    nothing); ``received`` the type codes of the host's frames, in order."""

    def __init__(self, lift: Any, rewrite: Rewrite = honest) -> None:
        self.factory: EndpointFactory = mock_endpoint_factory(lift)
        self.rewrite = rewrite
        self.received: list[int] = []

    @property
    def machine(self) -> Any:
        return self.factory.machine

    def got(self, kind: p.MsgType) -> bool:
        return int(kind) in self.received

    def __call__(self, **clocks: Any) -> RobotEndpoint:
        outer = self

        class Rewriting(RobotEndpoint):
            def on_frame(self, frame: p.Frame) -> tuple[p.Message, int] | None:
                outer.received.append(type_of(frame.message))
                answer = super().on_frame(frame)
                if answer is None:
                    return None
                out = outer.rewrite(frame, answer[0])
                if out is None:
                    return None
                return (_Raw(out) if isinstance(out, bytes) else out), answer[1]  # type: ignore[return-value]

            def encode(self, message: p.Message, t_us: int) -> bytes:
                if isinstance(message, _Raw):
                    return message.wire
                return super().encode(message, t_us)

        f = self.factory
        return Rewriting(
            f._make_robot,
            f.robot_config,
            machine=f.machine,
            tare_max_load_n=f.tare_max_load_n,
            **clocks,
        )


def hostile(lift: Any, rewrite: Rewrite = honest) -> tuple[SimEmulator, HostileEndpoints]:
    """A hostile robot on a simulated line: the emulator to install, and its endpoints (what
    the host sent)."""
    endpoints = HostileEndpoints(lift, rewrite)
    return SimEmulator(endpoints), endpoints


def emulator_session(*args: str) -> Result:
    """``liftcli session run ARGS --robot emulator --speed max --quiet --yes``."""
    return CliRunner().invoke(
        app,
        ["session", "run", *args, "--robot", "emulator", "--speed", "max", "--quiet", "--yes"],
    )


# -- the rig itself ------------------------------------------------------------------------------

LIFT_S = 15.0


@pytest.fixture(scope="module")
def demo() -> Any:
    return plan("demo", profiles_folder=BUNDLED_PROFILES, duration_s=LIFT_S)


@pytest.mark.slow  # a whole lift (approach and 15 s) over the simulated line
def test_an_installed_emulator_is_the_sessions_robot_and_outlives_it(
    demo: Any, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    emu = SimEmulator.of(demo).install(monkeypatch)
    out = tmp_path / "lift.mcap"
    result = emulator_session(
        "demo", "--profiles-dir", str(BUNDLED_PROFILES), "--duration", "15", "--out", str(out)
    )
    assert result.exit_code == 0, result.stderr
    [link] = emu.links
    assert not link.open and link.report.session  # a session, over, the host closed it
    assert emu.log[-1].startswith("session from sim://emulator ended (the host closed")
    assert emu.machine.received["SETPOINT"] > 1000  # the lift went to this robot
    assert emu.machine.plan is None  # the session's plan ended with it


def test_a_hostile_endpoint_rewrites_answers_and_records_the_hosts_frames(demo: Any) -> None:
    emu, robot = hostile(demo, on_hello_ack(watchdog_ms=0))
    sim = SimTime()
    link = emu.robot(sim, refuse_unfit=False)
    try:
        link.connect()
        assert link.hello_ack is not None and link.hello_ack.watchdog_ms == 0
    finally:
        link.close()
    assert robot.received[:2] == [int(p.MsgType.HELLO), int(p.MsgType.HEARTBEAT)]
    assert robot.got(p.MsgType.HELLO) and not robot.got(p.MsgType.SETPOINT)


def test_a_hostile_endpoint_sends_bytes_as_they_are_and_silence_as_nothing(demo: Any) -> None:
    sent = p.encode(7, 0, p.Heartbeat(0))
    answers = iter([sent, None])

    def rewrite(request: p.Frame, answer: p.Message) -> p.Message | bytes | None:
        return next(answers)

    emu, _ = hostile(demo, rewrite)
    sim = SimTime()
    link = emu.connect(sim)
    link.port.write(p.encode(1, 0, p.Hello(rate_hz=100, nonce=1)))
    assert link.port.read(0.1) == sent  # the bytes themselves, not an encoded answer
    link.port.write(p.encode(2, 0, p.Heartbeat(0)))
    assert link.port.read(0.1) == b""  # nothing within the 100 ms
    link.port.close()
