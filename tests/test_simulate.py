"""Seeded fault schedules (``liftcli.session.simulate``, ``liftcli robot simulate``): the draws,
the host's injections on the clock, the invariants' judge, the command, and 200 seeds."""

from __future__ import annotations

import math
import signal
from collections import Counter
from pathlib import Path
from typing import Any

import pytest
from typer.testing import CliRunner

from liftcli.cli.app import app
from liftcli.robot.kinds import RobotKind
from liftcli.session import simulate as sim
from liftcli.session.schedule import Injection, Schedule, draw
from liftcli.session.simulate import Run


def invoke(args: list[str]) -> Any:
    return CliRunner().invoke(app, args)


# -- the draws ----------------------------------------------------------------------------------


def test_a_seed_draws_the_same_schedule_every_time() -> None:
    assert [draw(s) for s in range(50)] == [draw(s) for s in range(50)]
    assert len({draw(s).describe() for s in range(50)}) > 40


def test_the_draws_cover_every_fault_phase_and_robot() -> None:
    schedules = [draw(s) for s in range(600)]
    kinds = Counter(i.kind for s in schedules for i in s.injections)
    phases = Counter(i.phase for s in schedules for i in s.injections)
    assert set(kinds) == {
        "drop", "corrupt", "reorder", "delay", "silence", "disconnect", "chest-spike",
        "sensor-freeze", "axis-fault", "host-stall", "abort", "no-contact", "no-lean",
    }  # fmt: skip
    assert set(phases) == {"approach", "go", "lean", "lift", "lowering", "stop"}
    lean_in = [s.lean_in_s for s in schedules]
    assert 0.01 < sum(math.isinf(v) for v in lean_in) / len(lean_in) < 0.1
    finite = [v for v in lean_in if math.isfinite(v)]
    assert min(finite) < 0.7 and max(finite) > 3.8 and all(0.5 <= v <= 4.0 for v in finite)
    assert {s.robot for s in schedules} == {RobotKind.EMULATOR, RobotKind.MOCK}
    assert any(not s.injections for s in schedules)  # a clean transfer is a case too
    # the link's faults only where there is a link; both light and heavy ones
    assert all(
        i.where != "link" for s in schedules if s.robot is RobotKind.MOCK for i in s.injections
    )
    harm = Counter((i.kind, i.harmful) for s in schedules for i in s.injections)
    for kind in ("drop", "corrupt", "reorder", "delay", "host-stall"):
        assert harm[(kind, True)] and harm[(kind, False)], kind
    for kind in ("drop", "corrupt", "reorder"):  # a moderate share: either outcome is right
        assert harm[(kind, None)], kind


def test_a_light_share_of_frames_hit_stays_well_within_the_links_budget() -> None:
    """A benign loss must let the lift complete by the link's own rule (§8: more than 10 of
    the last 100 frames unanswered stops it). With every benign link fault of a schedule at
    once, the expected share of unanswered round trips stays at 3 % or under, where a breach
    of the budget in a window is a 3-in-10^4 event; the first 10,000 draws had a benign band
    up to 2 %, and seed 2255 (4.6 % together) stopped on the budget, rightly."""
    from liftcli.session.schedule import LIGHT_SHARE

    worst = 0.0
    for seed in range(3000):
        light = [i for i in draw(seed).injections if i.where == "link" and i.harmful is False]
        shares = [float(i.spec.split(":")[1].split("@")[0]) for i in light if ":" in i.spec]
        kept = 1.0
        for share in shares:
            kept *= (1.0 - share) ** 2  # the host's frame and the robot's answer
        worst = max(worst, 1.0 - kept)
        assert all(sh <= LIGHT_SHARE for sh in shares), (seed, shares)
    assert 0.0 < worst <= 0.031


def test_a_schedule_names_its_replay() -> None:
    from liftcli.cli.robot import replay_command

    assert replay_command(17) == "liftcli robot simulate --seed 17 --seeds 1"


# -- the host's injections ----------------------------------------------------------------------


def _host(kind: str, spec: str, t_s: float) -> Injection:
    return Injection(kind, spec, t_s, True, 0.1, "lift", "host")


def test_a_stall_makes_the_wait_that_crosses_it_longer() -> None:
    clock = sim._ScheduledClock((_host("host-stall", "host-stall:0.25@1", 1.0),))
    clock.start(0)
    clock.wait_until_ns(500_000_000)
    assert clock.now_ns() == 500_000_000
    clock.wait_until_ns(1_010_000_000)  # crosses the stall at 1 s: wakes 250 ms late
    assert clock.now_ns() == 1_250_000_000
    clock.wait_until_ns(1_260_000_000)  # once only
    assert clock.now_ns() == 1_260_000_000


def test_an_abort_signals_as_the_wait_crosses_it() -> None:
    got: list[int] = []
    old = signal.signal(signal.SIGTERM, lambda signum, frame: got.append(signum))
    try:
        clock = sim._ScheduledClock((_host("abort", "abort@2", 2.0),))
        clock.wait_until_ns(3_000_000_000)  # before start(): the pre-flight, nothing happens
        assert got == []
        clock.start(0)
        clock.wait_until_ns(1_990_000_000)
        assert got == []
        clock.wait_until_ns(2_000_000_000)
        assert got == [signal.SIGTERM]
    finally:
        signal.signal(signal.SIGTERM, old)


# -- the judge ----------------------------------------------------------------------------------


def _schedule(*injections: Injection) -> Schedule:
    return Schedule(0, RobotKind.MOCK, False, injections)


SPIKE = Injection("chest-spike", "chest-spike:700@5", 5.0, True, 0.04, "lift", "robot")
LIGHT = Injection("drop", "drop:0.01@5", 5.0, False, 0.5, "lift", "link")


def _judged(run: Run) -> list[str]:
    return sim.judge(run, Path("/nonexistent/x.mcap"), None)


def test_a_harmful_fault_must_stop_within_its_bound() -> None:
    late = _judged(Run(_schedule(SPIKE), 3, "protective-stop", "chest", 5.1))
    assert any("after chest-spike:700@5's bound" in b for b in late)
    missed = _judged(Run(_schedule(SPIKE), 0, "completed", "lift complete", None))
    assert any("is harmful, and the transfer completed" in b for b in missed)


def test_a_spike_the_frozen_sensors_hide_is_due_by_the_freezes_bound() -> None:
    """Seeds 3494 and 3712: a spike a period or less before a freeze, or after it, reaches no
    fresh sample; the stop is due by the freeze's bound (stale sensors), not the spike's."""
    freeze = Injection("sensor-freeze", "sensor-freeze@4.997", 4.997, True, 0.2, "lift", "robot")
    hidden = _schedule(SPIKE, freeze)
    assert not [
        b for b in _judged(Run(hidden, 3, "protective-stop", "stale", 5.06)) if "bound" in b
    ]
    assert any("bound" in b for b in _judged(Run(hidden, 3, "protective-stop", "stale", 5.3)))
    later = Injection("sensor-freeze", "sensor-freeze@5.2", 5.2, True, 0.2, "lift", "robot")
    seen = _schedule(SPIKE, later)  # the spike had fresh samples before the freeze
    assert any("bound" in b for b in _judged(Run(seen, 3, "protective-stop", "stale", 5.3)))


def test_what_falls_in_the_clocks_jump_is_due_from_its_landing() -> None:
    """Seeds 408 and 599 of this stop's draws: an abort (and a spike) scheduled just after
    leaning on had ended, in the span the session clock jumped over to 0; the session stopped
    at its next cycle, t = 0.000 s. Due from the landing, not from a time that never came."""
    abort = Injection("abort", "abort@-5.546", -5.546, True, 0.04, "lean", "host")
    jumped = Run(_schedule(abort), 3, "protective-stop", "operator abort", 0.0, jumps=((-5.6, 0),))
    assert not [b for b in _judged(jumped) if "bound" in b]
    late = Run(_schedule(abort), 3, "protective-stop", "operator abort", 0.05, jumps=((-5.6, 0),))
    assert any("bound" in b for b in _judged(late))
    no_jump = Run(_schedule(abort), 3, "protective-stop", "operator abort", 0.0)
    assert any("after abort@-5.546's bound" in b for b in _judged(no_jump))


def test_a_bound_that_straddles_the_clocks_jump_runs_on_after_it() -> None:
    """Seed 676: a heavy reorder from -6.016 s (bound 0.5 s), 0.16 s before the clock jumped
    from -5.856 s to -0.02 s; the budget tripped at 0.14 s, 0.32 s of the host's time in."""
    reorder = Injection("reorder", "reorder:0.511@-6.016", -6.016, True, 0.5, "lean", "link")
    jumps = ((-5.856, -0.02),)
    held = Run(_schedule(reorder), 3, "protective-stop", "budget", 0.14, jumps=jumps)
    assert not [b for b in _judged(held) if "bound" in b]
    late = Run(_schedule(reorder), 3, "protective-stop", "budget", 0.35, jumps=jumps)
    assert any("bound" in b for b in _judged(late))


def test_the_scheduled_clock_records_its_jumps_forward() -> None:
    clock = sim._ScheduledClock(())
    clock.start(round(8e9))  # the session's first start: no jump
    clock.wait_until_ns(-round(5.5e9))
    clock.start(0)  # leaning on ends at -5.5 s: the clock jumps to 0
    assert clock.jumps == [(-5.5, 0.0)]


def test_a_spike_behind_a_lossy_link_is_due_by_the_stale_bound() -> None:
    """Seed 4200 of the first draws: drop 61.6 % from 12.019 s, a spike at 12.097 s, stopped
    at 12.140 s. The state carrying the spike may be lost; the next one, or the samples missed
    as stale, stop it. A light loss hides nothing: the spike's own bound holds."""
    heavy = Injection("drop", "drop:0.616@12.019", 12.019, True, 0.5, "lift", "link")
    spike = Injection("chest-spike", "chest-spike:884@12.097", 12.097, True, 0.04, "stop", "robot")
    lossy = Schedule(4200, RobotKind.EMULATOR, False, (heavy, spike))
    assert _judged(Run(lossy, 3, "protective-stop", "chest", 12.14)) == ["no recording"]
    light = Injection("drop", "drop:0.004@12.019", 12.019, False, 0.5, "lift", "link")
    clear = Schedule(0, RobotKind.EMULATOR, False, (light, spike))
    assert any("bound" in b for b in _judged(Run(clear, 3, "protective-stop", "chest", 12.14)))


def test_a_benign_schedule_must_complete() -> None:
    broken = _judged(Run(_schedule(LIGHT), 3, "protective-stop", "stale", 6.0))
    assert any("nothing harmful was injected" in b for b in broken)


def test_exit_code_1_is_always_broken() -> None:
    assert _judged(Run(_schedule(), 1, "error", "KeyError: 'x'", None)) == [
        "exit code 1: KeyError: 'x'"
    ]


def test_a_missing_recording_is_broken() -> None:
    assert "no recording" in _judged(Run(_schedule(SPIKE), 3, "protective-stop", "chest", 5.02))


# -- whole runs -----------------------------------------------------------------------------------


@pytest.mark.slow
def test_a_run_is_judged_on_its_recording_and_robot(tmp_path: Path) -> None:
    spike = Injection("chest-spike", "chest-spike:700@3", 3.0, True, 0.04, "lift", "robot")
    r = sim.run(Schedule(5, RobotKind.EMULATOR, False, (spike,)), tmp_path)
    assert r.ok, r.broken
    assert r.outcome == "protective-stop" and r.exit_code == 3
    assert r.stopped_at_s is not None and 3.0 <= r.stopped_at_s <= 3.04
    clean = sim.run(Schedule(6, RobotKind.MOCK, True, ()), tmp_path)
    assert clean.ok and clean.outcome == "completed", clean.broken


@pytest.mark.slow  # over 0.3 s of CPU
def test_the_command_replays_one_seed_and_says_what_held() -> None:
    result = invoke(["robot", "simulate", "--seeds", "1", "--seed", "7"])
    assert result.exit_code == 0, result.stderr
    assert "seed 7:" in result.stdout and "1 schedules (seeds 7-7)" in result.stdout
    assert "0 broke an invariant" in result.stdout


@pytest.mark.slow  # over 0.3 s of CPU
def test_a_broken_invariant_is_exit_2_with_the_replay(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(sim, "judge", lambda run, out, robot: ["made up"])
    result = invoke(["robot", "simulate", "--seeds", "1", "--seed", "7"])
    assert result.exit_code == 2
    assert "broken: made up" in result.stdout
    assert "replay: liftcli robot simulate --seed 7 --seeds 1" in result.stdout
    assert "1 of 1 schedules broke an invariant" in result.stderr
    assert "Traceback" not in result.stderr


@pytest.mark.subprocess
def test_200_seeded_schedules_hold_every_invariant() -> None:
    runs = sim.simulate(0, 200, workers=2)
    failed = [f"{r.schedule.describe()}: {r.broken}" for r in runs if not r.ok]
    assert not failed, "\n".join(failed)
    outcomes = Counter(r.outcome for r in runs)
    assert outcomes["completed"] > 20 and outcomes["protective-stop"] > 20
