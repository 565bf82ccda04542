"""The protocol's robot side for one session: host frames in, answers out, over a robot.

:class:`RobotEndpoint` is one connection's session with the emulated robot: it numbers and
places the host's frames (:class:`~liftcli.link.host_frames.HostFrames`), answers each by its
kind from a table of handlers (the state table of ``docs/hardware-link.md`` §4.9), has the
robot carry out what is asked (:class:`~liftcli.link.machine.Machine`, shared with the sessions
before and after), refuses a TARE under load (:class:`~liftcli.link.tare_check.TareCheck`)
and a PLAN it cannot simulate (:func:`~liftcli.link.plan_check.plan_from_message`), and
answers with STATE (:mod:`liftcli.link.robot_reports`). The wire's bytes, the link's faults
and the connection's timeouts are the conversation's (:mod:`liftcli.link.conversation`).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import ClassVar

from liftcli.errors import LiftError, RobotStateError
from liftcli.link import protocol as p
from liftcli.link.host_frames import HostFrames
from liftcli.link.machine import AnyMakeRobot, Machine, mode_of
from liftcli.link.robot_reports import hello_ack, state_message
from liftcli.link.tare_check import TARE_MAX_LOAD_N, TareCheck
from liftcli.robot.interface import Robot
from liftcli.robot.interface import Setpoint as RobotSetpoint
from liftcli.robotconfig import RobotConfig

EMULATOR_FIRMWARE = "liftcli-emu 1"
MAX_RATE_HZ = 1000
NO_PLAN_NOTE = (
    "the host sent no PLAN in this session: the emulator simulates the person of each "
    "session's PLAN (docs/hardware-link.md §4.10) and moves no one without one (a host that "
    "cannot send PLAN needs an emulator started with a profile of its own)"
)
# The commands a resent copy of is answered as the first was, and not carried out again.
_ONCE = (p.Enable, p.Disable, p.Tare, p.PlanMsg)


class RobotEndpoint:
    """The protocol's robot side for one session: host frames in, answers out, over a Robot.

    Implements the state table of ``docs/hardware-link.md`` §4.9. The robot (shared through
    :class:`Machine` with the sessions before and after this one) is built on the first valid
    frame and connected at once; the protocol's session starts at HELLO.

    ``needs_plan``: the emulator has no lift of its own, so a session that sent no PLAN is
    refused the motion: ENABLE from DISABLED and a SETPOINT it would follow are answered
    NOT_ALLOWED (ENABLE from STOPPED still clears a fault: the host's clear-fault step comes
    before its PLAN, §4.6), and :attr:`note` says why, for the emulator's log.

    A robot that answers otherwise (the conformance tests' misbehaving robots) overrides the
    step it does differently: :meth:`on_frame`, :meth:`_apply` (one frame of a session),
    :meth:`_command` (ENABLE, DISABLE, TARE, PLAN), :meth:`_moving` or :meth:`_state`.
    """

    def __init__(
        self,
        make_robot: AnyMakeRobot,
        robot_config: RobotConfig,
        *,
        machine: Machine | None = None,
        firmware: str = EMULATOR_FIRMWARE,
        max_rate_hz: int = MAX_RATE_HZ,
        monotonic: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
        tare_max_load_n: float = TARE_MAX_LOAD_N,
        needs_plan: bool = False,
    ) -> None:
        self._make_robot = make_robot
        self.needs_plan = needs_plan
        self.note: str | None = None  # why the last frame was refused, for the log
        self._noted: set[str] = set()  # the refusals logged in this session
        self.robot_config = robot_config
        self.machine = machine or Machine()
        self.firmware = firmware[:16]
        self.max_rate_hz = max_rate_hz
        self._mono = monotonic
        # how the robot is busy for a while (a slow TARE): the wall clock's sleep, or a
        # simulated link's hold (its answers and the frames behind them wait)
        self.sleep = sleep
        self._host_frames = HostFrames(monotonic)
        self._tare_check = TareCheck(tare_max_load_n)
        self.in_session = False
        self._setpoint_seq: int | None = None  # the newest SETPOINT followed (its seq)
        self._frame_seq = 0  # the seq of the frame being answered
        self.rx_lost = 0
        self.rx_corrupt = 0
        self._last_feed = 0.0
        self._done: dict[int, tuple[int, p.Ack]] = {}  # type -> (request, answer) carried out
        self._answering: p.Message | None = None  # the frame the next STATE answers
        self.tare_delay_s = 0.0  # the slow-tare fault: how long a TARE takes
        self.tx_seq = 0

    @property
    def robot(self) -> Robot | None:
        return self.machine.robot

    @property
    def fault(self) -> p.Fault:
        return self.machine.fault

    @property
    def tare_max_load_n(self) -> float:
        return self._tare_check.max_load_n

    def session_time_s(self) -> float | None:
        """The host's session clock as the robot tracks it; None before the first frame
        (:class:`~liftcli.link.host_frames.HostFrames`)."""
        return self._host_frames.session_time_s()

    # -- frames ---------------------------------------------------------------------------

    def on_frame(self, frame: p.Frame) -> tuple[p.Message, int] | None:
        """The answer (message, t_us) to one valid host frame, if any."""
        now = self._mono()
        late = self._host_frames.late(frame)
        self._host_frames.answering(frame, now, late)
        try:
            return self._answer(frame, now, late)
        finally:
            self._host_frames.answered()

    def _answer(self, frame: p.Frame, now: float, late: bool) -> tuple[p.Message, int] | None:
        if not late:
            self.rx_lost += self._host_frames.lost_before(frame)
        m = self.machine
        m.ensure_robot(self._make_robot, self._host_frames.clock_s)
        msg = frame.message
        name = f"0x{msg.type_code:02x}" if isinstance(msg, p.Unknown) else msg.TYPE.name
        m.received[name] = m.received.get(name, 0) + 1
        if isinstance(msg, p.Hello):
            return self._hello(msg), self._host_frames.t_us()
        if not self.in_session:
            if isinstance(msg, p.Stop):  # a STOP is carried out in every state
                self._stop(p.Fault.HOST_STOP)
            return self._state(frame.seq, p.Ack.NO_SESSION)
        self._last_feed = now  # every valid frame of the session's host feeds the watchdog
        self._frame_seq = frame.seq
        ack = self._apply(msg)
        self._answering = msg
        try:
            return self._state(frame.seq, ack)
        finally:
            self._answering = None

    def tick(self, now: float | None = None) -> None:
        """The robot's watchdog: enabled, and no valid frame for 100 ms -> stop. ``now``: the
        moment up to which the host is known to have sent nothing (when its driver last looked
        at the wire, before it read what was there); by default the clock's now."""
        now = self._mono() if now is None else now
        if self.machine.armed and now - self._last_feed > p.WATCHDOG_S:
            self._stop(p.Fault.WATCHDOG)

    def _hello(self, msg: p.Hello) -> p.HelloAck:
        """A HELLO of this protocol starts the session (and stops a robot still moving: a new
        host session never inherits motion); any HELLO is answered with the robot's figures."""
        if msg.major == p.PROTOCOL_MAJOR:
            if self._moving():
                self._stop(p.Fault.HOST_STOP)
            self.in_session = True
            self.rx_lost = 0
            self.rx_corrupt = 0
            self._setpoint_seq = None
            self._done.clear()
            self._noted.clear()
            self._last_feed = self._mono()
        return hello_ack(self.robot_config, msg.nonce, self.firmware, self.max_rate_hz)

    def _mode(self) -> p.Mode:
        return self.machine.mode()

    def _moving(self) -> bool:
        return self.robot is not None and self._mode() in (p.Mode.ENABLED, p.Mode.STOPPING)

    def _stop(self, fault: p.Fault) -> None:
        self.machine.stop(fault)

    # -- one frame of a running session, by its kind (§4.9) ----------------------------------

    def _apply(self, msg: p.Message) -> p.Ack:
        """One host frame of a running session, by the state table (§4.9)."""
        assert self.robot is not None
        handler = self._HANDLERS.get(type(msg))
        return p.Ack.UNSUPPORTED if handler is None else handler(self, msg)  # unknown, robot's

    def _setpoint(self, msg: p.Setpoint) -> p.Ack:
        robot = self.robot
        assert robot is not None
        seq, last = self._frame_seq, self._setpoint_seq
        if last is not None and p.seq_gap(last, seq) >= p.SEQ_MODULO // 2:
            # Older than the setpoint the robot follows (reordered on its way): answered as
            # the state table says, not followed (§3).
            return self.machine.setpoint_refusal() or p.Ack.OK
        if self._planless() and self.machine.setpoint_refusal() is None:
            return self._refuse_planless("SETPOINT")
        # The mock refuses a setpoint unless ENABLED without a fault (no extra sample here: a
        # sample costs the person's statics, and a SETPOINT comes every cycle).
        try:
            robot.command(
                RobotSetpoint(
                    msg.session_t_us * 1e-6,
                    msg.x_m,
                    msg.y_m,
                    msg.alpha_rad,
                    msg.vx_m_s,
                    msg.vy_m_s,
                    msg.valpha_rad_s,
                )
            )
        except RobotStateError:
            return self.machine.setpoint_refusal() or p.Ack.NOT_ENABLED
        self._setpoint_seq = seq
        return p.Ack.OK

    def _heartbeat(self, msg: p.Message) -> p.Ack:
        return p.Ack.OK

    def _host_stop(self, msg: p.Message) -> p.Ack:
        self._stop(p.Fault.HOST_STOP)
        return p.Ack.OK

    def _once(self, msg: p.Message) -> p.Ack:
        """A command carried out once for its request number: a resent copy is answered as
        the first was."""
        assert isinstance(msg, _ONCE)
        done = self._done.get(int(msg.TYPE))
        if done is not None and done[0] == msg.request:
            return done[1]
        ack = self._command(msg)
        self._done[int(msg.TYPE)] = (msg.request, ack)
        return ack

    def _command(self, msg: p.Enable | p.Disable | p.Tare | p.PlanMsg) -> p.Ack:
        """ENABLE, DISABLE, TARE or PLAN carried out, in the mode the robot is in now."""
        return self._COMMANDS[type(msg)](self, msg, self._mode())

    def _enable(self, msg: p.Enable, mode: p.Mode) -> p.Ack:
        if mode == p.Mode.STOPPING:
            return p.Ack.FAULT_LATCHED
        if mode == p.Mode.DISABLED and self._planless():
            return self._refuse_planless("ENABLE")
        return self.machine.enable()

    def _disable(self, msg: p.Disable, mode: p.Mode) -> p.Ack:
        return self.machine.disable(mode)

    def _tare(self, msg: p.Tare, mode: p.Mode) -> p.Ack:
        """TARE, allowed when DISABLED with no fault latched and nothing on the sensors."""
        robot = self.robot
        assert robot is not None
        if mode != p.Mode.DISABLED or self.machine.fault:
            return p.Ack.NOT_ALLOWED
        if self._tare_check.check(robot):
            self.note = f"TARE refused (not-allowed): {self._tare_check.text()}"
            return p.Ack.NOT_ALLOWED
        if self.tare_delay_s > 0:
            self.sleep(self.tare_delay_s)  # the sensors settle: the robot is busy
        robot.tare()
        self.machine.tares_done += 1
        return p.Ack.OK

    def _replan(self, msg: p.PlanMsg, mode: p.Mode) -> p.Ack:
        """Simulate the session's person along its lift, when DISABLED with no fault latched;
        INVALID for a plan it cannot (the log hears why: the wire has no room for it)."""
        if mode != p.Mode.DISABLED or self.machine.fault:
            return p.Ack.NOT_ALLOWED
        try:
            self.machine.simulate(self._make_robot, msg)
        except (LiftError, TypeError, ValueError) as exc:
            self.note = f"PLAN refused (invalid): {exc}"
            return p.Ack.INVALID
        return p.Ack.OK

    def _planless(self) -> bool:
        """No lift to simulate: the emulator has none of its own, and this session sent none."""
        return self.needs_plan and self.machine.plan is None

    def _refuse_planless(self, what: str) -> p.Ack:
        """NOT_ALLOWED for motion in a session with no PLAN; the log hears it once a session
        for each kind of frame (a host may stream refused setpoints at its rate)."""
        if what not in self._noted:
            self._noted.add(what)
            self.note = f"{what} refused (not-allowed): {NO_PLAN_NOTE}"
        return p.Ack.NOT_ALLOWED

    # a session's frame by its kind (§4.9; another kind is answered UNSUPPORTED), and the
    # commands carried out once
    _HANDLERS: ClassVar[dict[type, Callable[..., p.Ack]]] = {
        p.Heartbeat: _heartbeat,
        p.Setpoint: _setpoint,
        p.Stop: _host_stop,
        **dict.fromkeys(_ONCE, _once),
    }
    _COMMANDS: ClassVar[dict[type, Callable[..., p.Ack]]] = {
        p.Enable: _enable,
        p.Disable: _disable,
        p.Tare: _tare,
        p.PlanMsg: _replan,
    }

    # -- answers ----------------------------------------------------------------------------

    def _state(self, ack_seq: int, ack: p.Ack) -> tuple[p.State, int]:
        """STATE answering ``ack_seq`` with ``ack``, on a fresh sample of the robot."""
        assert self.robot is not None
        s = self.robot.read_state()
        robot_flags = int(s.flags)
        mode = mode_of(robot_flags)
        self.machine.latch(robot_flags, mode)
        loaded = int(self._tare_check.loaded) if isinstance(self._answering, p.Tare) else 0
        rx = (self.rx_corrupt, self.rx_lost)
        state = state_message(s, mode, self.machine.fault, (ack_seq, ack), loaded, rx)
        return state, self._host_frames.t_us()

    def encode(self, message: p.Message, t_us: int) -> bytes:
        self.tx_seq += 1
        return p.encode(self.tx_seq, t_us, message)

    def close(self) -> None:
        """The connection ended. The robot outlives it: moving, it stops (WATCHDOG) as its
        watchdog would within 100 ms of the host's last frame. The person outlives it too, as
        they are (a robot's person does not leave because its host did): at the lift time they
        reached, leaning on the holder as much as they did. The session's plan ends with it
        (:meth:`Machine.end_session`)."""
        robot = self.robot
        if robot is None or not self.in_session:
            return
        if self._moving():
            self._stop(p.Fault.WATCHDOG)
        self.machine.end_session(self._make_robot)
        self.in_session = False
