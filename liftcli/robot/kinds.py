"""The kinds of robot a session can drive (a leaf module: the CLI parses it at start-up)."""

from __future__ import annotations

from enum import StrEnum


class RobotKind(StrEnum):
    MOCK = "mock"  # the simulated robot, in-process
    LINK = "link"  # a robot over the hardware link (a real one or the emulator)
