"""The hardware link in simulated time: the host's :class:`liftcli.link.client.LinkRobot` and the
emulator's robot (:class:`liftcli.link.emulator.Conversation` over a
:class:`~liftcli.link.emulator.RobotEndpoint`) in one process and one thread, joined by a
modelled serial line on one :class:`liftcli.simtime.SimTime` (issue 20).

**The wire.** Each direction is a serial line at ``baud`` (921600 unless told), 8N1: a byte
takes 10 bit times, 10.9 us, and the bytes of one direction leave one after another, so a
frame waits for the one before it. Each frame then arrives ``latency_s`` later (a USB-UART
adapter's, 0.5 ms unless told). The emulator's link faults (drop, corrupt, reorder, delay,
silence, disconnect, slow-tare) act exactly as over TCP: they are :class:`Conversation`'s, not
this module's (a reordered frame is held back there, whole, and follows the next one in its
direction). A slow TARE keeps the robot busy: the frames behind it wait, as behind a real
robot's blocking tare.

**The host's port.** :class:`VirtualPort` has the methods the link client uses of a pyserial
port (write, read with a timeout, close). Reading with nothing there waits in simulated time:
the events due run (frames arrive, the robot's watchdog ticks) until bytes arrive or the
timeout passes. Nothing here reads the wall clock, so a seeded session is repeatable to the
byte.

**What it is not.** A model of a wire, not of a particular adapter: no flow control, no
buffer limit, no framing errors of the UART itself (a corrupt fault stands for them).
"""

from __future__ import annotations

import math
import random
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

from liftcli.errors import LinkError
from liftcli.link.client import LinkRobot
from liftcli.link.emulator import (
    TICK_S,
    BackgroundEmulator,
    ConnectionReport,
    Conversation,
    LinkFault,
    RobotEndpoint,
    mock_endpoint_factory,
)
from liftcli.link.link_faults import ConnectionFaults
from liftcli.simtime import SimTime

if TYPE_CHECKING:
    from liftcli.link import protocol as p
    from liftcli.pipeline import Plan
    from liftcli.robot.faults import Fault

VIRTUAL_URL = "sim://emulator"
BITS_PER_BYTE = 10  # 8N1: a start bit, 8 data bits, a stop bit


@dataclass(frozen=True)
class Wire:
    """The serial line's model: its rate and an adapter's latency, each way."""

    baud: int = 921_600
    latency_s: float = 0.0005

    def bytes_ns(self, count: int) -> int:
        return count * BITS_PER_BYTE * 1_000_000_000 // self.baud


class _Direction:
    """One direction of the line: bytes leave in order at the baud rate."""

    def __init__(self, sim: SimTime, wire: Wire) -> None:
        self.sim, self.wire = sim, wire
        self.free_ns = 0  # when the line has sent everything written so far

    def send(self, data: bytes, deliver: Callable[[bytes], None], delay_s: float = 0.0) -> None:
        start = max(self.sim.now_ns(), self.free_ns)
        self.free_ns = start + self.wire.bytes_ns(len(data))
        arrive = self.free_ns + round((self.wire.latency_s + delay_s) * 1e9)
        self.sim.at_ns(arrive, lambda: deliver(data))


class VirtualLink:
    """One host's connection to a simulated robot over a modelled serial line."""

    def __init__(
        self,
        sim: SimTime,
        endpoint: RobotEndpoint,
        *,
        wire: Wire | None = None,
        faults: tuple[LinkFault, ...] = (),
        seed: int = 0,
        log: Callable[[str], None] | None = None,
        claim: Callable[[p.Frame], bool] | None = None,
    ) -> None:
        """``claim``: whether a HELLO may open a session on this connection (the TCP server's
        one-session rule, for several connections to one robot); default: always."""
        self.sim = sim
        self.wire = wire or Wire()
        self.report = ConnectionReport(VIRTUAL_URL)
        self._up = _Direction(sim, self.wire)  # host -> robot
        self._down = _Direction(sim, self.wire)  # robot -> host
        self._log = log or (lambda line: None)
        self.conversation = Conversation(
            endpoint,
            ConnectionFaults(faults, random.Random(seed * 1_000_003 + 1)),
            self.report,
            now=sim.now_s,
            send=self._robot_sends,
            later=self._robot_sends_at,
            log=self._log,
            claim=claim or (lambda frame: True),
        )
        self.endpoint = endpoint
        endpoint.sleep = self._hold  # a slow TARE holds the robot, not this thread
        self.port = VirtualPort(self)
        self.open = True  # the robot's side
        self._host_open = True  # the host's: it sees the close after the bytes on the wire
        self._busy_until_ns = 0  # a slow TARE: the robot answers nothing before then
        self._host_rx = bytearray()
        sim.after_s(TICK_S, self._tick)

    # -- the robot's side ----------------------------------------------------------------

    def _tick(self) -> None:
        if not self.open:
            return
        ended = self.conversation.ended()
        if ended:
            self._end(ended)
            return
        self.endpoint.tick()
        self.sim.after_s(TICK_S, self._tick)

    def _robot_receives(self, data: bytes) -> None:
        if not self.open:
            return
        if self.sim.now_ns() < self._busy_until_ns:  # behind a slow TARE: wait for it
            self.sim.at_ns(self._busy_until_ns, lambda: self._robot_receives(data))
            return
        if not self.conversation.feed(data):
            self._end(self.report.ended or "the robot ended the connection")

    def _hold(self, seconds: float) -> None:
        """The robot is busy for ``seconds`` from now: its answer, and the frames behind it,
        wait (the endpoint's ``sleep`` on this line)."""
        until = self.sim.now_ns() + round(seconds * 1e9)
        self._busy_until_ns = max(self._busy_until_ns, until)

    def _robot_sends(self, wire: bytes) -> None:
        delay = max(0, self._busy_until_ns - self.sim.now_ns()) * 1e-9
        self._down.send(wire, self._host_receives, delay)

    def _robot_sends_at(self, due_s: float, wire: bytes) -> None:
        self._down.send(wire, self._host_receives, max(0.0, due_s - self.sim.now_s()))
        self.report.frames_out += 1

    def _end(self, why: str) -> None:
        if not self.open:
            return
        self.report.ended = self.report.ended or why
        self.open = False
        self.endpoint.close()
        self._log(self.report.line())
        # As over TCP, what the robot sent before it closed still arrives, then the close.
        last_ns = self._down.free_ns + round(self.wire.latency_s * 1e9)
        self.sim.at_ns(max(last_ns, self.sim.now_ns()), self._host_sees_close)

    def _host_sees_close(self) -> None:
        self._host_open = False

    # -- the host's side -----------------------------------------------------------------

    def _host_receives(self, data: bytes) -> None:
        if self._host_open:
            self._host_rx += data

    def host_sends(self, data: bytes) -> None:
        if not self._host_open:
            raise LinkError(f"connection lost (the robot closed it: {self.report.ended})")
        self._up.send(data, self._robot_receives)

    def host_reads(self, timeout_s: float) -> bytes:
        if not self._host_rx and self._host_open and timeout_s > 0:
            # At least a nanosecond past the timeout: a caller waiting for a float deadline
            # must find it passed, or it would wait again at the same instant for ever.
            self.sim.run_until_ns(
                self.sim.now_ns() + math.ceil(timeout_s * 1e9) + 1,
                lambda: bool(self._host_rx) or not self._host_open,
            )
        if not self._host_rx and not self._host_open:
            raise LinkError(f"connection lost (the robot closed it: {self.report.ended})")
        data = bytes(self._host_rx)
        self._host_rx.clear()
        return data

    def host_closes(self) -> None:
        self._host_open = False
        if self.open:
            self.report.ended = self.report.ended or "the host closed the connection"
            self._end(self.report.ended)


class VirtualPort:
    """The host's end of a :class:`VirtualLink`, as the link client uses a pyserial port."""

    def __init__(self, link: VirtualLink) -> None:
        self._link = link
        self.description = f"{VIRTUAL_URL} ({link.wire.baud} baud, simulated)"

    def write(self, data: bytes) -> None:
        self._link.host_sends(data)

    def read(self, timeout_s: float) -> bytes:
        return self._link.host_reads(timeout_s)

    def close(self) -> None:
        self._link.host_closes()


class _OwnEmulatorLinkRobot(LinkRobot):
    """A link robot that owns the emulator it talks to, and stops it when it closes."""

    def __init__(self, emulator: BackgroundEmulator, *args: object, **kwargs: object) -> None:
        super().__init__(emulator.socket_url, *args, **kwargs)  # type: ignore[arg-type]
        self._emulator = emulator

    def close(self) -> None:
        try:
            super().close()
        finally:
            self._emulator.close()


def emulated_robot(
    plan: Plan,
    clock_s: Callable[[], float],
    *,
    rate_hz: float,
    faults: tuple[Fault, ...] = (),
    seed: int = 0,
    sim: SimTime | None = None,
    wire: Wire | None = None,
    link_faults: tuple[LinkFault, ...] | tuple[str, ...] = (),
    lean_in_s: float | None = None,
) -> LinkRobot:
    """``--robot emulator``: the emulator's mock robot (simulating ``plan`` until the session's
    PLAN arrives, as ``robot emulate`` does) behind the hardware link, in this process. With
    ``sim`` (``--speed max``): over a :class:`VirtualLink` on that simulated time. Without: a
    :class:`BackgroundEmulator` on loopback TCP, in real time. The host side is the same
    :class:`LinkRobot` a real robot gets either way."""
    factory = mock_endpoint_factory(plan, faults, seed, lean_in_s=lean_in_s)
    link_faults = tuple(f if isinstance(f, LinkFault) else _link_fault(f) for f in link_faults)
    if sim is None:
        emulator = BackgroundEmulator(factory, faults=link_faults, seed=seed)
        return _OwnEmulatorLinkRobot(emulator, clock_s, rate_hz=rate_hz, plan=plan)
    endpoint = factory(monotonic=sim.now_s)  # its sleep: the line's hold (VirtualLink)
    link = VirtualLink(sim, endpoint, wire=wire, faults=link_faults, seed=seed)
    return SimulatedLinkRobot(link, clock_s, rate_hz=rate_hz, plan=plan)


class SimulatedLinkRobot(LinkRobot):
    """A link robot over a :class:`VirtualLink`; ``link`` reaches the robot's side (what the
    robot itself is doing, not only what the host last heard of it)."""

    def __init__(self, link: VirtualLink, *args: object, **kwargs: object) -> None:
        super().__init__(
            VIRTUAL_URL,
            *args,  # type: ignore[arg-type]
            monotonic=link.sim.now_s,
            open_port=lambda url: link.port,
            **kwargs,  # type: ignore[arg-type]
        )
        self.link = link


def _link_fault(text: str) -> LinkFault:
    from liftcli.errors import InputError
    from liftcli.link.emulator import parse_emulator_fault

    fault = parse_emulator_fault(text)
    if not isinstance(fault, LinkFault):
        raise InputError(f"{text!r} is not one of the link's faults")
    return fault
