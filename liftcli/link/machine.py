"""The simulated robot as the emulator's sessions share it, and its modes.

:class:`Machine` is what outlives one host's connection (the robot, a latched fault, whether
its watchdog is armed, the running session's plan) and carries out what the state table of
``docs/hardware-link.md`` §4.9 asks of the robot itself: the mode it is in, ENABLE, DISABLE, a
protective stop, and seating the person of a PLAN. Which frame may ask for what, and how it is
answered, is the endpoint's (:class:`liftcli.link.endpoint.RobotEndpoint`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

from liftcli.errors import RobotStateError
from liftcli.link import protocol as p
from liftcli.robot.interface import Flag, Robot

# The robot's flags as plain ints: IntFlag arithmetic goes through enum machinery, and the
# mode is read for every STATE.
_STOPPING, _HELD, _ENABLED, _FAULT = (
    int(Flag.STOPPING),
    int(Flag.HELD),
    int(Flag.ENABLED),
    int(Flag.FAULT),
)

# make_robot(clock_s, plan or None, start pose or None) -> Robot; a LiftError for a plan the
# robot cannot simulate
MakeRobot = Callable[
    [Callable[[], float], "p.PlanMsg | None", "tuple[float, float, float] | None"], Robot
]
# or, as robots were made before PLAN, make_robot(clock_s) -> the emulator's own robot
AnyMakeRobot = MakeRobot | Callable[[Callable[[], float]], Robot]


def mode_of(robot_flags: int) -> p.Mode:
    """The wire's mode for the robot's flags: a stop running, held after one, enabled, or
    disabled."""
    if robot_flags & _STOPPING:
        return p.Mode.STOPPING
    if robot_flags & _HELD:
        return p.Mode.STOPPED
    if robot_flags & _ENABLED:
        return p.Mode.ENABLED
    return p.Mode.DISABLED


@dataclass
class Machine:
    """What of the simulated robot outlives one host's connection, as on a real robot: the
    robot itself (pose, motion, latched fault, tare, and the person's contact with the holder).

    A host that drops its connection mid-lift leaves the robot stopped with WATCHDOG latched;
    the next host's first STATE reports it (and a TARE is refused until ENABLE clears it). A
    session that ends with the holder on the chest (a refused go) leaves it there, and a lift
    leaves its person resting on the holder at C4 (:meth:`liftcli.robot.mock.MockRobot.rest`). The
    plan is the session's own and is forgotten when the session ends: the next host starts
    with the person who bears on the holder, or, with nobody on it, the emulator's own person
    (with no lift of its own, :data:`liftcli.link.plan_check.IDLE_PERSON`), until it sends a
    PLAN."""

    robot: Robot | None = None
    fault: p.Fault = p.Fault.NONE
    armed: bool = False  # enabled: the watchdog runs
    plan: p.PlanMsg | None = None  # the running session's plan (None: the emulator's own)
    tares_done: int = 0  # tares carried out (the idempotence of a resent TARE is tested on it)
    received: dict[str, int] = field(default_factory=dict)  # valid host frames, by type name
    clock_s: Callable[[], float] = lambda: 0.0
    enabled_in_session: bool = False  # this session's host had the robot enabled (held anyone)

    # -- the robot, built once and seated again -----------------------------------------------

    def ensure_robot(self, make_robot: AnyMakeRobot, clock_s: Callable[[], float]) -> Robot:
        """The robot, on ``clock_s`` from now on; built and connected the first time."""
        self.clock_s = clock_s
        if self.robot is None:
            self.robot = self.build(make_robot, self.plan, None)
            self.robot.connect()
        return self.robot

    def build(
        self,
        make_robot: AnyMakeRobot,
        plan: p.PlanMsg | None,
        start: tuple[float, float, float] | None,
    ) -> Robot:
        """A robot for ``plan`` (None: the emulator's own lift) with its holder at ``start``,
        on this machine's clock (whichever endpoint answers now). A ``make_robot`` that takes
        only the clock is asked for the emulator's own, at power-up."""

        def clock() -> float:
            return self.clock_s()

        try:
            return make_robot(clock, plan, start)  # type: ignore[call-arg]
        except TypeError:
            if plan is not None or start is not None:
                raise
            return make_robot(clock)  # type: ignore[call-arg]

    def simulate(self, make_robot: AnyMakeRobot, plan: p.PlanMsg | None) -> None:
        """The robot simulates ``plan``'s person (None: the emulator's own), from where the
        holder is. A robot that can seat another person (the mock) stays the same machine:
        pose, motion, latched fault and tare; another is replaced by one built at its pose.
        A LiftError (TypeError, ValueError) for a plan the robot cannot simulate."""
        robot = self.robot
        assert robot is not None
        s = robot.read_state()
        pose = (s.x_m, s.y_m, s.alpha_rad)
        true = getattr(robot, "true_position", None)
        if callable(true):
            pose = true()
        new = self.build(make_robot, plan, pose)
        seat = getattr(robot, "seat", None)
        person = getattr(new, "person", None)
        if callable(seat) and person is not None:
            seat(person)
            new.close()
        else:
            new.connect()
            robot.close()
            self.robot = new
        self.plan = plan

    def end_session(self, make_robot: AnyMakeRobot) -> None:
        """The session's host left: its person stays as they are (:meth:`Robot.rest
        <liftcli.robot.mock.MockRobot.rest>`), and its plan ends. A person who bears on the
        holder (after a lift, resting on it at C4) stays the robot's until a PLAN seats
        another; otherwise the robot, where it is, simulates the emulator's own person again."""
        if self.enabled_in_session:
            rest = getattr(self.robot, "rest", None)
            bears = bool(rest()) if callable(rest) else False
        else:
            # A host that never enabled the robot held nobody: the person is as the host
            # before left them, whatever this one's clock said (a host that only sent
            # HEARTBEATs just before its lift's start had left the person leaning on fully,
            # and the next session's approach met 63 N at the contact).
            resting = getattr(self.robot, "resting", None)
            bears = bool(resting()) if callable(resting) else False
        self.enabled_in_session = False
        if self.plan is not None:
            if bears:
                self.plan = None  # the plan ends; the person on the holder stays
            else:
                self.simulate(make_robot, None)

    # -- its modes --------------------------------------------------------------------------

    def mode(self) -> p.Mode:
        """The mode the robot is in now (a fresh sample of its state)."""
        assert self.robot is not None
        return mode_of(int(self.robot.read_state().flags))

    def stop(self, fault: p.Fault) -> None:
        """A protective stop; ``fault`` is latched unless one is already."""
        assert self.robot is not None
        self.robot.protective_stop()
        if self.fault == p.Fault.NONE:
            self.fault = fault
        self.armed = False

    def enable(self) -> p.Ack:
        """ENABLE carried out: the latched fault cleared and the watchdog armed; FAULT_LATCHED
        when the robot will not (a stop still running)."""
        assert self.robot is not None
        try:
            self.robot.enable()
        except RobotStateError:
            return p.Ack.FAULT_LATCHED
        self.fault = p.Fault.NONE
        self.armed = True
        self.enabled_in_session = True
        return p.Ack.OK

    def disable(self, mode: p.Mode) -> p.Ack:
        """DISABLE carried out from ``mode``: the robot disabled if it was enabled, the
        watchdog disarmed (a running stop goes on to rest, STOPPED: DISABLE never ends one)."""
        assert self.robot is not None
        if mode == p.Mode.ENABLED:
            self.robot.disable()
        self.armed = False
        return p.Ack.OK

    def setpoint_refusal(self) -> p.Ack | None:
        """How the state table answers a SETPOINT now: None when it is followed (ENABLED, no
        fault latched), else NOT_ENABLED or FAULT_LATCHED."""
        assert self.robot is not None
        flags = self.robot.read_state().flags
        latched = self.fault or flags & (Flag.FAULT | Flag.STOPPING | Flag.HELD)
        if latched:
            return p.Ack.FAULT_LATCHED
        return None if flags & Flag.ENABLED else p.Ack.NOT_ENABLED

    def latch(self, robot_flags: int, mode: p.Mode) -> None:
        """The fault and watchdog as a fresh sample has them: a fault the robot cleared is
        cleared, one it latched on its own is INTERNAL, and a stopped robot is disarmed."""
        if not robot_flags & _FAULT:
            self.fault = p.Fault.NONE
        elif self.fault == p.Fault.NONE:
            self.fault = p.Fault.INTERNAL  # a fault the robot latched on its own
        if mode is p.Mode.STOPPING or mode is p.Mode.STOPPED:
            self.armed = False
