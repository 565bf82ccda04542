"""``liftcli robot emulate``: the robot's side of the wire protocol, on the mock's physics.

The emulator is what a session on the link is tested against when no robot is at hand. It
serves ``docs/hardware-link.md`` byte for byte over a real socket, and behind the protocol
runs the simulated robot (:class:`liftcli.robot.mock.MockRobot`: the same axes, person, forces
and robot faults as ``--robot mock``). On top it injects the link's own faults:

=================  ================================================  ======================
kind               from ``T_S`` on                                   VALUE (default)
=================  ================================================  ======================
``drop``           each frame, either way, is lost with this chance  fraction 0-1 (0.1)
``corrupt``        each frame, either way, arrives with a bad CRC    fraction 0-1 (0.1)
``delay``          every frame to the host is sent this much later   seconds (0.02)
``reorder``        each frame, either way, is held back and arrives  fraction 0-1 (0.1)
                   right after the next one in its direction
``disconnect``     the emulator closes the connection                none
``silence``        the emulator stops sending (the robot still runs  none
                   and still hears the host)
``slow-tare``      a TARE takes this long before it is answered      seconds (0.045)
=================  ================================================  ======================

plus the mock's ``chest-spike``, ``sensor-freeze``, ``axis-fault``, ``no-contact`` and
``early-contact``. ``T_S`` is session time: the host's session clock (HEARTBEAT and SETPOINT
carry it), negative before the lift (a fault at a negative time comes in the approach); without
``@T_S`` a ``drop``, ``corrupt``, ``delay``, ``reorder`` or ``slow-tare`` is on from the start,
a ``disconnect`` or ``silence`` comes at the lift's start (0).

One connection is one session, and one session runs at a time: a HELLO on a second connection
while a session runs is answered BUSY and that connection closed. Connections are served on
their own threads, so an idle or half-open one cannot hold the others up: a connection without
a HELLO within :data:`HANDSHAKE_TIMEOUT_S`, or a session silent for :data:`IDLE_TIMEOUT_S`, is
closed. The simulated robot outlives a connection as a real one does (its pose, its motion, a
latched fault, its tare), and so does its person: as the last host left them, leaning on the
holder as much as they did (after a lift: resting on it at C4), whatever the next host's clock
says; a host that never had the robot enabled held nobody and leaves them as it found them.
It simulates the person and lift of the session's PLAN (docs/hardware-link.md §4.10) until
that session ends; a PLAN's person takes over the lean of the one before, at the PLAN's start
(a lowering after its lift: on the holder at C4 from its first STATE). A PLAN it cannot simulate
is answered INVALID (:func:`plan_from_message` states the bounds).

It needs no profile of its own: between sessions the mock holds :data:`IDLE_PERSON`, a
placeholder nobody is lifted as, and a host that sends no PLAN is refused the motion (ENABLE
from DISABLED, and SETPOINT, answered NOT_ALLOWED). Given a lift of its own
(:func:`mock_endpoint_factory` with a plan: ``robot emulate --profile``, and the tests), it
simulates that person for a host that sends no PLAN, as in 1.x.

The pieces live in modules of their own, and every name stays importable from here:
:mod:`~liftcli.link.link_faults` (the link's faults and their parsing),
:mod:`~liftcli.link.endpoint` (the robot's side of one session, over
:mod:`~liftcli.link.machine`, :mod:`~liftcli.link.host_clock`, :mod:`~liftcli.link.tare_check`
and :mod:`~liftcli.link.robot_reports`), :mod:`~liftcli.link.plan_check` (PLAN's acceptance),
:mod:`~liftcli.link.conversation` (one connection's frames through the faults) and
:mod:`~liftcli.link.emulator_server` (serving over TCP and on a pty). This module builds the
emulator's robot and runs ``robot emulate``.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from ipaddress import ip_address
from pathlib import Path
from typing import TYPE_CHECKING
from urllib.parse import urlsplit

from liftcli.errors import InputError, Remedy
from liftcli.link import protocol as p
from liftcli.link.conversation import (
    HANDSHAKE_TIMEOUT_S,
    IDLE_TIMEOUT_S,
    TICK_S,
    ConnectionReport,
    Conversation,
)
from liftcli.link.emulator_server import (
    BUSY_GRACE_S,
    BUSY_LINGER_S,
    MAX_CONNECTIONS,
    BackgroundEmulator,
    EmulatorServer,
    PtyEmulator,
)
from liftcli.link.endpoint import EMULATOR_FIRMWARE, MAX_RATE_HZ, NO_PLAN_NOTE, RobotEndpoint
from liftcli.link.link_faults import (
    DEFAULT_DELAY_S,
    DEFAULT_FRACTION,
    DEFAULT_TARE_DELAY_S,
    EMULATOR_FAULT_KINDS,
    LINK_FAULT_KINDS,
    LINK_FAULT_SYNTAX,
    LinkFault,
    emulator_fault_kinds_help,
    parse_emulator_fault,
    parse_emulator_faults,
)
from liftcli.link.machine import Machine, MakeRobot
from liftcli.link.plan_check import (
    IDLE_PERSON,
    KEY_ALPHA_TOLERANCE_RAD,
    KEY_POSITION_TOLERANCE_M,
    KEY_TIME_TOLERANCE_S,
    idle_trajectory,
    plan_from_message,
)
from liftcli.link.tare_check import LOADED_FLAGS, SENSOR_NAMES, TARE_MAX_LOAD_N
from liftcli.robot import faults as robot_faults
from liftcli.robot.interface import Robot
from liftcli.robotconfig import RobotConfig

if TYPE_CHECKING:
    from liftcli.mechanics.trajectory import Trajectory
    from liftcli.pipeline import Plan

__all__ = [
    "BUSY_GRACE_S",
    "BUSY_LINGER_S",
    "DEFAULT_DELAY_S",
    "DEFAULT_FRACTION",
    "DEFAULT_LISTEN",
    "DEFAULT_TARE_DELAY_S",
    "EMULATOR_FAULT_KINDS",
    "EMULATOR_FIRMWARE",
    "HANDSHAKE_TIMEOUT_S",
    "IDLE_PERSON",
    "IDLE_TIMEOUT_S",
    "KEY_ALPHA_TOLERANCE_RAD",
    "KEY_POSITION_TOLERANCE_M",
    "KEY_TIME_TOLERANCE_S",
    "LINK_FAULT_KINDS",
    "LINK_FAULT_SYNTAX",
    "LOADED_FLAGS",
    "MAX_CONNECTIONS",
    "MAX_RATE_HZ",
    "NO_PLAN_NOTE",
    "SENSOR_NAMES",
    "TARE_MAX_LOAD_N",
    "TICK_S",
    "BackgroundEmulator",
    "ConnectionReport",
    "Conversation",
    "EmulatorRequest",
    "EmulatorServer",
    "EndpointFactory",
    "LinkFault",
    "Machine",
    "MakeRobot",
    "MockRobotMaker",
    "PtyEmulator",
    "RobotEndpoint",
    "emulator_fault_kinds_help",
    "emulator_robot",
    "idle_trajectory",
    "mock_endpoint_factory",
    "parse_emulator_fault",
    "parse_emulator_faults",
    "parse_listen",
    "plan_from_message",
    "run_emulator",
]

DEFAULT_LISTEN = "tcp://127.0.0.1:5757"


def parse_listen(url: str, *, allow_remote: bool = False) -> tuple[str, int]:
    """``tcp://HOST:PORT`` -> (host, port); loopback only unless ``allow_remote``."""
    where = Remedy("listen", url, "{option} {value}")
    parts = urlsplit(url.strip())
    if parts.scheme != "tcp" or not parts.hostname:
        raise InputError(where, f": write tcp://HOST:PORT, e.g. {DEFAULT_LISTEN}")
    try:
        port = parts.port
    except ValueError:
        raise InputError(where, ": the port is not a number in 0-65535") from None
    if port is None:
        raise InputError(where, ": give a port (0 picks a free one)")
    host = parts.hostname
    try:
        loopback = host == "localhost" or ip_address(host).is_loopback
    except ValueError:
        raise InputError(where, f": {host!r} is not an IP address or localhost") from None
    if not loopback and not allow_remote:
        raise InputError(
            where,
            ": the emulator listens on loopback only (127.0.0.1); pass ",
            Remedy("allow_remote"),
            " to listen on another address",
        )
    return host, port


@dataclass(frozen=True)
class MockRobotMaker:
    """Builds the emulator's mock robot on ``robot``: for a session's PLAN, or (None) the
    emulator's own lift ``own``; with its holder at ``start`` (None: ``power_up``, and that
    None: the configuration's home pose). The mock's faults and seed are the emulator's."""

    robot: RobotConfig
    own: Trajectory
    faults: tuple[robot_faults.Fault, ...] = ()
    seed: int = 0
    power_up: tuple[float, float, float] | None = None
    lean_in_s: float | None = None  # the person's lean-in time (None: the person's default)

    def __call__(
        self,
        clock_s: Callable[[], float],
        msg: p.PlanMsg | None = None,
        start: tuple[float, float, float] | None = None,
    ) -> Robot:
        """The mock for ``msg`` on the session clock ``clock_s``; an InputError for a PLAN it
        cannot simulate (:func:`plan_from_message`)."""
        from liftcli.robot.mock import MockConfig, MockRobot
        from liftcli.robot.person import PersonModel

        traj = self.own if msg is None else plan_from_message(msg, self.robot)
        person = (
            PersonModel(traj, self.robot)
            if self.lean_in_s is None
            else PersonModel(traj, self.robot, lean_in_s=self.lean_in_s)
        )
        return MockRobot(
            self.robot,
            person,
            clock_s,
            start=start if start is not None else self.power_up,
            faults=self.faults,
            config=MockConfig(seed=self.seed),
        )


def mock_endpoint_factory(
    plan: Plan | None,
    robot_faults_: tuple[robot_faults.Fault, ...] = (),
    seed: int = 0,
    *,
    robot_config: RobotConfig | None = None,
    tare_max_load_n: float = TARE_MAX_LOAD_N,
    power_up: tuple[float, float, float] | None = None,
    lean_in_s: float | None = None,
) -> EndpointFactory:
    """Endpoints backed by one mock robot, which outlives each connection as a real robot
    does. It simulates each session's PLAN, and between sessions (and for a host that sends
    none) ``plan``, the emulator's own lift. With no ``plan`` it has none: the mock holds
    :data:`IDLE_PERSON` between sessions, on ``robot_config`` (default: the built-in
    configuration), and a session that sends no PLAN is refused the motion
    (:class:`RobotEndpoint`'s ``needs_plan``).

    ``tare_max_load_n``: the load above which a TARE is refused. ``power_up``: where the
    holder is when the robot powers up (default: the robot configuration's home pose; tests
    power it up pressed into the chest to see a TARE refused under load)."""
    from liftcli.robotconfig import load_robot_config

    if plan is not None:
        robot, own = plan.robot, plan.trajectory
    else:
        robot = robot_config if robot_config is not None else load_robot_config(None)
        own = idle_trajectory(robot)
    make = MockRobotMaker(robot, own, robot_faults_, seed, power_up, lean_in_s)
    return EndpointFactory(make, robot, tare_max_load_n, needs_plan=plan is None)


class EndpointFactory:
    """One endpoint per connection, all on the same :class:`Machine` (``.machine``);
    ``needs_plan``: the emulator has no lift of its own (:class:`RobotEndpoint`)."""

    def __init__(
        self,
        make_robot: MakeRobot,
        robot: RobotConfig,
        tare_max_load_n: float,
        *,
        needs_plan: bool = False,
    ) -> None:
        self.machine = Machine()
        self._make_robot = make_robot
        self.robot_config = robot
        self.tare_max_load_n = tare_max_load_n
        self.needs_plan = needs_plan

    def __call__(
        self,
        *,
        monotonic: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
    ) -> RobotEndpoint:
        return RobotEndpoint(
            self._make_robot,
            self.robot_config,
            machine=self.machine,
            tare_max_load_n=self.tare_max_load_n,
            monotonic=monotonic,
            sleep=sleep,
            needs_plan=self.needs_plan,
        )


@dataclass(frozen=True)
class EmulatorRequest:
    """``liftcli robot emulate``: where to listen, which faults, on which robot.

    A session sends its plan (PLAN: person, comfort forces, duration) and the emulator simulates
    that person along that lift: one source of truth, and no profile needed. ``profile_id``
    (with ``forces_path``, ``model_forces``, ``model_path``, ``profiles_folder`` and
    ``duration_s``) gives it a lift of its own, for a host that cannot send PLAN: whom it
    simulates for such a host and between sessions. Without one, a host that sends no PLAN is
    refused ENABLE (NOT_ALLOWED, docs/hardware-link.md §4.10).
    """

    listen: str = DEFAULT_LISTEN
    faults: tuple[str, ...] = ()
    profile_id: str | None = None
    forces_path: Path | None = None
    model_forces: bool = False  # the force model's even when the person has personal forces
    model_path: Path | None = None
    profiles_folder: Path | None = None
    robot_config: Path | None = None
    duration_s: float = 26.0
    seed: int = 0
    allow_remote: bool = False
    tare_max_load_n: float = TARE_MAX_LOAD_N
    lean_in_s: float | None = None  # the simulated person's lean-in time (None: the default)


def emulator_robot(
    req: EmulatorRequest, warn: Callable[[str], None] = lambda text: None
) -> tuple[EndpointFactory, str]:
    """The robot ``robot emulate`` serves for ``req`` (its endpoints, the mock's faults in it)
    and, in words, whom it simulates. With no ``profile_id`` it needs no profile and no file:
    each session's PLAN, and a refusal for a host that sends none."""
    from liftcli.robotconfig import load_robot_config

    _, mock_faults = parse_emulator_faults(req.faults)
    if req.profile_id is None:
        factory = mock_endpoint_factory(
            None,
            mock_faults,
            req.seed,
            robot_config=load_robot_config(req.robot_config),
            tare_max_load_n=req.tare_max_load_n,
            lean_in_s=req.lean_in_s,
        )
        return factory, "a host that sends none is refused ENABLE"
    from liftcli.pipeline import plan_request

    plan = plan_request(req)  # type: ignore[arg-type]  # a LiftRequest, with its profile
    for message in plan.source.warnings:
        warn(message)
    factory = mock_endpoint_factory(
        plan, mock_faults, req.seed, tare_max_load_n=req.tare_max_load_n, lean_in_s=req.lean_in_s
    )
    return factory, (
        f"{plan.profile.id}'s {plan.trajectory.duration_s:g} s lift for a host that sends none"
    )


def run_emulator(
    req: EmulatorRequest,
    stop: threading.Event,
    log: Callable[[str], None],
    warn: Callable[[str], None] = lambda text: None,
) -> int:
    """Serve sessions until ``stop`` is set; returns how many sessions were served."""
    host, port = parse_listen(req.listen, allow_remote=req.allow_remote)
    link_faults, mock_faults = parse_emulator_faults(req.faults)
    factory, whom = emulator_robot(req, warn)
    server = EmulatorServer(factory, host, port, faults=link_faults, seed=req.seed, log=log)
    specs = [f.spec() for f in link_faults] + [f.spec() for f in mock_faults]
    faults = ", ".join(specs) or "none"
    log(
        f"listening on {server.url}: the mock robot, simulating each session's PLAN ({whom}); "
        f"faults: {faults}; a host connects to socket://{server.host}:{server.port}"
    )
    # The emulator stands for a robot's controller, which runs on its own real-time core: on
    # a shared machine an ordinary process is preempted long enough for the host to see its
    # sensors as stale (a protective stop). Under SCHED_FIFO where the OS allows it; the
    # connection threads inherit the policy.
    from liftcli.session.clock import realtime_priority

    with realtime_priority() as policy:
        log(f"scheduling: {policy}")
        server.serve_forever(stop)
    return server.sessions
