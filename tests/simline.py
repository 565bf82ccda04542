"""``robot check`` and ``robot conformance`` over the simulated serial line, in simulated time
(issue 20): the emulator's robot (or a misbehaving one) behind a
:class:`liftcli.link.conformance.EmulatorLine`, in one process, with no socket and no wall clock.

* :func:`conform` and :func:`check_on` run the core on a line;
* :func:`install` makes a line the robot of the CLI's ``--port sim://emulator`` (as
  ``tests/test_simlink_rig.py``'s ``SimEmulator.install`` does for ``--robot emulator``), so that
  a test of what the command prints runs on a robot of its own;
* :func:`kill_a_lift` is ``tests/hostile_robot.py``'s, on a line: a host that enabled the robot
  and vanished, leaving WATCHDOG latched;
* :class:`NoWallClock` replaces a module's ``time``: a test that it reads only the given clock.

A line's ``make`` is an endpoint factory called with the line's clocks (``monotonic=``,
``sleep=``): an :class:`~liftcli.link.emulator.EndpointFactory`, ``test_simlink_rig``'s
``HostileEndpoints``, or :func:`endpoints_of` for a misbehaving subclass of the endpoint.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import pytest

import liftcli.link.conformance as conformance
from liftcli.link import protocol as p
from liftcli.link.check import CheckReport, check_robot
from liftcli.link.client import LinkRobot
from liftcli.link.conformance import ConformanceReport, EmulatorLine, run_conformance
from liftcli.link.emulator import EndpointFactory, RobotEndpoint
from liftcli.link.virtual import VIRTUAL_URL

MakeEndpoint = Callable[..., RobotEndpoint]


def endpoints_of(make: EndpointFactory, kind: type[RobotEndpoint]) -> MakeEndpoint:
    """``make``'s endpoints (its one machine), of the misbehaving subclass ``kind``: for a line
    (which gives its clocks) or a ``BackgroundEmulator`` (which gives none)."""

    def endpoint(**clocks: Any) -> RobotEndpoint:
        return kind(
            make._make_robot,
            make.robot_config,
            machine=make.machine,
            tare_max_load_n=make.tare_max_load_n,
            **clocks,
        )

    return endpoint


class NoWallClock:
    """Stands for the module ``time`` in conformance and check (monkeypatch it in): any use of
    it fails the test. Their defaults (``time.monotonic``, ``time.sleep``) were bound when the
    functions were defined, so only a read of the wall clock past the given one is caught."""

    def __getattr__(self, name: str) -> Any:
        raise AssertionError(f"the wall clock was read: time.{name}")


def hooks(line: EmulatorLine) -> dict[str, Any]:
    return {"open_port": line.open_port, "monotonic": line.monotonic, "sleep": line.sleep}


def conform(line: EmulatorLine, **kwargs: Any) -> ConformanceReport:
    return run_conformance(VIRTUAL_URL, **kwargs, **hooks(line))


def check_on(line: EmulatorLine, **kwargs: Any) -> CheckReport:
    return check_robot(VIRTUAL_URL, **kwargs, **hooks(line))


def install(monkeypatch: pytest.MonkeyPatch, line: EmulatorLine) -> EmulatorLine:
    """``--port sim://emulator`` reaches ``line`` (every command the test runs: one robot)."""
    monkeypatch.setattr(conformance, "EmulatorLine", lambda: line)
    return line


def first_state(line: EmulatorLine) -> p.State:
    """The robot's mode and fault as a new session sees them (HELLO, one HEARTBEAT)."""
    robot = LinkRobot(VIRTUAL_URL, monotonic=line.monotonic, open_port=line.open_port)
    try:
        robot.connect()
        assert robot.wire_state is not None
        return robot.wire_state
    finally:
        robot.close()


def kill_a_lift(line: EmulatorLine) -> None:
    """A host that enabled the robot and vanished: the robot stops itself, WATCHDOG latched
    (as after a `session run` killed mid-lift)."""
    robot = LinkRobot(VIRTUAL_URL, monotonic=line.monotonic, open_port=line.open_port)
    robot.connect()
    robot.enable()
    robot.close()  # no STOP, no DISABLE
    line.sleep(0.2)
    machine = line.make.machine  # type: ignore[attr-defined]
    assert machine.fault == p.Fault.WATCHDOG
