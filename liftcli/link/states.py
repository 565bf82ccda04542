"""The robot's STATEs as the host takes them (``docs/hardware-link.md`` §4.7): in the robot's
frame order, with the robot's own counts of what it lost, each as the interface's
:class:`~liftcli.robot.interface.RobotState`.
"""

from __future__ import annotations

from liftcli.link import protocol as p
from liftcli.link.linkclock import LinkClock
from liftcli.link.stats import LinkCounter
from liftcli.robot.interface import Flag, RobotState

# Plain ints for the per-STATE path (_flags): IntFlag arithmetic goes through enum machinery.
_W_TARED, _W_AT_LIMIT = int(p.StateFlag.TARED), int(p.StateFlag.AT_LIMIT)
_W_POSE_INFEASIBLE = int(p.StateFlag.POSE_INFEASIBLE)
_CONNECTED, _TARED, _AT_LIMIT = int(Flag.CONNECTED), int(Flag.TARED), int(Flag.AT_LIMIT)
_POSE_INFEASIBLE, _ENABLED = int(Flag.POSE_INFEASIBLE), int(Flag.ENABLED)
_STOPPING, _HELD, _FAULT = int(Flag.STOPPING), int(Flag.HELD), int(Flag.FAULT)
_MODE_FLAGS = {p.Mode.ENABLED: _ENABLED, p.Mode.STOPPING: _STOPPING, p.Mode.STOPPED: _HELD}


def _flags(state: p.State) -> int:
    wire = int(state.flags)
    flags = _CONNECTED | _MODE_FLAGS.get(state.mode, 0)
    if wire & _W_TARED:
        flags |= _TARED
    if wire & _W_AT_LIMIT:
        flags |= _AT_LIMIT
    if wire & _W_POSE_INFEASIBLE:
        flags |= _POSE_INFEASIBLE
    if state.fault != p.Fault.NONE:
        flags |= _FAULT
    return flags


class StateReader:
    """The newest STATE taken: ``wire`` as it came (mode and fault code included), ``state``
    as the robot interface gives it. A STATE sent before one already taken (by the robot's
    frame ``seq``; reordered on its way) is not taken: ``late`` counts those (§3, "Frames out
    of order"). The robot's counts of the host frames it lost or found corrupt go to the
    link's counter, unwrapped from their 16 bits. Each state's sample time is put on the
    session clock through ``clock``'s stamps of the host frame it answers."""

    def __init__(self, counter: LinkCounter, clock: LinkClock) -> None:
        self._counter = counter
        self._clock = clock
        self.wire: p.State | None = None
        self.state: RobotState | None = None
        self.late = 0  # STATEs older than one taken (reordered on their way): ignored
        self._rx_seq: int | None = None  # the robot's seq of the newest STATE taken
        self._rx_prev: tuple[int, int] | None = None  # the robot's last (rx_lost, rx_corrupt)

    def in_order(self, seq: int) -> bool:
        """Whether a STATE of robot frame ``seq`` is newer than every one taken (it is then
        the newest); one that is not holds nothing newer than what the host has, and its host
        frame was counted unanswered (§8)."""
        if self._rx_seq is not None and p.seq_gap(self._rx_seq, seq) >= p.SEQ_MODULO // 2:
            self.late += 1
            return False
        self._rx_seq = seq
        return True

    def take(self, msg: p.State, answered: int, t_us: int) -> None:
        """The robot's newest state, answering host frame ``answered``, stamped ``t_us`` by
        the robot on the link clock."""
        self._track_robot_counters(msg)
        self.wire = msg
        self.state = RobotState(
            seq=msg.sample_seq,
            t_s=self._clock.sample_time_s(answered, t_us),
            x_m=msg.x_m,
            y_m=msg.y_m,
            alpha_rad=msg.alpha_rad,
            vx_m_s=msg.vx_m_s,
            vy_m_s=msg.vy_m_s,
            valpha_rad_s=msg.valpha_rad_s,
            chest_n=msg.chest_n,
            armpit_n=msg.armpit_n,
            foot_x_n=msg.foot_x_n,
            foot_y_n=msg.foot_y_n,
            flags=_flags(msg),
        )

    def _track_robot_counters(self, msg: p.State) -> None:
        now = (msg.rx_lost, msg.rx_corrupt)
        if self._rx_prev is not None:
            self._counter.robot_rx_lost += (now[0] - self._rx_prev[0]) % 0x10000
            self._counter.robot_rx_corrupt += (now[1] - self._rx_prev[1]) % 0x10000
        else:
            self._counter.robot_rx_lost, self._counter.robot_rx_corrupt = now
        self._rx_prev = now
