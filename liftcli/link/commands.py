"""The host's commands to the robot (``docs/hardware-link.md`` §4.3-§4.5, §6): TARE and ENABLE
before motion, each carried out or the session refused; SETPOINT streamed without a wait; STOP,
resent until the robot's state shows it; DISABLE on the way out.

The host tares only while the holder is known to be unloaded, and a fault the robot held when
the session began is cleared by ENABLE only after the operator's go that named it
(:meth:`Commander.acknowledge_fault`).
"""

from __future__ import annotations

import contextlib
import math

from liftcli.errors import LinkError, RobotStateError
from liftcli.link import protocol as p
from liftcli.link.answers import FailureKind, LinkFailed, ack_name, fault_name
from liftcli.link.channel import FrameChannel
from liftcli.link.handshake import PlanDelivery
from liftcli.robot.interface import Setpoint

# The sensors a refused TARE's STATE names loaded (protocol 2.1, docs/hardware-link.md §4.7)
_LOADED = (
    (p.StateFlag.CHEST_LOADED, "chest"),
    (p.StateFlag.ARMPIT_LOADED, "armpit"),
    (p.StateFlag.FOOT_X_LOADED, "foot x"),
    (p.StateFlag.FOOT_Y_LOADED, "foot y"),
)


class Commander:
    """The commands over ``channel``; ``plans`` sends the PLAN a latched fault held back once
    the fault is cleared, before the TARE or the ENABLE."""

    def __init__(self, channel: FrameChannel, plans: PlanDelivery) -> None:
        self._channel = channel
        self._plans = plans
        self.latched_at_connect = 0  # the fault the robot held when the session began
        self._acknowledged_fault: int | None = None  # the fault the operator's go named
        self._stop_requested = False
        self._stop_seq: int | None = None

    def acknowledge_fault(self) -> None:
        """The operator's go for clearing the fault the robot reports now (see
        :meth:`LinkRobot.acknowledge_fault`)."""
        state = self._channel.states.wire
        self._acknowledged_fault = state.fault if state is not None else None

    def tare(self) -> None:
        # The host tares only while the holder is known to be unloaded: disabled, no fault
        # latched (an earlier lift's person may still be on the holder), and before any
        # setpoint of this session (the approach brings the chest into contact).
        channel = self._channel
        channel.require_port()
        url, state = channel.url, channel.states.wire
        if state is not None and (state.mode != p.Mode.DISABLED or state.fault):
            fault = f", fault {fault_name(state.fault)} latched" if state.fault else ""
            raise LinkError(
                f"{url}: not taring: the robot reports mode {state.mode.name.lower()}"
                f"{fault}; the holder may be loaded (a person from an earlier lift), and a tare "
                "under load blinds the force monitor by that load"
            )
        # Where the holder is (clear of the person or not) is the session's judgement: it
        # tares before the approach, or at the standoff after backing off from the chest.
        self._plans.send_pending()
        state = channel.request(p.Tare(channel.next_request()), "TARE")
        if state.ack_result == p.Ack.NOT_ALLOWED:
            loaded = [name for flag, name in _LOADED if state.flags & flag]  # since 2.1
            raise LinkError(
                f"{url}: the robot refused TARE (not-allowed: it tares only disabled, "
                "with no fault latched and every sensor unloaded; it reports mode "
                f"{state.mode.name.lower()}"
                + (f", fault {fault_name(state.fault)}" if state.fault else "")
                + (f", the {' and '.join(loaded)} sensor loaded" if loaded else "")
                + ")"
            )
        if state.ack_result != p.Ack.OK:
            raise LinkError(f"{url}: the robot refused TARE ({ack_name(state.ack_result)})")
        if not state.flags & p.StateFlag.TARED:
            raise LinkError(
                f"{url}: the robot answered TARE OK, but the force sensors are not tared "
                "(its STATE's flag TARED is clear)"
            )

    def enable(self) -> None:
        # A HEARTBEAT first: the robot places ENABLE (which carries no session time) on the
        # session clock by the last one it heard, and the runner re-bases that clock just
        # before it enables (from the pre-flight to the approach's start).
        channel = self._channel
        state = channel.request(channel.heartbeat(), "HEARTBEAT")
        self._refuse_to_clear(state)
        self._plans.send_pending()
        state = channel.request(p.Enable(channel.next_request()), "ENABLE")
        url = channel.url
        if state.ack_result == p.Ack.FAULT_LATCHED:
            raise LinkError(
                f"{url}: the robot refused ENABLE (fault-latched: a protective stop is "
                "still running; wait until the robot holds)"
            )
        if state.ack_result != p.Ack.OK:
            raise LinkError(f"{url}: the robot refused ENABLE ({ack_name(state.ack_result)})")
        if state.mode != p.Mode.ENABLED or state.fault != p.Fault.NONE:
            fault = f", fault {fault_name(state.fault)}" if state.fault else ""
            raise LinkError(
                f"{url}: the robot acknowledged ENABLE but reports mode "
                f"{state.mode.name.lower()}{fault}"
            )
        self._stop_requested = False

    def _refuse_to_clear(self, state: p.State) -> None:
        """Refuse an ENABLE that would clear a fault the operator's go did not name (the go is
        used up either way), or that a robot neither disabled nor faulted would not take."""
        acknowledged, self._acknowledged_fault = self._acknowledged_fault, None
        url = self._channel.url
        if state.fault and state.fault != acknowledged:
            # ENABLE clears any latched fault (§4.10): only the operator's go that named this
            # fault may send it, never a go given for the lift, --yes or a check.
            earlier = " from an earlier session" if state.fault == self.latched_at_connect else ""
            raise LinkError(
                f"{url}: the robot reports fault {fault_name(state.fault)} latched"
                f"{earlier} (mode {state.mode.name.lower()}); ENABLE would clear it: it needs "
                "the operator's go that names it"
            )
        if state.mode != p.Mode.DISABLED and not state.fault:
            raise LinkError(
                f"{url}: not enabling: the robot reports mode {state.mode.name.lower()}, "
                "not disabled"
            )

    def setpoint(self, setpoint: Setpoint) -> None:
        """SETPOINT, without a wait: its answer (a STATE sampled as the setpoint arrived) is
        taken in by the next read, whose own HEARTBEAT answer, newer, wins."""
        channel = self._channel
        channel.require_port()
        if channel.lost_connection():
            raise LinkFailed(
                channel.health() or "link: connection lost", FailureKind.CONNECTION_LOST
            )
        state = channel.states.wire
        if (
            self._stop_requested
            or state is None
            or state.mode != p.Mode.ENABLED
            or state.fault != p.Fault.NONE
        ):
            raise RobotStateError("the robot is not enabled: enable() before streaming setpoints")
        values = setpoint.position() + setpoint.velocity()
        if not all(math.isfinite(v) for v in values):
            raise RobotStateError(f"setpoint is not finite: {values}")
        channel.send(p.Setpoint(*values, session_t_us=channel.clock.session_us()))
        channel.poll(0.0)

    def resend_stop(self) -> None:
        """A STOP is resent every cycle until the robot's state shows the stop: a lost STOP
        must not leave it holding the last setpoint, enabled."""
        state = self._channel.states.wire
        if (
            self._stop_requested
            and state is not None
            and state.mode == p.Mode.ENABLED
            and (self._stop_seq is None or self._stop_seq not in self._channel.pending)
        ):
            self._stop_seq = self._channel.send(p.Stop(p.StopCause.SAFETY_LIMIT))

    def stop(self) -> None:
        """STOP: returns at once (after at most REPLY_WAIT_S), the stop runs on the robot. When
        the link is gone, the robot's own watchdog stops it within 100 ms."""
        self._stop_requested = True
        if self._channel.port is None:
            return
        self._stop_seq = self._channel.send(p.Stop(p.StopCause.SAFETY_LIMIT))
        self._channel.await_answer(self._stop_seq)

    def disable(self) -> None:
        channel = self._channel
        if channel.port is None:
            return
        # On a dead link the robot's watchdog has stopped it already; disabling is moot.
        with contextlib.suppress(LinkError):
            channel.request(p.Disable(channel.next_request()), "DISABLE")
