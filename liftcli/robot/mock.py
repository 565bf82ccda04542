"""The simulated robot (``--robot mock``): what technicians train on and what CI runs.

It behaves like the machine rather than echoing its commands:

* **Axes.** Each axis (x, y, alpha) is a servo with a first-order lag of ``lag_s`` toward the
  latest setpoint (no velocity feed-forward, so it trails a moving setpoint by about
  ``speed * lag_s``), saturated at the axis's speed and acceleration limits from the handshake,
  and clamped to its range. The physics runs in substeps of at most ``substep_s`` up to the
  session clock each time the host talks to the robot, so it works on a real or a simulated
  clock alike.
* **Forces.** The forward statics of the same four-link model for the pose the axes actually
  reached (:mod:`liftcli.robot.person`: compensation undone at the lift phase, the hands' share
  of the weight carried outside the sensors), then a compliant chest cushion: the chest sensor
  sits behind a foam cushion of stiffness ``cushion_stiffness_n_m`` whose force relaxes toward
  the statics' chest force with time constant ``cushion_time_constant_s``, and whose
  compression moves the person's chest along the holder's normal.
* **Sensors.** A per-sensor bias drawn at power-up and seeded Gaussian noise on every fresh
  sample; the same seed gives the same session. :meth:`tare` zeroes whatever the sensors read
  at that moment: the bias, and the load on them too. Tared with the holder on the chest, every
  later reading is short by that contact force (as on a real robot: a tare cannot tell a load
  from a bias).
* **Protective stop.** From the velocity it has, the holder decelerates along its current
  direction of motion with one deceleration time for all axes (so the path keeps its tangent),
  each axis within 90 % of its acceleration limit; position and velocity stay continuous. Then
  it holds, with ``FAULT`` latched until :meth:`enable`.
* **Power-up** at the home pose of the robot configuration (``[home]``), not at the lift's
  start: a session's approach brings the holder to the person. Before the lift (session time
  below 0) the person is seated and the chest force is contact with the holder
  (:meth:`liftcli.robot.person.PersonModel.seated_load`).
* **Faults** (:mod:`liftcli.robot.faults`) switch on at their session time, which may be
  negative (in the approach); ``no-contact`` and ``early-contact`` move where the person sits.
* **Another person** (:meth:`MockRobot.seat`): the emulator simulates each session's PLAN on
  one robot, whose pose, motion, latched fault and tare stay as they are.
* **The person outlives the session** (:meth:`MockRobot.rest`): when the host that moved them
  leaves, the person stays as they are, whatever the next host's session clock says: at the lift
  time they had reached, leaning on the holder by the share they had (after a lift: on the
  saddle at C4, their whole lean on the holder, about 229 N chest for the demo person). A new
  person (the next session's PLAN) takes over that lean where the one before was, as far along
  from the seat to the saddle in their own transfer: a lowering's person rests on the holder at
  C4 (the lowering's start) from the first sample, leans on no less in its leaning-on phase,
  and lets go only as they sit back at its end; a lift's person after a lift is still on the
  saddle (the lift's end), which the session refuses to lift again. A fresh robot has no such
  rest: its person sits upright until asked to lean on (the module :mod:`liftcli.robot.person`).
  Nor has one whose latched fault an ENABLE cleared: that takes the operator's word that nobody
  is on the holder, so the person stopped on it was helped off.

The machine's parts have modules of their own: the axes (:mod:`liftcli.robot.mock_axes`), the
sensors (:mod:`liftcli.robot.mock_sensors`) and the person as the mock follows them
(:mod:`liftcli.robot.mock_person`); each carries the injected faults that act on it.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from liftcli.errors import RobotStateError
from liftcli.robot.faults import Fault
from liftcli.robot.interface import Flag, Robot, RobotInfo, RobotState, Setpoint
from liftcli.robot.mock_axes import STOP_ACCEL_FRACTION, Axes
from liftcli.robot.mock_person import HeldPerson
from liftcli.robot.mock_sensors import Sensors
from liftcli.robot.person import PersonModel
from liftcli.robotconfig import AXES, RobotConfig

__all__ = ["MAX_GAP_S", "MOCK_FIRMWARE", "STOP_ACCEL_FRACTION", "MockConfig", "MockRobot"]

MOCK_FIRMWARE = "liftcli-mock 1"
MAX_GAP_S = 5.0  # a clock jump longer than this, moving: at rest by then (not integrated)

# Plain ints: IntFlag arithmetic goes through enum machinery, too slow for every substep.
_AT_LIMIT = int(Flag.AT_LIMIT)
_CONNECTED = int(Flag.CONNECTED)
_ENABLED = int(Flag.ENABLED)
_FAULT = int(Flag.FAULT)
_HELD = int(Flag.HELD)
_POSE_INFEASIBLE = int(Flag.POSE_INFEASIBLE)
_STOPPING = int(Flag.STOPPING)
_TARED = int(Flag.TARED)


@dataclass(frozen=True)
class MockConfig:
    """The simulated machine's own figures (not the paper's: plausible values, documented)."""

    seed: int = 0
    lag_s: float = 0.05  # servo time constant
    substep_s: float = 0.005
    force_noise_n: float = 0.8  # 1-sigma, chest and armpit
    foot_noise_n: float = 0.5  # 1-sigma, both foot components
    position_noise_m: float = 5e-5  # encoder noise
    angle_noise_rad: float = math.radians(0.01)
    sensor_bias_n: float = 6.0  # 1-sigma of the power-up bias; tare() zeroes it (and any load)
    cushion_stiffness_n_m: float = 40_000.0
    cushion_time_constant_s: float = 0.05
    hand_support_scale: float = 1.0  # 1: the hands carry what the prediction leaves over


class MockRobot(Robot):
    """A simulated piggyback robot with a simulated care-receiver on it: its modes and
    flags over :class:`~liftcli.robot.mock_axes.Axes`,
    :class:`~liftcli.robot.mock_sensors.Sensors` and
    :class:`~liftcli.robot.mock_person.HeldPerson`, on the session clock ``clock_s``."""

    def __init__(
        self,
        robot: RobotConfig,
        person: PersonModel,
        clock_s: Callable[[], float],
        *,
        start: tuple[float, float, float] | None = None,
        faults: tuple[Fault, ...] = (),
        config: MockConfig | None = None,
    ) -> None:
        """``start``: where the holder is at power-up (default: the robot's home pose)."""
        self.robot_config = robot
        self.config = config or MockConfig()
        self._clock_s = clock_s
        faults = tuple(f for f in faults if f.kind != "io-error")
        self._held = HeldPerson(person, robot, faults)
        self._axes = Axes(robot, start if start is not None else _home(robot), faults)
        self._sensors = Sensors(self.config, faults)
        self._flags = 0
        self._sim_t: float | None = None
        self._seq = 0
        self._last: RobotState | None = None
        self._closed = False

    @property
    def person(self) -> PersonModel:
        """Whom the robot holds now (where the approach's faults seat them)."""
        return self._held.person

    @person.setter
    def person(self, person: PersonModel) -> None:
        """Seat ``person`` as they are, nowhere else (:meth:`seat` places and seats them)."""
        self._held.person = person

    # -- the interface --------------------------------------------------------------------

    def connect(self) -> RobotInfo:
        self._require_open()
        self._flags |= _CONNECTED
        self._advance()
        return RobotInfo(
            kind="mock",
            link="in-process",
            firmware=MOCK_FIRMWARE,
            axes=(self.robot_config.x, self.robot_config.y, self.robot_config.alpha),
            simulated=True,
        )

    def tare(self) -> None:
        self._require(_CONNECTED, "tare")
        self._advance()
        # Zero is what the sensors read now: their bias and whatever load they carry, the
        # person's contact included (a tare cannot tell the two apart). An injected
        # chest-spike is not a load: it stays on top of every reading.
        self._sensors.zero(self.tare_reading_n(self._t()))
        self._flags |= _TARED

    def tare_reading_n(self, t: float | None = None) -> tuple[float, float, float, float]:
        """What the four sensors (chest, armpit, foot x, foot y) read from their factory zero,
        averaged over a tare's 50 samples: the load they carry and a residue of the noise.

        The robot knows its sensors' factory calibration: the power-up bias (what the host
        sees before its TARE) is modelled as known to the robot, so an unloaded sensor reads
        about 0 here. The emulator refuses a TARE when any of them reads more than its
        unloaded limit (``docs/hardware-link.md`` §4.4)."""
        if t is None:
            self._advance()
            t = self._t()
        load, chest_n = self._held.truth(t, self._last_t(), self._axes.position(), self.config)
        f = load.forces
        return self._sensors.averaged((chest_n, f.armpit_n, f.foot_x_n, f.foot_y_n))

    def enable(self) -> None:
        self._require(_CONNECTED, "enable")
        self._advance()
        if self._flags & _STOPPING:
            raise RobotStateError("cannot enable during a protective stop; wait until held")
        if self._flags & _FAULT:
            # ENABLE clears a latched fault only on the operator's word that nobody is on the
            # holder (docs/hardware-link.md §4.6): the person stopped on it was helped off, and
            # sits as before their lift.
            self._held.seated_again()
        self._flags &= ~(_FAULT | _HELD)
        self._flags |= _ENABLED
        self._axes.stay()

    def enabled_now(self) -> bool:
        """Whether it follows setpoints now (for the fault simulator's check that a session
        leaves it disabled; the interface's read_state says so too, while it is open)."""
        return bool(self._flags & _ENABLED)

    def command(self, setpoint: Setpoint) -> None:
        self._require_open()
        self._advance()
        if not self._flags & _ENABLED or self._flags & (_FAULT | _STOPPING):
            raise RobotStateError("the robot is not enabled: enable() before streaming setpoints")
        values = setpoint.position()
        if not all(math.isfinite(v) for v in values):
            raise RobotStateError(f"setpoint is not finite: {values}")
        self._axes.follow(values, setpoint.velocity())

    def read_state(self) -> RobotState:
        self._require_open()
        self._advance()
        # Stamped with the physics' own time (on a real-time clock a later reading of the
        # clock would pair the velocities with a time they were not reached at).
        t = self._t()
        if self._last is not None and self._sensors.frozen(t):
            return self._last  # the sensors stopped: same seq, same values
        self._last = self._sample(t)
        return self._last

    def protective_stop(self) -> None:
        self._advance()
        if self._flags & (_STOPPING | _HELD):
            return
        self._flags |= _STOPPING | _FAULT
        self._flags &= ~_ENABLED
        if self._axes.begin_stop(self._now()):
            self._hold()

    def disable(self) -> None:
        self._advance()
        self._flags &= ~_ENABLED
        self._axes.brake()

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._flags &= ~(_CONNECTED | _ENABLED)

    def seat(self, person: PersonModel) -> None:
        """Someone else sits in front of the holder: the emulator simulates each session's
        PLAN, and its own person between sessions. The machine stays as it is (pose, motion,
        a latched fault, the sensors' bias and tare); the new person's chest is where their
        own lift puts it, so the same person seated again meets the holder as before. They
        are as far along from the seat to the saddle as the one before was, and lean on the
        holder as that one did (:meth:`HeldPerson.seat`)."""
        self._require_open()
        self._advance()
        self._held.seat(person, self._t(), self._last_t())

    def rest(self) -> bool:
        """The host that moved the person left: they stay as they are (their lift time and
        their lean on the holder) until a host moves them again, whatever its session clock
        says. True if they bear on the holder (leaning on it, or the holder at their chest)."""
        self._require_open()
        self._advance()
        return self._held.rest(self._t(), self._last_t(), self._axes.position())

    def resting(self) -> bool:
        """Whether a person rests on the holder as an earlier host left them (:meth:`rest`),
        without asking this session's clock."""
        return self._held.resting()

    def untared_forces_n(self) -> tuple[float, float, float, float]:
        """A fresh sample's four forces (chest, armpit, foot x, foot y) from the sensors'
        factory zero, without this session's tare: what a TARE now would zero. The emulator
        refuses a TARE when the holder carries more than its limit."""
        s = self.read_state()
        return self._sensors.untared((s.chest_n, s.armpit_n, s.foot_x_n, s.foot_y_n))

    # -- for tests and the display: the simulation's truth, not what the sensors say ------

    def true_position(self) -> tuple[float, float, float]:
        self._advance()
        return self._axes.position()

    def true_velocity(self) -> tuple[float, float, float]:
        self._advance()
        return self._axes.velocity()

    # -- simulation -----------------------------------------------------------------------

    def _now(self) -> float:
        return self._clock_s()

    def _t(self) -> float:
        """The physics' own time (the session clock's, once it has been read)."""
        return self._sim_t if self._sim_t is not None else self._now()

    def _last_t(self) -> float | None:
        """The session time of the last fresh sample (None: none yet)."""
        return None if self._last is None else self._last.t_s

    def _require_open(self) -> None:
        if self._closed:
            raise RobotStateError("the robot was closed; make a new one")

    def _require(self, flag: int, what: str) -> None:
        if not self._flags & flag:
            name = (Flag(flag).name or "ready").lower()
            raise RobotStateError(f"cannot {what}: the robot is not {name}")

    def _advance(self) -> None:
        """The physics up to the session clock's now."""
        now = self._now()
        if self._sim_t is None or now < self._sim_t:
            # First contact, or the session clock was re-based at the start of the lift.
            self._sim_t = now
            return
        axes = self._axes
        if not self._flags & (_ENABLED | _STOPPING):
            # Nothing moves while disabled (brakes): skip to now, however long it was.
            axes.brake_faulted(now)
            self._sim_t = now
            return
        stopping = bool(self._flags & _STOPPING)
        if now - self._sim_t > MAX_GAP_S:
            # The clock jumped far ahead (the emulator's next host runs its own session clock):
            # whatever was moving has long come to rest; integrating the gap would take
            # seconds of substeps for nothing.
            axes.jump(now - self._sim_t, stopping)
            if stopping:
                self._hold()
            self._sim_t = now
            return
        c = self.config
        enabled = bool(self._flags & _ENABLED)
        self._sim_t, held = axes.run(self._sim_t, now, stopping, enabled, c.lag_s, c.substep_s)
        if held:
            self._held_flags()

    def _hold(self) -> None:
        """The protective stop is over: the axes hold, with FAULT still latched."""
        self._axes.hold()
        self._held_flags()

    def _held_flags(self) -> None:
        self._flags &= ~_STOPPING
        self._flags |= _HELD

    def _sample(self, t: float) -> RobotState:
        self._seq += 1
        x, y, a = self._axes.position()
        load, cushion_n = self._held.truth(t, self._last_t(), (x, y, a), self.config)
        self._held.sampled(load, cushion_n)
        f = load.forces
        measured = self._sensors.measure((cushion_n, f.armpit_n, f.foot_x_n, f.foot_y_n), t)
        flags = self._flags
        if not load.feasible:
            flags |= _POSE_INFEASIBLE
        if self._axes.at_limit():
            flags |= _AT_LIMIT
        x_m, y_m, alpha_rad = self._sensors.pose(x, y, a)
        vx, vy, va = self._axes.velocity()
        return RobotState(
            seq=self._seq,
            t_s=t,
            x_m=x_m,
            y_m=y_m,
            alpha_rad=alpha_rad,
            vx_m_s=vx,
            vy_m_s=vy,
            valpha_rad_s=va,
            chest_n=measured[0],
            armpit_n=measured[1],
            foot_x_n=measured[2],
            foot_y_n=measured[3],
            flags=int(flags),
        )


def _home(robot: RobotConfig) -> tuple[float, float, float]:
    """Where the holder powers up: at home; a configuration whose ranges exclude its home
    powers up at the nearest pose in range (the axes' own end stops)."""
    hx, hy, ha = (
        min(max(p, robot.axis(name).min), robot.axis(name).max)
        for name, p in zip(AXES, robot.home.values(), strict=True)
    )
    return (hx, hy, ha)
