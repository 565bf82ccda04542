"""A lowering right after a lift, on the same robot, with the person still resting on the holder
(issue 21 point 3; docs/sessions.md "Where a lowering starts", docs/hardware-link.md §4.4).

The lift leaves the person on the saddle leaning on the holder at C4 (about 229 N chest for the
demo person). A robot built to the document still reads that when the next host connects: the
emulator's person outlives the session, and a new PLAN does not teleport or unload them. The
session then keeps the robot's zero, does not back off, and leans on at once; a holder at the
start pose with a force that is neither the approach's preload nor C4's, or on a robot with no
zero, is refused before anything moves."""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from conftest import BUNDLED_PROFILES
from mock_as_link import MockAsLink
from test_simlink_rig import SimEmulator
from test_tare_rule import Host, events, lift_on_one_robot, session

import liftcli.robot.factory as factory
from liftcli.errors import PreflightError
from liftcli.link import protocol as p
from liftcli.link.emulator import mock_endpoint_factory, parse_emulator_faults
from liftcli.pipeline import plan
from liftcli.recording import schemas
from liftcli.recording.mcapio import scan
from liftcli.recording.reader import decoded, read_info
from liftcli.robot.interface import Flag, RobotState
from liftcli.robot.mock import MockConfig, MockRobot
from liftcli.robot.person import PersonModel
from liftcli.session.lean import LEAN_HOLD_S, LeanTarget
from liftcli.session.preflight import REST_POSE_TOLERANCE_M, judge_lowering_start
from liftcli.session.request import GoQuestion, SessionRequest
from liftcli.session.runner import run_session

LIFT = plan("demo", profiles_folder=BUNDLED_PROFILES)
LOWER = plan("demo", profiles_folder=BUNDLED_PROFILES, lower=True)
C4 = LOWER.trajectory.forces[0]  # the lowering's start forces: the lift's end
C4_POSE = tuple(float(v) for v in LOWER.trajectory.evaluate(0.0)[0])
AP = LIFT.robot.approach
LEANING = LeanTarget.of(C4)


def states(path: Path) -> list[Any]:
    return [m for _, m in decoded(scan(path), schemas.TOPIC_STATE)]


def setpoints(path: Path) -> list[Any]:
    return [m for _, m in decoded(scan(path), schemas.TOPIC_SETPOINT)]


def assert_resting_start(path: Path) -> None:
    """The lowering began with the person resting on the holder at C4, and no setpoint before
    the lowering's path moved the holder off the start pose (none backed off)."""
    first = states(path)[0]
    assert first.chest_n == pytest.approx(C4.chest_n, abs=LEANING.band_n(C4.chest_n))
    assert first.foot_y_n == pytest.approx(C4.foot_y_n, abs=LEANING.band_n(C4.foot_y_n))
    before = [sp for sp in setpoints(path) if sp.t_s < 0.0]
    assert before, "leaning on holds the start pose with setpoints"
    for sp in before:
        assert (sp.x_m, sp.y_m) == pytest.approx(C4_POSE[:2], abs=1e-6)
        assert math.radians(sp.alpha_deg) == pytest.approx(C4_POSE[2], abs=1e-6)
        assert sp.x_m >= first.x_m - REST_POSE_TOLERANCE_M
    said = events(path)
    assert not any(e.startswith("phase: approach") for e in said), said
    assert any(e.startswith("no approach: the person rests on the holder") for e in said), said
    assert any("kept the robot's zero" in e for e in said), said
    end = read_info(path).end
    assert end["outcome"] == "completed", end
    assert float(end["lean_s"]) == pytest.approx(LEAN_HOLD_S, abs=0.02)  # leaned on already


# -- the emulator: the person outlives the session ---------------------------------------------


def _lifted(make: Any, *, tare: bool) -> None:
    """A host's session that leaves the lift's person resting on the holder at C4: the robot
    powered up there (``make``'s power_up), the lift's PLAN, and a HEARTBEAT at the lift's end
    (the person's whole lean on the holder), then the host leaves."""
    host = Host(make)
    if tare:  # the holder clear of the emulator's idle person: unloaded
        assert host.answer(p.Tare(0)).ack_result == p.Ack.OK
    assert host.answer(p.plan_message(LIFT)).ack_result == p.Ack.OK
    # the robot held the person for the lift (a host that never enabled it held nobody)
    assert host.answer(p.Enable(1)).ack_result == p.Ack.OK
    assert host.answer(p.Disable(2)).ack_result == p.Ack.OK
    at_end = host.endpoint.on_frame(
        p.Frame(host.seq + 1, 0, p.Heartbeat(round(LIFT.trajectory.duration_s * 1e6)))
    )
    assert at_end is not None
    assert at_end[0].chest_n == pytest.approx(C4.chest_n, abs=LEANING.band_n(C4.chest_n))
    host.endpoint.close()


def test_the_emulated_person_rests_on_the_holder_across_sessions_and_a_new_plan() -> None:
    make = mock_endpoint_factory(None, power_up=C4_POSE)
    _lifted(make, tare=True)
    assert make.machine.plan is None  # the plan ended with its session; the person did not
    host = Host(make)  # the next host: its session clock far before any lift
    seen = [host.answer(p.Heartbeat(0))]
    assert host.answer(p.plan_message(LOWER)).ack_result == p.Ack.OK
    seen.append(host.answer(p.Heartbeat(0)))
    for state in seen:
        assert state.flags & p.StateFlag.TARED
        assert abs(state.chest_n - C4.chest_n) <= 5.0, state  # 229 N, not 15 N nor 0
        assert abs(state.foot_y_n - C4.foot_y_n) <= 5.0, state
        assert (state.x_m, state.y_m) == pytest.approx(C4_POSE[:2], abs=1e-3)


def test_a_lift_plan_after_a_lift_finds_the_person_still_on_the_saddle() -> None:
    """A second lift's PLAN after a lift: the person is where the lift left them, on the
    saddle at C4 resting on the holder; not seated again in front of the robot with their
    whole lean, to fall on the holder at the first touch (202 N within 0.1 s of contact,
    an approach stopped at 63.7 N, before the fix)."""
    make = mock_endpoint_factory(None, power_up=C4_POSE)
    _lifted(make, tare=True)
    host = Host(make)
    assert host.answer(p.plan_message(LIFT)).ack_result == p.Ack.OK
    state = host.answer(p.Heartbeat(0))
    assert abs(state.chest_n - C4.chest_n) <= 5.0, state  # 229 N at C4, not 0
    assert abs(state.foot_y_n - C4.foot_y_n) <= 5.0, state
    assert (state.x_m, state.y_m) == pytest.approx(C4_POSE[:2], abs=1e-3)


def test_with_nobody_on_the_holder_the_emulator_seats_its_idle_person_between_sessions() -> None:
    """Nobody bears on the holder (a fresh robot, holder at home): the emulator simulates its
    idle person between sessions, as before."""
    make = mock_endpoint_factory(None)
    host = Host(make)
    assert host.answer(p.plan_message(LIFT)).ack_result == p.Ack.OK
    host.endpoint.close()
    robot = make.machine.robot
    assert robot is not None and robot.person.trajectory.profile.id == "emulator-idle"


def test_the_mock_keeps_its_persons_lean_when_the_host_leaves_and_another_is_seated() -> None:
    now = [LIFT.trajectory.duration_s]
    robot = MockRobot(
        LIFT.robot, PersonModel(LIFT.trajectory, LIFT.robot), lambda: now[0], start=C4_POSE
    )
    robot.connect()
    at_end = robot.read_state().chest_n
    assert at_end == pytest.approx(C4.chest_n, abs=LEANING.band_n(C4.chest_n))
    assert robot.rest()  # the host left; the person bears on the holder
    readings = []
    for t_s, seat in ((-100.0, False), (-99.0, True), (-8.0, False), (-1.0, False), (0.0, False)):
        now[0] = t_s
        if seat:
            robot.seat(PersonModel(LOWER.trajectory, LOWER.robot))
        readings.append(robot.read_state())
    for state in readings:
        assert abs(state.chest_n - at_end) <= 6.0, (state.t_s, state.chest_n)
        assert abs(state.foot_y_n - C4.foot_y_n) <= 6.0, (state.t_s, state.foot_y_n)


# -- the session's judgment of where a lowering starts --------------------------------------


def _state(chest_n: float, foot_y_n: float, *, dx_m: float = 0.0, tared: bool = True) -> RobotState:
    x, y, a = C4_POSE
    flags = int(Flag.CONNECTED) | (int(Flag.TARED) if tared else 0)
    return RobotState(1, -20.0, x + dx_m, y, a, 0.0, 0.0, 0.0, chest_n, 0.0, 0.0, foot_y_n, flags)


def test_the_lowerings_start_is_judged_by_pose_zero_and_forces() -> None:
    assert judge_lowering_start(_state(C4.chest_n, C4.foot_y_n), C4_POSE, C4, AP) is True
    assert judge_lowering_start(_state(AP.preload_n, 2.0), C4_POSE, C4, AP) is False
    assert judge_lowering_start(_state(0.5, 0.3), C4_POSE, C4, AP) is False  # nobody on it
    away = _state(C4.chest_n, C4.foot_y_n, dx_m=-2 * REST_POSE_TOLERANCE_M)
    assert judge_lowering_start(away, C4_POSE, C4, AP) is False  # not at the start pose
    with pytest.raises(PreflightError, match="holds no zero since it powered up"):
        judge_lowering_start(_state(C4.chest_n, C4.foot_y_n, tared=False), C4_POSE, C4, AP)
    with pytest.raises(PreflightError) as wrong:
        judge_lowering_start(_state(80.0, 60.0), C4_POSE, C4, AP)
    text = str(wrong.value)
    assert "chest 80.0 N, foot 60.0 N" in text
    assert f"preload (chest {AP.preload_n:g} ± {AP.preload_tolerance_n:g} N)" in text
    assert f"start forces with the person resting on it ({LEANING.describe()})" in text


def test_a_holder_at_the_start_pose_pressing_a_wrong_force_is_refused(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The holder at the lowering's start pose, tared, a person sitting 40 mm closer than its
    plan: their chest pressed by about 75 N, neither the preload nor C4's 229 N."""
    _, faults = parse_emulator_faults(["early-contact:40"])
    make = mock_endpoint_factory(None, faults, power_up=C4_POSE)
    first = Host(make)
    assert first.answer(p.Tare(0)).ack_result == p.Ack.OK
    first.endpoint.close()
    line = _refused_lowering(make, tmp_path, monkeypatch)
    assert "the holder stands at the lowering's start pose pressing with chest " in line
    assert f"neither the approach's preload (chest {AP.preload_n:g} ± " in line
    assert (
        f"nor the lowering's start forces with the person resting on it ({LEANING.describe()})"
        in line
    )
    assert "nothing was tared or moved" in line


def _refused_lowering(make: Any, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> str:
    """A lowering on ``make``'s robot, refused before motion: its one line of stderr (exit 2,
    no TARE, ENABLE or SETPOINT sent, no recording)."""
    received = dict(make.machine.received)
    SimEmulator(make).install(monkeypatch)
    out = tmp_path / "lower.mcap"
    result = session(out, "--lower")
    assert result.exit_code == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, lines
    for kind in ("TARE", "ENABLE", "SETPOINT"):
        assert make.machine.received.get(kind, 0) == received.get(kind, 0), kind
    assert not out.exists()
    return lines[0]


def test_a_load_on_a_holder_clear_of_the_start_pose_is_refused_by_its_zero() -> None:
    from liftcli.session.preflight_session import _refuse_a_load_away_from_the_person as refuse

    on_saddle = _state(C4.chest_n, C4.foot_y_n)
    with pytest.raises(PreflightError) as lifted:
        refuse(on_saddle, LIFT)
    assert f"(chest {C4.chest_n:.1f} N, above the approach's limit 60 N)" in str(lifted.value)
    assert "put them down first (a lowering)" in str(lifted.value)  # the core's plain words
    with pytest.raises(PreflightError, match="relieve the holder with the robot's own") as low:
        refuse(_armpit(AP.max_armpit_n + 1.0), LOWER)
    assert "armpit 41.0 N, above the approach's limit 40 N" in str(low.value)
    assert "--lower" not in str(low.value) and "a lowering" not in str(low.value)
    assert "clear of the lowering's start pose" in str(low.value)
    with pytest.raises(PreflightError, match=r"\(chest nan N, above"):
        refuse(_state(math.nan, 0.0), LIFT)  # a reading that cannot be trusted
    refuse(_state(AP.max_chest_n, 0.0), LIFT)  # at the limit: the approach's own judgement
    refuse(_state(C4.chest_n, C4.foot_y_n, tared=False), LIFT)  # bias in it: the robot's tare


def _armpit(armpit_n: float) -> RobotState:
    x, y, a = C4_POSE
    flags = int(Flag.CONNECTED) | int(Flag.TARED)
    return RobotState(1, -20.0, x, y, a, 0.0, 0.0, 0.0, 0.0, armpit_n, 0.0, 0.0, flags)


def test_a_lowering_with_no_zero_and_the_person_on_the_holder_is_refused_before_motion(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    make = mock_endpoint_factory(None, power_up=C4_POSE)
    _lifted(make, tare=False)  # the person on the holder at C4; the robot never tared
    line = _refused_lowering(make, tmp_path, monkeypatch)
    assert "the robot holds no zero since it powered up (TARED clear)" in line
    assert "lower the person with the robot's own controls" in line
    assert make.machine.tares_done == 0


# -- whole sessions --------------------------------------------------------------------------


@pytest.mark.slow  # two whole sessions
def test_a_lift_then_a_lowering_on_one_emulated_robot_starts_from_rest(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    make, lift, lower = lift_on_one_robot(tmp_path, monkeypatch)
    left = states(lift)[-1]
    assert left.chest_n == pytest.approx(C4.chest_n, abs=LEANING.band_n(C4.chest_n))
    tares = make.machine.received["TARE"]
    second = session(lower, "--lower")
    assert second.exit_code == 0, second.stderr
    assert make.machine.received["TARE"] == tares and make.machine.tares_done == 1
    assert_resting_start(lower)
    # Where the lift left them: the lowering's first sample within a few newtons of the lift's
    # last (noise and the cushion), not the 15 N a seated person gave before.
    assert abs(states(lower)[0].chest_n - left.chest_n) <= 6.0


@pytest.mark.slow  # two whole sessions
def test_a_lift_right_after_a_lift_on_one_robot_is_refused_before_motion_and_says_lower(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The technician runs the lift again with the person still on the saddle: refused in
    the pre-flight, nothing tared or moved, and told to put them down first."""
    make, _, _ = lift_on_one_robot(tmp_path, monkeypatch)
    tares = make.machine.received["TARE"]
    again = tmp_path / "again.mcap"
    second = session(again)
    assert second.exit_code == 2, second.stderr
    line = second.stderr.strip()
    assert line.startswith("liftcli: error: the holder carries a load clear of the lift's"), line
    assert "chest " in line and "above the approach's limit 60 N" in line
    assert "put them down first (the same command with --lower)" in line
    assert make.machine.received["TARE"] == tares
    assert not again.exists()
    # robot check says so too (it said "fit for a lift"), without refusing the robot
    from liftcli.cli.flags import flag
    from liftcli.link.check import check_robot
    from liftcli.link.virtual import VIRTUAL_URL
    from liftcli.simtime import SimTime

    sim = SimTime()
    link = SimEmulator(make).connect(sim)
    report = check_robot(VIRTUAL_URL, duration_s=0.2, open_port=lambda url: link.port,
                         monotonic=sim.now_s, sleep=sim.advance_s)  # fmt: skip
    assert report.ok and report.resting and report.resting[0].startswith("chest 2"), report
    assert report.verdict(flag).startswith("OK: robot and link fit, but someone rests on the ")
    assert report.verdict(flag).endswith("a lift is refused until they are put down (--lower)")
    lowered = session(tmp_path / "lower.mcap", "--lower")  # the advice, taken
    assert lowered.exit_code == 0, lowered.stderr
    assert_resting_start(tmp_path / "lower.mcap")


class _Kept(MockAsLink):
    """The mock as a robot that outlives its host's session (the link's kind, so the go is
    asked): closing it is the host leaving, the person staying (``rest``)."""

    def close(self) -> None:
        self.disable()
        self.rest()


@pytest.mark.slow  # two whole sessions
def test_a_lift_then_a_lowering_on_one_mock_with_the_go_asked(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    clock: list[Callable[[], float]] = []
    kept: list[_Kept] = []

    def build(req: factory.RobotRequest) -> MockRobot:
        clock[:] = [req.clock_s]
        person = PersonModel(req.trajectory, req.robot)
        if not kept:
            robot = _Kept(req.robot, person, lambda: clock[0](), config=MockConfig(seed=req.seed))
            robot.calls = []
            kept.append(robot)
        else:
            kept[0].seat(person)  # the next session's person, on the same machine
        return kept[0]

    monkeypatch.setitem(factory.BUILDERS, "link", build)
    asked: list[GoQuestion] = []

    def go(question: GoQuestion) -> bool:
        asked.append(question)
        return True

    base = {"profile_id": "demo", "profiles_folder": BUNDLED_PROFILES, "speed": "max"}
    base |= {"robot_kind": "link", "link": "socket://127.0.0.1:9"}
    lifted = run_session(SessionRequest(**base, out=tmp_path / "lift.mcap"), confirm=go)
    assert lifted.outcome == "completed", lifted.reason
    lowered = run_session(
        SessionRequest(**base, out=tmp_path / "lower.mcap", lower=True), confirm=go
    )
    assert lowered.outcome == "completed", lowered.reason
    assert kept[0].calls == ["tare"]  # the lift's, at home; the lowering kept that zero
    assert [q.direction for q in asked] == ["lift", "lower"]
    assert asked[1].contact_chest_n == pytest.approx(C4.chest_n, abs=LEANING.band_n(C4.chest_n))
    assert_resting_start(tmp_path / "lower.mcap")
    said = events(tmp_path / "lower.mcap")
    assert any("operator's go given" in e for e in said), said


def test_review_says_a_lowering_from_rest_had_no_approach() -> None:
    from types import SimpleNamespace

    from liftcli.cli.review import _approach_line

    rest = SimpleNamespace(
        duration_s=0.0, outcome="contact", contact_chest_n=228.7, contact_error_m=0.0
    )
    line = _approach_line(SimpleNamespace(approach=rest, reason_code=""))  # type: ignore[arg-type]
    assert line == "no approach: the person rested on the holder at 228.7 N"
    from liftcli.replay.session import ApproachSummary

    moved = ApproachSummary(
        duration_s=9.92,
        outcome="contact",
        contact_chest_n=15.9,
        contact_error_m=0.0014,
        peak_chest_n=16.2,
    )
    line = _approach_line(SimpleNamespace(approach=moved, reason_code=""))  # type: ignore[arg-type]
    assert line.startswith("approach: done in 9.92 s, in contact: chest 15.9 N once the contact")
