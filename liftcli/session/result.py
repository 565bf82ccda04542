"""What a session gives back: its result (:class:`SessionResult`, with the approach's
:class:`ApproachReport` and the loop's :class:`LoopStats`), and what its observer (the CLI's
live display) sees each cycle (:class:`Snapshot`), the observer kept from ending a lift
(:class:`GuardedObserver`).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, Protocol

from liftcli.session.vocabulary import Outcome, TripCode

if TYPE_CHECKING:
    from liftcli.robot.interface import RobotState
    from liftcli.session.safety import SafetyLimits


@dataclass(frozen=True)
class ApproachReport:
    """How the approach went: its time, and the contact it ended with (None: it did not)."""

    from_pose: tuple[float, float, float]
    duration_s: float  # from its start to the end of the contact's settling
    contact_chest_n: float | None
    contact_error_m: float | None  # where contact came, in x, from the lift's start pose
    peak_chest_n: float
    outcome: TripCode | Literal["contact"]

    def to_dict(self) -> dict[str, Any]:
        return {
            "outcome": self.outcome,
            "from_mm_deg": [
                round(self.from_pose[0] * 1000, 1),
                round(self.from_pose[1] * 1000, 1),
                round(math.degrees(self.from_pose[2]), 2),
            ],
            "duration_s": round(self.duration_s, 3),
            "contact_chest_n": None
            if self.contact_chest_n is None
            else round(self.contact_chest_n, 2),
            "contact_error_mm": None
            if self.contact_error_m is None
            else round(self.contact_error_m * 1000, 2),
            "peak_chest_n": round(self.peak_chest_n, 2),
        }


@dataclass(frozen=True)
class Snapshot:
    """One cycle, as the live display sees it."""

    t_s: float
    duration_s: float
    phase: str
    state: RobotState
    limits: SafetyLimits
    predicted_chest_n: float
    alpha_offset_rad: float  # the compliant correction; nan under position control
    stopping: bool
    note: str = ""  # what the phase waits for, in words ("" for the lift: its own figures)


@dataclass(frozen=True)
class LoopStats:
    cycles: int
    period_mean_ms: float
    jitter_p99_ms: float
    jitter_max_ms: float
    overruns: int
    work_mean_ms: float
    work_max_ms: float
    clock: str  # "realtime" or "simulated"

    def to_metadata(self) -> dict[str, str]:
        return {
            "cycles": str(self.cycles),
            "period_mean_ms": f"{self.period_mean_ms:.6f}",
            "jitter_p99_ms": f"{self.jitter_p99_ms:.6f}",
            "jitter_max_ms": f"{self.jitter_max_ms:.6f}",
            "overruns": str(self.overruns),
            "work_mean_ms": f"{self.work_mean_ms:.6f}",
            "work_max_ms": f"{self.work_max_ms:.6f}",
            "clock": self.clock,
        }


@dataclass(frozen=True)
class SessionResult:
    outcome: Outcome  # completed, protective-stop or go-refused
    reason_code: TripCode | Literal[""]  # "" when completed
    reason: str
    stopped_at_s: float | None
    path: Path
    recording_ok: bool
    recording_problem: str
    recording_rebuilt: bool
    messages: int
    stats: LoopStats
    profile_id: str
    duration_s: float
    warnings: tuple[str, ...]
    direction: str = "lift"
    phase: str = "lift"  # where it ended: "approach", "go", "lean" or "lift"
    approach: ApproachReport | None = None
    go: str = ""  # "given", "refused", "withdrawn", "given in advance (--yes)", "not asked ..."
    compaction_failure: str = ""  # the finished file could not be compacted (it lacks the figure)

    def to_dict(self) -> dict[str, Any]:
        """The result as data (``session run --json``): stable keys, SI units in the names."""
        s = self.stats
        return {
            "outcome": self.outcome,
            "reason_code": self.reason_code,
            "reason": self.reason,
            "phase": self.phase,
            "stopped_at_s": self.stopped_at_s,
            "profile_id": self.profile_id,
            "direction": self.direction,
            "duration_s": self.duration_s,
            "path": str(self.path),
            "recording_ok": self.recording_ok,
            "recording_problem": self.recording_problem,
            "recording_rebuilt": self.recording_rebuilt,
            "messages": self.messages,
            "approach": None if self.approach is None else self.approach.to_dict(),
            "go": self.go,
            "compaction_failure": self.compaction_failure,
            "loop": dataclasses.asdict(s),
            "warnings": list(self.warnings),
        }

    @property
    def stop_message(self) -> str:
        rec = f"recorded to {self.path}"
        if self.recording_rebuilt:
            rec = f"recording rebuilt at {self.path}"
        if not self.recording_ok:
            rec = self.recording_problem
        if self.outcome is Outcome.GO_REFUSED:
            return f"{self.reason}; {rec}"
        where = "" if self.stopped_at_s is None else f" at t = {self.stopped_at_s:.2f} s"
        return f"protective stop{where}: {self.reason}; {rec}"


class Observer(Protocol):
    """What the CLI's display gets from the loop. ``render_cost_s`` is what a tick costs; the
    loop ticks only when the cycle has twice that left (at least DISPLAY_BUDGET_S)."""

    @property
    def render_cost_s(self) -> float: ...

    def event(self, t_s: float, level: str, text: str) -> None: ...

    def tick(self, snapshot: Snapshot) -> None: ...


class NullObserver:
    render_cost_s = 0.0

    def event(self, t_s: float, level: str, text: str) -> None:
        pass

    def tick(self, snapshot: Snapshot) -> None:
        pass


class GuardedObserver:
    """The display, kept from ending a lift: a closed pipe, a full stdout, a closed terminal or
    any other failure of the observer switches the display off, and the lift goes on with its
    monitor and recording (``docs/sessions.md``: a person in the air is safer carried on to
    the end than stopped because a terminal went away; Ctrl-C and SIGHUP still stop it).
    ``failure`` says what happened, for the recording."""

    def __init__(self, inner: Observer) -> None:
        self.inner: Observer | None = inner
        self.failure: str | None = None

    @property
    def render_cost_s(self) -> float:
        return self.inner.render_cost_s if self.inner else 0.0

    def _failed(self, exc: BaseException) -> None:
        self.inner = None
        self.failure = f"the display failed ({type(exc).__name__}: {exc}); the lift went on"

    def event(self, t_s: float, level: str, text: str) -> None:
        if self.inner is not None:
            try:
                self.inner.event(t_s, level, text)
            except Exception as exc:
                self._failed(exc)

    def tick(self, snapshot: Snapshot) -> None:
        if self.inner is not None:
            try:
                self.inner.tick(snapshot)
            except Exception as exc:
                self._failed(exc)
