"""The person leans on in their own time, and the session waits for them (issue 21, points 1,
2 and 6): the simulated person's weight shifts from the seat onto the holder and the pedal over
a lean-in time of their own, with continuous forces; the "leaning on" phase holds the start
pose until the chest and foot forces are at the start's, then the lift begins with its floor
armed; a person who never leans on is stopped within the phase's bound, nothing lifted."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from conftest import BUNDLED_PROFILES, SESSION_RUN, demo_plan, demo_start
from hypothesis import given, settings
from hypothesis import strategies as st
from test_transfer import request

from liftcli.cli import main
from liftcli.errors import InputError
from liftcli.mechanics.statics import ComfortForces
from liftcli.pipeline import plan
from liftcli.replay.session import read_session
from liftcli.robot.interface import LEAN_PHASE_S, Setpoint
from liftcli.robot.mock import MockConfig, MockRobot
from liftcli.robot.person import PersonModel, lean_share, parse_lean_in
from liftcli.session.lean import LEAN_BAND, LEAN_BAND_MIN_N, LEAN_HOLD_S
from liftcli.session.runner import run_session
from liftcli.session.vocabulary import Outcome, TripCode
from liftcli.simtime import SimTime

QUIET = MockConfig(seed=3, force_noise_n=0.0, foot_noise_n=0.0, sensor_bias_n=0.0)
# Between two 10 ms samples no force steps by more than this anywhere in a transfer (the
# fastest lean-in the sweeps draw, 0.5 s, moves the chest about 7 N a sample; the sensors'
# noise adds the rest). Before the phase a whole lean landed in one sample: 183 N.
MAX_STEP_N = 12.0


def c0() -> ComfortForces:
    """The demo lift's forces at C0, where leaning on ends."""
    return demo_plan().trajectory.forces[0]


# -- the share a person has shifted ----------------------------------------------------------


@settings(max_examples=200, deadline=None)
@given(
    lean_in_s=st.floats(0.1, 60.0),
    a=st.floats(-1.0, 70.0),
    b=st.floats(-1.0, 70.0),
)
def test_the_share_is_monotone_bounded_and_its_rate_is_bounded(
    lean_in_s: float, a: float, b: float
) -> None:
    lo, hi = sorted((a, b))
    s_lo, s_hi = lean_share(lo, lean_in_s), lean_share(hi, lean_in_s)
    assert 0.0 <= s_lo <= s_hi <= 1.0
    # |d share / dt| <= pi / (2 lean_in): a half cosine
    assert s_hi - s_lo <= math.pi / (2 * lean_in_s) * (hi - lo) + 1e-12


def test_the_share_starts_at_zero_ends_at_one_and_never_comes_for_never() -> None:
    assert lean_share(0.0, 2.0) == 0.0 and lean_share(-3.0, 2.0) == 0.0
    assert lean_share(1.0, 2.0) == pytest.approx(0.5)
    assert lean_share(2.0, 2.0) == 1.0 and lean_share(50.0, 2.0) == 1.0
    assert lean_share(1e6, math.inf) == 0.0


@pytest.mark.parametrize(
    ("text", "value"), [("1.5", 1.5), ("4", 4.0), ("never", math.inf), ("NEVER", math.inf)]
)
def test_a_lean_in_time_is_seconds_or_never(text: str, value: float) -> None:
    assert parse_lean_in(text) == value


@pytest.mark.parametrize("text", ["0", "-1", "nan", "inf", "61", "soon", ""])
def test_a_bad_lean_in_time_is_bad_input(text: str) -> None:
    with pytest.raises(InputError, match="lean-in"):
        parse_lean_in(text)


# -- the person ----------------------------------------------------------------------------


def test_the_seats_share_falls_as_the_holders_rises() -> None:
    demo = demo_plan()
    start_pose = demo_start()
    person = PersonModel(demo.trajectory, demo.robot)
    shares = np.linspace(0.0, 1.0, 11)
    loads = [person.load(-1.0, *start_pose, share=float(s)) for s in shares]
    chest = [ld.forces.chest_n for ld in loads]
    foot = [ld.forces.foot_y_n for ld in loads]
    seat = [ld.seat_n for ld in loads]
    assert np.all(np.diff(chest) > 0) and np.all(np.diff(foot) > 0)
    assert np.all(np.diff(seat) < 0)
    weight = person.body.modelled_weight_n
    assert seat[0] > 0.9 * weight  # seated: the seat carries nearly all of it
    assert seat[-1] == pytest.approx(0.0, abs=1.0)  # leaned on: the holder, pedal and hands
    leaned = person.load(0.0, *start_pose)  # the lift's start: the plan's C0 forces
    assert loads[-1].forces.chest_n == pytest.approx(leaned.forces.chest_n, rel=1e-9)
    assert leaned.forces.chest_n == pytest.approx(c0().chest_n, rel=0.01)


def test_nobody_leans_on_a_holder_that_is_not_at_their_chest() -> None:
    demo = demo_plan()
    start_pose = demo_start()
    person = PersonModel(demo.trajectory, demo.robot)
    away = (start_pose[0] - 0.10, start_pose[1], start_pose[2])
    load = person.load(-2.0, *away, share=1.0)
    assert load.forces.chest_n == 0.0 and load.forces.foot_y_n == 0.0


def _held_at_start(lean_in_s: float, until_s: float) -> list[Any]:
    """A mock robot holding the start pose from before the leaning-on phase to ``until_s``."""
    demo = demo_plan()
    start_pose = demo_start()
    sim = SimTime()
    t0 = -LEAN_PHASE_S - 1.0
    robot = MockRobot(
        demo.robot,
        PersonModel(demo.trajectory, demo.robot, lean_in_s=lean_in_s),
        lambda: sim.now_s() + t0,
        config=QUIET,
        start=start_pose,  # type: ignore[arg-type]
    )
    robot.connect()
    robot.enable()
    states = []
    while sim.now_s() + t0 < until_s:
        robot.command(Setpoint(sim.now_s() + t0, *start_pose))
        states.append(robot.read_state())
        sim.advance_s(0.01)
    return states


@pytest.mark.parametrize("lean_in_s", [0.5, 1.5, 4.0])
def test_the_mock_person_leans_on_over_their_own_time_continuously(lean_in_s: float) -> None:
    states = _held_at_start(lean_in_s, -LEAN_PHASE_S + lean_in_s + 1.0)
    t = np.array([s.t_s for s in states])
    chest = np.array([s.chest_n for s in states])
    foot = np.array([s.foot_y_n for s in states])
    before = t < -LEAN_PHASE_S
    assert np.all(chest[before] < 30.0)  # the approach's preload: seated
    done = t >= -LEAN_PHASE_S + lean_in_s + 0.3  # the cushion's lag besides
    assert chest[done] == pytest.approx(c0().chest_n, rel=0.02)
    assert foot[done] == pytest.approx(c0().foot_y_n, rel=0.02)
    # half way through the lean-in, half way there
    mid = np.argmin(np.abs(t - (-LEAN_PHASE_S + lean_in_s / 2)))
    assert 0.3 < (chest[mid] - chest[0]) / (c0().chest_n - chest[0]) < 0.7
    bound = math.pi / (2 * lean_in_s) * (c0().foot_y_n + 1.0) * 0.01 + 0.5
    assert np.abs(np.diff(foot)).max() <= bound
    assert np.abs(np.diff(chest)).max() <= bound


def test_a_person_who_never_leans_on_stays_seated() -> None:
    states = _held_at_start(math.inf, -1.0)
    assert max(s.chest_n for s in states) < 30.0
    assert max(s.foot_y_n for s in states) < 30.0


# -- the session ---------------------------------------------------------------------------


def _events(path: Path) -> list[tuple[float, str]]:
    return [(e.t_s, e.text) for e in read_session(path).events]


def _max_step_n(path: Path) -> float:
    v = read_session(path).state.values
    return float(max(np.abs(np.diff(v[k])).max() for k in ("chest_n", "foot_y_n")))


@pytest.mark.slow
@pytest.mark.parametrize("lean_in_s", [0.5, 2.0, 4.0])
def test_the_lift_waits_for_the_person_to_lean_on(tmp_path: Path, lean_in_s: float) -> None:
    out = tmp_path / "lift.mcap"
    result = run_session(request(out, lean_in_s=lean_in_s))
    assert result.outcome is Outcome.COMPLETED, result.reason
    rec = read_session(out)
    texts = [x for _, x in _events(out)]
    assert "phase: leaning on" in texts
    lean_event = next(x for x in texts if x.startswith("leaned on in "))
    took = float(rec.end["lean_s"])
    assert f"leaned on in {took:.2f} s" in lean_event
    # the band is reached before the lean-in ends, then held LEAN_HOLD_S
    assert LEAN_HOLD_S <= took <= lean_in_s + LEAN_HOLD_S + 0.1
    # the holder did not move along the lift before it: every setpoint before t = 0 from the
    # phase on is the start pose
    sp = rec.setpoint
    lean_t = (sp.t_s >= -LEAN_PHASE_S) & (sp.t_s < 0)
    assert lean_t.any()
    for name, value in zip(("x_m", "y_m"), demo_start()[:2], strict=True):
        assert np.allclose(sp.values[name][lean_t], value, atol=1e-9)
    # at the lift's start the forces are the start's, within the band
    st_ = rec.state
    first = int(np.argmax(st_.t_s >= 0))
    chest0 = st_.values["chest_n"][first]
    assert abs(chest0 - c0().chest_n) <= max(LEAN_BAND * c0().chest_n, LEAN_BAND_MIN_N)
    assert _max_step_n(out) <= MAX_STEP_N


@pytest.mark.slow  # over 0.3 s of CPU
def test_a_person_who_never_leans_on_is_stopped_with_nothing_lifted(tmp_path: Path) -> None:
    out = tmp_path / "never.mcap"
    result = run_session(request(out, lean_in_s=math.inf))
    assert result.outcome is Outcome.PROTECTIVE_STOP
    assert result.reason_code == TripCode.DID_NOT_LEAN_ON
    assert f"did not lean on within {LEAN_PHASE_S:g} s" in result.reason
    assert "nothing was lifted" in result.reason
    rec = read_session(out)
    assert rec.end["ended_in"] == "lean"
    # within the phase's bound of its start, and no setpoint of the lift was ever sent
    assert result.stopped_at_s is not None and result.stopped_at_s <= 0.0 + 1e-9
    assert not np.any(rec.setpoint.t_s >= 0)
    phase = rec.state.t_s >= -LEAN_PHASE_S
    assert phase.sum() >= LEAN_PHASE_S * 100 - 1
    assert np.all(np.abs(rec.state.values["y_m"][phase] - demo_start()[1]) < 0.002)
    summary = rec.transfer()
    assert summary.lean is not None and not summary.lean.leaned
    assert summary.where == "while the person leaned on"


@pytest.mark.slow
def test_the_chest_floor_arms_at_the_phases_end_not_before(tmp_path: Path) -> None:
    """A slow lean-in (4 s) lies under the lift's chest floor (half the smallest comfort chest
    force) for seconds: before the phase, a lift armed its floor 0.5 s after t = 0 and stopped
    on it ("chest force 43.4 N is below its floor 98.8 N")."""
    out = tmp_path / "slow.mcap"
    result = run_session(request(out, lean_in_s=4.0))
    assert result.outcome is Outcome.COMPLETED, result.reason
    rec = read_session(out)
    floor = float(rec.meta_json("safety_limits")["chest_floor_n"])
    st_ = rec.state
    leaning = (st_.t_s >= -LEAN_PHASE_S) & (st_.t_s < 0)
    assert (st_.values["chest_n"][leaning] < floor).sum() > 50  # > 0.5 s under it, no stop


@pytest.mark.slow
@pytest.mark.parametrize("lean_in_s", [0.5, 2.0, 4.0])
def test_a_lowering_waits_for_the_person_to_lean_on_and_ends_as_they_sit_back(
    tmp_path: Path, lean_in_s: float
) -> None:
    out = tmp_path / "lower.mcap"
    result = run_session(request(out, lower=True, lean_in_s=lean_in_s))
    assert result.outcome is Outcome.COMPLETED, result.reason
    texts = [x for _, x in _events(out)]
    assert any(x.startswith("leaned on in ") and x.endswith("the lowering starts") for x in texts)
    assert "phase: sitting back" in texts
    rec = read_session(out)
    took = float(rec.end["sit_back_s"])
    assert 0.3 <= took <= lean_in_s + LEAN_HOLD_S + 0.1
    # the seat takes the weight again: at the end the holder and the pedal carry little, and
    # the forces fell smoothly (no floor stop on the way down)
    end = rec.state.t_s >= rec.duration_s
    chest, foot = rec.state.values["chest_n"][end], rec.state.values["foot_y_n"][end]
    last = demo_plan().trajectory.forces[0]  # a lowering ends at C0's forces
    assert chest[0] > 0.8 * last.chest_n and foot[0] > 0.8 * last.foot_y_n
    assert chest[-1] <= max(LEAN_BAND * last.chest_n, LEAN_BAND_MIN_N)
    assert _max_step_n(out) <= MAX_STEP_N
    # the holder held its last pose while they sat back
    sp = rec.setpoint
    sitting = sp.t_s > rec.duration_s
    assert sitting.any() and np.ptp(sp.values["y_m"][sitting]) < 1e-9
    assert rec.transfer().sit_back_s == pytest.approx(took)


def test_the_person_sits_back_only_at_a_lowerings_end() -> None:
    demo = demo_plan()
    lower = plan("demo", profiles_folder=BUNDLED_PROFILES, lower=True)
    person = PersonModel(lower.trajectory, lower.robot, lean_in_s=2.0)
    t_end = lower.trajectory.duration_s
    assert person.sat_back_share(t_end - 0.01) == 1.0
    assert person.sat_back_share(t_end + 1.0) == pytest.approx(0.5)
    assert person.sat_back_share(t_end + 2.0) == 0.0
    lift = PersonModel(demo.trajectory, demo.robot, lean_in_s=2.0)
    assert lift.sat_back_share(demo.trajectory.duration_s + 5.0) == 1.0


@pytest.mark.slow
def test_the_cli_takes_lean_in_and_refuses_it_for_a_real_robot(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code = main(
        [
            *SESSION_RUN,
            "--speed",
            "max",
            "--quiet",
            "--lean-in",
            "never",
            "--duration",
            "15",
            "--out",
            str(tmp_path / "never.mcap"),
        ]
    )
    err = capsys.readouterr().err
    assert code == 3 and "did not lean on" in err and "Traceback" not in err
    code = main(
        [
            "session",
            "run",
            "demo",
            "--robot",
            "link",
            "--port",
            "socket://127.0.0.1:9",
            "--profiles-dir",
            str(BUNDLED_PROFILES),
            "--lean-in",
            "2",
            "--yes",
        ]
    )
    err = capsys.readouterr().err
    assert code == 2 and "--lean-in" in err and "own time" in err
    code = main([*SESSION_RUN, "--lean-in", "soon"])
    assert code == 2 and "--lean-in 'soon'" in capsys.readouterr().err


class _Watcher:
    render_cost_s = 0.0

    def __init__(self) -> None:
        self.snaps: list[Any] = []

    def event(self, t_s: float, level: str, text: str) -> None:
        pass

    def tick(self, snapshot: Any) -> None:
        self.snaps.append(snapshot)


@pytest.mark.slow
def test_the_display_shows_what_the_phase_waits_for(tmp_path: Path) -> None:
    watcher = _Watcher()
    result = run_session(request(tmp_path / "shown.mcap", lean_in_s=3.0), watcher)
    assert result.outcome is Outcome.COMPLETED, result.reason
    leaning = [s for s in watcher.snaps if s.phase == "leaning on"]
    assert leaning and all(s.t_s < 0 for s in leaning)
    first, last = leaning[0].note, leaning[-1].note
    assert first.startswith("leaning on: chest ") and f"of {c0().chest_n:.0f} N" in first
    assert "of 8 s left to lean on)" in last and "the lift starts within 15% held 0.5 s" in last
    assert all(s.note == "" for s in watcher.snaps if s.t_s >= 0)


def test_a_real_time_session_above_the_hosts_rate_is_bad_input(
    capsys: pytest.CaptureFixture[str],
) -> None:
    """docs/hardware-link.md §7: liftcli's host keeps the 50 ms rule up to 250 Hz."""
    code = main([*SESSION_RUN, "--rate", "500", "--quiet"])
    err = capsys.readouterr().err
    assert code == 2 and "--rate 500 Hz" in err and "250 Hz" in err and "Traceback" not in err
