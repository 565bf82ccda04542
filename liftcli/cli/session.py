"""``liftcli session``: run a lift against a robot, watch it live, record it."""

from __future__ import annotations

import contextlib
import math
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from liftcli.cli import flags
from liftcli.cli.common import (
    DurationOption,
    ForcesOption,
    ModelOption,
    ProfileIdArgument,
    ProfilesDirOption,
    RobotConfigOption,
    fault_option,
    forces_choice,
    out_console,
    say,
    silence,
    warn,
)
from liftcli.defaults import DEFAULT_RATE_HZ, PAPER_DURATION_S
from liftcli.robot.faults import fault_kinds_help
from liftcli.robot.kinds import RobotKind
from liftcli.session.vocabulary import ControlMode, Outcome, Speed

if TYPE_CHECKING:
    from liftcli.comfort.records import Lean, Want
    from liftcli.session.request import GoQuestion, SessionRequest
    from liftcli.session.result import SessionResult, Snapshot

app = typer.Typer(help="Lift sessions: run a lift, watch it, record it.", no_args_is_help=True)

STATUS_INTERVAL_S = 1.0  # plain-line status every second of session time
RENDER_INTERVAL_S = 0.05  # live panel: at most 20 renders per second of wall time
KEY_WAIT_S = 0.001  # each look at the go's key waits this long for it (a cycle is 10 ms)


ROBOT_HELP = (
    "Robot to drive: mock (the simulated robot, in-process: no --port, no operator's go), "
    "link (a robot over the hardware link at --port, a real one or `liftcli robot emulate`; "
    "asks the operator's go before the lift) or emulator (the emulator in-process over the "
    "link's protocol: on a simulated 921600-baud line at --speed max, on loopback TCP in real "
    "time; asks the go as link does)."
)


# session run's longer options. The robot, and how it is driven:
RobotKindOption = Annotated[
    RobotKind,
    typer.Option("--robot", help=ROBOT_HELP, show_default=False, case_sensitive=False),
]
PortOption = Annotated[
    str | None,
    typer.Option(
        "--port",
        help="A hardware robot's link: serial device, DEVICE@BAUD or socket://HOST:PORT "
        "(the mock takes none).",
        show_default=False,
    ),
]
SpeedOption = Annotated[
    Speed,
    typer.Option(
        "--speed",
        help="realtime: paced by the clock; max: unpaced on a simulated clock (mock and "
        "emulator only).",
    ),
]
FaultOption = Annotated[
    list[str] | None,
    fault_option(
        f"Inject a fault (mock, emulator; repeatable): {fault_kinds_help()}; from T_S session "
        "seconds (default 0, the lift's start; negative: in the approach; io-error from 0 "
        "on; no-contact and early-contact take no @T_S)."
    ),
]
LeanInOption = Annotated[
    str | None,
    typer.Option(
        "--lean-in",
        help="SECONDS or never: how long the simulated person (mock, emulator) takes to "
        "lean onto the holder after the go (default 1.5 s). The session waits for them.",
        show_default=False,
    ),
]
YesOption = Annotated[
    bool,
    typer.Option(
        "--yes",
        help="Give the operator's go in advance (--robot link: scripted runs, CI). Never "
        "clears a fault latched by an earlier lift.",
    ),
]
# the lift and its limits:
ControlOption = Annotated[
    ControlMode,
    typer.Option(
        "--control",
        help="Follow the reference, or comply with the chest "
        "force (bounded holder-angle correction).",
    ),
]
LowerOption = Annotated[
    bool,
    typer.Option(
        "--lower",
        help="Put the person down: the reverse transfer, from the saddle back to the seat "
        "or bed (same model, limits, monitor and recording).",
    ),
]
ChestLimitOption = Annotated[
    float | None,
    typer.Option(
        "--chest-limit",
        help="Chest force limit in N (default: 1.5 x the largest predicted chest force).",
        show_default=False,
    ),
]
ArmpitLimitOption = Annotated[
    float | None,
    typer.Option(
        "--armpit-limit",
        help="Armpit force limit in N (default: "
        "the larger of 1.5 x and +30 N over the largest predicted).",
        show_default=False,
    ),
]
AllowImplausibleOption = Annotated[
    bool,
    typer.Option(
        "--allow-implausible",
        help="Run even if a keyframe's statics "
        "posture is outside human joint ranges (recorded as a warning).",
    ),
]
AllowExtrapolationOption = Annotated[
    bool,
    typer.Option(
        "--allow-extrapolation",
        help="Lift on a real robot (--robot link) even if the person is outside the force "
        "model's training ranges (recorded as a warning).",
    ),
]
# what it writes:
OutOption = Annotated[
    Path | None,
    typer.Option(
        "--out",
        help="Recording path (.mcap; default "
        "logs/ID/<UTC time>-<session id>.mcap). Never overwritten.",
        show_default=False,
    ),
]
JsonResultOption = Annotated[
    bool,
    typer.Option(
        "--json",
        help="Print the result as one JSON object on stdout (outcome, stop code and "
        "reason, recording path, approach and loop figures); events are not printed.",
    ),
]


@app.command("run", short_help="Run a whole transfer for a profile and record it.")
def run(
    profile_id: ProfileIdArgument,
    robot: RobotKindOption,
    port: PortOption = None,
    forces: ForcesOption = None,
    model: ModelOption = None,
    duration: DurationOption = PAPER_DURATION_S,
    rate: Annotated[
        float, typer.Option("--rate", help="Control loop rate in Hz.")
    ] = DEFAULT_RATE_HZ,
    control: ControlOption = ControlMode.POSITION,
    speed: SpeedOption = Speed.REALTIME,
    fault: FaultOption = None,
    out: OutOption = None,
    quiet: Annotated[
        bool, typer.Option("--quiet", help="Plain lines: events and the result only.")
    ] = False,
    allow_implausible: AllowImplausibleOption = False,
    allow_extrapolation: AllowExtrapolationOption = False,
    chest_limit: ChestLimitOption = None,
    armpit_limit: ArmpitLimitOption = None,
    seed: Annotated[int, typer.Option("--seed", help="Seed of the mock's sensor noise.")] = 0,
    lean_in: LeanInOption = None,
    lower: LowerOption = False,
    yes: YesOption = False,
    json_out: JsonResultOption = False,
    profiles_dir: ProfilesDirOption = None,
    robot_config: RobotConfigOption = None,
) -> None:
    """Run a lift for a profile against a robot and record it: the approach to the chest, on a
    real robot the operator's go, then the lift (exit 3 on a protective stop or a refused go).
    """
    from liftcli.errors import ProtectiveStop
    from liftcli.robot.person import parse_lean_in
    from liftcli.session.request import SessionRequest

    robot_faults, link_faults = _split_faults(robot, tuple(fault or ()))
    lean_in_s = None if lean_in is None else parse_lean_in(lean_in)
    _check_arguments(robot, port, robot_faults, yes, speed, lean_in_s)  # bad input first
    forces_path, model_forces = forces_choice(forces)
    request = SessionRequest(
        profile_id=profile_id,
        robot_kind=robot,
        link=port,
        forces_path=forces_path,
        model_forces=model_forces,
        model_path=model,
        profiles_folder=profiles_dir,
        robot_config=robot_config,
        duration_s=duration,
        rate_hz=rate,
        control=control,
        speed=speed,
        faults=robot_faults,
        link_faults=link_faults,
        out=out,
        allow_implausible=allow_implausible,
        allow_extrapolation=allow_extrapolation,
        seed=seed,
        chest_limit_n=chest_limit,
        armpit_limit_n=armpit_limit,
        lower=lower,
        assume_go=yes,
        lean_in_s=lean_in_s,
    )
    result = _run_displayed(request, quiet=quiet, json_out=json_out)
    _print_result(result, json_out=json_out)
    if comfort_is_asked(result, json_out=json_out):
        ask_comfort(result, profiles_dir)
    if result.outcome != Outcome.COMPLETED:
        raise ProtectiveStop(result.stop_message)


def _print_result(result: SessionResult, *, json_out: bool) -> None:
    """The result on stdout, as JSON or as lines, after the warning of a recording left
    uncompacted (it is whole, only not compacted). A closed pipe or a full stdout loses the
    result's lines, never the session's exit code."""
    if result.compaction_failure:
        warn(result.compaction_failure)
    try:
        if json_out:
            import json

            typer.echo(json.dumps(result.to_dict(), indent=2))
        else:
            render_result(result)
    except OSError:
        silence(sys.stdout)


def _split_faults(
    robot: RobotKind, faults: tuple[str, ...]
) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """(the robot's faults, the link's): the emulator in this process takes the link's too
    (drop, corrupt, delay, reorder, silence, disconnect, slow-tare), as ``robot emulate`` does."""
    if robot is not RobotKind.EMULATOR:
        return faults, ()
    from liftcli.link.emulator import LINK_FAULT_KINDS

    def kind(text: str) -> str:
        return text.split("@")[0].split(":")[0].strip().lower()

    return (
        tuple(f for f in faults if kind(f) not in LINK_FAULT_KINDS),
        tuple(f for f in faults if kind(f) in LINK_FAULT_KINDS),
    )


def _check_arguments(
    robot: RobotKind,
    port: str | None,
    faults: tuple[str, ...],
    yes: bool,
    speed: Speed,
    lean_in_s: float | None = None,
) -> None:
    """Refuse a bad combination of options before any work: a robot that cannot take them, a
    go that cannot be asked."""
    from liftcli.errors import InputError
    from liftcli.robot.factory import check_robot_arguments

    check_robot_arguments(robot, port, faults, lean_in_s)
    from liftcli.robot.factory import GO_KINDS

    if robot in GO_KINDS and not yes and not person_at_terminal():
        raise InputError(
            f"--robot {robot} asks the operator's go before the lift, on stderr, and stdin or "
            "stderr is not a terminal: run it from a terminal (stdout may go to a pipe or a "
            "file), or give the go in advance with --yes"
        )
    if robot is RobotKind.EMULATOR and not yes and speed is Speed.MAX:
        raise InputError(
            f"--speed max runs the {robot} robot's transfer in simulated time, where nobody can "
            "be asked the operator's go in time: give it in advance with --yes, or run at "
            "--speed realtime"
        )


def _run_displayed(request: SessionRequest, *, quiet: bool, json_out: bool) -> SessionResult:
    """The session, shown live on a terminal or as plain lines (none with ``--json``)."""
    from liftcli.session.runner import run_session

    live = not quiet and not json_out and out_console().is_terminal
    display: _LiveDisplay | _PlainDisplay = (
        _LiveDisplay("lowering" if request.lower else "lift")
        if live
        else _PlainDisplay(quiet, silent=json_out)
    )
    # The display never decides a lift's outcome: a closed pipe or a full stdout switches it
    # off (the runner guards it during the lift; here its set-up, tear-down and the result).
    _shown(display.__enter__)
    try:
        return run_session(request, display, confirm=_Confirm(display), spell=flags.flag)
    finally:
        _shown(lambda: display.__exit__(None, None, None))


def person_at_terminal() -> bool:
    """Whether a person can see and answer a question here (tests replace this): the
    questions go to stderr and the answers come from stdin, so both must be terminals. A
    question on a stderr sent to a file would wait for an answer nobody was asked for."""
    import sys

    try:
        return sys.stdin.isatty() and sys.stderr.isatty()
    except (AttributeError, ValueError):
        return False


class _Confirm:
    """The operator's go at the terminal: the question on stderr (stdout stays the session's
    output), one key: Enter is the go, any other key or Ctrl-C refuses it; a question that
    cannot be shown (stderr closed) is a refused go. The key is read on a thread while the
    session watches the robot; the session may withdraw the question (a fault, the link lost,
    SIGTERM), which ends the read at once and says why."""

    def __init__(self, display: _LiveDisplay | _PlainDisplay) -> None:
        self.display = display

    def __call__(self, question: GoQuestion) -> _KeyPrompt | bool:
        _shown(self.display.pause)
        try:
            for line in go_lines(question):
                typer.echo(line, err=True)
        except OSError:
            silence(sys.stderr)
            _shown(self.display.resume)
            return False
        return _KeyPrompt(self.display)


class _KeyPrompt:
    """One key, read on a thread (:func:`read_key`) until it comes or the question is withdrawn."""

    def __init__(self, display: _LiveDisplay | _PlainDisplay) -> None:
        import threading

        self.display = display
        self._key: str | None = None
        self._done = threading.Event()
        self._stop = threading.Event()
        self._closed = False
        self._thread = threading.Thread(target=self._read, name="liftcli-go-key", daemon=True)
        self._thread.start()

    def _read(self) -> None:
        try:
            self._key = read_key(self._stop)
        except (KeyboardInterrupt, EOFError, OSError, ValueError):
            self._key = ""  # Ctrl-C in a raw terminal, stdin gone: no go
        finally:
            self._done.set()

    def answer(self) -> bool | None:
        # A moment's wait for the key: a person answers in real time, and a session on the
        # simulated clock would otherwise spend the go's whole time budget in a blink.
        if not self._done.wait(KEY_WAIT_S):
            return None
        given = self._key in ("\r", "\n")
        self._close("")
        return given

    def withdraw(self, reason: str) -> None:
        self._stop.set()
        # The reader restores the terminal's mode as it ends (within its 50 ms poll).
        self._thread.join(timeout=0.5)
        self._close(f"The go is withdrawn: {reason}. Nothing moves.")

    def _close(self, line: str) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            typer.echo(line, err=True)
        except OSError:
            silence(sys.stderr)
        _shown(self.display.resume)


def read_key(stop: Any) -> str | None:
    """One key from the terminal, or None once ``stop`` (a threading.Event) is set. On a real
    terminal: cbreak mode (Ctrl-C stays a signal, which the session turns into a withdrawal)
    and a select() that looks at ``stop`` every 50 ms. Elsewhere (tests' stand-in streams):
    click's getchar, which cannot be withdrawn, on its daemon thread."""
    import os
    import select

    try:
        fd = sys.stdin.fileno()
        tty = os.isatty(fd)
    except (AttributeError, OSError, ValueError):
        tty = False
    if not tty:
        return typer.getchar()
    import termios
    import tty as ttymode

    saved = termios.tcgetattr(fd)
    try:
        ttymode.setcbreak(fd, termios.TCSANOW)
        while not stop.is_set():
            ready, _, _ = select.select([fd], [], [], 0.05)
            if ready:
                data = os.read(fd, 32)
                if not data:
                    return ""  # end of input: no go
                return data.decode(errors="replace")[:1]
        return None
    finally:
        termios.tcsetattr(fd, termios.TCSADRAIN, saved)


def _shown(step: Any) -> None:
    """A step of the display; a closed pipe or a full stdout switches the display off, never
    the session."""
    try:
        step()
    except OSError:
        silence(sys.stdout)


def go_lines(q: GoQuestion) -> list[str]:
    """The question, as the technician reads it."""
    what = "LOWERING" if q.direction == "lower" else "LIFT"
    if q.kind == "clear-fault":
        return [
            f"The robot reports a fault latched by an earlier lift: {q.fault}.",
            "The person may still be on the holder. Nothing is tared or moved until you check.",
            "Make sure no one is on the holder, then press Enter to clear the fault "
            "(any other key stops).",
        ]
    lim = q.limits
    contact = "" if q.contact_chest_n is None else f"; contact {q.contact_chest_n:.1f} N"
    return [
        f"{what} of {q.profile_id} ({q.height_mm:g} mm, {q.weight_kg:g} kg), "
        f"{q.duration_s:g} s{contact}",
        f"plan: {q.verdict.summary(flags.flag)}",
        f"limits: chest {lim.chest_n:.0f} N (floor {lim.chest_floor_n:.0f} N), armpit "
        f"{lim.armpit_n:.0f} N, tracking {lim.tracking_m * 1000:.0f} mm / "
        f"{math.degrees(lim.tracking_rad):.1f} deg",
        "Press Enter to start; any other key or Ctrl-C stops without moving"
        + (f" (the question stands for {q.expires_s:g} s)." if q.expires_s else "."),
    ]


def render_result(result: SessionResult) -> None:
    s = result.stats
    what = "lowering" if result.direction == "lower" else "lift"
    a = result.approach
    if a is not None and a.contact_chest_n is not None and a.duration_s == 0.0:
        # a lowering from rest (docs/sessions.md "Where a lowering starts"): nothing moved
        say(f"no approach: the person rested on the holder at {a.contact_chest_n:.1f} N")
    elif a is not None and a.contact_chest_n is not None:
        say(
            f"approach: done in {a.duration_s:.2f} s, in contact: chest "
            f"{a.contact_chest_n:.1f} N once the contact had settled, "
            f"{(a.contact_error_m or 0.0) * 1000:+.1f} mm from the start pose in x"
        )
    if result.outcome == Outcome.COMPLETED:
        say(
            f"completed: {result.profile_id}, {result.duration_s:g} s {what}; "
            f"recorded {result.messages} messages to {result.path}"
        )
    else:
        if result.outcome == Outcome.GO_REFUSED:
            say(f"not started: {result.reason}")
        else:
            say(f"protective stop at t = {result.stopped_at_s:.2f} s: {result.reason}")
        if result.recording_ok:
            say(
                f"recorded {result.messages} messages to {result.path}"
                + (" (rebuilt after the I/O error)" if result.recording_rebuilt else "")
            )
    say(
        f"loop ({s.clock} clock): {s.cycles} cycles, period {s.period_mean_ms:.3f} ms mean, "
        f"jitter p99 {s.jitter_p99_ms:.3f} ms, max {s.jitter_max_ms:.3f} ms, "
        f"{s.overruns} overruns; work {s.work_mean_ms:.3f} ms mean"
    )


# -- after the lift: the person's comfort (docs/comfort.md, "The questions and the scale") -------


def comfort_is_asked(result: SessionResult, *, json_out: bool) -> bool:
    """Whether the person's comfort is asked after this session: a lift or a lowering that
    completed, with its recording whole, and a person at the terminal (stdin and stderr
    terminals, and not --json, whose output is a program's). Not after a protective stop:
    the person may still be on the holder and has the technician's whole attention; the lift
    is rated later, if at all, with 'liftcli review rate' (a stopped lift was not felt to its
    end)."""
    return (
        result.outcome == Outcome.COMPLETED
        and result.recording_ok
        and not json_out
        and person_at_terminal()
    )


class _NoAnswer(Exception):
    """The questions were left (Ctrl-C, the end of input): nothing is recorded."""


def ask_comfort(result: SessionResult, profiles_folder: Path | None) -> None:
    """Ask the person's comfort at the terminal and append it to their comfort log, tied to
    the finished recording. The questions and the answers go to stderr (stdout stays the
    session's result). A log that cannot take the rating is said before any question is
    asked; a rating that could not be written is said with the command that records it."""
    from liftcli.cli.review import rate_command, rated_lines, sidecar_lines
    from liftcli.comfort.records import ComfortLog, Rating, default_operator, recording_ref
    from liftcli.errors import LiftError

    later = rate_command(result.path, profiles_folder=profiles_folder)
    try:
        log = ComfortLog(profiles_folder, result.profile_id)
        log.entries()  # a damaged log: said now, not after the person has answered
        ref = recording_ref(result.path)
    except LiftError as exc:
        warn(f"the person's comfort is not asked: {flags.message(exc)}")
        return
    try:
        with _signals_end_the_questions():
            answers = comfort_answers(result.direction, result.profile_id)
        if answers is None:
            _say(f"comfort: nothing recorded (every question skipped); rate it later: {later}")
            return
        overall, chest, armpit, lean = answers
        rating = Rating(ref, overall, chest, armpit, lean=lean)
        try:
            entry = log.rate(rating, by=default_operator())
        except LiftError as exc:
            warn(
                f"the comfort rating was not recorded: {flags.message(exc)}; record it with: "
                + rate_command(result.path, rating, profiles_folder=profiles_folder)
            )
            return
        for line in [*rated_lines(entry, log.path), *sidecar_lines(result.path, profiles_folder)]:
            _say(line)
    except (_NoAnswer, KeyboardInterrupt):  # Ctrl-C, SIGTERM or SIGHUP between two reads too
        _say(f"\ncomfort: not recorded (no answer); rate it later: {later}")
    except OSError:  # stderr closed: the questions cannot be shown
        silence(sys.stderr)


@contextlib.contextmanager
def _signals_end_the_questions() -> Iterator[None]:
    """While the person's comfort is asked, SIGTERM and SIGHUP (the terminal closing) end the
    questions as Ctrl-C does: nothing is recorded, the command to rate the lift later is said,
    and the session's own exit code stands (the lift is over; only the questions are cut)."""
    import signal

    def interrupt(signum: int, frame: object) -> None:
        raise KeyboardInterrupt

    before = {}
    for sig in (signal.SIGTERM, signal.SIGHUP):
        with contextlib.suppress(ValueError):  # not the main thread: the signals stay as they are
            before[sig] = signal.signal(sig, interrupt)
    try:
        yield
    finally:
        for sig, handler in before.items():
            signal.signal(sig, handler)


def comfort_answers(
    direction: str, profile_id: str
) -> tuple[int | None, dict[str, Want], dict[str, Want], Lean] | None:
    """The questions, one line each; Enter gives the answer each names in brackets (the
    overall: not given; the leaning on: right; the parts: right throughout). None when every
    one was answered with Enter: nothing was said."""
    from liftcli.comfort.phases import PHASES

    what = "lowering" if direction == "lower" else "lift"
    names = phase_words(direction)
    order = PHASES[::-1] if direction == "lower" else PHASES  # as the person went through them
    _say(
        f"How did the {what} feel to {profile_id}? Ask them. Enter gives the answer in "
        "brackets; Ctrl-C records nothing."
    )
    overall = _ask(
        "  Overall, from 0 (worst imaginable) to 10 (could not be better)? (Enter: not given): ",
        _overall,
    )
    # as the person went through it: the leaning on came first, before the lift moved
    lean: Lean | None = _ask(
        f"  Leaning on, before the {what}: r rushed (the {what} began before they were "
        "ready), w kept waiting (on the holder longer than they needed)? (r/w; Enter: "
        "right): ",
        _lean,
    )
    _say(f"  The {what}'s parts:")
    for p in order:
        _say(f"    {PHASES.index(p) + 1} {p} {names[p]}")
    wants: list[dict[str, Want]] = []
    for where in ("chest", "armpits"):
        picked = _ask(
            f"  {where.capitalize()}: where was the force not right? "
            "(2 or C1-C2,C3-C4; all; Enter: right throughout): ",
            _phases_named,
        )
        found: dict[str, Want] = {}
        picked = picked or {}
        for phase in (p for p in order if p in picked):  # as the person went through them
            want = picked[phase]
            if want is None:
                want = _ask(
                    f"    {phase} {names[phase]}: less or more force on the {where}? "
                    "(l/m; Enter: neither, the part dropped): ",
                    _want,
                )
            if want is not None:
                found[phase] = want
        wants.append({p: found[p] for p in PHASES if p in found})
    if overall is None and not wants[0] and not wants[1] and lean is None:
        return None
    return overall, wants[0], wants[1], "right" if lean is None else lean


def phase_words(direction: str) -> dict[str, str]:
    """Each phase (``C0-C1`` ...) in the words of the session's events: a lowering passes
    through the same postures the other way (C3-C4 first: lifting off the saddle)."""
    from liftcli.comfort.phases import PHASE_NAMES, PHASES
    from liftcli.session.lift import LOWER_PHASES

    if direction != "lower":
        return dict(PHASE_NAMES)
    # LOWER_PHASES runs in time: "lifting off the saddle (C4-C3)" is the lift's C3-C4
    return {PHASES[-1 - i]: text.rsplit(" (", 1)[0] for i, text in enumerate(LOWER_PHASES)}


def _say(line: str) -> None:
    from liftcli.cli.common import fold_for_stderr

    typer.echo(fold_for_stderr(line), err=True)


def _ask(prompt: str, parse: Any) -> Any:
    """One line from the person at the terminal, parsed; a line that does not parse is said
    why and asked again. Enter (an empty line) is None: the answer the prompt names."""
    from liftcli.cli.common import fold_for_stderr
    from liftcli.errors import InputError

    while True:
        typer.echo(fold_for_stderr(prompt), err=True, nl=False)
        try:
            line = sys.stdin.readline()
        except KeyboardInterrupt:
            raise _NoAnswer from None
        if not line:
            raise _NoAnswer  # the end of input: no one is answering
        text = line.strip()
        if not text:
            return None
        try:
            return parse(text)
        except InputError as exc:
            _say(f"    {exc}; again, or Enter for the answer in brackets")


def _overall(text: str) -> int:
    from liftcli.errors import InputError

    if not text.isdigit() or not 0 <= int(text) <= 10:
        raise InputError(f"{text!r} is not a whole number from 0 to 10")
    return int(text)


def _lean(text: str) -> Lean:
    from liftcli.errors import InputError

    word = text.lower()
    if word in ("r", "rushed"):
        return "rushed"
    if word in ("w", "waited", "kept waiting"):
        return "waited"
    if word in ("ok", "right"):
        return "right"
    raise InputError(f"{text!r} is neither rushed (r) nor kept waiting (w)")


def _want(text: str) -> Want:
    from liftcli.errors import InputError

    word = text.lower()
    if word in ("l", "less", "-"):
        return "less"
    if word in ("m", "more", "+"):
        return "more"
    raise InputError(f"{text!r} is neither less (l) nor more (m)")


def _phases_named(text: str) -> dict[str, Want | None]:
    """``"2"``, ``"c1-c2, 4"``, ``"all"``, ``"2=less 4=more"`` -> the phases named, each with
    its want when given with it (None: asked next). A number is the phase's (1 = C0-C1); a
    lowering's phase may be named either way round (C4-C3 is C3-C4)."""
    from liftcli.comfort.phases import PHASES, phase_named
    from liftcli.errors import InputError

    found: dict[str, Want | None] = {}
    for item in text.replace(",", " ").split():
        name, sep, want_text = item.partition("=")
        want = _want(want_text) if sep else None
        key = name.upper()
        if key == "ALL":
            phases: tuple[str, ...] = PHASES
        elif key.isdigit() and 1 <= int(key) <= len(PHASES):
            phases = (PHASES[int(key) - 1],)
        elif (named := phase_named(key)) is not None:
            phases = (named,)  # C4-C3, as a lowering runs it, is C3-C4
        else:
            raise InputError(f"{name!r} is not a part: 1-{len(PHASES)}, {', '.join(PHASES)} or all")
        for phase in phases:
            if phase in found:
                raise InputError(f"{phase} is named twice")
            found[phase] = want
    return {p: found[p] for p in PHASES if p in found}


def _newtons(value: float) -> str:
    """A force in whole newtons as a line shows it: never "-0" (a reading of -0.3 N is 0 N),
    and "nan" for a reading that is not a number (the monitor stops on it)."""
    return f"{round(value):d}" if math.isfinite(value) else "nan"


def _force_line(snap: Snapshot) -> str:
    st = snap.state
    return (
        f"chest {_newtons(st.chest_n)} N (limit {snap.limits.chest_n:.0f}), "
        f"armpit {_newtons(st.armpit_n)} N (limit {snap.limits.armpit_n:.0f}), "
        f"foot x {_newtons(st.foot_x_n)} N, y {_newtons(st.foot_y_n)} N"
    )


class _PlainDisplay:
    """Without a terminal, or with --quiet: one line per event (and per second of lift)."""

    render_cost_s = 0.0  # a line of text: nothing to budget for

    def __init__(self, quiet: bool, silent: bool = False) -> None:
        self.quiet = quiet or silent
        self.silent = silent  # --json: stdout is the result's; warnings still go to stderr
        self._next_status = -math.inf

    def __enter__(self) -> _PlainDisplay:
        return self

    def __exit__(self, *exc: object) -> None:
        pass

    def pause(self) -> None:
        """Before the operator's go: each line is already out."""

    def resume(self) -> None:
        """After the go: nothing to redraw."""

    def event(self, t_s: float, level: str, text: str) -> None:
        if level == "warning":
            warn(text)
        elif not self.silent:
            typer.echo(f"[{t_s:7.2f} s] {text}")

    def tick(self, snap: Snapshot) -> None:
        if self.quiet or snap.t_s < self._next_status:
            return
        self._next_status = math.floor(snap.t_s / STATUS_INTERVAL_S + 1) * STATUS_INTERVAL_S
        progress = min(1.0, max(0.0, snap.t_s / snap.duration_s))
        state = "stopping" if snap.stopping else snap.phase
        typer.echo(f"[{snap.t_s:7.2f} s] {progress:4.0%} {state}: {_force_line(snap)}")


class _LiveDisplay:
    """A rich panel: phase, progress, the four forces against their limits, elapsed time.

    Rendered from the control loop when there is time left in the cycle (never from a
    second thread, whose hold on the GIL would cost the loop its timing)."""

    def __init__(self, what: str = "lift") -> None:
        from rich.live import Live

        self.what = what  # "lift" or "lowering": what the panel names
        self._live = Live(console=out_console(), auto_refresh=False, transient=False)
        self._last = -math.inf
        self._events: list[tuple[str, str]] = []
        self.render_cost_s = 0.002

    def __enter__(self) -> _LiveDisplay:
        from rich.text import Text

        self._live.__enter__()
        # The first render pays for rich's set-up: do it now, not inside a control cycle.
        self._live.update(Text(f"preparing the {self.what} ..."), refresh=True)
        return self

    def __exit__(self, *exc: Any) -> None:
        self._print_events()
        self._live.__exit__(*exc)

    def pause(self) -> None:
        """Before the operator's go: the events so far printed and the panel drawn for the last
        time and left above the question (a live panel would redraw over it)."""
        self._print_events()
        self._live.stop()

    def resume(self) -> None:
        """After the go: a new live panel below the question and the answer (the stopped one
        would move back up over them to redraw)."""
        from rich.live import Live

        self._live = Live(console=out_console(), auto_refresh=False, transient=False)
        self._live.start()

    def event(self, t_s: float, level: str, text: str) -> None:
        # Printed at the next tick, which the loop schedules where the cycle has time left.
        self._events.append((f"[{t_s:7.2f} s] {text}", level))

    def _print_events(self) -> None:
        for line, level in self._events:
            style = {"warning": "yellow", "error": "bold red"}.get(level, "")
            self._live.console.print(line, style=style, markup=False, highlight=False)
        self._events.clear()

    def tick(self, snap: Snapshot) -> None:
        now = time.perf_counter()
        if now - self._last < RENDER_INTERVAL_S and not snap.stopping and not self._events:
            return  # at --speed max session time runs faster than a terminal can follow
        self._last = now
        self._print_events()
        width = self._live.console.width
        self._live.update(self._render(snap, self.what, width), refresh=True)
        spent = time.perf_counter() - now
        # The loop renders only when the cycle has room for this (see Observer.render_cost_s).
        self.render_cost_s = max(spent, 0.8 * self.render_cost_s)

    @staticmethod
    def _render(snap: Snapshot, what: str = "lift", width: int = 100) -> Any:
        """Plain text with block bars: about a tenth of the cost of rich's tables and
        progress bars, which matters inside a 10 ms cycle."""
        from rich.text import Text

        st = snap.state
        progress = min(1.0, max(0.0, snap.t_s / snap.duration_s))
        text = Text()
        head = "STOPPING" if snap.stopping else snap.phase
        text.append(
            f"{head}   t = {snap.t_s:5.1f} / {snap.duration_s:g} s   {progress:4.0%}\n",
            style="bold red" if snap.stopping else "bold",
        )
        # the bars fit the terminal (at 50 columns they wrapped onto lines of their own)
        text.append(_bar(progress, max(10, min(60, width - 1))) + "\n", style="cyan")
        text.append(f"{'force':<8}{'N':>6}{'limit':>7}{'floor':>7}\n", style="bold")
        # the chest's floor, where the phase has one: below it, a stop (the person is not held)
        floor = snap.limits.chest_floor_n
        for name, value, limit, low in (
            ("chest", st.chest_n, snap.limits.chest_n, floor if floor > 0 else None),
            ("armpit", st.armpit_n, snap.limits.armpit_n, None),
            ("foot x", st.foot_x_n, None, None),
            ("foot y", st.foot_y_n, None, None),
        ):
            under = "-" if low is None else f"{low:.0f}"
            if limit is None:
                text.append(f"{name:<8}{_newtons(value):>6}{'-':>7}{under:>7}\n")
                continue
            share = max(0.0, min(1.0, value / limit)) if math.isfinite(value) else 0.0
            text.append(f"{name:<8}{_newtons(value):>6}{limit:7.0f}{under:>7}  ")
            force_bar = max(5, min(30, width - 31))
            text.append(_bar(share, force_bar) + "\n", style="red" if share > 0.8 else "green")
        if snap.note:
            text.append(snap.note)
        elif snap.stopping:
            text.append("protective stop: the holder brings the person to rest and holds them")
        elif math.isfinite(snap.predicted_chest_n):
            text.append(f"predicted chest {snap.predicted_chest_n:.0f} N")
            if math.isfinite(snap.alpha_offset_rad):  # under compliant control
                text.append(f"   compliant offset {math.degrees(snap.alpha_offset_rad):+.1f} deg")
        elif snap.t_s < 0.0:  # before the lift; after it (settling, sitting back) nothing
            text.append(f"approach: slow, limited, monitored; the {what} starts at t = 0")
        return text


def _bar(share: float, width: int) -> str:
    full = round(share * width)
    return "█" * full + "·" * (width - full)
