"""The session's end: its end record, the recording finished, and its result."""

from __future__ import annotations

import json
from typing import TYPE_CHECKING, Literal

from liftcli.session.metadata import loop_stats
from liftcli.session.result import SessionResult
from liftcli.session.vocabulary import Outcome, TripCode

if TYPE_CHECKING:
    from liftcli.session.runner import _Loop
    from liftcli.session.safety import Trip


def finish(
    loop: _Loop,
    trip: Trip | None,
    stopped_at: float | None,
    go_refused: str | None,
    warnings: list[str],
) -> SessionResult:
    """The session's end record, the recording finished, and the result."""
    stats = loop_stats(loop.periods, loop.work, loop.period_ns, loop.overruns, loop.clock.kind)
    outcome, code, reason = _outcome(loop, trip, go_refused)
    end = {
        "outcome": outcome.value,
        "reason_code": str(code),
        "reason": reason,
        "stopped_at_s": "" if stopped_at is None else f"{stopped_at:.3f}",
        **_phases_metadata(loop),
        **stats.to_metadata(),
        **loop.robot.session_metadata(),
    }
    if loop.rec.failure:
        end["recording_failure"] = loop.rec.failure
    loop.event(
        loop.k * loop.period_ns,
        "info" if outcome is Outcome.COMPLETED else "error",
        f"end: {outcome}" + ("" if outcome is Outcome.COMPLETED else f" ({reason})"),
    )
    report = loop.rec.finish(end)
    if report.compaction_failure:
        warnings = [*warnings, report.compaction_failure]
    return SessionResult(
        outcome=outcome,
        reason_code=code,
        reason=reason,
        stopped_at_s=stopped_at,
        path=report.path,
        recording_ok=report.ok,
        recording_problem=report.problem,
        recording_rebuilt=report.rebuilt,
        messages=report.messages,
        stats=stats,
        profile_id=loop.plan.profile.id,
        duration_s=loop.duration_s,
        warnings=tuple(warnings),
        direction=loop.direction,
        phase=loop.ended_in,
        approach=loop.approach_report,
        go=loop.go,
        compaction_failure=report.compaction_failure,
    )


def _outcome(
    loop: _Loop, trip: Trip | None, go_refused: str | None
) -> tuple[Outcome, TripCode | Literal[""], str]:
    """The session's outcome, its reason's code and its words."""
    if go_refused is not None:
        return Outcome.GO_REFUSED, TripCode.GO_REFUSED, go_refused
    if trip is not None:
        return Outcome.PROTECTIVE_STOP, trip.code, trip.message
    return Outcome.COMPLETED, "", f"{loop.what()} complete"


def _phases_metadata(loop: _Loop) -> dict[str, str]:
    """What the end record says of the phases: where the session ended, the go, how long the
    go's wait, leaning on and sitting back took (each only when it happened), the approach."""
    took = {"go_wait_s": loop.go_wait_s, "lean_s": loop.lean_s, "sit_back_s": loop.sit_back_s}
    return {
        "ended_in": loop.ended_in,
        "go": loop.go,
        **{key: f"{s:.3f}" for key, s in took.items() if s is not None},
        "approach": json.dumps(loop.approach_report.to_dict() if loop.approach_report else None),
    }
