"""The emulator in the host's process runs as a robot's firmware would: ahead of the machine's
other processes, under SCHED_FIFO where the OS allows it (``realtime_priority``), so that a host
loop under SCHED_FIFO never waits for the interpreter's lock behind a thread of the emulator
that the machine's other processes preempted. Its connections' threads inherit the policy."""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable

import pytest
from conftest import demo_plan

from liftcli.link.client import LinkRobot
from liftcli.link.emulator import BackgroundEmulator, PtyEmulator, mock_endpoint_factory
from liftcli.session.clock import RT_PRIORITY, SimulatedClock, realtime_priority

needs_policies = pytest.mark.skipif(
    not hasattr(os, "sched_getscheduler"), reason="no scheduling policies on this platform"
)


def _fifo_allowed() -> bool:
    """Whether a thread of this process may take SCHED_FIFO (asked from a thread that ends)."""
    allowed: list[bool] = []

    def probe() -> None:
        with realtime_priority() as policy:
            allowed.append(policy.startswith("SCHED_FIFO"))

    thread = threading.Thread(target=probe)
    thread.start()
    thread.join()
    return allowed[0]


def _policy_when_started(emulator: BackgroundEmulator | PtyEmulator) -> str:
    deadline = time.monotonic() + 5.0
    while not emulator.policy and time.monotonic() < deadline:
        time.sleep(0.001)
    return emulator.policy


EMULATORS: dict[str, Callable[[], BackgroundEmulator | PtyEmulator]] = {
    "tcp": lambda: BackgroundEmulator(mock_endpoint_factory(demo_plan(), (), 0)),
    "pty": lambda: PtyEmulator(mock_endpoint_factory(demo_plan(), (), 0)),
}


@needs_policies
@pytest.mark.parametrize("kind", sorted(EMULATORS))
def test_the_emulators_thread_runs_under_sched_fifo_where_it_may(kind: str) -> None:
    allowed = _fifo_allowed()
    with EMULATORS[kind]() as emulator:
        said = _policy_when_started(emulator)
        native = emulator._thread.native_id
        assert native is not None
        if allowed:
            assert said == f"SCHED_FIFO priority {RT_PRIORITY}"
            assert os.sched_getscheduler(native) == os.SCHED_FIFO
            assert os.sched_getparam(native).sched_priority == RT_PRIORITY
        else:
            assert said.startswith("SCHED_OTHER (SCHED_FIFO refused")
            assert os.sched_getscheduler(native) == os.SCHED_OTHER
    # this thread (the test's, as a host's) is left as it was
    assert os.sched_getscheduler(0) == os.SCHED_OTHER


@needs_policies
def test_a_connections_thread_inherits_the_policy() -> None:
    allowed = _fifo_allowed()
    with BackgroundEmulator(mock_endpoint_factory(demo_plan(), (), 0)) as emulator:
        before = {t.ident for t in threading.enumerate()}
        robot = LinkRobot(emulator.socket_url, SimulatedClock().now_s)
        try:
            robot.connect()
            serving = [t for t in threading.enumerate() if t.ident not in before]
            assert serving, "no thread serves the connection"
            want = os.SCHED_FIFO if allowed else os.SCHED_OTHER
            assert {os.sched_getscheduler(t.native_id or 0) for t in serving} == {want}
        finally:
            robot.close()
