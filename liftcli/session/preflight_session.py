"""The session's pre-flight, before anything moves: the plan judged with this session's limits
(:func:`judge_plan`), then the robot (:func:`preflight`: the handshake and the first state
judged as ``robot check`` judges them, :func:`liftcli.session.preflight.judge_robot`; a fault
latched by an earlier lift cleared only on the operator's word; the tare, or the robot's zero
kept). A refusal raises :class:`~liftcli.errors.PreflightError` (exit 2, nothing recorded).
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

from liftcli.errors import LiftError, MessagePart, PreflightError, Remedy, Spell, render_parts
from liftcli.link.client import LinkRobot
from liftcli.robot.interface import Flag, Robot, RobotInfo, RobotState
from liftcli.session.approach_path import holder_clear
from liftcli.session.preflight import (
    FAULT_LATCHED,
    Problem,
    judge_lowering_start,
    judge_robot,
    over_approach_limits,
    refuse_unfit,
    resting_loads,
)
from liftcli.session.request import Confirm, GoQuestion, SessionRequest, put_question
from liftcli.session.signals import operator_abort
from liftcli.session.vocabulary import Speed

if TYPE_CHECKING:
    from liftcli.pipeline import Plan
    from liftcli.session.safety import SafetyLimits

PROMPT_POLL_S = 0.02  # a question asked outside the loop is polled this often


def judge_plan(
    req: SessionRequest, plan: Plan, spell: Spell | None = None
) -> tuple[SafetyLimits, list[str]]:
    """The plan's verdict with this session's limits: refuse (exit 2) before anything moves,
    or the limits to monitor and the warnings to record (their overrides spelled by ``spell``,
    the CLI's flags: a recording says what the operator was shown)."""
    from liftcli.robot.factory import SIMULATED_KINDS
    from liftcli.verdict import ProblemKind, judge

    verdict = judge(
        plan.trajectory,
        plan.robot,
        chest_limit_n=req.chest_limit_n,
        armpit_limit_n=req.armpit_limit_n,
        measured=plan.source.origin.startswith("file:"),
    )
    warnings = list(plan.warnings)
    allowed = req.allow_implausible and any(
        p.kind is ProblemKind.IMPLAUSIBLE for p in verdict.problems
    )
    for problem in verdict.problems:
        if problem.kind is ProblemKind.IMPLAUSIBLE and allowed:
            warnings.append(
                render_parts(
                    (f"{problem.message} (allowed with ", Remedy("allow_implausible"), ")"), spell
                )
            )
            continue
        if problem.kind in (ProblemKind.LEGS, ProblemKind.FORCES) and allowed:
            # The forecast follows a flexed knee; an implausible plan's statics do not, so
            # its forecast says nothing: the monitor alone watches this lift.
            warnings.append(f"{problem.message} (not checked ahead: implausible plan)")
            continue
        advice = problem.advice_parts
        if problem.kind is ProblemKind.IMPLAUSIBLE:
            advice += ("; ", Remedy("allow_implausible", text="{option} runs it anyway"))
        raise PreflightError(f"{problem.message}; ", *advice)
    if plan.source.in_training_range is False and req.robot_kind not in SIMULATED_KINDS:
        warnings.append(_extrapolation_allowed(req, plan, spell))
    return verdict.limits.for_rate(req.rate_hz), warnings


def _extrapolation_allowed(req: SessionRequest, plan: Plan, spell: Spell | None) -> str:
    """A real robot's lift of a person outside the force model's training cohort: refused,
    unless the operator allowed it; then the warning to record."""
    from liftcli.verdict import MEASURE_ADVICE

    if not req.allow_extrapolation:
        raise PreflightError(
            f"{plan.profile.id} is outside the force model's training cohort, so its comfort "
            f"forces are extrapolated ({'; '.join(plan.source.warnings)}); ",
            *MEASURE_ADVICE,
            "; ",
            Remedy(
                "allow_extrapolation", req.robot_kind, "{option} lifts on the {value} robot anyway"
            ),
        )
    allowed_with: tuple[MessagePart, ...] = (
        "comfort forces extrapolated (allowed with ",
        Remedy("allow_extrapolation"),
        ")",
    )
    return render_parts(allowed_with, spell)


@dataclass(frozen=True)
class Preflight:
    """What the pre-flight found: the handshake, the state the approach starts from, and
    whether the tare waits for the approach's retract (the holder started close enough to the
    person to be resting on them: a tare there would take their weight for zero), or whether
    the robot's zero from an earlier tare in this power cycle is kept instead; ``resting``: a
    lowering whose person rests on the holder at its start pose (a lift on this robot left
    them there): no approach, the zero kept, leaning on at once."""

    info: RobotInfo
    state: RobotState
    tare_pending: bool
    kept_zero: bool = False
    resting: bool = False


def preflight(
    robot: Robot, plan: Plan, req: SessionRequest, limits: SafetyLimits, ask: Confirm
) -> Preflight:
    """Before any motion: handshake, limits, the reported pose, a fault latched by an earlier
    lift (judged by :func:`liftcli.session.preflight.judge_robot`, as ``robot check`` judges),
    tare. Raises PreflightError."""
    info = robot.connect()
    state = robot.read_state()
    hello = robot.hello_ack if isinstance(robot, LinkRobot) else None
    fault = info.latched_fault or robot.fault_description()
    found = judge_robot(info, state, plan.robot, hello=hello, rate_hz=req.rate_hz, fault=fault)
    refuse_unfit(found)
    _check_reported(info, plan, req)
    latched = [pr for pr in found if pr.code == FAULT_LATCHED]
    if latched:
        clear_latched_fault(robot, plan, req, limits, fault, latched[0], ask)
        state = robot.read_state()
    start, _, _ = plan.trajectory.evaluate(0.0)
    start_pose = (float(start[0]), float(start[1]), float(start[2]))
    if not holder_clear(state.position(), start_pose, plan.robot.approach, info.axes):
        return _close_to_the_person(info, state, start_pose, plan)
    _refuse_a_load_away_from_the_person(state, plan)
    # Tare only with the holder clear of the person, with no fault latched by an earlier lift
    # (or the operator's word that no one is on the holder): a tare under load would blind the
    # force monitor by that load.
    robot.tare()
    state = robot.read_state()
    if not state.has(Flag.TARED):
        raise PreflightError("the force sensors are not tared")
    return Preflight(info, state, tare_pending=False)


def _refuse_a_load_away_from_the_person(state: RobotState, plan: Plan) -> None:
    """A holder clear of the lift's start pose that carries a load, read against the zero the
    robot took since it powered up (``TARED``): someone rests on it, such as the person on the
    saddle after a lift. A tare would take their weight for zero (the robot refuses one under
    load anyway), and the approach would move them. Untared readings carry the sensors'
    power-up bias: the robot's own tare judges those."""
    loads = resting_loads(state, plan.robot.approach)
    if not loads:
        return
    what = "lowering" if plan.trajectory.direction == "lower" else "lift"
    found = (
        f"the holder carries a load clear of the {what}'s start pose ({'; '.join(loads)}): "
        "someone rests on it; nothing was tared or moved; "
    )
    if plan.trajectory.direction == "lift":
        raise PreflightError(
            found,
            "if the person is on the saddle, put them down first (",
            Remedy("lower", True, "the same command with {option}", "a lowering"),
            "), else relieve the holder with the robot's own controls",
        )
    raise PreflightError(found, "relieve the holder with the robot's own controls")


def _close_to_the_person(
    info: RobotInfo, state: RobotState, start_pose: tuple[float, float, float], plan: Plan
) -> Preflight:
    """A holder that starts closer to the person than the approach's standoff: it may rest
    on the chest (a refused go leaves it there). Tared here, the person's weight would read
    as zero for the whole lift; the approach backs off first and tares at the standoff.
    Refused when it presses harder than the approach allows."""
    ap = plan.robot.approach
    if plan.trajectory.direction == "lower" and judge_lowering_start(
        state, start_pose, plan.trajectory.forces[0], ap
    ):
        # The person rests on the holder at the lowering's start pose, as the lift left
        # them: backing off would take away what they lean on. The zero is the robot's
        # (judge_lowering_start refuses a robot with none), and leaning on starts at once.
        return Preflight(info, state, tare_pending=False, kept_zero=True, resting=True)
    pressing = over_approach_limits(state, ap)
    if pressing:
        name, value, limit = pressing[0]
        raise PreflightError(
            f"the holder starts {(state.x_m - start_pose[0]) * 1000:+.0f} mm from the "
            f"lift's start pose, pressing with a {name} force of {value:.1f} N, above "
            f"the approach's limit {limit:g} N: nothing was tared or moved; relieve the "
            "person with the robot's own controls, then start the session again"
        )
    # A zero the robot took since it powered up (TARED: an earlier session's, taken with
    # the holder clear, as every tare of this host is) is kept: the holder may carry the
    # person now (a lowering right after a lift), and the robot refuses a tare under load.
    kept = state.has(Flag.TARED)
    return Preflight(info, state, tare_pending=not kept, kept_zero=kept)


def _check_reported(info: RobotInfo, plan: Plan, req: SessionRequest) -> None:
    """What the robot reports against what the session needs: a simulated robot for a
    simulated clock, and limits no tighter than the plan's."""
    from liftcli.mechanics.trajectory import limit_violations

    if req.speed is Speed.MAX and not info.simulated:
        raise PreflightError(
            Remedy("speed", "max", "{option} {value}"),
            f" needs a simulated robot; {info.kind} runs in real time",
        )
    reported = dataclasses.replace(plan.robot, x=info.axes[0], y=info.axes[1], alpha=info.axes[2])
    tighter = limit_violations(plan.trajectory, reported)
    if tighter:
        raise PreflightError(f"the robot reports tighter limits: {tighter[0].message()}")


def ask_and_wait(robot: Robot, ask: Confirm, question: GoQuestion) -> tuple[bool, str]:
    """A question asked before the session's loop runs (the clear-fault question): the link
    kept alive meanwhile, SIGTERM, SIGINT and a lost link withdraw it. (given, why not)."""
    with operator_abort() as abort, robot.waiting() as link_problem:
        prompt = put_question(ask, question)
        while True:
            given = prompt.answer()
            if given is not None:
                return given and not abort.reason, abort.reason or "not confirmed"
            why = abort.reason or link_problem()
            if why:
                prompt.withdraw(why)
                return False, why
            time.sleep(PROMPT_POLL_S)


def clear_latched_fault(
    robot: Robot,
    plan: Plan,
    req: SessionRequest,
    limits: SafetyLimits,
    fault: str,
    problem: Problem,
    ask: Confirm,
) -> None:
    """A fault latched before this session (an aborted lift): the person may still be on the
    holder, so nothing is tared or moved until the operator says the holder is clear."""
    what = fault or "a latched fault"
    question = GoQuestion(
        "clear-fault",
        plan.profile.id,
        plan.profile.height_mm,
        plan.profile.weight_kg,
        req.direction,
        plan.trajectory.duration_s,
        plan.verdict,
        limits,
        fault=what,
    )
    given, why = (False, "") if req.assume_go else ask_and_wait(robot, ask, question)
    if not given:
        raise PreflightError(
            *problem.parts,
            "; nothing was tared or moved"
            + (f" (the question was withdrawn: {why})" if why and why != "not confirmed" else ""),
        )
    try:
        robot.acknowledge_fault()  # the operator's word: ENABLE may clear this fault
        robot.enable()  # the only way out of a latched fault; no setpoint follows
        robot.disable()
    except LiftError as exc:
        raise PreflightError(f"the robot would not clear its fault: {exc}") from None
