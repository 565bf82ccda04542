"""The simulated robot's force sensors and encoders: what it measures of the truth.

A per-sensor bias drawn at power-up, seeded Gaussian noise on every fresh sample, the tare's
zero, and the injected sensor faults (``chest-spike`` on top of every chest reading,
``sensor-freeze``: the last sample again). One random stream, in a fixed order (the bias at
power-up; per sample the four forces, then x, y and alpha), so the same seed gives the same
session.
"""

from __future__ import annotations

import math
import random
from typing import TYPE_CHECKING

from liftcli.robot.faults import Fault

if TYPE_CHECKING:
    from liftcli.robot.mock import MockConfig

Forces = tuple[float, float, float, float]  # chest, armpit, foot x, foot y (N)


class Sensors:
    """The four force sensors (chest, armpit, foot x, foot y) and the three encoders."""

    def __init__(self, config: MockConfig, faults: tuple[Fault, ...]) -> None:
        # Python's generator, not numpy's: four numbers a sample cost less without arrays.
        self._rng = random.Random(config.seed)
        self.gauss = self._rng.gauss
        self._sigma = (
            config.force_noise_n,
            config.force_noise_n,
            config.foot_noise_n,
            config.foot_noise_n,
        )
        self._position_noise_m = config.position_noise_m
        self._angle_noise_rad = config.angle_noise_rad
        self._bias = [self.gauss(0.0, config.sensor_bias_n) for _ in range(4)]
        self._offset = [0.0] * 4
        self._spikes = tuple(f for f in faults if f.kind == "chest-spike")
        self._freezes = tuple(f for f in faults if f.kind == "sensor-freeze")

    def averaged(self, carried: Forces) -> Forces:
        """What the sensors read of ``carried`` from their factory zero, averaged over a
        tare's 50 samples: the load and a residue of the noise."""
        gauss = self.gauss
        a, b, c, d = (
            v + gauss(0.0, s / math.sqrt(50.0)) for v, s in zip(carried, self._sigma, strict=True)
        )
        return (a, b, c, d)

    def zero(self, reading: Forces) -> None:
        """Tare: zero is what they read now, ``reading`` (from the factory zero) on top of
        their bias; a tare cannot tell a load from a bias."""
        self._offset = [b + v for b, v in zip(self._bias, reading, strict=True)]

    def measure(self, true: Forces, t: float) -> list[float]:
        """One fresh reading of the ``true`` forces at ``t``: bias, tare, noise and any
        chest spike."""
        gauss = self.gauss
        measured = [
            v + b - o + gauss(0.0, s)
            for v, b, o, s in zip(true, self._bias, self._offset, self._sigma, strict=True)
        ]
        spike = sum(f.force_n or 0.0 for f in self._spikes if f.active(t))
        measured[0] += spike
        return measured

    def pose(self, x: float, y: float, a: float) -> tuple[float, float, float]:
        """What the encoders read of the holder's pose (after the forces, in this order)."""
        gauss = self.gauss
        return (
            x + gauss(0.0, self._position_noise_m),
            y + gauss(0.0, self._position_noise_m),
            a + gauss(0.0, self._angle_noise_rad),
        )

    def untared(self, measured: Forces) -> Forces:
        """``measured`` forces from the factory zero, without the tare."""
        o, b = self._offset, self._bias
        return (
            measured[0] + o[0] - b[0],
            measured[1] + o[1] - b[1],
            measured[2] + o[2] - b[2],
            measured[3] + o[3] - b[3],
        )

    def frozen(self, t: float) -> bool:
        """The sensors stopped (``sensor-freeze``) by ``t``."""
        return any(f.active(t) for f in self._freezes)
