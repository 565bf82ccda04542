"""``liftcli logs``: inspect and recover session recordings."""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from liftcli.cli.common import ProfilesDirOption, utc_time

if TYPE_CHECKING:
    from collections.abc import Mapping

    from liftcli.recording.reader import RecordingInfo
    from liftcli.replay.session import SessionEntry

app = typer.Typer(help="Session recordings: summarise, recover.", no_args_is_help=True)

FileArgument = Annotated[
    Path, typer.Argument(metavar="FILE", help="A session recording (.mcap).", show_default=False)
]


def _t(value: object) -> str:
    """A value read from a recording, safe for the terminal (control characters escaped)."""
    from liftcli.fileio import printable

    return printable(str(value))


def _num(value: object, fmt: str) -> str:
    """A number the metadata check has passed (or None: not recorded) in ``fmt``."""
    return "?" if value is None else format(float(value), fmt)  # type: ignore[arg-type]


InfoJsonOption = Annotated[
    bool,
    typer.Option(
        "--json",
        help="Print the summary as JSON: format, format_version, path, size_bytes, complete, "
        "problem, read_from (summary or scan), library, messages (per topic), span_s, session, "
        "end, recovery (the metadata records, or null), events (t_s, level, message), rating "
        "(the person's rating of the lift, or null), rating_problem (why none is shown: a "
        "damaged comfort log, or null).",
    ),
]
ListJsonOption = Annotated[
    bool,
    typer.Option(
        "--json",
        help="Print the sessions as JSON: format, format_version, folder, sessions (path, "
        "profile_id, started_utc, duration_s, outcome, problem), skipped (path, problem).",
    ),
]


@app.command("info", short_help="Summarise a recording: whom, robot, outcome, rating.")
def info(
    file: FileArgument, as_json: InfoJsonOption = False, profiles_dir: ProfilesDirOption = None
) -> None:
    """Summarise a recording: profile, robot, outcome, the person's rating, loop timing,
    topics, events.

    A complete recording is read from its summary (the index at its end); a truncated one is
    read whole, and says why it is incomplete. The rating is the one that stands for the
    file's SHA-256 in the person's comfort log in the profiles folder.
    """
    from liftcli.cli.review import rating_lines, warn_rating_problem
    from liftcli.recording.reader import info_document, read_info
    from liftcli.replay.comfort import rating_document, rating_lookup

    r = read_info(file)  # every field read below has been checked for its type
    profile_id = r.session.get("profile_id", "")
    lookup = rating_lookup(r.path, profiles_dir, profile_id) if profile_id else None
    if as_json:
        warn_rating_problem(lookup)
        doc = info_document(r)
        doc["rating"] = rating_document(lookup)
        doc["rating_problem"] = (lookup.problem or None) if lookup else None
        typer.echo(json.dumps(doc, indent=1))
    else:
        _print_info(r, rating_lines(lookup, profiles_dir))


@app.command("comfort", short_help="Write a recording's rating for Foxglove (FILE.comfort.mcap).")
def comfort(file: FileArgument, profiles_dir: ProfilesDirOption = None) -> None:
    """Write FILE's rating for Foxglove: FILE.comfort.mcap beside it, one foxglove.Log
    message on /comfort at the lift's end, from the person's comfort log.

    Open both files together in Foxglove (Open local file(s), select both): they merge into
    one timeline. The recording is never touched; the sidecar is derived from the log and
    rewritten each time (review rate writes it too). Refused: a recording with no rating, a
    damaged log, a file at the sidecar's name that is not a sidecar.
    """
    from liftcli.replay.comfort import rating_text, write_sidecar

    side = write_sidecar(file, profiles_dir)
    did = "rewrote" if side.replaced else "wrote"
    typer.echo(f"{did} {side.path}: /comfort at t = {side.t_s:.2f} s (the lift's end)")
    typer.echo(_t(f"  {rating_text(side.lookup)}"))


def _print_info(r: RecordingInfo, rating: list[str] | None = None) -> None:
    from liftcli.recording.leftovers import recording_of
    from liftcli.recording.writer import recover_command

    original = recording_of(r.path)
    word = "TRUNCATED"
    if r.problem:  # a flipped byte is damage, not a cut (the problem says which)
        from liftcli.recording.mcapio import cut_or_damaged

        word = cut_or_damaged(r.problem).upper()
    if r.complete:
        state = "complete, indexed"
    elif original is not None:  # `logs recover` refuses it: no advice to run it
        state = (
            f"{word} ({_t(r.problem or 'no summary')}); the temporary copy of a compaction "
            f"of {_t(original.name)} that did not finish, not a recording"
        )
    elif not r.session and not sum(r.counts.values()):  # `logs recover` refuses it too
        state = (
            f"{word} ({_t(r.problem or 'no summary')}); nothing of a session in it: nothing "
            "can be replayed or recovered: delete it"
        )
    else:
        state = (
            f"{word} ({_t(r.problem or 'no summary')}); recover it with {recover_command(r.path)}"
        )
    typer.echo(f"{r.path}: {state}; {r.size_bytes / 1024:.0f} KiB, {_t(r.library)}")
    if r.session:
        _print_start(r.session)
    _print_end(r.end)
    for line in rating or ():
        typer.echo(_t(line))
    if r.recovery:
        typer.echo(
            _t(
                f"recovered from {r.recovery.get('source')}: kept "
                f"{r.recovery.get('kept_messages')} messages, dropped "
                f"{r.recovery.get('dropped_bytes')} bytes"
            )
        )
    counts = ", ".join(f"{t} {n}" for t, n in sorted(r.counts.items()))
    typer.echo(f"messages: {_t(counts) or 'none'}; span {r.span_s:.2f} s")
    for ev in r.events:
        typer.echo(f"  [{ev.t_s:7.2f} s] {_t(ev.level)}: {_t(ev.message)}")


def _print_start(s: Mapping[str, str]) -> None:
    """The session's start metadata: whom, with which forces and robot, under which limits."""
    origin, model = s.get("forces_origin"), s.get("model_id")
    # the model's own forces name the model already: "model:ID", not "model:ID; model ID"
    forces = f"forces {origin}" + ("" if origin == f"model:{model}" else f"; model {model}")
    typer.echo(
        _t(
            f"profile {s.get('profile_id')} ({s.get('profile_height_mm')} mm, "
            f"{s.get('profile_weight_kg')} kg); {forces}"
        )
    )
    typer.echo(
        _t(
            f"robot {s.get('robot_kind')} ({s.get('robot_link')}); {s.get('control_mode')} "
            f"control at {s.get('rate_hz')} Hz, {s.get('speed')} speed; started "
            f"{utc_time(str(s.get('started_utc', '')))}; session {s.get('session_id')}"
        )
    )
    faults = json.loads(s.get("faults") or "[]")
    if faults:
        typer.echo(_t(f"faults: {', '.join(faults)}"))
    limits = json.loads(s.get("safety_limits") or "{}")
    if limits:
        floor = limits.get("chest_floor_n")
        floor_text = "" if floor is None else f", chest floor {_num(floor, '.0f')} N"
        typer.echo(
            f"limits: chest {_num(limits.get('chest_n'), '.0f')} N{floor_text}, armpit "
            f"{_num(limits.get('armpit_n'), '.0f')} N, tracking "
            f"{_num(limits.get('tracking_mm'), 'g')} mm / "
            f"{_num(limits.get('tracking_deg'), 'g')} deg"
        )


def _print_end(e: Mapping[str, str]) -> None:
    """The session's end metadata: the outcome, the loop's timing and what compaction left
    undone, or that there is none."""
    from liftcli.recording.leftovers import MARK

    if not e:
        typer.echo("outcome: unknown (the session did not write its end)")
        return
    where = f" at t = {_t(e['stopped_at_s'])} s" if e.get("stopped_at_s") else ""
    typer.echo(_t(f"outcome: {e.get('outcome')}{where}: {e.get('reason')}"))
    if e.get("period_mean_ms"):
        typer.echo(
            f"loop ({_t(e.get('clock'))} clock): {_t(e.get('cycles'))} cycles, period "
            f"{_num(e.get('period_mean_ms'), '.3f')} ms mean, jitter p99 "
            f"{_num(e.get('jitter_p99_ms') or None, '.3f')} ms, max "
            f"{_num(e.get('jitter_max_ms') or None, '.3f')} ms, "
            f"{_t(e.get('overruns'))} overruns"
        )
    if e.get(MARK):
        typer.echo(_t(f"compaction: {e[MARK]}"))


@app.command("recover", short_help="Turn a truncated recording into a complete one.")
def recover(
    file: FileArgument,
    out: Annotated[
        Path | None,
        typer.Option(
            "--out",
            help="Where to write the recovered file (default: FILE.recovered.mcap).",
            show_default=False,
        ),
    ] = None,
    force: Annotated[
        bool,
        typer.Option(
            "--force",
            help="Replace an existing --out file, unless it is a recording (only an earlier "
            "recovered file can be replaced; recordings never are).",
        ),
    ] = False,
) -> None:
    """Turn a truncated recording (a killed session) into a complete, indexed file: every
    whole record up to the cut (a damaged chunk is skipped, and what follows it kept)."""
    from liftcli.recording.mcapio import cut_or_damaged
    from liftcli.recording.recovery import recover as do_recover
    from liftcli.replay.foxglove_view import scene_from_recording

    r = do_recover(file, out, force=force, scene=scene_from_recording)
    kept = ", ".join(f"{t} {n}" for t, n in sorted(r.kept.items())) or "none"
    state = (
        "was already complete"
        if r.was_complete
        else (
            f"was {cut_or_damaged(r.problem)} ({r.problem or 'no summary'}; "
            f"{r.dropped_bytes} bytes dropped)"
        )
    )
    span = f", {r.last_s:.2f} s" if r.last_s is not None else ""
    typer.echo(f"{r.source} {state}")
    typer.echo(f"wrote {r.out}: kept {r.kept_total} messages ({_t(kept)}){span}")


@app.command("list", short_help="The recorded sessions under DIR, one row each.")
def list_(
    folder: Annotated[
        Path | None,
        typer.Argument(
            metavar="[DIR]", help="Folder of recordings (default: ./logs).", show_default=False
        ),
    ] = None,
    as_json: ListJsonOption = False,
) -> None:
    """A table of the recorded sessions under DIR: profile, start, duration, outcome.

    In a pipe or a file the table is as wide as its longest name (nothing is cut).
    """
    from liftcli.cli.common import warn
    from liftcli.recording.mcapio import cut_or_damaged
    from liftcli.replay.session import list_document, list_sessions
    from liftcli.session.request import DEFAULT_LOGS_DIR

    root = folder if folder is not None else DEFAULT_LOGS_DIR
    # the default folder is made by the first session, so its absence means "nothing yet";
    # a folder the user named that does not exist is a typo and stays an error
    found = list_sessions(root, missing_ok=folder is None)
    _warn_leftovers(root)
    if as_json:
        typer.echo(json.dumps(list_document(root, found), indent=1))
        return
    entries = [e for e in found if not e.damaged]
    for e in found:
        if e.damaged:  # a session that never began recording: say so, do not list it
            warn(
                f"skipped {_t(e.path)}: {cut_or_damaged(e.problem)}, not a session "
                f"({_t(e.problem)}); nothing in it can be replayed or recovered: delete it"
            )
    if not entries:
        typer.echo(f"no recordings yet in {root}")
        return
    _print_sessions(root, entries)


def _warn_leftovers(root: Path) -> None:
    """The temporaries of killed compactions under ``root``: personal data, not sessions."""
    from liftcli.cli.common import warn
    from liftcli.fileio import size_text
    from liftcli.recording.leftovers import leftovers

    if not root.is_dir():
        return
    for left in leftovers(root, recursive=True):
        what = (
            "the next session recorded in its folder removes it, or delete it "
            f"({_t(left.recording)} holds the whole session)"
            if left.recording_there
            else f"{_t(left.recording)} is not there, so it is kept: it may be the only copy left"
        )
        warn(
            f"{_t(left.path)}: the temporary copy ({size_text(left.size_bytes)}, personal data) of "
            f"a compaction of {_t(left.recording.name)} that did not finish, not a session; {what}"
        )


def _print_sessions(root: Path, entries: list[SessionEntry]) -> None:
    from rich.markup import escape
    from rich.table import Table

    from liftcli.cli.common import table_console

    def cell(text: object) -> str:  # text from a file: no control characters, no rich markup
        return escape(_t(text))

    table = Table("recording", "profile", "started (UTC)", "duration (s)", "outcome")
    for e in entries:
        rel = e.path.relative_to(root) if e.path.is_relative_to(root) else e.path
        duration = "-" if e.duration_s is None else f"{e.duration_s:.1f}"
        outcome = f"{e.outcome}: {e.problem}" if e.outcome == "unreadable" else e.outcome
        table.add_row(
            cell(rel), cell(e.profile_id), cell(e.started_utc[:19]), duration, cell(outcome)
        )
    table_console().print(table)
