"""TARE's precondition on the robot's side: no sensor carries a load (docs/hardware-link.md
§4.4). A tare takes whatever the sensors read for their zero, so one taken with the holder on
the chest, an arm on the armpit sensor or a foot on the pedal would make every later reading
short by that load: the robot refuses it, and its answer's STATE names the loaded sensors.
"""

from __future__ import annotations

from liftcli.link import protocol as p
from liftcli.robot.interface import Robot

# TARE is refused when any sensor reads more than this from its factory zero: below the
# approach's lowest preload (15 - 10 N) by 2 N, and far above a tare's averaged noise (0.1 N)
TARE_MAX_LOAD_N = 3.0
SENSOR_NAMES = ("chest", "armpit", "foot x", "foot y")
LOADED_FLAGS = (
    p.StateFlag.CHEST_LOADED,
    p.StateFlag.ARMPIT_LOADED,
    p.StateFlag.FOOT_X_LOADED,
    p.StateFlag.FOOT_Y_LOADED,
)


class TareCheck:
    """Which sensors a TARE now would find loaded, and the last finding, in words."""

    def __init__(self, max_load_n: float = TARE_MAX_LOAD_N) -> None:
        self.max_load_n = max_load_n
        self.loaded = p.StateFlag(0)  # the last TARE's finding: the sensors it found loaded
        self._reading_n: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)

    def check(self, robot: Robot) -> p.StateFlag:
        """The sensors that read more than :attr:`max_load_n` (either way) from their factory
        zero, averaged over a tare's samples: a TARE now would take that load for zero, so it
        is refused. Every sensor counts: the chest's preload, an armpit, a foot on the pedal.
        Kept as :attr:`loaded` for the answer's STATE."""
        reading = getattr(robot, "tare_reading_n", None)  # the mock's, from its factory zero
        if callable(reading):
            forces = reading()
        else:  # another simulated robot: its readings as they are
            s = robot.read_state()
            forces = (s.chest_n, s.armpit_n, s.foot_x_n, s.foot_y_n)
        self._reading_n = tuple(forces)
        loaded = p.StateFlag(0)
        for flag, force in zip(LOADED_FLAGS, forces, strict=True):
            if not abs(force) <= self.max_load_n:
                loaded |= flag
        self.loaded = loaded
        return loaded

    def text(self) -> str:
        """The last TARE's loaded sensors, with their readings, for the emulator's log."""
        named = [
            f"{name} {force:.1f} N"
            for name, flag, force in zip(SENSOR_NAMES, LOADED_FLAGS, self._reading_n, strict=True)
            if self.loaded & flag
        ]
        return (
            f"loaded ({', '.join(named)} from the factory zero; the limit is {self.max_load_n:g} N)"
        )
