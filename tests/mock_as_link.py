"""The mock robot under the hardware link's name, for the go path at ``--speed max``.

The runner asks for the operator's go by the robot's kind, so a mock that reports itself as a
link runs the go path without a socket (``tests/test_transfer.py``, ``test_go_and_contact.py``,
``test_lowering_after_lift.py``, ``test_review_before_the_lift.py``).
"""

from __future__ import annotations

import dataclasses
from typing import Any

from liftcli.robot.interface import RobotInfo
from liftcli.robot.mock import MockRobot


class MockAsLink(MockRobot):
    """The mock, reporting itself as a hardware link; every TARE the host asks for is noted in
    ``calls`` (a builder may give it the test's own list)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.calls: list[str] = []

    def connect(self) -> RobotInfo:
        return dataclasses.replace(super().connect(), kind="link")

    def tare(self) -> None:
        self.calls.append("tare")
        super().tare()
