"""``liftcli logs``: inspect and recover session recordings."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

app = typer.Typer(help="Session recordings: summarise, recover.", no_args_is_help=True)

FileArgument = Annotated[
    Path, typer.Argument(metavar="FILE", help="A session recording (.mcap).", show_default=False)
]


@app.command("info")
def info(file: FileArgument) -> None:
    """Summarise a recording: profile, robot, outcome, loop timing, topics, events."""
    from liftcli.recording.reader import read_info

    r = read_info(file)
    s, e = r.session, r.end
    state = (
        "complete, indexed"
        if r.complete
        else f"TRUNCATED ({r.problem or 'no summary'}); run 'liftcli logs recover {r.path}'"
    )
    typer.echo(f"{r.path}: {state}; {r.size_bytes / 1024:.0f} KiB, {r.library}")
    if s:
        typer.echo(
            f"profile {s.get('profile_id')} ({s.get('profile_height_mm')} mm, "
            f"{s.get('profile_weight_kg')} kg); forces {s.get('forces_origin')}; "
            f"model {s.get('model_id')}"
        )
        typer.echo(
            f"robot {s.get('robot_kind')} ({s.get('robot_link')}); {s.get('control_mode')} "
            f"control at {s.get('rate_hz')} Hz, {s.get('speed')} speed; started "
            f"{s.get('started_utc')}; session {s.get('session_id')}"
        )
        faults = json.loads(s.get("faults", "[]"))
        if faults:
            typer.echo(f"faults: {', '.join(faults)}")
        limits = json.loads(s.get("safety_limits", "{}"))
        if limits:
            typer.echo(
                f"limits: chest {limits['chest_n']:.0f} N, armpit {limits['armpit_n']:.0f} N, "
                f"tracking {limits['tracking_mm']:g} mm / {limits['tracking_deg']:g} deg"
            )
    if e:
        where = f" at t = {e['stopped_at_s']} s" if e.get("stopped_at_s") else ""
        typer.echo(f"outcome: {e.get('outcome')}{where}: {e.get('reason')}")
        if "period_mean_ms" in e:
            typer.echo(
                f"loop ({e.get('clock')} clock): {e.get('cycles')} cycles, period "
                f"{float(e['period_mean_ms']):.3f} ms mean, jitter p99 "
                f"{float(e['jitter_p99_ms']):.3f} ms, max {float(e['jitter_max_ms']):.3f} ms, "
                f"{e.get('overruns')} overruns"
            )
    else:
        typer.echo("outcome: unknown (the session did not write its end)")
    if r.recovery:
        typer.echo(
            f"recovered from {r.recovery.get('source')}: kept "
            f"{r.recovery.get('kept_messages')} messages, dropped "
            f"{r.recovery.get('dropped_bytes')} bytes"
        )
    counts = ", ".join(f"{t} {n}" for t, n in sorted(r.counts.items()))
    typer.echo(f"messages: {counts or 'none'}; span {r.span_s:.2f} s")
    for ev in r.events:
        typer.echo(f"  [{ev.t_s:7.2f} s] {ev.level}: {ev.message}")


@app.command("recover")
def recover(
    file: FileArgument,
    out: Annotated[
        Path | None,
        typer.Option(
            "--out",
            help="Where to write the recovered file (default: "
            "FILE.recovered.mcap). Never overwritten.",
            show_default=False,
        ),
    ] = None,
) -> None:
    """Turn a truncated recording (a killed session) into a complete, indexed file."""
    from liftcli.recording.recovery import recover as do_recover

    r = do_recover(file, out)
    kept = ", ".join(f"{t} {n}" for t, n in sorted(r.kept.items())) or "none"
    state = (
        "was already complete"
        if r.was_complete
        else (f"was truncated ({r.problem or 'no summary'}; {r.dropped_bytes} bytes dropped)")
    )
    span = f", {r.last_s:.2f} s" if r.last_s is not None else ""
    typer.echo(f"{r.source} {state}")
    typer.echo(f"wrote {r.out}: kept {r.kept_total} messages ({kept}){span}")


@app.command("list")
def list_(
    folder: Annotated[
        Path | None,
        typer.Argument(
            metavar="[DIR]", help="Folder of recordings (default: ./logs).", show_default=False
        ),
    ] = None,
) -> None:
    """A table of the recorded sessions under DIR: profile, start, duration, outcome."""
    from rich.table import Table

    from liftcli.cli.common import out_console
    from liftcli.replay.session import list_sessions
    from liftcli.session.runner import DEFAULT_LOGS_DIR

    root = folder if folder is not None else DEFAULT_LOGS_DIR
    # the default folder is made by the first session, so its absence means "nothing yet";
    # a folder the user named that does not exist is a typo and stays an error
    entries = list_sessions(root, missing_ok=folder is None)
    if not entries:
        typer.echo(f"no recordings yet in {root}")
        return
    table = Table("recording", "profile", "started (UTC)", "duration (s)", "outcome")
    for e in entries:
        rel = e.path.relative_to(root) if e.path.is_relative_to(root) else e.path
        duration = "-" if e.duration_s is None else f"{e.duration_s:.1f}"
        outcome = f"{e.outcome}: {e.problem}" if e.outcome == "unreadable" else e.outcome
        table.add_row(str(rel), e.profile_id, e.started_utc[:19], duration, outcome)
    out_console().print(table)
