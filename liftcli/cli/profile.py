"""``liftcli profile``: create, list, show and validate care-receiver profiles."""

from __future__ import annotations

import json
from enum import StrEnum
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from liftcli.cli.common import (
    ModelOption,
    ProfilesDirOption,
    RobotConfigOption,
    out_console,
    table_console,
    utc_time,
    warn,
)

if TYPE_CHECKING:
    from liftcli.comfort.records import Entry
    from liftcli.comfort.tuning import Proposal

app = typer.Typer(help="Care-receiver profiles (pseudonymous ids).", no_args_is_help=True)


IdArgument = Annotated[str, typer.Argument(metavar="ID")]
MachineJsonOption = Annotated[bool, typer.Option("--json", help="Machine-readable output.")]


class Sex(StrEnum):
    female = "female"
    male = "male"


@app.command("create", short_help="Write a new profile (profiles/ID.toml).")
def create(
    profile_id: Annotated[str, typer.Argument(metavar="ID", help="Pseudonymous id.")],
    height_mm: Annotated[float, typer.Option("--height-mm", help="Height, 1200-2100 mm.")],
    weight_kg: Annotated[float, typer.Option("--weight-kg", help="Weight, 30-150 kg.")],
    sex: Annotated[Sex | None, typer.Option("--sex", help="Optional.")] = None,
    note: Annotated[str, typer.Option("--note", help="Free text; no names.")] = "",
    force: Annotated[bool, typer.Option("--force", help="Replace an existing profile.")] = False,
    profiles_dir: ProfilesDirOption = None,
) -> None:
    """Write profiles/ID.toml (mode 0600; an existing one only with --force)."""
    from liftcli import profiles

    profile = profiles.make_profile(
        profile_id, height_mm, weight_kg, sex.value if sex else None, note
    )
    path = profiles.save_profile(profile, profiles.profiles_dir(profiles_dir), force=force)
    typer.echo(f"wrote {path}")


@app.command("list")
def list_(
    profiles_dir: ProfilesDirOption = None,
    as_json: MachineJsonOption = False,
) -> None:
    """A table of the profiles in the folder."""
    from liftcli import profiles
    from liftcli.fileio import printable

    listing = profiles.list_profiles(profiles.profiles_dir(profiles_dir))
    for name, reason in listing.invalid:  # a file's name may hold anything: escape it
        warn(f"skipped {printable(name)}: {printable(reason)}")
    if as_json:
        typer.echo(json.dumps([p.to_dict() for p in listing.profiles], indent=1))
        return
    from rich.table import Table

    table = Table("id", "height (mm)", "weight (kg)", "sex", "note")
    for p in listing.profiles:
        table.add_row(p.id, f"{p.height_mm:.0f}", f"{p.weight_kg:g}", p.sex or "", _shown(p.note))
    out_console().print(table)


def _shown(text: str) -> str:
    """Text from a profile file, safe for the terminal: control characters escaped, and
    rich's markup (``[red]``) shown as typed rather than obeyed."""
    from rich.markup import escape

    from liftcli.fileio import printable

    return escape(printable(text))


@app.command("show")
def show(
    profile_id: IdArgument,
    profiles_dir: ProfilesDirOption = None,
    as_json: MachineJsonOption = False,
) -> None:
    """One profile, with the body model derived from it."""
    from liftcli import profiles
    from liftcli.mechanics.body import Body

    profile = profiles.load_profile(profile_id, profiles.profiles_dir(profiles_dir))
    body = Body(profile.height_m, profile.weight_kg)
    derived = {
        "bmi_kg_m2": round(profile.weight_kg / profile.height_m**2, 1),
        "calf_length_mm": round(body.calf_length_m * 1000),
        "thigh_length_mm": round(body.thigh_length_m * 1000),
        "torso_length_mm": round(body.torso_length_m * 1000),
        "modelled_weight_n": round(body.modelled_weight_n, 1),
    }
    if as_json:
        typer.echo(json.dumps({**profile.to_dict(), "derived": derived}, indent=1))
        return
    console = out_console()
    console.print(
        f"[bold]{profile.id}[/bold]  {profile.height_mm:.0f} mm, {profile.weight_kg:g} kg"
        + (f", {profile.sex}" if profile.sex else "")
    )
    if profile.note:
        console.print(f"note: {_shown(profile.note)}")
    for key, value in derived.items():
        console.print(f"  {key}: {value}")


@app.command("validate", short_help="Check one profile file (exit 2 with the reason).")
def validate(
    path: Annotated[Path, typer.Argument(help="A profile TOML file.")],
) -> None:
    """Check one profile file; exit 2 with the reason if it is not valid."""
    from liftcli import profiles

    profile = profiles.load_profile_file(path)
    problem = profiles.exposure_problem(path)
    if problem:
        warn(f"{path}: {problem}")
    typer.echo(
        f"{path}: valid profile {profile.id} ({profile.height_mm:.0f} mm, {profile.weight_kg:g} kg)"
    )


AcceptOption = Annotated[
    bool,
    typer.Option(
        "--accept",
        help="Store the proposal as the person's personal forces (a tuning entry in their "
        "comfort log); their next lifts use them by default.",
    ),
]
AcceptedByOption = Annotated[
    str | None,
    typer.Option(
        "--by",
        help="Who accepts it (default: $LIFTCLI_OPERATOR, else the login name).",
        show_default=False,
    ),
]


@app.command("tune", short_help="Propose the next lift's forces from the person's ratings.")
def tune(
    profile_id: IdArgument,
    accept: AcceptOption = False,
    by: AcceptedByOption = None,
    as_json: MachineJsonOption = False,
    profiles_dir: ProfilesDirOption = None,
    model: ModelOption = None,
    robot_config: RobotConfigOption = None,
) -> None:
    """Propose the forces of the person's next lift from their rated lifts: per posture the
    forces before and after, how far the chest holder's path moves, and the verdict. Each part
    and phase moves by a bounded step (stated in the output); a step a session would refuse is
    halved, and a lift rated right everywhere proposes no change. With --accept the proposal
    is stored as the person's personal forces."""
    from liftcli.cli import flags
    from liftcli.comfort.records import default_operator
    from liftcli.comfort.tuning import accept as accept_proposal
    from liftcli.comfort.tuning import propose

    proposal = propose(
        profile_id, profiles_folder=profiles_dir, robot_config=robot_config, model_path=model
    )
    entry = None
    if accept and proposal.changed:
        entry = accept_proposal(proposal, by=by or default_operator(), profiles_folder=profiles_dir)
    if as_json:
        doc = proposal.to_dict(flags.flag)
        doc["accepted"] = (
            None if entry is None else {"seq": entry.seq, "at_utc": entry.at_utc, "by": entry.by}
        )
        typer.echo(json.dumps(doc, indent=1))
        return
    render_proposal(proposal)
    line = _acceptance_line(profile_id, proposal, entry, asked=accept)
    if line:
        out_console().print(line)


def _acceptance_line(profile_id: str, p: Proposal, entry: Entry | None, *, asked: bool) -> str:
    """After the proposal: that it was stored, that there was nothing to store, or how to
    store it (nothing when it changes nothing and was not asked to be stored)."""
    if entry is not None:
        return (
            f"accepted: entry {entry.seq} of {profile_id}'s comfort log, by {_shown(entry.by)} "
            f"at {utc_time(entry.at_utc)}; their next lifts use these forces (--forces model "
            "goes back to the model)"
        )
    if asked:
        return "nothing to accept: the proposal changes nothing"
    if p.changed:
        return f"store it with: liftcli profile tune {profile_id} --accept"
    return ""


def render_proposal(p: Proposal) -> None:
    """The proposal in a terminal: what it rests on, the forces per posture, the verdict."""
    import math

    from rich.table import Table

    from liftcli.cli import flags

    console = table_console()  # in a pipe a line stays a line (rich folded it at 80)
    lifts = f"{p.rated_lifts} rated lift{'s' if p.rated_lifts != 1 else ''}"
    used = f" (rating entries {', '.join(str(e.seq) for e in p.used)})" if p.used else ""
    console.print(
        f"[bold]{p.profile_id}[/bold]: the forces of {p.started_from}, tuned on {lifts}{used}"
    )
    named = [c for c in p.cells if c.answer != "right"]
    for c in named:
        console.print(
            f"  {c.part} {c.phase}: {c.answer} (named in {c.answers} of {p.rated_lifts}); "
            f"now {c.factor_before:+.1%} of the model, estimate {c.estimate:+.1%}, "
            f"proposed {c.factor_after:+.1%}"
        )
    for note in p.notes:
        console.print(f"  {_shown(note)}")
    if not p.changed:
        console.print("no change proposed")
    else:
        feet = any(
            (b.foot_x_n, b.foot_y_n) != (a.foot_x_n, a.foot_y_n)
            for b, a in zip(p.before, p.after, strict=True)
        )
        columns = ["posture", "chest (N)", "armpit (N)"]
        if feet:
            columns += ["foot x (N)", "foot y (N)"]
        table = Table(
            *columns,
            "holder moves (mm)",
            "turns (deg)",
            caption="each % is of the current force; the step bound below is of the model's",
        )
        for i, (b, a) in enumerate(zip(p.before, p.after, strict=True)):
            row = [f"C{i}", _change(b.chest_n, a.chest_n), _change(b.armpit_n, a.armpit_n)]
            if feet:
                row += [_change(b.foot_x_n, a.foot_x_n), _change(b.foot_y_n, a.foot_y_n)]
            row += [
                f"{p.holder_shift_m[i] * 1000:.1f}",
                f"{math.degrees(p.holder_turn_rad[i]):+.1f}",
            ]
            table.add_row(*row)
        console.print(table)
        console.print(_felt_table(p))
        console.print("a phase named moves toward its aim; one rated right stays where it was felt")
        console.print(
            f"largest move along the lift: {p.largest_shift_m * 1000:.1f} mm at "
            f"t = {p.largest_shift_t_s:.1f} s" + ("" if feet else "; the foot forces are kept")
        )
    console.print(f"step bound: {p.step_bound}")
    console.print(f"verdict: {p.verdict.summary(flags.flag)}")


def _felt_table(p: Proposal) -> Any:
    """Every phase as the person would feel it, against the model's lift, now and with the
    proposal: the named ones move toward their aim, the others stay where they were felt (why
    a keyframe next to a right phase can move against the answer: docs/comfort.md)."""
    from rich.table import Table

    from liftcli.comfort.phases import PHASES

    table = Table(
        "felt",
        *PHASES,
        caption="felt per phase, % of the model's lift",  # the rest under it, as a line
    )
    for part in ("chest", "armpit"):
        cells = {c.phase: c for c in p.cells if c.part == part}
        row = []
        for phase in PHASES:
            c = cells.get(phase)
            if c is None:
                row.append("-")
                continue
            row.append(f"{_pct(c.factor_before)} -> {_pct(c.factor_after)} ({c.answer})")
        table.add_row(part, *row)
    return table


def _pct(share: float) -> str:
    """``-0.00004`` -> ``+0.0%``: a share as a signed percentage, never "-0.0%"."""
    shown = round(share, 3)
    return f"{shown if shown != 0 else 0.0:+.1%}"


def _change(before: float, after: float) -> str:
    if abs(after - before) < 0.05:
        return f"{before:.1f}"
    return f"{before:.1f} -> {after:.1f} ({(after / before - 1):+.1%})"
