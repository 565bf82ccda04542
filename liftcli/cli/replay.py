"""``liftcli replay``: a recorded session in rerun or meshcat (and the viewers' shared edge)."""

from __future__ import annotations

import time
from enum import StrEnum
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from liftcli.cli.common import warn

if TYPE_CHECKING:
    from liftcli.replay.views import Shown


class Viewer(StrEnum):
    rerun = "rerun"
    meshcat = "meshcat"


SaveOption = Annotated[
    Path | None,
    typer.Option(
        "--save",
        help="Write the view to this file instead of opening a viewer: .rrd for rerun, .html "
        "for meshcat (one self-contained page that plays offline).",
        show_default=False,
    ),
]
ForceOption = Annotated[bool, typer.Option("--force", help="Replace an existing --save file.")]


def render_shown(shown: Shown) -> None:
    """Say what was written or where the viewer is; for meshcat, serve until Ctrl+C."""
    for note in shown.notes:
        warn(note)
    what = f"{shown.frames} frames, {shown.duration_s:g} s"
    if shown.path is not None:
        typer.echo(f"wrote {shown.path} ({shown.viewer}, {what})")
        return
    if shown.url is None:
        typer.echo(f"sent to the {shown.viewer} viewer ({what})")
        return
    typer.echo(f"meshcat viewer at {shown.url} ({what}); press Ctrl+C to stop it")
    try:
        while True:
            time.sleep(0.5)
    except KeyboardInterrupt:
        typer.echo("stopped the meshcat viewer", err=True)
    finally:
        shown.live.close()


def replay(
    session: Annotated[Path, typer.Argument(metavar="SESSION.mcap", help="A session recording.")],
    viewer: Annotated[
        Viewer, typer.Option("--viewer", help="Where to show it.", case_sensitive=False)
    ] = Viewer.rerun,
    save: SaveOption = None,
    force: ForceOption = False,
) -> None:
    """Replay a session: the 3-D figure on the session's timeline, setpoint against measured
    for x, y and alpha, the four forces with their limits, and the events."""
    from liftcli.replay.session import replay_session

    render_shown(replay_session(session, viewer.value, save, force=force))
