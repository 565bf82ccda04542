"""``liftcli review``: the comfort review of a recorded session, or of one trajectory against
another (the paper's Tables 6 and 7)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer
from typer.core import TyperGroup

from liftcli.cli.common import (
    PlotHeightOption,
    PlotWidthOption,
    ProfileIdArgument,
    ProfilesDirOption,
    table_console,
    utc_time,
)

if TYPE_CHECKING:
    from liftcli.comfort.records import Entry, Rating
    from liftcli.replay.comfort import RatingLookup
    from liftcli.replay.history import History
    from liftcli.replay.review import Review
    from liftcli.replay.session import TransferSummary

SESSION_COMMAND = "session"


class ReviewGroup(TyperGroup):
    """``review SESSION.mcap`` is ``review session SESSION.mcap``; ``review compare A B`` stays."""

    def parse_args(self, ctx: Any, args: list[str]) -> Any:
        help_flags = ctx.help_option_names or ("--help",)
        if args and args[0] not in self.commands and args[0] not in help_flags:
            args = [SESSION_COMMAND, *args]  # also 'review --json S.mcap'
        return super().parse_args(ctx, args)


app = typer.Typer(
    cls=ReviewGroup,
    help="Comfort review of a recorded session, or of one lift against another.\n\n"
    "'liftcli review SESSION.mcap [--reference REF] [--json]': a recorded session: how it ended, "
    "its approach and the operator's go, and its lift per phase, with its tracking error and "
    "time above each limit (the session form: SESSION.mcap in place of a command). A session "
    "that ended before its lift (a stopped approach, a refused go) shows the rest.\n\n"
    "'liftcli review compare A B': lift A against lift B, each a session (.mcap) or a "
    "trajectory file (trajectory generate --out X.csv or X.json), any pair.\n\n"
    "'liftcli review rate SESSION.mcap --overall N [--chest ...] [--armpit ...] [--lean ...]': "
    "how a recorded lift felt to the person, kept in their comfort log (docs/comfort.md).\n\n"
    "'liftcli review history ID': the person's lifts in time order, their ratings, forces and "
    "what changed from one to the next.",
    no_args_is_help=True,
)

JsonOption = Annotated[
    bool, typer.Option("--json", help="Print the review as JSON (mm, degrees, newtons).")
]


@app.command(SESSION_COMMAND, hidden=True)
def session(
    recording: Annotated[Path, typer.Argument(metavar="SESSION.mcap", help="A session recording.")],
    reference: Annotated[
        Path | None,
        typer.Option(
            "--reference",
            help="Another session (.mcap) or a trajectory CSV to compute the paper's average "
            "deviations against (same time span).",
            show_default=False,
        ),
    ] = None,
    as_json: JsonOption = False,
    profiles_dir: ProfilesDirOption = None,
) -> None:
    """How the session ended, its approach and the operator's go, and how the person rated
    it (their comfort log in the profiles folder); per lift phase: peak and mean of each force
    and axis; tracking error; time above each limit; with --reference, the average deviation
    per axis and of the chest force."""
    from liftcli.replay.review import review_session

    render(review_session(recording, reference, profiles_dir), as_json, profiles_dir)


@app.command("compare", short_help="Lift A against lift B (sessions or trajectory files).")
def compare(
    a: Annotated[
        Path,
        typer.Argument(
            metavar="A", help="The lift reviewed: a session (.mcap) or a trajectory (CSV, JSON)."
        ),
    ],
    b: Annotated[
        Path,
        typer.Argument(
            metavar="B", help="The reference: a session (.mcap) or a trajectory (CSV, JSON)."
        ),
    ],
    as_json: JsonOption = False,
    profiles_dir: ProfilesDirOption = None,
) -> None:
    """Lift A against lift B, each a session's measured lift or a trajectory file (told by
    its content; the review says which it read): per-phase peak and mean, A minus B per axis,
    and the paper's average deviation 100 * mean|A - B| / mean|B| over the common time grid
    (Table 6; of the chest force too when both are sessions). Two sessions are also compared
    by their plans' keyframe forces, chest and armpit (Table 7), and each says where its
    forces came from (model:ID or personal:SEQ) and how the person rated it: give the
    model's first lift as A and the tuned one as B, the person's own reference."""
    from liftcli.replay.review import compare_trajectories

    render(compare_trajectories(a, b, profiles_dir), as_json, profiles_dir)


# review rate's longer options, in the order its help lists them
OverallOption = Annotated[
    int,
    typer.Option(
        "--overall",
        metavar="N",
        help="How the lift felt overall: 0 (worst imaginable) to 10 (could not be better).",
        show_default=False,
    ),
]


def _wants_option(flag: str, where: str) -> Any:
    return typer.Option(
        flag,
        metavar="PHASE=less|more[,...]",
        help=f"The phases where the force on the {where} was off, and whether the person "
        "wanted less or more there: C0-C1, C1-C2, C2-C3, C3-C4 (any case) or all; "
        "comma-separated or repeated. A phase not named was right.",
        show_default=False,
    )


RatedByOption = Annotated[
    str | None,
    typer.Option(
        "--by",
        metavar="NAME",
        help="Who gives the rating (default: $LIFTCLI_OPERATOR, else the login name).",
        show_default=False,
    ),
]
LeanOption = Annotated[
    str | None,
    typer.Option(
        "--lean",
        metavar="right|rushed|waited",
        help="How leaning onto the holder before the lift felt: right, rushed (the lift "
        "began before they were ready) or waited (kept leaning on the holder longer than "
        "they needed). Not given: not asked.",
        show_default=False,
    ),
]
WhoseOption = Annotated[
    str | None,
    typer.Option(
        "--profile",
        metavar="ID",
        help="Whose lift you mean it to be: refused if the recording is another person's.",
        show_default=False,
    ),
]


@app.command("rate", short_help="Record how a recorded lift felt to the person.")
def rate(
    recording: Annotated[
        Path, typer.Argument(metavar="FILE.mcap", help="The session recording rated.")
    ],
    overall: OverallOption,
    chest: Annotated[list[str] | None, _wants_option("--chest", "chest")] = None,
    armpit: Annotated[list[str] | None, _wants_option("--armpit", "armpits")] = None,
    by: RatedByOption = None,
    note: Annotated[
        str, typer.Option("--note", metavar="TEXT", help="A note kept with the rating.")
    ] = "",
    lean: LeanOption = None,
    profile: WhoseOption = None,
    profiles_dir: ProfilesDirOption = None,
) -> None:
    """Record how a recorded lift felt to the person, or correct an earlier rating of it.

    The rating goes to the person's comfort log beside their profile
    (PROFILES_DIR/ID.comfort.jsonl), tied to the recording by its SHA-256; the recording itself
    is never touched. Rating the same recording again supersedes the earlier rating, which
    stays in the log. The rating is also written for Foxglove to FILE.comfort.mcap beside the
    recording (liftcli logs comfort FILE rewrites it)."""
    from liftcli.comfort.records import ComfortLog, default_operator
    from liftcli.errors import ComfortRecordError

    rating = _rating(recording, overall, chest, armpit, note, lean)
    ref = rating.recording
    if profile is not None and profile != ref.profile_id:
        raise ComfortRecordError(
            f"{recording} is a recording of {ref.profile_id!r}, not of {profile!r}: "
            "nothing recorded"
        )
    log = ComfortLog(profiles_dir, ref.profile_id)
    entry = log.rate(rating, by=default_operator() if by is None else by)
    for line in rated_lines(entry, log.path):
        typer.echo(line)
    for line in sidecar_lines(recording, profiles_dir):  # written once the rating is said
        typer.echo(line)


def _rating(
    recording: Path,
    overall: int,
    chest: list[str] | None,
    armpit: list[str] | None,
    note: str,
    lean: str | None,
) -> Rating:
    """``review rate``'s answers as a rating of ``recording``, each checked in the order given
    before the recording is read."""
    from liftcli.comfort.phases import parse_lean
    from liftcli.comfort.records import Rating, parse_wants, recording_ref
    from liftcli.errors import InputError

    if not 0 <= overall <= 10:
        raise InputError(
            f"--overall {overall} is outside 0-10 (0 = worst imaginable, 10 = could not be better)"
        )
    chest_wants = parse_wants(",".join(chest or ()), "--chest")
    armpit_wants = parse_wants(",".join(armpit or ()), "--armpit")
    lean_answer = None if lean is None else parse_lean(lean)
    return Rating(recording_ref(recording), overall, chest_wants, armpit_wants, note, lean_answer)


def sidecar_lines(recording: Path, profiles_folder: Path | None) -> list[str]:
    """Write (or rewrite) the recording's Foxglove sidecar after a rating landed, and say so;
    a sidecar that cannot be written is a warning: the rating is in the log either way."""
    from liftcli.cli.common import warn
    from liftcli.errors import LiftError
    from liftcli.replay.comfort import write_sidecar

    try:
        side = write_sidecar(recording, profiles_folder)
    except LiftError as exc:
        warn(f"the rating is recorded, but its Foxglove sidecar is not: {exc}")
        return []
    return [f"  for Foxglove: {side.path} (open it together with the recording)"]


def rate_command(
    path: Path, rating: Rating | None = None, *, profiles_folder: Path | None = None
) -> str:
    """The ``review rate`` command that records ``rating`` of ``path`` (without one: its
    ``--overall N`` left to fill in), quoted to paste into a shell."""
    import shlex

    words = ["liftcli", "review", "rate", str(path)]
    if rating is None:
        words += ["--overall", "N"]
    else:
        words += ["--overall", "N" if rating.overall is None else str(rating.overall)]
        for flag, wants in (("--chest", rating.chest), ("--armpit", rating.armpit)):
            if wants:
                words += [flag, ",".join(f"{p}={w}" for p, w in wants.items())]
        if rating.lean is not None:
            words += ["--lean", rating.lean]
        if rating.note:
            words += ["--note", rating.note]
    if profiles_folder is not None:
        words += ["--profiles-dir", str(profiles_folder)]
    return " ".join(shlex.quote(w) if w != "N" else w for w in words)


def rated_lines(entry: Entry, log: Path) -> list[str]:
    """What was recorded, as ``review rate`` and the session say it back."""
    from liftcli.comfort.records import Rating, describe
    from liftcli.fileio import printable

    rating = entry.body
    assert isinstance(rating, Rating)
    ref = rating.recording
    lines = [
        f"recorded: comfort entry {entry.seq} in {log}, by {printable(entry.by)} at "
        f"{utc_time(entry.at_utc)}",
        f"  of {printable(ref.name)} (sha256 {ref.sha256[:12]}): {printable(ref.profile_id)}'s "
        f"{'lowering' if ref.direction == 'lower' else 'lift'} {_started(ref.started_utc)}"
        + (f", {printable(ref.outcome)}" if ref.outcome else ""),
        f"  {describe(rating)}" + (f"; note: {printable(rating.note)}" if rating.note else ""),
    ]
    if entry.supersedes is not None:
        lines.append(
            f"  supersedes entry {entry.supersedes}, the earlier rating of this recording "
            "(it stays in the log)"
        )
    return lines


def _started(started_utc: str) -> str:
    return f"started {utc_time(started_utc)}" if started_utc else "(start not recorded)"


def _fmt(value: Any, digits: int = 1) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    return f"{value:.{digits}f}"


def rating_lines(lookup: RatingLookup | None, profiles_folder: Path | None = None) -> list[str]:
    """How the person rated a recorded lift, as ``review`` and ``logs info`` show it: the
    rating, who gave it and when, and the rating it corrected; that it is not rated (and how
    to rate it); or, in one line, why no rating is shown (a damaged log). None: nothing."""
    from liftcli.comfort.records import Rating, describe

    if lookup is None:
        return []
    if lookup.problem:
        return [f"comfort: {lookup.problem}"]
    rating, entry = lookup.rating, lookup.entry
    if rating is None or entry is None:
        later = rate_command(lookup.recording, profiles_folder=profiles_folder)
        return [f"comfort: not rated (rate it: {later})"]
    note = f"; note: {rating.note}" if rating.note else ""
    lines = [
        f"comfort: {describe(rating)}{note}",
        f"  rated by {entry.by} at {utc_time(entry.at_utc)} (entry {entry.seq} of {lookup.log})",
    ]
    old = lookup.superseded
    if old is not None and isinstance(old.body, Rating):
        lines.append(
            f"  corrects entry {old.seq}, by {old.by} at {utc_time(old.at_utc)}: "
            f"{describe(old.body)}"
        )
    return lines


def warn_rating_problem(*lookups: RatingLookup | None) -> None:
    """A damaged log, on stderr in one line (for --json, whose rating is then null)."""
    from liftcli.cli.common import warn

    for lookup in lookups:
        if lookup is not None and lookup.problem:
            warn(f"{lookup.recording}: {lookup.problem}")


def render(review: Review, as_json: bool, profiles_folder: Path | None = None) -> None:
    from liftcli.replay.review import review_document

    doc = review_document(review)
    if as_json:
        warn_rating_problem(review.comfort, review.reference_comfort)
        typer.echo(json.dumps(doc, indent=1))
        return
    from rich.markup import escape
    from rich.padding import Padding

    from liftcli.fileio import printable

    console = table_console()  # in a pipe: as wide as the tables, nothing cut
    lines = [(_review_head(review), 0)]
    lines += [(line, 2) for line in _review_notes(review, profiles_folder)]
    for text, indent in lines:
        # text from a file: no control characters, no rich markup; a line folded on a
        # terminal keeps its indent
        console.print(Padding(escape(printable(text)), (0, 0, 0, indent), expand=False))
    if not review.has_lift:
        return  # no lift: no phase, no tracking, no deviation to show
    for table in _lift_tables(review, doc):
        console.print(table)


def _review_head(review: Review) -> str:
    """What was reviewed: "D1: session, lift, 20 s" (a trajectory file has no direction)."""
    if review.direction is None:
        return f"{review.subject}: {review.kind}, {review.duration_s:g} s lift"
    from liftcli.recording.metadata import DIRECTION_LABELS

    label = DIRECTION_LABELS[review.direction]
    planned = "" if review.has_lift else " planned"
    return f"{review.subject}: {review.kind}, {label}, {review.duration_s:g} s{planned}"


def _review_notes(review: Review, profiles_folder: Path | None) -> list[str]:
    """The lines under the head: the session's end, approach and go (side by side with the
    reference's leaning on), the review's notes, the person's rating."""
    lines = []
    a, b = review.transfer, review.reference_transfer
    if a is not None and b is not None:
        # two sessions: each one's end, approach and go, named (B's were not shown: a B that
        # stopped, or was approached another way, read as A's), then their leaning on apart
        for label, t in (("A", a), ("B", b)):
            for line in transfer_lines(t)[:3]:
                name, _, rest = line.partition(": ")
                lines.append(f"{name} ({label}): {rest}")
        lines += transfer_phase_lines(a, b)
    elif a is not None:
        lines += transfer_lines(a)
    return [*lines, *review.notes, *comfort_lines(review, profiles_folder)]


def _lift_tables(review: Review, doc: dict[str, Any]) -> list[Any]:
    """The lift's tables, from its review document: per phase, the tracking error, the time
    above each limit, and against a reference its deviations (Tables 6 and 7)."""
    from rich.table import Table

    phases: list[dict[str, Any]] = doc["phases"]
    stop = review.transfer.stopped_at_s if review.transfer is not None else None

    def heading(p: dict[str, Any]) -> str:
        span = f"{p['phase']} ({p['t_start_s']:g}-{p['t_end_s']:g} s"
        if stop is not None and p["t_start_s"] <= stop < p["t_end_s"]:
            span += f", to the stop at {stop:.2f} s"  # its figures cover only that much
        return span + ")"

    def phase_table(rows: list[dict[str, Any]], title: str) -> Any:
        """One table of ``rows`` (a session's or a trajectory's quantities: its own names) on
        A's phases."""
        table = Table("peak / mean", *(heading(p) for p in phases), title=title)
        for n in [
            k for k in (rows[0] if rows else {}) if k not in ("phase", "t_start_s", "t_end_s")
        ]:
            table.add_row(n, *(f"{_fmt(p[n]['peak'])} / {_fmt(p[n]['mean'])}" for p in rows))
        return table

    reference = doc["reference"]
    if reference is None or not reference["phases"]:
        tables = [phase_table(phases, "per lift phase")]
    else:  # side by side on A's phases: each its own table, named
        from rich.markup import escape

        from liftcli.fileio import printable

        def named(which: str, subject: str) -> str:  # a file's name: no markup, no controls
            return f"per lift phase: {which}, {escape(printable(subject))}"

        tables = [
            phase_table(phases, named("A", review.subject)),
            phase_table(reference["phases"], named("B", reference["subject"])),
        ]
    tracking: dict[str, dict[str, Any]] = doc["tracking_error"]
    t = Table("axis", "mean |e|", "max |e|", "RMS", title=f"tracking error ({review.tracking_of})")
    for name, e in tracking.items():
        t.add_row(name, _fmt(e["mean_abs"], 2), _fmt(e["max_abs"], 2), _fmt(e["rms"], 2))
    tables.append(t)
    above: dict[str, dict[str, Any]] = doc["time_above_limit_s"]
    if above:
        t = Table("quantity", "limit", "time above (s)", title="time above each limit")
        for name, a in above.items():
            t.add_row(name, _fmt(a["limit"], 2), _fmt(a["seconds"], 2))
        tables.append(t)
    ref: dict[str, Any] | None = doc["reference"]
    return tables if ref is None else [*tables, *_reference_tables(ref)]


def _reference_tables(ref: dict[str, Any]) -> list[Any]:
    """Against the reference: the average deviation per axis (Table 6) and, for two
    sessions, of their planned forces at the keyframes (Table 7)."""
    from rich.table import Table

    devs: dict[str, float | None] = ref["deviation_percent"]
    t = Table(*devs, title=f"average deviation (%) against {ref['subject']}")
    t.add_row(*(_fmt(v, 2) for v in devs.values()))
    forces: dict[str, float | None] | None = ref["planned_forces_deviation_percent"]
    if not forces:
        return [t]
    f = Table("planned forces at C0-C4 (Table 7)", *forces)
    f.add_row("average deviation (%)", *(_fmt(v, 2) for v in forces.values()))
    return [t, f]


def comfort_lines(review: Review, profiles_folder: Path | None) -> list[str]:
    """The person's rating of the reviewed lift (and of the reference, for two sessions:
    "comfort (A)", "comfort (B)"). An unrated session that ended before its lift says
    nothing: there was no lift to rate."""
    a, b = review.comfort, review.reference_comfort
    if a is not None and a.entry is None and not a.problem and not review.has_lift:
        a = None
    if b is None:
        return rating_lines(a, profiles_folder)
    out = []
    for label, lookup in (("A", a), ("B", b)):
        for i, line in enumerate(rating_lines(lookup, profiles_folder)):
            out.append(line.replace("comfort:", f"comfort ({label}):", 1) if i == 0 else line)
    return out


def transfer_lines(t: TransferSummary) -> list[str]:
    """The session's end, approach and go, one line each, as a reviewer reads them."""
    if t.outcome == "completed":
        end = f"end: completed {t.where}".rstrip()
    else:
        at = "" if t.stopped_at_s is None else f" at t = {t.stopped_at_s:.2f} s"
        code = f" ({t.reason_code})" if t.reason_code and t.reason_code != t.outcome else ""
        end = f"end: {t.outcome} {t.where}".rstrip() + at + code
        if t.reason:
            end += f": {t.reason}"
    lines = [end, _approach_line(t), _go_line(t), _lean_line(t)]
    if t.sit_back_s is not None:
        lines.append(f"sitting back: sat back in {t.sit_back_s:.2f} s")
    return lines


def transfer_phase_lines(a: TransferSummary, b: TransferSummary) -> list[str]:
    """Two sessions' leaning on (and a lowering's sitting back) side by side, A against B:
    "leaning on (A | B): 2.75 s | 1.20 s, A - B +1.55 s"."""
    from liftcli.replay.review import transfer_phase_s

    out = []
    for phase, label in (("lean", "leaning on"), ("sit_back", "sitting back")):
        sa, sb = transfer_phase_s(a, phase), transfer_phase_s(b, phase)
        if phase == "sit_back" and sa is None and sb is None:
            continue  # two lifts: neither sits back
        line = f"{label} (A | B): {_seconds_or(sa, a, phase)} | {_seconds_or(sb, b, phase)}"
        if sa is not None and sb is not None:
            line += f", A - B {sa - sb:+.2f} s"
        out.append(line)
    return out


def _seconds_or(value: float | None, t: TransferSummary, phase: str) -> str:
    if value is not None:
        return f"{value:.2f} s"
    if phase == "sit_back" and t.direction != "lower":
        return "a lift (none)"
    return "not recorded"


def _lean_line(t: TransferSummary) -> str:
    lean = t.lean
    if lean is None:
        reached = t.ended_in not in ("approach", "go")
        return "leaning on: not recorded" if reached else "leaning on: not reached"
    if not lean.leaned:
        return "leaning on: the person did not lean on; nothing was lifted"
    took = "" if lean.took_s is None else f" in {lean.took_s:.2f} s"
    return f"leaning on: leaned on{took}"


def _approach_line(t: TransferSummary) -> str:
    a = t.approach
    if a is None:
        return "approach: not recorded"
    if a.outcome == "contact" and a.duration_s == 0.0 and a.contact_chest_n is not None:
        return f"no approach: the person rested on the holder at {a.contact_chest_n:.1f} N"
    took = "" if a.duration_s is None else f"{a.duration_s:.2f} s"
    if a.outcome == "contact":
        line = f"approach: done{f' in {took}' if took else ''}, in contact"
    else:  # its code, unless the end's line says it already
        code = "" if a.outcome == t.reason_code else f" ({a.outcome})"
        line = f"approach: stopped{f' after {took}' if took else ''}{code}"
    if a.contact_chest_n is not None:
        line += f": chest {a.contact_chest_n:.1f} N once the contact had settled"
        if a.contact_error_m is not None:
            line += f", {a.contact_error_m * 1000:+.1f} mm from the lift's start pose in x"
    elif a.outcome != "contact":
        line += ", no contact"
    if a.peak_chest_n is not None:
        line += f"; peak chest force {a.peak_chest_n:.1f} N"
    if a.from_events:
        line += " (from its event: the file keeps no end record)"
    return line


def _go_line(t: TransferSummary) -> str:
    from liftcli.replay.session import ANSWERED

    go = t.go
    if go.status is None:
        return f"go: {go.recorded}" if go.recorded else "go: not recorded"
    if go.status in ANSWERED:
        wait = "" if go.wait_s is None else f" after {go.wait_s:.1f} s"
        return f"go: {go.status}{wait}"
    if go.recorded.startswith(go.status):
        return f"go: {go.recorded}"  # "not asked (simulated robot)", "given in advance (--yes)"
    return f"go: {go.status} (the session ended {t.where})"


@app.command("history", short_help="A person's lifts in time order, rated and tuned.")
def history(
    profile_id: ProfileIdArgument,
    as_json: Annotated[
        bool,
        typer.Option(
            "--json",
            help="Print the history as JSON: format, format_version, profile_id, logs_folder, "
            "comfort_log, rating_problem, lifts (lift, path, sha256, session_id, started_utc, "
            "direction, outcome, forces_origin, forces_from, tuning, forces, chest_n_per_phase, "
            "rating, change), ratings_without_recording, skipped.",
        ),
    ] = False,
    profiles_dir: ProfilesDirOption = None,
    logs_dir: Annotated[
        Path | None,
        typer.Option(
            "--logs-dir",
            help="Folder of recordings; the person's are under DIR/ID (default: ./logs, where "
            "session run records).",
            show_default=False,
        ),
    ] = None,
    width: PlotWidthOption = 100,
    height: PlotHeightOption = 24,
) -> None:
    """A person's lifts in time order: outcome, rating, the planned forces at the keyframes,
    where they came from (model:ID, or personal:SEQ, the tuning in the comfort log) and what
    changed from the lift before (N and %); then a terminal plot of the overall rating and of
    the planned chest force per phase across the lifts.

    The lifts are the person's recordings under DIR/ID (liftcli logs list shows them); the
    ratings are the ones that stand in their comfort log (PROFILES_DIR/ID.comfort.jsonl). A
    damaged log is said in one line and no rating is shown.
    """
    from liftcli.cli.common import warn
    from liftcli.replay.history import history_document, person_history

    h = person_history(profile_id, profiles_folder=profiles_dir, logs_folder=logs_dir)
    if h.problem:
        warn(h.problem)
    if as_json:
        typer.echo(json.dumps(history_document(h), indent=1))
        return
    render_history(h, width, height)


def render_history(h: History, width: int, height: int) -> None:
    from liftcli.comfort.records import Rating, describe

    console = table_console()
    n = len(h.lifts)
    console.print(
        _cell(
            f"{h.profile_id}: {n} lift{'s' if n != 1 else ''} in {h.logs_folder}; comfort log "
            f"{h.log}"
        )
    )
    for path, why in h.skipped:
        console.print(_cell(f"  skipped {path}: {why}"))
    if not h.lifts:
        console.print(f"no recordings of {_cell(h.profile_id)} in {_cell(h.logs_folder)}")
    else:
        console.print(_lifts_table(h))
        for part, field, label in (
            ("chest", "chest_n", "chest"),
            ("armpit", "armpit_n", "armpit"),
        ):
            console.print(_keyframe_forces_table(h, part, field, label))
        typer.echo(render_history_plot(h, width, height))
    for e in h.unmatched:
        if isinstance(e.body, Rating):
            console.print(
                _cell(
                    f"rated, recording not under {h.logs_folder}: {e.body.recording.name} "
                    f"(sha256 {e.body.recording.sha256[:12]}, entry {e.seq}): {describe(e.body)}"
                )
            )


def _cell(text: object) -> str:
    """Text from a file, for a rich table or line: no control characters, no markup."""
    from rich.markup import escape

    from liftcli.fileio import printable

    return escape(printable(str(text)))


def _lifts_table(h: History) -> Any:
    """The person's lifts, one row each: recording, start, outcome, leaning on, where the
    forces came from, the rating that stands and who gave it."""
    from rich.table import Table

    from liftcli.comfort.records import describe
    from liftcli.replay.history import origin_words

    table = Table(title="lifts")
    for name in ("#", "recording", "started (UTC)", "outcome", "leaned on", "forces from",
                 "rating", "rated by"):  # fmt: skip
        table.add_column(name, overflow="fold")  # a narrow terminal wraps a cell, never cuts it
    for x in h.lifts:
        r = x.comfort.rating
        e = x.comfort.entry
        if r is None or e is None:
            rating, rated = ("-" if h.problem else "not rated"), ""
        else:
            rating = describe(r) + (f"; note: {r.note}" if r.note else "")
            rated = f"{e.by}, {utc_time(e.at_utc)} (entry {e.seq}"
            rated += f", corrects {e.supersedes})" if e.supersedes else ")"
        inside = x.path.is_relative_to(h.logs_folder)
        table.add_row(
            str(x.number),
            _cell(x.path.relative_to(h.logs_folder) if inside else x.path),
            _cell(utc_time(x.started_utc)),
            _cell(x.outcome),
            _cell(_lean_cell(x.lean_s, x.sit_back_s)),
            _cell(origin_words(x)),
            _cell(rating),
            _cell(rated),
        )
    return table


def _keyframe_forces_table(h: History, part: str, field: str, label: str) -> Any:
    """One force (``field`` of the planned forces; ``part`` of the change) at the keyframes,
    per lift, with its change from the lift before (N and %)."""
    from rich.table import Table

    t = Table(
        "#",
        *(f"C{k}" for k in range(5)),
        title=f"planned {label} force at the keyframes (N; change from the lift before)",
    )
    for x in h.lifts:
        cells = []
        for k in range(5):
            if x.forces is None:
                cells.append("-")
                continue
            text = f"{getattr(x.forces[k], field):.1f}"
            if x.change is not None:
                kc = x.change.keyframes[k]
                dn, dp = getattr(kc, f"{part}_n"), getattr(kc, f"{part}_pct")
                if dn != 0.0:
                    pct = "" if dp is None else f", {dp:+.1f} %"
                    text += f" ({dn:+.1f} N{pct})"
            cells.append(text)
        t.add_row(str(x.number), *cells)
    return t


def _lean_cell(lean_s: float | None, sit_back_s: float | None) -> str:
    """How long the person took to lean on (and to sit back, after a lowering): "2.75 s",
    "2.77 s; sat back in 2.78 s", "-" where the recording does not say."""
    text = "-" if lean_s is None else f"{lean_s:.2f} s"
    if sit_back_s is not None:
        text += f"; sat back in {sit_back_s:.2f} s"
    return text


PHASE_MARKERS = ("1", "2", "3", "4")  # the history plot's phases, as the questions number them


def render_history_plot(h: History, width: int, height: int) -> str:
    """The overall rating (0-10) and the planned chest force per phase, across the lifts."""
    from liftcli.cli.common import label_y_by_data, plotext_figure
    from liftcli.comfort.phases import PHASES

    plt = plotext_figure()
    plt.plot_size(max(40, width), max(12, height))
    plt.theme("clear")
    plt.subplots(2, 1)
    numbers = [x.number for x in h.lifts]
    span = (numbers[0] - 0.5, numbers[-1] + 0.5)  # both plots over every lift, rated or not
    plt.subplot(1, 1)
    rated = {
        x.number: x.comfort.rating.overall
        for x in h.lifts
        if x.comfort.rating is not None and x.comfort.rating.overall is not None
    }
    for n, overall in rated.items():  # a line only between lifts next to each other, both rated
        if n + 1 in rated:
            plt.plot([n, n + 1], [overall, rated[n + 1]], marker="braille")
    if rated:
        plt.scatter(list(rated), list(rated.values()), marker="o")
    plt.ylim(0, 10)
    plt.yticks([0, 10])  # the ends only: a low plot has no row for a third
    plt.xlim(*span)
    plt.xticks(numbers)
    plt.title("overall rating (0-10)" + ("" if rated else ": none"))
    plt.subplot(2, 1)
    per_phase = [(x.number, x.chest_per_phase_n) for x in h.lifts if x.chest_per_phase_n]
    for i, phase in enumerate(PHASES):
        if per_phase:
            plt.plot(
                [n for n, _ in per_phase],
                [v[i] for _, v in per_phase if v is not None],
                marker=PHASE_MARKERS[i],  # told apart without colour (the plots have none)
                label=phase,
            )
    if per_phase:
        label_y_by_data(plt, [f for _, v in per_phase for f in v], 1)
    plt.xlim(*span)
    plt.xticks(numbers)
    plt.title("planned chest force per phase (N)")
    plt.xlabel("lift")
    return str(plt.build())
