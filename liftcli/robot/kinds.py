"""The kinds of robot a session can drive (a leaf module: the CLI parses it at start-up)."""

from __future__ import annotations

from enum import StrEnum


class RobotKind(StrEnum):
    MOCK = "mock"  # the simulated robot, in-process
    LINK = "link"  # a robot over the hardware link (a real one or the emulator)
    # the emulator in-process, over the hardware link's protocol: on a simulated serial line
    # in simulated time (--speed max), or on loopback TCP in real time
    EMULATOR = "emulator"
