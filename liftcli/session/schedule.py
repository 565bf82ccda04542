"""The seeded fault schedules of ``liftcli robot simulate`` (:mod:`liftcli.session.simulate`):
a schedule (:func:`draw`) is a pure function of its seed, the robot, the direction, the
person's lean-in time and zero to three injections, each at a moment drawn in one phase of
the transfer, with whether it is harmful and the bound its stop must meet."""

from __future__ import annotations

import math
import random
from dataclasses import dataclass

from liftcli.robot.interface import LEAN_PHASE_S
from liftcli.robot.kinds import RobotKind
from liftcli.robot.person import LEAN_IN_S

DURATION_S = 15.0  # the transfer's lift (the demo's shortest on the default robot: 14.7 s)
RATE_HZ = 50.0  # half the default rate: half the work, the same monitor (stale >= 2.5 periods)
PROFILE = "demo"
WATCHDOG_S = 0.1  # the robot's (docs/hardware-link.md §7)
PERIOD_S = 1.0 / RATE_HZ
# frozen or missing samples: stale past 2.5 periods, the stop within the next cycles
STALE_BOUND_S = 0.2
LIGHT_SHARE = 0.005  # a benign share of frames lost, corrupt or reordered, each way


@dataclass(frozen=True)
class Injection:
    """One fault of a schedule."""

    kind: str  # e.g. "drop", "chest-spike", "host-stall", "abort"
    spec: str  # as given: a --fault text, or the host's own ("host-stall:0.3@5")
    t_s: float  # the session time it begins
    harmful: bool | None  # must end in a protective stop (None: as the motion makes it)
    bound_s: float  # a harmful one: the stop's latest time after t_s
    phase: str  # where t_s was drawn: approach, go, lean, lift, lowering, stop
    where: str  # "link", "robot", "host" or "person"


@dataclass(frozen=True)
class Schedule:
    seed: int
    robot: RobotKind
    lower: bool
    injections: tuple[Injection, ...]
    lean_in_s: float = LEAN_IN_S  # the simulated person's (inf: never leans on)

    @property
    def harmful(self) -> tuple[Injection, ...]:
        return tuple(i for i in self.injections if i.harmful is True)

    @property
    def either(self) -> bool:
        """An injection whose harm the motion decides (an axis that stops following)."""
        return any(i.harmful is None for i in self.injections)

    def describe(self) -> str:
        what = "lowering" if self.lower else "lift"
        faults = ", ".join(f"{i.spec} ({i.phase})" for i in self.injections) or "no faults"
        return f"seed {self.seed}: {self.robot} {what}, lean-in {self.lean_in_s:g} s; {faults}"


def _at(rng: random.Random, phase: str, lean_in_s: float) -> float:
    """A moment of ``phase``: the approach runs before the leaning-on phase (which begins at
    -LEAN_PHASE_S); with the go given in advance, the holder holds at the chest just before
    it, where the go is asked; leaning on lasts about the person's lean-in time."""
    if phase == "approach":
        return round(rng.uniform(-LEAN_PHASE_S - 8.0, -LEAN_PHASE_S - 1.0), 3)
    if phase == "go":
        return round(rng.uniform(-LEAN_PHASE_S - 0.5, -LEAN_PHASE_S - 0.02), 3)
    if phase == "lean":
        span = min(lean_in_s, LEAN_PHASE_S - 0.5)
        return round(rng.uniform(-LEAN_PHASE_S + 0.02, -LEAN_PHASE_S + span), 3)
    return round(rng.uniform(0.2, DURATION_S - 0.5), 3)  # the lift or the lowering


def _one(rng: random.Random, robot: RobotKind, lower: bool, t_s: float, phase: str) -> Injection:
    kinds = ["chest-spike", "sensor-freeze", "axis-fault", "host-stall", "abort"]
    if robot is RobotKind.EMULATOR:
        kinds += ["drop", "corrupt", "reorder", "delay", "silence", "disconnect"]
    kind = rng.choice(kinds)
    at = f"@{t_s:g}"
    if kind in ("drop", "corrupt", "reorder"):
        # Three bands of the share of frames hit, each way. Light: benign. A round trip is
        # unanswered when either of its frames is hit: one light fault leaves at most 1 % of
        # them unanswered, §8's sound link, which breaks the budget (12 in 100) in fewer than
        # one transfer in 10^7; three at once, 3 %: 1.6 in 10^5 per window (Poisson, mean 3).
        # (A light band up to 2 % let two faults together leave 4.6 %, 10^-3 per window: a
        # link §8 calls failing, stopped on the budget as it may be; with the budget at 10,
        # seed 2255 of the first 10,000 draws, drop 1.1 % and corrupt 1.2 %.) Moderate
        # (2-10 %, §8's failing to broken links): either outcome is right, as the line's luck
        # breaks the budget or not. Heavy (most frames): harmful, past the budget at once.
        band = rng.random()
        if band < 0.5:
            share, harmful = round(rng.uniform(0.5, 0.9), 3), True
        elif band < 0.85:
            share, harmful = round(rng.uniform(0.0, LIGHT_SHARE), 4), False
        else:
            share, harmful = round(rng.uniform(0.02, 0.1), 3), None
        return Injection(kind, f"{kind}:{share:g}{at}", t_s, harmful, 0.5, phase, "link")
    if kind == "delay":
        long = rng.random() < 0.5
        s = round(rng.uniform(0.2, 0.5) if long else rng.uniform(0.0, 0.005), 4)
        return Injection(kind, f"delay:{s:g}{at}", t_s, long, 0.3, phase, "link")
    if kind in ("silence", "disconnect"):
        return Injection(kind, f"{kind}{at}", t_s, True, 0.2, phase, "link")
    if kind == "chest-spike":
        n = round(rng.uniform(600.0, 900.0))  # past any chest limit of the demo (about 400 N)
        return Injection(kind, f"chest-spike:{n}{at}", t_s, True, 2 * PERIOD_S, phase, "robot")
    if kind == "sensor-freeze":
        return Injection(kind, f"sensor-freeze{at}", t_s, True, STALE_BOUND_S, phase, "robot")
    if kind == "axis-fault":
        # The robot does not report it: the axis brakes and the monitor sees the tracking
        # error grow, as fast as the setpoint moves away. Neither outcome is wrong by itself:
        # the tracking invariant judges it (a stop within two periods of the error passing
        # its limit).
        axis = rng.choice(["x", "y", "alpha"])
        return Injection(kind, f"axis-fault:{axis}{at}", t_s, None, 0.0, phase, "robot")
    if kind == "host-stall":
        # Past 100 ms the robot's watchdog stops it, and the host finds the fault when it
        # wakes. The mock, in-process, has no watchdog: after a stall it follows again, and
        # whether the path's jump ahead trips the tracking limits is the motion's.
        long = rng.random() < 0.5
        s = round(rng.uniform(0.15, 0.4) if long else rng.uniform(0.0, 0.02), 3)
        harmful = long if robot is RobotKind.EMULATOR else (None if long else False)
        return Injection(kind, f"host-stall:{s:g}{at}", t_s, harmful, s + 0.2, phase, "host")
    return Injection("abort", f"abort{at}", t_s, True, 2 * PERIOD_S, phase, "host")


def draw(seed: int) -> Schedule:
    """The schedule of ``seed`` (the same every time)."""
    rng = random.Random(seed)
    robot = rng.choice([RobotKind.EMULATOR, RobotKind.MOCK])
    lower = rng.random() < 0.3
    # The person's lean-in time, 0.5-4 s; one in 20 never leans on: stopped by the phase's
    # bound (its last cycle before session time zero), nothing lifted.
    lean_in_s = math.inf if rng.random() < 0.05 else round(rng.uniform(0.5, 4.0), 2)
    injections: list[Injection] = []
    if rng.random() < 0.05:  # nobody in front of the holder: the approach's own stop
        injections.append(
            Injection("no-contact", "no-contact", -10.0, True, 30.0, "approach", "robot")
        )
    if math.isinf(lean_in_s):
        injections.append(
            Injection(
                "no-lean", "lean-in:never", -LEAN_PHASE_S, True, LEAN_PHASE_S, "lean", "person"
            )
        )
    for _ in range(rng.choice([0, 1, 1, 1, 2, 2, 3])):
        phase = rng.choice(["approach", "go", "lean", "transfer", "transfer", "transfer"])
        phase = ("lowering" if lower else "lift") if phase == "transfer" else phase
        injections.append(_one(rng, robot, lower, _at(rng, phase, lean_in_s), phase))
    first = min((i for i in injections if i.harmful is True), key=lambda i: i.t_s, default=None)
    if first is not None and rng.random() < 0.3:  # a second fault during the stop
        t = round(first.t_s + rng.uniform(0.0, 0.8), 3)
        injections.append(_one(rng, robot, lower, t, "stop"))
    return Schedule(seed, robot, lower, tuple(sorted(injections, key=lambda i: i.t_s)), lean_in_s)
