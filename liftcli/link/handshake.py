"""Opening a session with the robot (``docs/hardware-link.md`` §5): HELLO and its answer
(:func:`say_hello`), the robot refused when it is unfit or of another geometry
(:func:`refuse_unfit`, :func:`refuse_other_geometry`), what the rest of liftcli learns of it
(:func:`robot_info`), and the session's plan (PLAN, :class:`PlanDelivery`), which a fault
latched on the robot holds back until the operator's go has cleared it.
"""

from __future__ import annotations

import secrets
from typing import TYPE_CHECKING

from liftcli.errors import LinkError
from liftcli.link import protocol as p
from liftcli.link.answers import ACK_CODES, ack_name, fault_name
from liftcli.link.fitness import (
    LEFT_TO_THE_SESSION,
    SENSOR_BITS,
    geometry_mismatch,
    robot_problems,
)
from liftcli.robot.interface import RobotInfo
from liftcli.robotconfig import AxisLimits

if TYPE_CHECKING:
    from liftcli.link.channel import FrameChannel
    from liftcli.link.client import LinkPlan

HELLO_RETRY_S = 0.2
PLAN_RETRY_S = 0.25  # PLAN: a simulated robot plans the lift before it answers ...
PLAN_PATIENCE_S = 2.0  # ... within this; nothing moves meanwhile


def say_hello(channel: FrameChannel, rate_hz: float, timeout_s: float) -> p.HelloAck:
    """HELLO, resent every :data:`HELLO_RETRY_S` until the robot answers it (HELLO_ACK with its
    nonce) or ``timeout_s`` has passed; a robot that serves another host (BUSY), of another
    major version, or silent is refused (:class:`~liftcli.errors.LinkError`)."""
    url, hello = channel.url, channel.hello
    hello.nonce = secrets.randbits(32)
    message = p.Hello(rate_hz=max(1, min(0xFFFF, round(rate_hz))), nonce=hello.nonce)
    deadline = channel.mono() + timeout_s
    while hello.ack is None:
        channel.send(message)
        retry = min(deadline, channel.mono() + HELLO_RETRY_S)
        while hello.ack is None and channel.failure is None and not hello.busy:
            left = retry - channel.mono()
            if left <= 0:
                break
            channel.poll(left)
        if hello.busy:
            raise LinkError(f"{url}: the robot is busy with another session")
        if channel.failure is not None:
            raise LinkError(f"{url}: {channel.failure}")
        if hello.ack is None and channel.mono() >= deadline:
            raise LinkError(
                f"{url}: no answer to the handshake within {timeout_s:g} s"
                + (channel.garbled() or " (is a robot on this port, at this baud rate?)")
            )
    ack = hello.ack
    if ack.major != p.PROTOCOL_MAJOR:
        raise LinkError(
            f"{url}: the robot speaks protocol {ack.major}.{ack.minor}, liftcli "
            f"{p.PROTOCOL_MAJOR}.{p.PROTOCOL_MINOR}"
        )
    return ack


def refuse_unfit(url: str, ack: p.HelloAck, rate_hz: float) -> None:
    """Refuse a robot :func:`~liftcli.link.fitness.robot_problems` finds unfit to be driven at
    ``rate_hz`` (what the session judges itself aside)."""
    unfit = [
        pr.message for pr in robot_problems(ack, rate_hz) if pr.code not in LEFT_TO_THE_SESSION
    ]
    if unfit:
        raise LinkError(f"{url}: the robot is not fit for a lift: {'; '.join(unfit)}")


def refuse_other_geometry(url: str, ack: p.HelloAck, plan: LinkPlan) -> None:
    """Refuse a robot whose ankle or saddle are not those the plan was made on."""
    mismatch = geometry_mismatch(ack, plan.robot)
    if mismatch is not None:
        raise LinkError(f"{url}: ", *mismatch)


def robot_info(
    ack: p.HelloAck, description: str, *, simulated: bool, latched_fault: int
) -> RobotInfo:
    """The robot as its handshake (and the first state's latched fault) describe it."""
    axes = tuple(
        AxisLimits(name, a.min, a.max, a.max_speed, a.max_accel, unit)
        for name, a, unit in (("x", ack.x, "m"), ("y", ack.y, "m"), ("alpha", ack.alpha, "rad"))
    )
    return RobotInfo(
        kind="link",
        link=description,
        firmware=ack.firmware,
        axes=(axes[0], axes[1], axes[2]),
        simulated=simulated,
        sensors=frozenset(name for name, bit in SENSOR_BITS.items() if ack.sensors & bit),
        latched_fault=fault_name(latched_fault) if latched_fault else "",
    )


class PlanDelivery:
    """The session's plan to the robot (PLAN), from which a simulated robot simulates the
    person: at connect() (:meth:`at_connect`), or, when a fault is latched there (the robot
    takes no plan then, §4.10), once the operator's go has cleared the fault, before the TARE
    and before anything moves (:meth:`send_pending`)."""

    def __init__(self, channel: FrameChannel, plan: LinkPlan | None) -> None:
        self._channel = channel
        self._plan = plan
        self._pending = False  # the session's PLAN, held back while a fault is latched

    def at_connect(self, fault: int) -> None:
        """The first state reports ``fault`` latched (or 0): send the plan now, or hold it."""
        if self._plan is not None and not fault:
            self._send(self._plan)
        self._pending = self._plan is not None and bool(fault)

    def send_pending(self) -> None:
        """The PLAN held back at connect() by a latched fault, once the robot is disabled with
        no fault (after the operator's go cleared it)."""
        state = self._channel.states.wire
        if (
            self._pending
            and self._plan is not None
            and state is not None
            and state.mode == p.Mode.DISABLED
            and not state.fault
        ):
            self._pending = False
            self._send(self._plan)

    def _send(self, plan: LinkPlan) -> None:
        channel = self._channel
        # The key postures go to a robot of minor 1 or later only: a 2.0 robot gets the 2.0
        # layout it knows (docs/hardware-link.md §11).
        minor = channel.hello.ack.minor if channel.hello.ack is not None else 0
        msg = p.plan_message(plan, channel.next_request(), robot_minor=minor)
        state = channel.request(msg, "PLAN", retry_s=PLAN_RETRY_S, patience_s=PLAN_PATIENCE_S)
        if state.ack_result != p.Ack.OK:
            why: str = {
                p.Ack.NOT_ALLOWED: "it takes a plan only disabled, with no fault latched",
                p.Ack.INVALID: "it cannot carry out this plan",
            }.get(p.Ack(state.ack_result) if state.ack_result in ACK_CODES else p.Ack.OK, "")
            raise LinkError(
                f"{channel.url}: the robot refused PLAN, the plan for {plan.profile.id} "
                f"({plan.trajectory.duration_s:g} s lift), with {ack_name(state.ack_result)}"
                + (f": {why}" if why else "")
                + f" (mode {state.mode.name.lower()}"
                + (f", fault {fault_name(state.fault)})" if state.fault else ")")
            )
