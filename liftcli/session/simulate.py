"""Seeded fault schedules: random faults at random moments of whole transfers, over the
emulated link and on the mock, each run checked against the safety invariants (issue 20,
point 3; ``liftcli robot simulate``).

**A schedule** (:func:`liftcli.session.schedule.draw`) is a pure function of its seed: the
robot (the emulator over a simulated serial line, or the mock), the direction (a lift or a
lowering) and zero to three injections, each at a moment drawn in one phase of the transfer:
the approach (session time before zero), the go (the last half second before it: over the link
the go, given in advance, is checked there), the lift or the lowering, or the stop (a second
fault soon after a first, harmful one). The injections:

* the link's (emulator only): frame loss, corruption and reordering, a light share (up to
  0.5 % of frames each way: benign, §8's sound link, within its budget, where a frame
  overtaken by the next counts as unanswered), a moderate one (2-10 %: either outcome, as
  the line's luck breaks the budget or not) or most frames (harmful); a latency spike, short
  (benign) or past the stale-sensor limit (harmful); a robot that stops answering
  (``silence``); a disconnect;
* the robot's: a chest-force spike, frozen sensors, an axis that stops following (the
  robot's own fault, its answer codes following), nobody in front of the holder;
* the host's: a stall of the session loop, short (benign) or past the robot's 100 ms watchdog
  (harmful); the operator's abort (SIGTERM, as Ctrl-C).

Every run is a real session (:func:`liftcli.session.runner.run_session`) at ``--speed max``
on one simulated clock, so a seed replays exactly. **The invariants** (:func:`judge`):

1. no force past its limit for longer than the monitor's bound (one control period: the
   monitor judges every sample);
2. every harmful injection ends in a protective stop within its stated bound after it began,
   and a schedule with none harmful lets the transfer complete;
3. the robot is left disabled (holding, after a stop: STOPPED, its fault latched);
4. the recording is complete (compacted and whole);
5. the exit code the CLI would give is 0, 2 or 3, never 1 (an exception that is not a
   :class:`~liftcli.errors.LiftError` is a 1).

A failure names its seed; the seed alone replays it (the CLI spells the command).
"""

from __future__ import annotations

import json
import math
import os
import signal
import tempfile
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from liftcli.session.clock import SimulatedClock
from liftcli.session.schedule import (
    DURATION_S,
    PERIOD_S,
    PROFILE,
    RATE_HZ,
    STALE_BOUND_S,
    Injection,
    Schedule,
    draw,
)

if TYPE_CHECKING:
    from liftcli.recording.mcapio import Scan

# ---------------------------------------------------------------------------------------------
# The host's own injections, on the session's clock.


class _ScheduledClock(SimulatedClock):
    """A simulated clock whose waits carry the host's injections: a stall makes the wait that
    crosses it longer (the loop wakes late: what a host the OS did not schedule sees), and an
    abort sends this process SIGTERM as the wait crosses it (the session's handler takes it as
    Ctrl-C)."""

    def __init__(self, injections: tuple[Injection, ...]) -> None:
        super().__init__()
        self._pending = sorted(
            (i for i in injections if i.where == "host"), key=lambda i: i.t_s, reverse=True
        )
        self.started = False
        # (from, to) session seconds of every jump forward of the session clock after its
        # start (the go's to -8 s, the end of leaning on to 0): the times in between never
        # happen, and what was due in them is seen at the landing
        self.jumps: list[tuple[float, float]] = []

    def start(self, lead_ns: int = 0) -> int:
        before = self.now_s() if self.started else None
        self.started = True
        origin = super().start(lead_ns)
        if before is not None and self.now_s() > before:
            self.jumps.append((before, self.now_s()))
        return origin

    def wait_until_ns(self, deadline_ns: int) -> None:
        while self.started and self._pending and deadline_ns >= self._pending[-1].t_s * 1e9:
            injection = self._pending.pop()
            super().wait_until_ns(round(injection.t_s * 1e9))
            if injection.kind == "abort":
                os.kill(os.getpid(), signal.SIGTERM)
            else:
                seconds = float(injection.spec.split(":")[1].split("@")[0])
                self.sim.advance_s(seconds)
        super().wait_until_ns(deadline_ns)


# ---------------------------------------------------------------------------------------------
# A run and its judgement.


@dataclass
class Run:
    schedule: Schedule
    exit_code: int
    outcome: str
    reason: str
    stopped_at_s: float | None
    broken: list[str] = field(default_factory=list)
    wall_s: float = 0.0
    jumps: tuple[tuple[float, float], ...] = ()  # the session clock's, see _ScheduledClock

    @property
    def ok(self) -> bool:
        return not self.broken


def run(schedule: Schedule, folder: Path) -> Run:
    """One schedule as a session, judged."""
    from liftcli.errors import LiftError
    from liftcli.session.request import SessionRequest
    from liftcli.session.runner import run_session
    from liftcli.session.vocabulary import Speed

    out = folder / f"seed-{schedule.seed}.mcap"
    robot_faults = tuple(i.spec for i in schedule.injections if i.where == "robot")
    link_faults = tuple(i.spec for i in schedule.injections if i.where == "link")
    robots: list[object] = []
    started = time.perf_counter()
    clock = _ScheduledClock(schedule.injections)
    try:
        result = run_session(
            SessionRequest(
                PROFILE,
                robot_kind=schedule.robot,
                profiles_folder=_profiles(),
                duration_s=DURATION_S,
                rate_hz=RATE_HZ,
                speed=Speed.MAX,
                faults=robot_faults,
                link_faults=link_faults,
                out=out,
                seed=schedule.seed,
                lower=schedule.lower,
                assume_go=True,
                lean_in_s=schedule.lean_in_s,
            ),
            on_robot=robots.append,
            clock=clock,
        )
    except LiftError as exc:
        r = Run(schedule, 2, "refused", str(exc), None)
    except Exception as exc:  # a bug: the CLI would exit 1 with a traceback
        r = Run(schedule, 1, "error", f"{type(exc).__name__}: {exc}", None)
    else:
        code = 0 if result.outcome == "completed" else 3
        r = Run(schedule, code, str(result.outcome), result.reason, result.stopped_at_s)
    r.wall_s = time.perf_counter() - started
    r.jumps = tuple(clock.jumps)
    r.broken = judge(r, out, robots[0] if robots else None)
    return r


def _profiles() -> Path:
    """The bundled demo profile's folder (the repository's ``profiles/``, or the current
    folder's when liftcli is installed elsewhere)."""
    here = Path(__file__).resolve().parents[2] / "profiles"
    return here if (here / f"{PROFILE}.toml").exists() else Path("profiles")


def judge(r: Run, out: Path, robot: object | None) -> list[str]:
    """The invariants this run broke, in words (none: it held)."""
    s = r.schedule
    broken: list[str] = []
    if r.exit_code not in (0, 2, 3):
        broken.append(f"exit code {r.exit_code}: {r.reason}")
        return broken
    due = min((_due(s, i, r.jumps) for i in s.harmful), default=None)
    if due is None and r.outcome != "completed" and not s.either:
        broken.append(
            f"nothing harmful was injected, and the transfer ended {r.outcome}: {r.reason}"
        )
    if due is not None:
        first = min(s.harmful, key=lambda i: _due(s, i, r.jumps))
        if r.outcome == "completed":
            broken.append(f"{first.spec} is harmful, and the transfer completed")
        elif r.stopped_at_s is not None and r.stopped_at_s > due + 1e-6:
            broken.append(
                f"stopped at t = {r.stopped_at_s:.3f} s, after {first.spec}'s bound "
                f"(t = {due:.3f} s)"
            )
    if r.exit_code == 2:
        return broken  # refused before any motion: no recording, nothing moved
    broken += _recording_problems(out)
    broken += _robot_problems(robot)
    return broken


def _due(s: Schedule, injection: Injection, jumps: tuple[tuple[float, float], ...] = ()) -> float:
    """The latest session time of the stop a harmful injection calls for. A chest spike that
    begins while the sensors are frozen, or less than a period before they freeze (no fresh
    sample need carry it), is never seen: the frozen sensors are, by their own bound (seeds
    3494 and 3712 of the first 10,000 draws: a spike 3 ms before and 5 ms after a freeze,
    each stopped as stale within the freeze's bound); nor is one behind a link that loses or
    holds back frames, until a state arrives or the samples are missed as stale."""
    due = _later(_seen_from(s, injection, jumps), injection.bound_s, jumps)
    if injection.kind != "chest-spike":
        return due
    for other in s.injections:
        if other.kind == "sensor-freeze" and other.t_s <= injection.t_s + PERIOD_S:
            due = max(due, _later(_seen_from(s, other, jumps), other.bound_s, jumps))
        elif other.where == "link" and other.harmful is not False and other.t_s <= injection.t_s:
            # Frames lost on the way: the spike is seen on the next state that arrives, or
            # the samples are missed as stale (seed 4200: drop 61.6 % from 12.019 s, a spike
            # at 12.097 s, stopped at 12.140 s, 3 ms past the spike's own 40 ms).
            due = max(due, _later(_seen_from(s, injection, jumps), STALE_BOUND_S, jumps))
    return due


def _later(t_s: float, seconds: float, jumps: tuple[tuple[float, float], ...]) -> float:
    """The session time ``seconds`` of the host's own time after ``t_s``: a jump of the session
    clock in between adds its length (seed 676: a heavy reorder from -6.016 s, 0.16 s before
    leaning on ended and the clock jumped from -5.856 s to -0.02 s; the link's budget tripped
    0.16 s after the landing, 0.32 s into the fault of its 0.5 s bound)."""
    end = t_s + seconds
    for before, after in sorted(jumps):
        if t_s < before < end:
            end += after - before
    return end


def _seen_from(
    s: Schedule, injection: Injection, jumps: tuple[tuple[float, float], ...] = ()
) -> float:
    """When the host can first see an injection: when it begins, or, when it begins during a
    host stall, when the host wakes (nothing is judged while the host sleeps), or, when it
    falls in a span the session clock jumped over (the end of leaning on jumps to 0), at the
    landing: that is the next cycle (seeds 408 and 599: an abort and a spike scheduled just
    after the phase ended, stopped at t = 0.000 s, one cycle later)."""
    t = injection.t_s
    for before, after in jumps:
        if before < t < after:
            t = after
    for stall in s.injections:
        if stall.kind == "host-stall" and stall is not injection:
            end = stall.t_s + float(stall.spec.split(":")[1].split("@")[0])
            if stall.t_s <= t < end:
                t = end
    return t


def _recording_problems(out: Path) -> list[str]:
    from liftcli.recording import schemas
    from liftcli.recording.mcapio import scan
    from liftcli.recording.reader import decoded, read_info

    if not out.exists():
        return ["no recording"]
    found = scan(out)
    if not found.complete:
        return [f"the recording is not complete: {found.problem or 'no footer'}"]
    info = read_info(out)
    end = info.end
    safety = json.loads(info.session.get("safety_limits") or "{}")
    limits = {
        "chest_n": float(safety.get("chest_n", math.inf)),
        "armpit_n": float(safety.get("armpit_n", math.inf)),
    }
    stop_at = end.get("stopped_at_s") or ""
    stop_s = float(stop_at) if stop_at else math.inf
    for _, state in decoded(found, schemas.TOPIC_STATE):
        for name, limit in limits.items():
            if getattr(state, name) > limit and state.t_s < stop_s - PERIOD_S - 1e-6:
                return [
                    f"{name} {getattr(state, name):.1f} N over its limit {limit:.1f} N at "
                    f"t = {state.t_s:.3f} s, and the stop came at {stop_at or 'no time'}"
                ]
    late = _tracking_late(found, safety, stop_s)
    return [late] if late else []


def _tracking_late(found: Scan, safety: dict[str, float], stop_s: float) -> str | None:
    """A state further from the setpoint before it than the tracking limits, more than two
    periods before the stop (or with no stop)."""
    from liftcli.recording import schemas
    from liftcli.recording.reader import decoded

    limit_m = float(safety.get("tracking_mm", math.inf)) / 1000.0
    limit_deg = float(safety.get("tracking_deg", math.inf))
    setpoints = list(decoded(found, schemas.TOPIC_SETPOINT))
    i, last = 0, None
    for t_ns, state in decoded(found, schemas.TOPIC_STATE):
        while i < len(setpoints) and setpoints[i][0] < t_ns:  # the one it was following
            last = setpoints[i][1]
            i += 1
        if last is None or not state.fresh or state.t_s >= stop_s - 2 * PERIOD_S - 1e-6:
            continue  # a stale sample is the staleness check's, not the tracking's
        off = (
            max(abs(state.x_m - last.x_m), abs(state.y_m - last.y_m)) > limit_m + 1e-9
            or abs(state.alpha_deg - last.alpha_deg) > limit_deg + 1e-9
        )
        if off:
            stopped = "no time" if math.isinf(stop_s) else f"{stop_s:.3f} s"
            return (
                f"the holder was off its setpoint past the tracking limits at t = "
                f"{state.t_s:.3f} s, and the stop came at {stopped}"
            )
    return None


def _robot_problems(robot: object | None) -> list[str]:
    """The robot itself (over the link: the emulated robot, not what the host last heard)
    follows no setpoint: disabled, or stopping or holding after a stop."""
    from liftcli.link.virtual import SimulatedLinkRobot
    from liftcli.robot.mock import MockRobot

    if isinstance(robot, SimulatedLinkRobot):
        robot = robot.link.endpoint.robot
    if isinstance(robot, MockRobot) and robot.enabled_now():
        return ["the robot was left enabled"]
    return []


# ---------------------------------------------------------------------------------------------
# Many seeds.


def _worker(seeds: list[int]) -> list[Run]:
    with tempfile.TemporaryDirectory(prefix="liftcli-simulate-") as tmp:
        return [run(draw(seed), Path(tmp)) for seed in seeds]


def simulate(
    first_seed: int, count: int, *, workers: int = 1, on_run: Callable[[Run], None] | None = None
) -> list[Run]:
    """Seeds ``first_seed`` .. ``first_seed + count - 1``, each drawn and run and judged."""
    seeds = list(range(first_seed, first_seed + count))
    runs: list[Run] = []
    if workers <= 1 or count < 2:
        for seed in seeds:
            done = _worker([seed])
            runs += done
            if on_run:
                for d in done:
                    on_run(d)
        return runs
    import multiprocessing

    pool = multiprocessing.get_context("spawn").Pool(workers)
    try:
        for done in pool.imap(_worker, _chunks(seeds, 4)):
            runs += done
            if on_run:
                for d in done:
                    on_run(d)
        pool.close()  # every task answered: let the workers finish, not killed mid-reply
    except BaseException:
        pool.terminate()
        raise
    finally:
        pool.join()
    return runs


def _chunks(seeds: list[int], size: int) -> Iterator[list[int]]:
    for i in range(0, len(seeds), size):
        yield seeds[i : i + size]
