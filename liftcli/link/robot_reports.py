"""What the robot tells the host: HELLO_ACK (its geometry, limits and rates) and STATE (one
fresh sample with its mode, latched fault and flags), built from the simulated robot's own
figures (docs/hardware-link.md §4.2, §4.3)."""

from __future__ import annotations

from liftcli.link import protocol as p
from liftcli.robot.interface import Flag, RobotState
from liftcli.robotconfig import RobotConfig

# The robot's flags STATE carries, each with the wire's, as plain ints (IntFlag arithmetic goes
# through enum machinery, and a STATE goes out for every host frame).
_CARRIED = tuple(
    (int(robot), int(wire))
    for robot, wire in (
        (Flag.TARED, p.StateFlag.TARED),
        (Flag.AT_LIMIT, p.StateFlag.AT_LIMIT),
        (Flag.POSE_INFEASIBLE, p.StateFlag.POSE_INFEASIBLE),
    )
)
ALL_SENSORS = p.Sensor.CHEST | p.Sensor.ARMPIT | p.Sensor.FOOT_X | p.Sensor.FOOT_Y


def hello_ack(cfg: RobotConfig, nonce: int, firmware: str, max_rate_hz: int) -> p.HelloAck:
    """The answer to a HELLO: the robot's name, firmware, rate, watchdog, sensors and axes."""
    return p.HelloAck(
        nonce=nonce,
        firmware=firmware,
        name=cfg.name.encode("ascii", "replace")[:24].decode("ascii"),
        max_rate_hz=max_rate_hz,
        watchdog_ms=round(p.WATCHDOG_S * 1000),
        sensors=ALL_SENSORS,
        ankle_x_m=cfg.ankle_x_m,
        ankle_y_m=cfg.ankle_y_m,
        saddle_height_m=cfg.saddle_height_m,
        x=p.AxisInfo(cfg.x.min, cfg.x.max, cfg.x.max_speed, cfg.x.max_accel),
        y=p.AxisInfo(cfg.y.min, cfg.y.max, cfg.y.max_speed, cfg.y.max_accel),
        alpha=p.AxisInfo(cfg.alpha.min, cfg.alpha.max, cfg.alpha.max_speed, cfg.alpha.max_accel),
    )


def state_message(
    s: RobotState,
    mode: p.Mode,
    fault: p.Fault,
    answer: tuple[int, p.Ack],
    loaded: int,
    rx: tuple[int, int],
) -> p.State:
    """STATE for the sample ``s``: ``answer`` (the host frame's seq, its result), the
    ``loaded`` sensors a TARE found (0 but in TARE's answer), ``rx`` (corrupt frames, lost
    frames) counted since HELLO. The tare outlives sessions: TARED says a zero was taken since
    power-up (§4.7)."""
    robot_flags = int(s.flags)
    flags = loaded
    for robot_flag, wire_flag in _CARRIED:
        if robot_flags & robot_flag:
            flags |= wire_flag
    return p.State(
        ack_seq=answer[0],
        ack_result=int(answer[1]),
        mode=mode,
        fault=int(fault),
        sample_seq=s.seq % p.SEQ_MODULO,
        flags=p.StateFlag(flags),
        rx_corrupt=rx[0] % 0x10000,
        rx_lost=rx[1] % 0x10000,
        x_m=s.x_m,
        y_m=s.y_m,
        alpha_rad=s.alpha_rad,
        vx_m_s=s.vx_m_s,
        vy_m_s=s.vy_m_s,
        valpha_rad_s=s.valpha_rad_s,
        chest_n=s.chest_n,
        armpit_n=s.armpit_n,
        foot_x_n=s.foot_x_n,
        foot_y_n=s.foot_y_n,
    )
