"""``liftcli profile``: create, list, show and validate care-receiver profiles."""

from __future__ import annotations

import json
from enum import StrEnum
from pathlib import Path
from typing import Annotated

import typer

from liftcli.cli.common import ProfilesDirOption, out_console, warn

app = typer.Typer(help="Care-receiver profiles (pseudonymous ids).", no_args_is_help=True)


class Sex(StrEnum):
    female = "female"
    male = "male"


@app.command("create")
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
    as_json: Annotated[bool, typer.Option("--json", help="Machine-readable output.")] = False,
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
    profile_id: Annotated[str, typer.Argument(metavar="ID")],
    profiles_dir: ProfilesDirOption = None,
    as_json: Annotated[bool, typer.Option("--json", help="Machine-readable output.")] = False,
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


@app.command("validate")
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
