"""``liftcli robot``: the hardware link: check a robot, or emulate one."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Annotated, Any

import typer

from liftcli.cli.common import (
    DurationOption,
    ForcesOption,
    JsonOption,
    ModelOption,
    ProfilesDirOption,
    RobotConfigOption,
    fault_option,
    forces_choice,
    warn,
)
from liftcli.defaults import DEFAULT_RATE_HZ, PAPER_DURATION_S

if TYPE_CHECKING:
    from pathlib import Path

    from liftcli.link.check import CheckReport
    from liftcli.link.emulator import EmulatorRequest
    from liftcli.session.simulate import Run

# emulator.emulator_fault_kinds_help(), written out: importing the emulator costs every
# `robot` command about 90 ms (tests/test_faults.py keeps the two the same).
EMULATOR_FAULT_KINDS_HELP = (
    "drop[:FRACTION], corrupt[:FRACTION], delay[:SECONDS], reorder[:FRACTION], disconnect, "
    "silence, slow-tare[:SECONDS], chest-spike[:N], sensor-freeze, axis-fault[:x|y|alpha], "
    "no-contact, early-contact[:MM]"
)

app = typer.Typer(
    help="The hardware link (docs/hardware-link.md): check a robot, or emulate one.",
    no_args_is_help=True,
)

PortOption = Annotated[
    str,
    typer.Option(
        "--port",
        metavar="URL",
        help="The robot: a serial device (/dev/ttyUSB0, /dev/ttyUSB0@BAUD; 921600 baud by "
        "default) or socket://HOST:PORT; sim://emulator: the emulator's robot in this process, "
        "in simulated time.",
        show_default=False,
    ),
]


def _line_for(port: str) -> dict[str, Any]:
    """How ``robot check`` and ``robot conformance`` reach ``port``: a real port on the wall
    clock (nothing to give: the core's defaults), or for sim://emulator the emulator's robot on
    a simulated serial line in simulated time, in this process (its port opener and clock)."""
    if not port.strip().startswith("sim://"):
        return {}  # importing the emulator costs a real port's check about 90 ms
    from liftcli.link.conformance import EmulatorLine
    from liftcli.link.virtual import VIRTUAL_URL

    if port.strip() != VIRTUAL_URL:
        return {}  # pyserial refuses it in one line ("protocol 'sim' not known")
    line = EmulatorLine()
    return {"open_port": line.open_port, "monotonic": line.monotonic, "sleep": line.sleep}


@app.command("check", short_help="Handshake with a robot and judge it as a session would.")
def check(
    port: PortOption,
    rate: Annotated[float, typer.Option("--rate", help="Read rate in Hz.")] = DEFAULT_RATE_HZ,
    duration: Annotated[
        float, typer.Option("--duration", help="How long to read the sensors, in seconds.")
    ] = 1.0,
    robot_config: RobotConfigOption = None,
    as_json: JsonOption = False,
) -> None:
    """Handshake, read the sensors without moving, judge the robot and the link.

    Reports identity, limits, sensors, readings and link quality, and judges the robot as a
    session's pre-flight does: a watchdog of 1-100 ms, the rate within the robot's, all four
    force sensors, sane axis limits, the ankle and saddle within 1 mm of the robot
    configuration (--robot-config, as the session's), the mode, the holder's pose within the
    reported ranges, no fault latched (which it never clears: an interactive session run's go
    does); and, from reading, fresh sensor samples and lost and corrupt frames within the
    budget. Exit 0 when all hold; 2 (one line naming the problems) when any does not, or the
    robot does not answer. It only reads: PLAN, TARE and motion are left to robot
    conformance. --port sim://emulator checks the emulator's robot in this process, in
    simulated time.

    --json prints the report as JSON (SI units, null for a missing figure), before the exit-2
    line when the check fails: robot, sensors, mode, fault, axes, geometry, forces_n,
    resting_on_holder, samples, link, ok, verdict, problems (code, message). A holder that
    carries more than the approach's limits against the robot's zero (someone rests on it) is
    said in the verdict, not refused: a lift is, until the person is put down (--lower).
    """
    import json

    from liftcli.errors import LinkError
    from liftcli.link.check import check_robot

    report = check_robot(
        port, rate_hz=rate, duration_s=duration, robot_config=robot_config, **_line_for(port)
    )
    if as_json:
        typer.echo(json.dumps(report.to_dict(), indent=1))
    else:
        render_check(report)
    if not report.ok:
        raise LinkError(f"{report.info.link}: robot check failed: ", *report.problem_parts())


def render_check(r: CheckReport) -> None:
    lines = [*_robot_lines(r), *_axis_lines(r), *_reading_lines(r)]
    width = max(len(k) for k, _ in lines)
    for key, value in lines:
        typer.echo(f"{key:<{width}}  {value}")


def _robot_lines(r: CheckReport) -> list[tuple[str, str]]:
    """What the robot says it is: name, port, watchdog, sensors, mode."""
    from liftcli.link.client import fault_name
    from liftcli.robot.interface import SENSORS

    h = r.hello
    missing = r.info.missing_sensors()
    return [
        ("robot", f"{h.name or '(unnamed)'}, firmware {h.firmware}, protocol {h.major}.{h.minor}"),
        ("port", r.info.link),
        ("watchdog", f"{h.watchdog_ms} ms; setpoints up to {h.max_rate_hz} Hz"),
        (
            "sensors",
            (", ".join(n.replace("_", " ") for n in SENSORS if n in r.info.sensors) or "none")
            + (f" (missing: {', '.join(n.replace('_', ' ') for n in missing)})" if missing else ""),
        ),
        (
            "mode",
            r.wire.mode.name.lower()
            + (f", fault latched: {fault_name(r.wire.fault)}" if r.wire.fault else ", no fault"),
        ),
    ]


def _axis_lines(r: CheckReport) -> list[tuple[str, str]]:
    """Each axis: range, speed and acceleration limits, where it is now (mm or deg)."""
    lines = []
    for axis, pos in zip(r.info.axes, r.last.position(), strict=True):
        if axis.unit == "rad":
            lines.append(
                (
                    f"axis {axis.name}",
                    f"{math.degrees(axis.min):.1f} to {math.degrees(axis.max):.1f} deg, "
                    f"{math.degrees(axis.max_speed):.1f} deg/s, "
                    f"{math.degrees(axis.max_accel):.1f} deg/s^2; now {math.degrees(pos):.2f} deg",
                )
            )
        else:
            lines.append(
                (
                    f"axis {axis.name}",
                    f"{axis.min * 1000:.0f} to {axis.max * 1000:.0f} mm, "
                    f"{axis.max_speed * 1000:.0f} mm/s, {axis.max_accel * 1000:.0f} mm/s^2; "
                    f"now {pos * 1000:.1f} mm",
                )
            )
    return lines


def _reading_lines(r: CheckReport) -> list[tuple[str, str]]:
    """What the check read: geometry, forces, samples, the link's figures, what it did not
    try, the verdict."""
    from liftcli.cli.flags import flag
    from liftcli.link.check import NOT_TRIED
    from liftcli.robot.interface import Flag

    h, s, st = r.hello, r.last, r.stats
    rtt = (
        "no round trips"
        if st.answered == 0
        else f"round trip p50 {st.rtt_p50_ms:.2f} ms, p99 {st.rtt_p99_ms:.2f} ms, max "
        f"{st.rtt_max_ms:.2f} ms"
    )
    return [
        (
            "geometry",
            f"ankle at ({h.ankle_x_m * 1000:.0f}, {h.ankle_y_m * 1000:.0f}) mm, saddle "
            f"{h.saddle_height_m * 1000:.0f} mm",
        ),
        (
            "forces",
            f"chest {s.chest_n:.1f} N, armpit {s.armpit_n:.1f} N, foot x {s.foot_x_n:.1f} N, "
            f"foot y {s.foot_y_n:.1f} N ({'tared' if s.has(Flag.TARED) else 'not tared'})",
        ),
        (
            "samples",
            f"{r.samples} read in {r.duration_s:.2f} s at {r.rate_hz:g} Hz, {r.fresh} fresh",
        ),
        (
            "link",
            f"{st.sent} frames sent, {st.received} received, {st.lost} lost, {st.corrupt} "
            f"corrupt; {rtt}; the robot saw {st.robot_rx_lost} lost, {st.robot_rx_corrupt} "
            "corrupt",
        ),
        ("not tried", NOT_TRIED),
        ("verdict", r.verdict(flag)),
    ]


ListenOption = Annotated[
    str,
    typer.Option(
        "--listen",
        metavar="tcp://HOST:PORT",
        help="Where to listen (loopback only unless --allow-remote; port 0 picks one).",
    ),
]
AllowRemoteOption = Annotated[
    bool,
    typer.Option("--allow-remote", help="Allow a --listen address other than loopback."),
]
EmulatorProfileOption = Annotated[
    str | None,
    typer.Option(
        "--profile",
        metavar="ID",
        help="A person of the emulator's own, for a host that sends no PLAN (with --forces, "
        "--model, --duration, --profiles-dir). Default: none; each session's PLAN says whom "
        "it lifts, and a host that sends none is refused ENABLE.",
        show_default=False,
    ),
]
EmulatorLeanInOption = Annotated[
    str | None,
    typer.Option(
        "--lean-in",
        help="SECONDS or never: how long the simulated person takes to lean onto the "
        "holder once asked (default 1.5 s).",
        show_default=False,
    ),
]
EmulatorFaultOption = Annotated[
    list[str] | None,
    fault_option(
        "Inject a fault (repeatable; from T_S session seconds, negative before the lift): "
        f"{EMULATOR_FAULT_KINDS_HELP}."
    ),
]
TareLimitOption = Annotated[
    float,
    typer.Option(
        "--tare-limit",
        metavar="N",
        help="Refuse a TARE with more than N newtons on any force sensor, from its "
        "factory zero (docs/hardware-link.md §4.4: 3 N).",
    ),
]


@app.command("emulate", short_help="Serve an emulated robot on loopback.")
def emulate(
    listen: ListenOption = "tcp://127.0.0.1:5757",
    fault: EmulatorFaultOption = None,
    profile_id: EmulatorProfileOption = None,
    forces: ForcesOption = None,
    model: ModelOption = None,
    duration: DurationOption = PAPER_DURATION_S,
    seed: Annotated[int, typer.Option("--seed", help="Seed of noise and link faults.")] = 0,
    lean_in: EmulatorLeanInOption = None,
    allow_remote: AllowRemoteOption = False,
    profiles_dir: ProfilesDirOption = None,
    robot_config: RobotConfigOption = None,
    tare_limit: TareLimitOption = 3.0,
) -> None:
    """Serve the wire protocol on the mock robot's physics, one session per connection.

    One session runs at a time: a second host's HELLO is answered BUSY (the host reports "the
    robot is busy with another session"). A connection without a HELLO within 2 s, or a session
    silent for 2 s (a host gone without closing), is closed; idle connections hold nobody up.

    A session (and robot conformance) sends its plan (person, forces, duration) and the
    emulator simulates that lift: it needs no profile, and runs anywhere. A host that sends no
    PLAN is refused ENABLE (not-allowed), unless --profile gives the emulator a person of its
    own (--forces, --model, --duration and --profiles-dir then say that person's lift).
    Stops on Ctrl-C or SIGTERM.
    """
    from liftcli.link.emulator import EmulatorRequest
    from liftcli.robot.person import parse_lean_in

    if profile_id is None:
        _warn_unused_person_options(forces, model, duration, profiles_dir)
    request = EmulatorRequest(
        listen=listen,
        faults=tuple(fault or ()),
        profile_id=profile_id,
        forces_path=forces_choice(forces)[0],
        model_forces=forces_choice(forces)[1],
        model_path=model,
        profiles_folder=profiles_dir,
        robot_config=robot_config,
        duration_s=duration,
        seed=seed,
        allow_remote=allow_remote,
        tare_max_load_n=tare_limit,
        lean_in_s=None if lean_in is None else parse_lean_in(lean_in),
    )
    served = _serve_until_signalled(request)
    typer.echo(f"stopped after {served} session{'s' if served != 1 else ''}")


def _warn_unused_person_options(
    forces: str | None, model: Path | None, duration: float, profiles_dir: Path | None
) -> None:
    """Without --profile, the options that say the emulator's own person's lift say nothing.
    Scripts written for 1.x hosts pass them; every host now sends its PLAN: a warning each,
    not a refusal."""
    for name, given in (
        ("--forces", forces is not None),
        ("--model", model is not None),
        ("--duration", duration != PAPER_DURATION_S),
        ("--profiles-dir", profiles_dir is not None),
    ):
        if given:
            warn(
                f"{name} is not used: it says the lift of the emulator's own person (--profile "
                "ID), for a host that sends no PLAN; without one the emulator simulates each "
                "session's PLAN"
            )


def _serve_until_signalled(request: EmulatorRequest) -> int:
    """Run the emulator until Ctrl-C or SIGTERM sets its stop (the handlers go in only on the
    main thread, the one Python delivers signals to), then put the earlier handlers back.
    The number of sessions served."""
    import signal
    import threading

    from liftcli.link.emulator import run_emulator

    stop = threading.Event()
    previous = {}
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            previous[sig] = signal.signal(sig, lambda *_: stop.set())
    try:
        return run_emulator(request, stop, typer.echo, warn)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


@app.command("conformance", short_help="Check a robot against the protocol, clause by clause.")
def conformance(
    port: PortOption,
    rate: Annotated[
        float, typer.Option("--rate", help="The rate announced in HELLO, Hz.")
    ] = DEFAULT_RATE_HZ,
    as_json: JsonOption = False,
) -> None:
    """Check a robot against docs/hardware-link.md, clause by clause (§13 lists them).

    For firmware teams: framing and the document's vectors, the handshake, every answer code,
    a session's PLAN, a short move and back (1 cm, 1 deg), the watchdog's timing, a protective
    stop and setpoints after it. Run it with nobody on the holder: it tares, enables the drives
    and moves the holder. It refuses to start (exit 2) on a robot holding a fault latched
    before it (an earlier lift's: clear it with the operator's go in an interactive session
    run) and clears none but its own. Prints PASS, FAIL or SKIP (a clause the line cannot
    carry) per clause; exit 0 when every clause run passes, 2 (one line naming the failed
    clauses) otherwise. --port sim://emulator runs it against the emulator's robot in this
    process, in simulated time (under a second).
    """
    import json

    from liftcli.link.conformance import conformance_error, run_conformance

    report = run_conformance(port, rate_hz=rate, **_line_for(port))
    if as_json:
        typer.echo(json.dumps(report.to_dict(), indent=1))
    else:
        width = max((len(c.name) for c in report.clauses), default=0)
        for c in report.clauses:
            verdict = "SKIP" if c.skipped else "PASS" if c.ok else "FAIL"
            typer.echo(f"{verdict}  {c.name:<{width}}  {c.detail}")
        passed = sum(c.ok and not c.skipped for c in report.clauses)
        skipped = sum(c.skipped for c in report.clauses)
        run = len(report.clauses) - skipped
        tail = f" ({skipped} skipped: this line cannot carry them)" if skipped else ""
        typer.echo(f"{passed} of {run} clauses pass{tail}")
    if not report.ok:
        raise conformance_error(report)


def replay_command(seed: int) -> str:
    """The one command that runs schedule ``seed`` again, exactly."""
    return f"liftcli robot simulate --seed {seed} --seeds 1"


@app.command("simulate", short_help="Seeded random fault schedules, checked for safety.")
def simulate(
    seeds: Annotated[
        int, typer.Option("--seeds", min=1, help="How many schedules: seeds S .. S+N-1.")
    ] = 20,
    seed: Annotated[int, typer.Option("--seed", help="The first seed.")] = 0,
    workers: Annotated[int, typer.Option("--workers", min=1, help="Processes to run them in.")] = 1,
    as_json: JsonOption = False,
) -> None:
    """Run seeded random fault schedules and check the safety invariants on each.

    Each seed draws a transfer (a lift or a lowering of the demo person, on the emulator over a
    simulated serial line or on the mock) and up to three faults at random moments of the
    approach, the go, the lift or lowering and the stop: frame loss, corruption, latency
    spikes, a disconnect, a robot that stops answering, a chest-force spike, frozen sensors,
    an axis that stops following, host stalls, the operator's abort. It runs as a real session
    in simulated time and is judged: no force past its limit beyond the monitor's bound, every
    harmful fault stopped within its bound and a benign schedule completed, the robot left
    disabled, the recording complete, an exit code of 0, 2 or 3. A failure prints its seed and
    the command that replays it exactly. Exit 0 when every invariant holds, 2 otherwise.
    """
    import json
    import time

    from liftcli.errors import InputError
    from liftcli.session.simulate import simulate as run_schedules

    started = time.perf_counter()

    def show(r: Run) -> None:  # as each is judged: a failure, or the one schedule asked for
        if as_json or (r.ok and seeds > 1):
            return
        _print_run(r)

    runs = run_schedules(seed, seeds, workers=workers, on_run=show)
    took = time.perf_counter() - started
    failed = [r for r in runs if not r.ok]
    if as_json:
        typer.echo(json.dumps(simulation_document(runs, (seed, seed + seeds - 1), took), indent=1))
    else:
        typer.echo(_simulation_summary(runs, (seed, seed + seeds - 1), took))
    if failed:
        raise InputError(
            f"{len(failed)} of {len(runs)} schedules broke an invariant (seeds "
            f"{', '.join(str(r.schedule.seed) for r in failed[:10])}"
            f"{', ...' if len(failed) > 10 else ''}); replay one with: "
            f"{replay_command(failed[0].schedule.seed)}"
        )


def _print_run(r: Run) -> None:
    """One schedule's run: what it drew, how it ended, each invariant it broke and, for a
    failure, the command that replays it."""
    head = "FAIL" if not r.ok else "ok"
    stop = "" if r.stopped_at_s is None else f" at t = {r.stopped_at_s:.3f} s"
    typer.echo(f"{head}  {r.schedule.describe()}")
    typer.echo(f"      {r.outcome}{stop} (exit {r.exit_code}): {r.reason}")
    for b in r.broken:
        typer.echo(f"      broken: {b}")
    if not r.ok:
        typer.echo(f"      replay: {replay_command(r.schedule.seed)}")


def _outcome_counts(runs: list[Run]) -> dict[str, int]:
    """How many runs ended each way, in the order the outcomes first came."""
    outcomes: dict[str, int] = {}
    for r in runs:
        outcomes[r.outcome] = outcomes.get(r.outcome, 0) + 1
    return outcomes


def simulation_document(runs: list[Run], seeds: tuple[int, int], wall_s: float) -> dict[str, Any]:
    """``robot simulate --json``: the seeds (first, last), the counts, and each failure with
    the command that replays it."""
    failed = [r for r in runs if not r.ok]
    return {
        "seeds": list(seeds),
        "runs": len(runs),
        "failed": len(failed),
        "outcomes": _outcome_counts(runs),
        "wall_s": round(wall_s, 3),
        "failures": [
            {
                "seed": r.schedule.seed,
                "schedule": r.schedule.describe(),
                "outcome": r.outcome,
                "reason": r.reason,
                "broken": r.broken,
                "replay": replay_command(r.schedule.seed),
            }
            for r in failed
        ],
    }


def _simulation_summary(runs: list[Run], seeds: tuple[int, int], wall_s: float) -> str:
    """The one line after the runs: outcomes, failures, how long, how fast."""
    counts = ", ".join(f"{n} {k}" for k, n in sorted(_outcome_counts(runs).items()))
    failed = sum(not r.ok for r in runs)
    return (
        f"{len(runs)} schedules (seeds {seeds[0]}-{seeds[1]}): {counts}; "
        f"{failed} broke an invariant; {wall_s:.0f} s, "
        f"{60 * len(runs) / max(wall_s, 1e-9):.0f} schedules a minute"
    )
