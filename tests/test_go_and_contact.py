"""Nothing between the approach and the lift goes unchecked (issue 18, findings 1 and 3-6): the go
wait is watched like the lift, a fault during it withdraws the question and is never cleared by
the go, the contact is verified again where the lift starts, a reported pose outside the robot's
own range is refused, a retry after a refused go never tares the person away, and SIGTERM or a
lost link ends the question at once.

The "link" robot here is the mock behind the link's name (as in ``test_transfer.py``), so the
go path runs at ``--speed max``; the real link's own guard (ENABLE never clears a fault nobody
named) is tested against a scripted robot over the simulated serial line at the end. SIGTERM
and the terminal's key read are real time (a signal, a pty): marked ``realtime``.
"""

from __future__ import annotations

import dataclasses
import math
import os
import signal
import threading
import time
from pathlib import Path
from typing import Any

import pytest
from conftest import demo_plan, demo_start
from hostile_robot import on_every_state
from mock_as_link import MockAsLink
from test_simlink_rig import hostile
from test_transfer import request as transfer_request

import liftcli.robot.factory as factory
from liftcli.errors import LinkError, PreflightError
from liftcli.link import protocol as p
from liftcli.recording.reader import open_recording
from liftcli.robot.interface import Flag, RobotInfo, RobotState
from liftcli.robot.mock import MockConfig, MockRobot
from liftcli.robot.person import PersonModel
from liftcli.session.request import GoQuestion, SessionRequest
from liftcli.session.runner import run_session
from liftcli.session.safety import SafetyLimits, SafetyMonitor
from liftcli.session.vocabulary import TripCode
from liftcli.simtime import SimTime

PORT = "socket://127.0.0.1:9"


def request(out: Path, **kw: Any) -> SessionRequest:
    return transfer_request(out, **{"robot_kind": "link", "link": PORT, **kw})


class Prompt:
    """An operator who answers ``given`` after ``polls`` looks at the question; ``on_poll`` runs
    at every look (the test's hand in the world while the question is up)."""

    def __init__(self, given: bool, polls: int = 50, on_poll: Any = None) -> None:
        self.given, self.polls, self.on_poll = given, polls, on_poll
        self.seen = 0
        self.withdrawn: str | None = None

    def answer(self) -> bool | None:
        self.seen += 1
        if self.on_poll is not None:
            self.on_poll(self.seen)
        return self.given if self.seen >= self.polls else None

    def withdraw(self, reason: str) -> None:
        self.withdrawn = reason


class Linkish(MockAsLink):
    """The mock as a link robot, with a hand to latch a fault or cut the link during the go
    wait (``fail_after_disable``: reads after the go's DISABLE before it happens)."""

    fault_after_disable: int | None = None
    lost_after_disable: int | None = None
    chest_scale_from_t: tuple[float, float] | None = None  # (t_s, factor)
    reported_start: tuple[float, float, float] | None = None

    def enable(self) -> None:
        self.calls.append("enable")
        super().enable()

    def disable(self) -> None:
        self.calls.append("disable")
        self.reads_since_disable = 0
        super().disable()

    def fault_description(self) -> str:
        return "emergency-stop" if self._faulted() else ""

    def _faulted(self) -> bool:
        n = getattr(self, "reads_since_disable", None)
        return (
            self.fault_after_disable is not None
            and n is not None
            and (n >= self.fault_after_disable)
        )

    def read_state(self) -> RobotState:
        state = super().read_state()
        if getattr(self, "reads_since_disable", None) is not None:
            self.reads_since_disable += 1
            if self.lost_after_disable is not None and (
                self.reads_since_disable > self.lost_after_disable
            ):
                raise LinkError("link: connection lost (read failed: socket disconnected)")
        if self._faulted():
            state = dataclasses.replace(state, flags=(state.flags | Flag.FAULT) & ~Flag.ENABLED)
        if self.chest_scale_from_t is not None and state.t_s >= self.chest_scale_from_t[0]:
            state = dataclasses.replace(state, chest_n=state.chest_n * self.chest_scale_from_t[1])
        return state


def linkish(monkeypatch: pytest.MonkeyPatch, **attrs: Any) -> list[str]:
    calls: list[str] = []
    kind = attrs.pop("kind", "link")
    start = attrs.pop("start", None)
    offset = attrs.pop("chest_offset_m", 0.0)

    def build(req: factory.RobotRequest) -> MockRobot:
        person = PersonModel(req.trajectory, req.robot, chest_offset_m=offset)
        robot = Linkish(
            req.robot,
            person,
            req.clock_s,
            config=MockConfig(seed=req.seed),
            **({"start": start} if start is not None else {}),
        )
        robot.calls = calls
        robot.person = person  # where this test seats them (the mock's faults would re-seat)
        for name, value in attrs.items():
            setattr(robot, name, value)
        return robot

    monkeypatch.setitem(factory.BUILDERS, kind, build)
    return calls


def states(path: Path) -> list[Any]:
    rec = open_recording(path)
    return list(rec.states) if hasattr(rec, "states") else []


def flags_recorded(path: Path) -> list[int]:
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    with path.open("rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        return [d.flags for _, _, _, d in reader.iter_decoded_messages(topics=["/state"])]


# -- 1: a fault during the go ------------------------------------------------------------------


@pytest.mark.slow
def test_a_fault_during_the_go_withdraws_the_question_and_nothing_enables(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The robot latches EMERGENCY_STOP 2 s into the go wait; the operator presses Enter at 6 s.
    The go is withdrawn at 2 s, the robot is never enabled again, the fault is recorded."""
    calls = linkish(monkeypatch, fault_after_disable=200)
    prompt = Prompt(True, polls=600)
    out = tmp_path / "fault.mcap"
    result = run_session(request(out), confirm=lambda q: prompt)
    assert result.outcome == "go-refused" and result.phase == "go"
    assert result.go == "withdrawn"
    assert "emergency-stop" in result.reason and "nothing was lifted" in result.reason
    assert prompt.withdrawn is not None and "emergency-stop" in prompt.withdrawn
    assert prompt.seen < 600  # withdrawn before the operator's Enter
    assert calls.count("enable") == 1  # the approach's; the go never re-enabled
    assert any(f & Flag.FAULT for f in flags_recorded(out))


@pytest.mark.slow
def test_a_go_given_to_a_robot_that_faulted_since_the_last_look_is_refused(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The fault appears on the very cycle the Enter is read: the state is judged after the
    answer is taken, and the go does not enable."""
    calls = linkish(monkeypatch, fault_after_disable=5)
    result = run_session(request(tmp_path / "late.mcap"), confirm=lambda q: Prompt(True, 5))
    assert result.outcome == "go-refused", result.reason
    assert calls.count("enable") == 1


@pytest.mark.slow
def test_a_go_on_a_sound_robot_still_lifts(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    calls = linkish(monkeypatch)
    out = tmp_path / "go.mcap"
    result = run_session(request(out), confirm=lambda q: Prompt(True, polls=300))
    assert result.outcome == "completed", result.reason
    assert result.go == "given"
    assert calls == ["tare", "enable", "disable", "enable", "disable"]
    # The wait was watched: about 3 s of state at the session's rate between the go question
    # and the go.
    from test_transfer import read_back

    _, events, _ = read_back(out)
    asked = next(t for t, text in events if text == "waiting for the operator's go")
    n_wait = sum(1 for t_s in _state_times(out) if asked < t_s < 0)
    assert n_wait >= 290


def _state_times(path: Path) -> list[float]:
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    with path.open("rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        start_ns = int(meta["liftcli.session"]["start_wall_ns"])
        return [
            (m.log_time - start_ns) * 1e-9
            for _, _, m, _ in reader.iter_decoded_messages(topics=["/state"])
        ]


@pytest.mark.slow
def test_an_unanswered_go_expires(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    linkish(monkeypatch)
    prompt = Prompt(True, polls=10**9)
    result = run_session(request(tmp_path / "t.mcap"), confirm=lambda q: prompt)
    assert result.outcome == "go-refused" and "no answer within 120 s" in result.reason
    assert prompt.withdrawn == "no answer within 120 s"


def test_a_link_never_enables_through_a_fault_nobody_named() -> None:
    """The link's own guard, over the simulated serial line: a robot that latches
    EMERGENCY_STOP while disabled; ENABLE is never sent, whatever the host's caller asks."""
    demo = demo_plan()
    stopped = on_every_state(after_s=-1e9, mode=p.Mode.STOPPED, fault=p.Fault.EMERGENCY_STOP)
    armed = [False]

    def rewrite(request: p.Frame, answer: p.Message) -> p.Message | bytes | None:
        return stopped(request, answer) if armed[0] else answer

    emu, robot = hostile(demo, rewrite)
    link = emu.robot(SimTime(), plan=demo)
    link.connect()
    link.tare()
    armed[0] = True
    with pytest.raises(LinkError, match=r"emergency-stop latched .*needs the operator.s go"):
        link.enable()
    link.close()
    assert robot.got(p.MsgType.TARE)  # the robot heard the host until then
    assert p.MsgType.ENABLE not in robot.received


# -- 3: contact where and when the lift starts -------------------------------------------------


@pytest.mark.slow
def test_a_person_further_back_loses_contact_at_the_start_pose(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """14 mm further back than planned: contact comes past the start pose; drawn back to it,
    the chest is no longer in contact. A stop in the approach, not a lift from no contact."""
    linkish(monkeypatch, kind="mock", chest_offset_m=0.014)
    out = tmp_path / "back.mcap"
    result = run_session(request(out, robot_kind="mock", link=None))
    assert result.outcome == "protective-stop" and result.phase == "approach", result.reason
    assert result.reason_code == TripCode.APPROACH_CONTACT
    assert "contact lost" in result.reason


@pytest.mark.slow
def test_a_contact_that_fades_at_the_lift_start_stops_at_once(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The chest force fades to 2 % from t = 0 (under 5 N): a stop on the first cycles of the
    lift, not 0.5 s later when the lift's own floor arms."""
    linkish(monkeypatch, kind="mock", chest_scale_from_t=(0.0, 0.02))
    result = run_session(request(tmp_path / "fade.mcap", robot_kind="mock", link=None))
    assert result.outcome == "protective-stop" and result.phase == "lift", result.reason
    assert result.reason_code == TripCode.CHEST_CONTACT_LOST
    assert result.stopped_at_s is not None and result.stopped_at_s < 0.05


def test_a_contact_lost_during_the_go_wait_withdraws_it(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    linkish(monkeypatch, chest_scale_from_t=(-100.0, 1.0))

    def lean_away(n: int) -> None:  # the person leans away from the holder while asked
        if n == 100:
            robot = factory_robot[0]
            robot.chest_scale_from_t = (-1e9, 0.0)

    factory_robot: list[Linkish] = []
    real = factory.BUILDERS["link"]
    monkeypatch.setitem(
        factory.BUILDERS, "link", lambda req: factory_robot.append(real(req)) or factory_robot[-1]
    )
    result = run_session(
        request(tmp_path / "away.mcap"), confirm=lambda q: Prompt(True, 300, lean_away)
    )
    assert result.outcome == "go-refused" and result.go == "withdrawn", result.reason
    assert "contact" in result.reason and "floor" in result.reason


def test_the_monitor_holds_the_contact_floor_until_the_lift_floor_arms() -> None:
    limits = SafetyLimits(
        chest_n=300, armpit_n=50, chest_floor_n=90, floor_arm_s=0.5, contact_floor_n=5.0
    )
    monitor = SafetyMonitor(limits)
    state = RobotState(1, 0.0, *demo_start(), 0, 0, 0, 3.0, 0.0, 0.0, 100.0, 0)
    trip = monitor.check(state, None, now_s=0.0)
    assert trip is not None and trip.code == TripCode.CHEST_CONTACT_LOST
    assert "contact's floor 5" in trip.message


# -- 4: a pose outside the robot's own range ---------------------------------------------------


@pytest.mark.parametrize(
    ("start", "named"),
    [((0.3, 5.0, 0.5), "y = 5000.0 mm"), ((math.nan, 0.9, 0.5), "x = nan mm")],
    ids=["y-5m", "x-nan"],
)
def test_a_pose_outside_the_reported_range_is_refused_before_motion(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, start: Any, named: str
) -> None:
    calls = linkish(monkeypatch, kind="mock", start=start)
    out = tmp_path / "far.mcap"
    with pytest.raises(PreflightError, match=f"holder at {named}, outside its own") as err:
        run_session(request(out, robot_kind="mock", link=None))
    assert "\n" not in str(err.value)
    assert "enable" not in calls and not out.exists()


# -- 5: a retry after a refused go -------------------------------------------------------------


@pytest.mark.slow
def test_a_retry_after_a_refused_go_tares_clear_of_the_person(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The refused go left the holder at the chest. The retry backs off first, tares at the
    standoff and lifts; it never tares with the holder on the person."""
    calls = linkish(monkeypatch, start=demo_start())
    out = tmp_path / "retry.mcap"
    result = run_session(request(out), confirm=lambda q: True)
    assert result.outcome == "completed", result.reason
    assert calls[:4] == ["enable", "disable", "tare", "enable"]  # tared after backing off
    from test_transfer import read_back

    _, events, _ = read_back(out)
    assert any("tared at the standoff" in text for _, text in events)


# -- 6: the go question ends on SIGTERM and on a lost link -------------------------------------


@pytest.mark.realtime
def test_sigterm_during_the_go_question_ends_it_at_once(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    linkish(monkeypatch)

    def term(n: int) -> None:
        if n == 20:
            os.kill(os.getpid(), signal.SIGTERM)

    prompt = Prompt(True, polls=10**6, on_poll=term)
    started = time.monotonic()
    result = run_session(request(tmp_path / "term.mcap"), confirm=lambda q: prompt)
    assert time.monotonic() - started < 10
    assert result.outcome == "go-refused" and "SIGTERM" in result.reason
    assert prompt.withdrawn == "SIGTERM" and prompt.seen < 30


@pytest.mark.slow
def test_a_link_lost_during_the_go_question_withdraws_it(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    calls = linkish(monkeypatch, lost_after_disable=30)
    prompt = Prompt(True, polls=500)
    out = tmp_path / "lost.mcap"
    result = run_session(request(out), confirm=lambda q: prompt)
    assert result.outcome == "go-refused" and result.go == "withdrawn"
    assert result.stopped_at_s is None and "protective stop" not in result.stop_message
    assert "connection lost" in result.reason
    assert prompt.withdrawn is not None and prompt.seen < 40
    assert calls.count("enable") == 1


@pytest.mark.realtime
def test_the_terminal_key_read_ends_when_withdrawn(monkeypatch: pytest.MonkeyPatch) -> None:
    """A real terminal (a pty): a key is read in cbreak mode, and a withdrawal ends the read
    within its 50 ms poll."""
    import io
    import sys

    from liftcli.cli.session import read_key

    master, slave = os.openpty()
    try:
        monkeypatch.setattr(sys, "stdin", io.TextIOWrapper(io.FileIO(slave, closefd=False)))
        stop = threading.Event()
        os.write(master, b"\n")
        assert read_key(stop) == "\n"
        timer = threading.Timer(0.1, stop.set)
        timer.start()
        started = time.monotonic()
        assert read_key(stop) is None
        assert time.monotonic() - started < 1.0
    finally:
        os.close(master)
        os.close(slave)


@pytest.mark.realtime
def test_the_clear_fault_question_is_withdrawn_on_sigterm(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The question before clearing a latched fault ends on SIGTERM too, and clears nothing."""
    calls = linkish(monkeypatch)

    class Latched(Linkish):
        def connect(self) -> RobotInfo:
            return dataclasses.replace(super().connect(), latched_fault="watchdog")

    real = factory.BUILDERS["link"]

    def build(req: factory.RobotRequest) -> MockRobot:
        robot = real(req)
        robot.__class__ = Latched
        return robot

    monkeypatch.setitem(factory.BUILDERS, "link", build)

    def term(n: int) -> None:
        if n == 3:
            os.kill(os.getpid(), signal.SIGTERM)

    def ask(q: GoQuestion) -> Prompt:
        assert q.kind == "clear-fault"
        return Prompt(True, polls=10**6, on_poll=term)

    with pytest.raises(PreflightError, match=r"withdrawn: SIGTERM"):
        run_session(request(tmp_path / "c.mcap"), confirm=ask)
    assert "enable" not in calls and "tare" not in calls


# -- 8: a compaction that fails is said, on stderr and in the JSON: with the rest of a session
# on a full disk, in test_compaction_failures.py.
