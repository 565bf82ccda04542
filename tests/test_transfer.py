"""The whole transfer against the mock: the approach, the operator's go, the lift and the
lowering (issue 12 points 1-3), read back with the mcap library.

A "link" robot here is the mock behind the link's name (its builder replaced): the runner's go
logic keys on the robot's kind, so the go path runs at ``--speed max`` without a socket; the
emulator's own end-to-end runs are in the link's tests.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from typing import Any

import pytest
from conftest import BUNDLED_PROFILES, demo_plan, demo_start
from mock_as_link import MockAsLink
from typer.testing import CliRunner

import liftcli.robot.factory as factory
from liftcli.cli.app import app
from liftcli.cli.flags import flag
from liftcli.errors import ConfigError, InputError, PreflightError, RecordingError
from liftcli.mechanics.trajectory import reversed_transfer
from liftcli.recording.metadata import METADATA_END, METADATA_START, check_metadata, direction_label
from liftcli.robot.interface import RobotInfo
from liftcli.robot.mock import MockConfig, MockRobot
from liftcli.robot.person import PersonModel
from liftcli.robotconfig import load_robot_config
from liftcli.session.approach_path import plan_approach
from liftcli.session.request import GoQuestion, SessionRequest
from liftcli.session.runner import run_session
from liftcli.session.safety import SafetyLimits, SafetyMonitor


def request(out: Path, **kw: Any) -> SessionRequest:
    base = {
        "profile_id": "demo",
        "profiles_folder": BUNDLED_PROFILES,
        "duration_s": 15.0,
        "speed": "max",
        "out": out,
    }
    return SessionRequest(**{**base, **kw})


def read_back(path: Path) -> tuple[dict[str, dict[str, str]], list[tuple[float, str]], list[Any]]:
    """Metadata by name, events (session time, text) and setpoints, with the mcap library."""
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    with path.open("rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        start_ns = int(meta[METADATA_START]["start_wall_ns"])
        events, setpoints = [], []
        for _, channel, message, decoded in reader.iter_decoded_messages(
            topics=["/events", "/setpoint"]
        ):
            if channel.topic == "/events":
                events.append(((message.log_time - start_ns) * 1e-9, decoded.message))
            else:
                setpoints.append(decoded)
    return meta, events, setpoints


def phases(events: list[tuple[float, str]]) -> list[str]:
    return [text.removeprefix("phase: ") for _, text in events if text.startswith("phase: ")]


class _LinkLike(MockAsLink):
    """The mock, reporting itself as a hardware link (and, if asked, a latched fault)."""

    latched = ""

    def connect(self) -> RobotInfo:
        return dataclasses.replace(super().connect(), latched_fault=self.latched)

    def enable(self) -> None:
        self.calls.append("enable")
        super().enable()


def fake_link(monkeypatch: pytest.MonkeyPatch, latched: str = "") -> list[str]:
    calls: list[str] = []

    def build(req: factory.RobotRequest) -> MockRobot:
        robot = _LinkLike(
            req.robot,
            PersonModel(req.trajectory, req.robot),
            req.clock_s,
            config=MockConfig(seed=req.seed),
        )
        robot.latched = latched
        robot.calls = calls
        return robot

    monkeypatch.setitem(factory.BUILDERS, "link", build)
    return calls


def far_mock(monkeypatch: pytest.MonkeyPatch, start: tuple[float, float, float]) -> None:
    def build(req: factory.RobotRequest) -> MockRobot:
        person = PersonModel(req.trajectory, req.robot)
        return MockRobot(req.robot, person, req.clock_s, start=start, faults=req.faults)

    monkeypatch.setitem(factory.BUILDERS, "mock", build)


# -- the approach ----------------------------------------------------------------------------


@pytest.mark.slow
def test_a_lift_starts_with_an_approach_from_home_that_ends_in_contact(tmp_path: Path) -> None:
    demo = demo_plan()
    ap = demo.robot.approach
    out = tmp_path / "lift.mcap"
    result = run_session(request(out))
    assert result.outcome == "completed", result.reason
    a = result.approach
    assert a is not None and a.outcome == "contact"
    assert a.from_pose == pytest.approx(demo.robot.home.values(), abs=1e-3)  # powered up at home
    assert a.contact_chest_n is not None
    assert abs(a.contact_chest_n - ap.preload_n) <= ap.preload_tolerance_n
    assert a.peak_chest_n < ap.max_chest_n
    assert a.contact_error_m is not None and abs(a.contact_error_m) < 0.005
    meta, events, setpoints = read_back(out)
    assert phases(events) == [
        "approach: to the chest",
        "approach: contact search",
        "approach: in contact",
        "leaning on",
        "beginning of lifting (C0-C1)",
        "rising (C1-C2)",
        "falling (C2-C3)",
        "putting on the saddle (C3-C4)",
        "settling at the end of the lift",
    ]
    start = check_metadata(METADATA_START, meta[METADATA_START], out)
    end = check_metadata(METADATA_END, meta[METADATA_END], out)
    assert start["direction"] == "lift" and start["go"] == "not asked (simulated robot)"
    assert start["approach"]["home_mm_deg"][0] == pytest.approx(300.0)
    assert end["approach"]["outcome"] == "contact" and end["ended_in"] == "lift"
    # The approach ran before session time zero, within its own speed limit, and it ends at
    # the lift's first setpoint: no jump between the two.
    before = [sp for sp in setpoints if sp.t_s < 0]
    lift = [sp for sp in setpoints if sp.t_s >= 0]
    assert before and lift and lift[0].t_s == 0.0
    assert max(abs(sp.vx_m_s) for sp in before) <= ap.max_speed_m_s + 1e-9
    assert before[-1].x_m == pytest.approx(lift[0].x_m, abs=1e-9)
    assert before[-1].y_m == pytest.approx(lift[0].y_m, abs=1e-9)


@pytest.mark.slow
@pytest.mark.parametrize(
    "start",
    [(-0.15, 1.60, math.radians(70.0)), (0.85, 0.40, math.radians(5.0))],
    ids=["far-behind", "past-the-chest"],
)
def test_an_approach_from_a_far_pose(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, start: tuple[float, float, float]
) -> None:
    """From the corners of the workspace: from behind and above, and from past the chest
    (which first backs off along x, never sweeping through the person)."""
    start_pose = demo_start()
    far_mock(monkeypatch, start)
    out = tmp_path / "far.mcap"
    result = run_session(request(out))
    assert result.outcome == "completed", result.reason
    _, events, setpoints = read_back(out)
    kinds = phases(events)
    assert ("approach: backing off from the chest" in kinds) == (start[0] > start_pose[0])
    before = [sp for sp in setpoints if sp.t_s < 0]
    surface_x = start_pose[0] - demo_plan().robot.approach.preload_n / 1500.0
    for sp in before:
        # At the chest's depth the holder either backs straight off (its own height and
        # angle) or is in front of the chest: it never sweeps through the person.
        backing_off = (
            abs(sp.y_m - start[1]) < 1e-3 and abs(math.radians(sp.alpha_deg) - start[2]) < 1e-3
        )
        if sp.x_m > surface_x and not backing_off and abs(sp.y_m - start_pose[1]) > 0.06:
            pytest.fail(f"the approach sweeps through the person at {sp}")


def test_the_approach_path_keeps_its_limits() -> None:
    demo = demo_plan()
    ap = demo.robot.approach
    start_pose = demo_start()
    path = plan_approach(demo.robot.home.values(), start_pose, ap, (demo.robot.x, demo.robot.y,
                         demo.robot.alpha))  # fmt: skip
    assert [leg.kind for leg in path.legs] == ["move", "search"]
    ts = [i * 0.01 for i in range(int(path.duration_s / 0.01) + 1)]
    for t in ts:
        _, vel, leg = path.at(t)
        assert abs(vel[0]) <= ap.max_speed_m_s + 1e-9
        assert abs(vel[2]) <= ap.max_speed_rad_s + 1e-9
        if leg.kind == "search":
            assert abs(vel[0]) <= ap.contact_speed_m_s + 1e-9
    end, v_end, _ = path.at(path.duration_s)
    assert end[0] == pytest.approx(start_pose[0] + ap.overtravel_m)
    assert v_end == (0.0, 0.0, 0.0)


@pytest.mark.slow
def test_a_contact_that_never_comes_is_a_protective_stop(tmp_path: Path) -> None:
    out = tmp_path / "nobody.mcap"
    result = run_session(request(out, faults=("no-contact",)))
    assert result.outcome == "protective-stop" and result.phase == "approach"
    assert result.reason_code == "approach-no-contact"
    assert "contact never came" in result.reason and "15 mm past" in result.reason
    assert result.stopped_at_s is not None and result.stopped_at_s < 0
    meta, events, setpoints = read_back(out)
    assert not [sp for sp in setpoints if sp.t_s >= 0]  # the lift never started
    end = check_metadata(METADATA_END, meta[METADATA_END], out)
    assert end["approach"]["outcome"] == "approach-no-contact"
    assert end["approach"]["contact_chest_n"] is None
    assert any(text.startswith("protective stop: contact never came") for _, text in events)


def test_a_person_closer_than_planned_stops_the_approach(tmp_path: Path) -> None:
    result = run_session(request(tmp_path / "close.mcap", faults=("early-contact:60",)))
    assert result.outcome == "protective-stop" and result.phase == "approach"
    assert result.reason_code in ("approach-early-contact", "approach-force")
    assert "closer to the robot than the plan expects" in result.reason
    assert (
        result.approach is not None
        and result.approach.peak_chest_n < demo_plan().robot.approach.max_chest_n + 20
    )


@pytest.mark.slow  # over 0.3 s of CPU
def test_excessive_force_during_the_approach(tmp_path: Path) -> None:
    """A contact search as fast as the free move (80 mm/s): the holder runs on past the
    preload for the three samples contact takes and its own lag, and the chest force passes
    the approach's limit before the holder is at rest."""
    config = tmp_path / "robot.toml"
    config.write_text(
        "[approach]\ncontact_speed_m_s = 0.08\npreload_tolerance_n = 5.0\nmax_chest_n = 22.0\n"
    )
    result = run_session(request(tmp_path / "force.mcap", robot_config=config))
    assert result.outcome == "protective-stop" and result.phase == "approach"
    assert result.reason_code == "approach-force", result.reason
    assert result.reason.startswith("excessive force during the approach: chest force")
    assert "above its limit 22.0 N" in result.reason


def test_an_abort_during_the_approach_is_a_protective_stop(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import liftcli.session.runner as runner

    real = runner._Loop._approach

    def abort_soon(self: Any, abort: Any) -> Any:
        abort.reason = "Ctrl-C"
        return real(self, abort)

    monkeypatch.setattr(runner._Loop, "_approach", abort_soon)
    result = run_session(request(tmp_path / "abort.mcap"))
    assert result.reason_code == "operator-abort" and result.phase == "approach"
    assert result.reason.startswith("during the approach: operator abort")


# -- the operator's go -------------------------------------------------------------------------


def test_a_link_lift_needs_the_go_or_yes(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    fake_link(monkeypatch)
    with pytest.raises(InputError, match="needs the operator's go"):
        run_session(request(tmp_path / "x.mcap", robot_kind="link", link="socket://127.0.0.1:9"))
    assert not (tmp_path / "x.mcap").exists()


@pytest.mark.slow
def test_a_refused_go_ends_the_session_without_a_lift(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    calls = fake_link(monkeypatch)
    asked: list[GoQuestion] = []

    def refuse(q: GoQuestion) -> bool:
        asked.append(q)
        return False

    out = tmp_path / "refused.mcap"
    req = request(out, robot_kind="link", link="socket://127.0.0.1:9")
    result = run_session(req, confirm=refuse)
    assert result.outcome == "go-refused" and result.phase == "go" and result.go == "refused"
    assert "nothing was lifted" in result.stop_message
    [q] = asked
    assert q.kind == "lift" and q.profile_id == "demo" and q.height_mm == 1740
    assert q.contact_chest_n is not None and q.verdict.summary() == "a session would run this lift"
    assert calls == ["tare", "enable"]  # tared at home; never enabled again after the approach
    meta, events, setpoints = read_back(out)
    assert not [sp for sp in setpoints if sp.t_s >= 0]
    assert meta[METADATA_END]["go"] == "refused"
    assert meta[METADATA_END]["outcome"] == "go-refused"
    assert any("waiting for the operator's go" in text for _, text in events)
    assert any("the operator's go was refused" in text for _, text in events)


@pytest.mark.slow
def test_a_given_go_runs_the_lift_from_session_time_zero(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    calls = fake_link(monkeypatch)
    out = tmp_path / "go.mcap"
    req = request(out, robot_kind="link", link="socket://127.0.0.1:9")
    result = run_session(req, confirm=lambda q: True)
    assert result.outcome == "completed", result.reason
    assert result.go == "given"
    assert calls == ["tare", "enable", "enable"]  # the go re-enables the held robot
    _, events, setpoints = read_back(out)
    assert next(sp.t_s for sp in setpoints if sp.t_s >= 0) == 0.0
    assert "approach: in contact" in phases(events)


@pytest.mark.slow
def test_yes_gives_the_go_in_advance(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    fake_link(monkeypatch)
    req = request(tmp_path / "y.mcap", robot_kind="link", link="socket://127.0.0.1:9",
                  assume_go=True)  # fmt: skip
    result = run_session(req, confirm=lambda q: pytest.fail("asked despite --yes"), spell=flag)
    assert result.outcome == "completed" and result.go == "given in advance (--yes)"


@pytest.mark.slow
def test_a_latched_fault_is_not_tared_away(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A fault latched by an earlier lift: the person may be on the holder. --yes never clears
    it; the operator's go does, and only then the sensors are tared."""
    calls = fake_link(monkeypatch, latched="watchdog (earlier lift aborted)")
    out = tmp_path / "f.mcap"
    req = request(out, robot_kind="link", link="socket://127.0.0.1:9", assume_go=True)
    with pytest.raises(PreflightError, match=r"latched by an earlier lift \(watchdog"):
        run_session(req)
    assert "tare" not in calls and not out.exists()
    asked: list[str] = []

    def answer(q: GoQuestion) -> bool:
        asked.append(q.kind)
        return q.kind == "clear-fault"  # clear it, then refuse the lift

    calls.clear()
    result = run_session(dataclasses.replace(req, assume_go=False), confirm=answer)
    assert asked == ["clear-fault", "lift"]
    assert calls[:3] == ["enable", "tare", "enable"]  # cleared before the tare
    assert result.outcome == "go-refused"


# -- putting down ------------------------------------------------------------------------------


def test_the_lowering_is_the_lift_backward() -> None:
    demo = demo_plan()
    low = reversed_transfer(demo.trajectory)
    assert low.direction == "lower"
    t = [0.0, 3.3, 12.0, 25.9, 26.0]
    for ti in t:
        a, va, _ = low.evaluate(ti)
        b, vb, _ = demo.trajectory.evaluate(26.0 - ti)
        assert a == pytest.approx(b, abs=1e-12)
        assert va == pytest.approx(-vb, abs=1e-12)
    assert [k.posture for k in low.keyframes] == [4, 3, 2, 1, 0]
    with pytest.raises(ValueError):
        reversed_transfer(low)


@pytest.mark.slow
def test_a_lowering_end_to_end(tmp_path: Path) -> None:
    demo = demo_plan()
    out = tmp_path / "lower.mcap"
    result = run_session(request(out, lower=True))
    assert result.outcome == "completed", result.reason
    assert result.direction == "lower" and result.reason == "lowering complete"
    meta, events, setpoints = read_back(out)
    start = check_metadata(METADATA_START, meta[METADATA_START], out)
    assert start["direction"] == "lower"
    assert direction_label(start) == "lowering (saddle to seat)"
    assert phases(events)[3:] == [
        "leaning on",
        "lifting off the saddle (C4-C3)",
        "rising (C3-C2)",
        "lowering (C2-C1)",
        "putting down on the seat (C1-C0)",
        "sitting back",
    ]
    c4 = demo.trajectory.keyframes[-1]
    first = next(sp for sp in setpoints if sp.t_s >= 0)
    assert first.x_m == pytest.approx(c4.x_m, abs=1e-9)  # from the saddle
    last = setpoints[-1]
    assert last.x_m == pytest.approx(demo.trajectory.keyframes[0].x_m, abs=1e-9)  # to the seat


def test_the_direction_is_checked_on_read(tmp_path: Path) -> None:
    assert direction_label({}) == "lift (seat to saddle)"  # older recordings are lifts
    assert direction_label({"direction": "lift"}) == "lift (seat to saddle)"
    with pytest.raises(RecordingError, match="direction is 'sideways', not lift or lower"):
        check_metadata(METADATA_START, {"direction": "sideways"}, "x.mcap")


# -- limits and configuration ------------------------------------------------------------------


def test_the_lift_floor_waits_for_the_lean() -> None:
    from liftcli.robot.interface import RobotState

    def state(seq: int, chest: float) -> RobotState:
        return RobotState(seq, 0, 0, 0, 0, 0, 0, 0, chest, 10, 10, 100, 0)

    limits = SafetyLimits(chest_n=300, armpit_n=50, chest_floor_n=90, floor_arm_s=0.5)
    monitor = SafetyMonitor(limits)
    assert monitor.check(state(1, 15.0), None, now_s=0.0) is None  # the preload, leaning on
    assert monitor.check(state(2, 60.0), None, now_s=0.2) is None
    trip = monitor.check(state(3, 60.0), None, now_s=0.5)
    assert trip is not None and trip.code == "chest-contact-lost"
    armed = SafetyMonitor(limits)
    assert armed.check(state(1, 150.0), None, now_s=0.0) is None  # reached: armed at once
    assert armed.check(state(2, 60.0), None, now_s=0.1) is not None


def test_home_and_approach_come_from_the_robot_configuration(tmp_path: Path) -> None:
    cfg = load_robot_config()
    assert cfg.home.values() == pytest.approx((0.30, 0.90, math.radians(30.0)))
    assert cfg.approach.preload_n == 15.0
    bad = tmp_path / "bad.toml"
    bad.write_text("[approach]\nmax_chest_n = 20.0\n")
    with pytest.raises(ConfigError, match="max_chest_n must lie above"):
        load_robot_config(bad)
    bad.write_text("[approach]\nspeed = 1.0\n")
    with pytest.raises(ConfigError, match=r"unknown key 'approach\.speed'"):
        load_robot_config(bad)


def test_the_seated_person_pushes_only_in_contact() -> None:
    demo = demo_plan()
    ap = demo.robot.approach
    person = PersonModel(demo.trajectory, demo.robot)
    x0, y0, a0 = demo_start()
    assert person.load(-1.0, *demo.robot.home.values()).forces.chest_n == 0.0
    assert person.load(-1.0, x0 - 0.02, y0, a0).forces.chest_n == 0.0
    at_start = person.load(-1.0, x0, y0, a0).forces
    assert at_start.chest_n == pytest.approx(ap.preload_n)
    deeper = person.load(-1.0, x0 + 0.01, y0, a0).forces
    assert deeper.chest_n == pytest.approx(ap.preload_n + 15.0)  # 1500 N/m
    assert person.load(-1.0, x0 + 0.01, y0 + 0.1, a0).forces.chest_n == 0.0  # above the chest
    # at the lift's start the forces are the plan's C0 forces
    lifted = person.load(0.0, x0, y0, a0).forces
    assert lifted.chest_n == pytest.approx(demo.trajectory.forces[0].chest_n, rel=1e-3)


# -- the command line --------------------------------------------------------------------------

LINK = ["session", "run", "demo", "--robot", "link", "--port", "socket://127.0.0.1:9",
        "--profiles-dir", str(BUNDLED_PROFILES), "--speed", "max", "--duration", "15"]  # fmt: skip


def test_cli_link_without_a_terminal_is_refused(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    calls = fake_link(monkeypatch)
    result = CliRunner().invoke(app, [*LINK, "--out", str(tmp_path / "a.mcap")])
    assert result.exit_code == 2
    assert "stdin or stderr is not a terminal" in result.stderr and "--yes" in result.stderr
    assert calls == [] and not (tmp_path / "a.mcap").exists()


@pytest.mark.slow
@pytest.mark.parametrize(
    ("key", "code", "outcome"),
    [("\n", 0, "completed"), ("n", 3, "go-refused"), ("\x03", 3, "go-refused")],
    ids=["enter", "other-key", "ctrl-c"],
)
def test_cli_operator_go(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, key: str, code: int, outcome: str
) -> None:
    import typer

    import liftcli.cli.session as cli_session

    fake_link(monkeypatch)
    monkeypatch.setattr(cli_session, "person_at_terminal", lambda: True)
    if key == "\x03":  # in a raw terminal Ctrl-C is KeyboardInterrupt out of getchar

        def interrupted(echo: bool = False) -> str:
            raise KeyboardInterrupt

        monkeypatch.setattr(typer, "getchar", interrupted)
    out = tmp_path / "go.mcap"
    result = CliRunner().invoke(app, [*LINK, "--quiet", "--out", str(out)], input=key)
    assert result.exit_code == code, result.stderr
    assert "LIFT of demo (1740 mm, 70 kg)" in result.stderr
    assert "Press Enter to start" in result.stderr
    if code:
        assert "liftcli: error: the operator's go was refused" in result.stderr
        assert "nothing was lifted" in result.stderr
    assert read_back(out)[0][METADATA_END]["outcome"] == outcome


@pytest.mark.slow
def test_cli_a_go_question_that_cannot_be_shown_is_refused(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """stderr closed (its reader gone) when the go is asked: nothing is lifted."""
    import typer

    import liftcli.cli.session as cli_session

    fake_link(monkeypatch)
    monkeypatch.setattr(cli_session, "person_at_terminal", lambda: True)
    real_echo = typer.echo

    def echo(message: object = None, *args: object, err: bool = False, **kw: object) -> None:
        if err and "Press Enter" in str(message):
            raise BrokenPipeError(32, "Broken pipe")
        real_echo(message, *args, err=err, **kw)  # type: ignore[arg-type]

    monkeypatch.setattr(typer, "echo", echo)
    monkeypatch.setattr(cli_session, "silence", lambda stream: None)  # CliRunner's streams
    out = tmp_path / "go.mcap"
    result = CliRunner().invoke(app, [*LINK, "--quiet", "--out", str(out)], input="\n")
    assert result.exit_code == 3, result.stderr
    assert read_back(out)[0][METADATA_END]["outcome"] == "go-refused"


@pytest.mark.slow
def test_cli_yes_and_json(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    fake_link(monkeypatch)
    out = tmp_path / "y.mcap"
    result = CliRunner().invoke(app, [*LINK, "--yes", "--json", "--lower", "--out", str(out)])
    assert result.exit_code == 0, result.stderr
    assert result.stderr == ""
    doc = json.loads(result.stdout)
    assert list(doc) == [
        "outcome", "reason_code", "reason", "phase", "stopped_at_s", "profile_id",
        "direction", "duration_s", "path", "recording_ok", "recording_problem",
        "recording_rebuilt", "messages", "approach", "go", "compaction_failure", "loop",
        "warnings",
    ]  # fmt: skip
    assert doc["outcome"] == "completed" and doc["direction"] == "lower"
    assert doc["go"] == "given in advance (--yes)" and doc["path"] == str(out)
    assert doc["approach"]["outcome"] == "contact" and doc["loop"]["clock"] == "simulated"


@pytest.mark.slow
def test_cli_json_on_a_stop_is_exit_3(tmp_path: Path) -> None:
    args = ["session", "run", "demo", "--robot", "mock", "--profiles-dir", str(BUNDLED_PROFILES),
            "--speed", "max", "--fault", "no-contact", "--json",
            "--out", str(tmp_path / "n.mcap")]  # fmt: skip
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 3
    doc = json.loads(result.stdout)
    assert doc["outcome"] == "protective-stop" and doc["reason_code"] == "approach-no-contact"
    assert doc["phase"] == "approach" and doc["stopped_at_s"] < 0


@pytest.mark.slow
def test_cli_trajectory_lower(tmp_path: Path) -> None:
    args = ["trajectory", "generate", "demo", "--profiles-dir", str(BUNDLED_PROFILES), "--json"]
    lift = json.loads(CliRunner().invoke(app, args).stdout)
    lower = json.loads(CliRunner().invoke(app, [*args, "--lower"]).stdout)
    assert lift != lower
    result = CliRunner().invoke(app, ["trajectory", "preview", "demo", "--profiles-dir",
                                      str(BUNDLED_PROFILES), "--lower"])  # fmt: skip
    assert result.exit_code == 0, result.stderr
    assert result.stdout.index("C4") < result.stdout.index("C0")
