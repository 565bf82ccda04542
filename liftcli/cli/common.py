"""Options and rendering shared by the command groups."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

if TYPE_CHECKING:
    from rich.console import Console

ProfilesDirOption = Annotated[
    Path | None,
    typer.Option(
        "--profiles-dir",
        help="Folder of profiles (default: $LIFTCLI_PROFILES, else ./profiles).",
        show_default=False,
    ),
]
RobotConfigOption = Annotated[
    Path | None,
    typer.Option(
        "--robot-config",
        help="TOML file overriding the built-in robot geometry and limits.",
        show_default=False,
    ),
]

_stderr: Console | None = None
_stdout: Console | None = None


def err_console() -> Console:
    global _stderr
    if _stderr is None:
        from rich.console import Console

        _stderr = Console(stderr=True, highlight=False)
    return _stderr


def out_console() -> Console:
    global _stdout
    if _stdout is None:
        from rich.console import Console

        _stdout = Console(highlight=False)
    return _stdout


def warn(message: str) -> None:
    """A warning: one line on stderr, never a failure."""
    typer.echo(f"liftcli: warning: {' '.join(message.split())}", err=True)
