"""``--robot KIND``: build the robot a session drives.

Each kind is one builder in :data:`BUILDERS`; the hardware link adds its own line. A builder
gets the session's plan (the mock needs the care-receiver and the lift to simulate; a real
robot ignores them), the session clock, the injected faults and the link address.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

from liftcli.errors import InputError
from liftcli.robot.faults import ROBOT_FAULT_KINDS, Fault
from liftcli.robot.interface import Robot

if TYPE_CHECKING:
    from liftcli.pipeline import Plan


@dataclass(frozen=True)
class RobotRequest:
    kind: str
    plan: Plan
    clock_s: Callable[[], float]
    faults: tuple[Fault, ...] = ()
    seed: int = 0
    link: str | None = None  # --port: a serial device or socket://HOST:PORT, for hardware


def _mock(req: RobotRequest) -> Robot:
    from liftcli.robot.mock import MockConfig, MockRobot
    from liftcli.robot.person import PersonModel

    person = PersonModel(req.plan.trajectory, req.plan.robot)
    return MockRobot(
        req.plan.robot, person, req.clock_s, faults=req.faults, config=MockConfig(seed=req.seed)
    )


def _link(req: RobotRequest) -> Robot:
    from liftcli.link.client import LinkRobot

    assert req.link is not None  # check_robot_arguments
    # The plan goes to the robot (PLAN): a simulated robot simulates this person along this
    # lift, and a robot whose geometry is not the plan's is refused at the handshake.
    return LinkRobot(req.link, req.clock_s, rate_hz=req.plan.rate_hz, plan=req.plan)


BUILDERS: dict[str, Callable[[RobotRequest], Robot]] = {"mock": _mock, "link": _link}
SIMULATED_KINDS = ("mock",)


def robot_kinds() -> tuple[str, ...]:
    return tuple(BUILDERS)


def check_robot_arguments(kind: str, link: str | None, faults: tuple[str, ...] = ()) -> None:
    """The robot's kind, address and faults, checked before any planning: bad input first."""
    if kind not in BUILDERS:
        raise InputError(f"robot {kind!r} is not one of: {', '.join(BUILDERS)}")
    if kind in SIMULATED_KINDS and link:
        raise InputError(f"--robot {kind} takes no --port: it runs in-process")
    if kind == "link" and not link:
        raise InputError("--robot link needs --port URL: a serial device or socket://HOST:PORT")
    if faults and kind not in SIMULATED_KINDS:
        first = faults[0].split(":")[0].split("@")[0]
        raise InputError(
            f"--fault {first} needs a simulated robot (--robot mock); faults are never "
            "injected into a real lift (an emulator takes its own --fault)"
        )


def make_robot(req: RobotRequest) -> Robot:
    check_robot_arguments(req.kind, req.link)
    injected = [f for f in req.faults if f.kind in ROBOT_FAULT_KINDS]
    if injected and req.kind not in SIMULATED_KINDS:
        raise InputError(
            f"--fault {injected[0].kind} needs a simulated robot (--robot mock); faults are "
            "never injected into a real lift"
        )
    return BUILDERS[req.kind](req)
