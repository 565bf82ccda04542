"""Build the robot a session drives, by its kind (``mock``, ``link``, ``emulator``).

Each kind is one builder in :data:`BUILDERS`; the hardware link adds its own line. A builder
gets what it needs of the session's lift (the mock: the trajectory and the robot to simulate
the care-receiver on; the link: the plan it sends the robot), the session clock, the injected
faults and the link address. The robot layer does not know the planner.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

from liftcli.errors import InputError, Remedy
from liftcli.robot.faults import ROBOT_FAULT_KINDS, Fault
from liftcli.robot.interface import Robot
from liftcli.robot.kinds import RobotKind

if TYPE_CHECKING:
    from liftcli.link.client import LinkPlan
    from liftcli.mechanics.trajectory import Trajectory
    from liftcli.robotconfig import RobotConfig
    from liftcli.simtime import SimTime


@dataclass(frozen=True)
class RobotRequest:
    kind: RobotKind
    trajectory: Trajectory  # the lift the mock simulates its care-receiver along
    robot: RobotConfig
    rate_hz: float
    clock_s: Callable[[], float]
    faults: tuple[Fault, ...] = ()
    seed: int = 0
    link: str | None = None  # a serial device or socket://HOST:PORT, for hardware
    lift: LinkPlan | None = None  # what the link sends the robot (PLAN): the session's plan
    sim: SimTime | None = None  # the simulated clock's time (--speed max), for the emulator
    link_faults: tuple[str, ...] = ()  # the emulator's link faults (parsed by the emulator)
    lean_in_s: float | None = None  # the simulated person's lean-in time (None: the default)


def _mock(req: RobotRequest) -> Robot:
    from liftcli.robot.mock import MockConfig, MockRobot
    from liftcli.robot.person import PersonModel

    person = (
        PersonModel(req.trajectory, req.robot)
        if req.lean_in_s is None
        else PersonModel(req.trajectory, req.robot, lean_in_s=req.lean_in_s)
    )
    return MockRobot(
        req.robot, person, req.clock_s, faults=req.faults, config=MockConfig(seed=req.seed)
    )


def _link(req: RobotRequest) -> Robot:
    from liftcli.link.client import LinkRobot

    assert req.link is not None  # check_robot_arguments
    # The plan goes to the robot (PLAN): a simulated robot simulates this person along this
    # lift, and a robot whose geometry is not the plan's is refused at the handshake.
    return LinkRobot(req.link, req.clock_s, rate_hz=req.rate_hz, plan=req.lift)


def _emulator(req: RobotRequest) -> Robot:
    from liftcli.link.virtual import emulated_robot

    assert req.lift is not None  # a session's robot always has its plan
    return emulated_robot(
        req.lift,  # type: ignore[arg-type]  # the session's Plan (a LinkPlan with its robot)
        req.clock_s,
        rate_hz=req.rate_hz,
        faults=req.faults,
        seed=req.seed,
        sim=req.sim,
        link_faults=req.link_faults,
        lean_in_s=req.lean_in_s,
    )


BUILDERS: dict[RobotKind, Callable[[RobotRequest], Robot]] = {
    RobotKind.MOCK: _mock,
    RobotKind.LINK: _link,
    RobotKind.EMULATOR: _emulator,
}
# In-process robots: no --port, faults may be injected, and the person may lie outside the
# force model's cohort (nobody is lifted).
SIMULATED_KINDS = (RobotKind.MOCK, RobotKind.EMULATOR)
# Robots whose lift waits for the operator's go after the approach, as a real robot's does.
GO_KINDS = (RobotKind.LINK, RobotKind.EMULATOR)


def _needs_simulated(fault: str) -> tuple[str | Remedy, ...]:
    return (
        Remedy("faults", fault, "{option} {value}"),
        " needs a simulated robot (",
        Remedy("robot_kind", RobotKind.MOCK.value, "{option} {value}"),
        "); faults are never injected into a real lift",
    )


def robot_kinds() -> tuple[str, ...]:
    return tuple(BUILDERS)


def check_robot_arguments(
    kind: RobotKind | str,
    link: str | None,
    faults: tuple[str, ...] = (),
    lean_in_s: float | None = None,
) -> None:
    """The robot's kind, address and faults, checked before any planning: bad input first."""
    if kind not in BUILDERS:
        raise InputError(f"robot {kind!r} is not one of: {', '.join(BUILDERS)}")
    if kind in SIMULATED_KINDS and link:
        raise InputError(
            Remedy("robot_kind", kind, "{option} {value}"),
            " takes no ",
            Remedy("link"),
            ": it runs in-process",
        )
    if kind == RobotKind.LINK and not link:
        raise InputError(
            Remedy("robot_kind", kind, "{option} {value}"),
            " needs ",
            Remedy("link", "URL", "{option} {value}", "a link address"),
            ": a serial device or socket://HOST:PORT",
        )
    if lean_in_s is not None and kind not in SIMULATED_KINDS:
        raise InputError(
            Remedy("lean_in"),
            " sets a simulated person's lean-in time (",
            Remedy("robot_kind", RobotKind.MOCK.value, "{option} {value}"),
            "); on a real robot the person leans on in their own time, and the session waits",
        )
    if faults and kind not in SIMULATED_KINDS:
        first = faults[0].split(":")[0].split("@")[0]
        raise InputError(
            *_needs_simulated(first),
            " (an emulator takes its own ",
            Remedy("faults"),
            ")",
        )


def make_robot(req: RobotRequest) -> Robot:
    check_robot_arguments(req.kind, req.link)
    injected = [f for f in req.faults if f.kind in ROBOT_FAULT_KINDS]
    if injected and req.kind not in SIMULATED_KINDS:
        raise InputError(*_needs_simulated(injected[0].kind))
    return BUILDERS[req.kind](req)
