"""Options and rendering shared by the command groups."""

from __future__ import annotations

import errno
import os
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, TextIO

import typer

if TYPE_CHECKING:
    from rich.console import Console

ProfileIdArgument = Annotated[str, typer.Argument(metavar="ID", help="Profile id.")]
ForcesOption = Annotated[
    str | None,
    typer.Option(
        "--forces",
        metavar="FILE|model",
        help="Comfort forces CSV: posture,chest_n,armpit_n,foot_x_n,foot_y_n (postures 0-4); "
        "or model: the force model's forces. Default: the person's personal forces when a "
        "tuning was accepted (liftcli profile tune ID --accept), else the model's.",
        show_default=False,
    ),
]
MODEL_FORCES = "model"  # --forces model: the force model's, not the person's personal forces


def forces_choice(value: str | None) -> tuple[Path | None, bool]:
    """``--forces``: (the forces file or None, whether the model's forces are asked for). The
    word ``model`` names the force model; a file called so is given with its folder
    (``./model``)."""
    if value is None:
        return None, False
    if value == MODEL_FORCES:
        return None, True
    return Path(value), False


DurationOption = Annotated[
    float, typer.Option("--duration", help="Lift duration in seconds (knots scale with it).")
]
ModelOption = Annotated[
    Path | None,
    typer.Option(
        "--model",
        help="Model directory (default: the model shipped with liftcli, trained on its derived "
        "cohort).",
        show_default=False,
    ),
]
JsonOption = Annotated[bool, typer.Option("--json", help="Print JSON instead of a table.")]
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

PlotWidthOption = Annotated[int, typer.Option("--width", help="Plot width in characters.")]
PlotHeightOption = Annotated[int, typer.Option("--height", help="Plot height in lines.")]


def fault_option(help_text: str) -> Any:
    """``--fault KIND[:VALUE][@T_S]``, repeatable; each command lists the kinds it injects."""
    return typer.Option("--fault", metavar="KIND[:VALUE][@T_S]", help=help_text, show_default=False)


_stderr: Console | None = None
_stdout: Console | None = None


def console(**options: Any) -> Console:
    """A rich Console whose closed stdout raises ``BrokenPipeError``, as any other write does
    (rich's own answer is exit 1, an internal error here; the CLI edge makes it exit 141,
    liftcli/cli/app.py), and whose closed stderr drops what is left to say."""
    from rich.console import Console

    class _Console(Console):
        def on_broken_pipe(self) -> None:
            if self.stderr:
                silence(sys.stderr)
                return
            raise BrokenPipeError(errno.EPIPE, "the output was closed")

    return _Console(**options)


def silence(stream: TextIO) -> None:
    """``stream`` (stdout or stderr) is gone, a closed pipe or a full device: the rest goes to
    /dev/null, so that neither a later write nor the interpreter's flush at exit fails."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, stream.fileno())
        os.close(devnull)
    except (OSError, ValueError):  # no such stream to speak of
        pass


def fresh_consoles() -> None:
    """Forget the consoles: the next :func:`out_console` and :func:`err_console` are made for the
    streams and the terminal width of now. Called at the start of every invocation, so that one
    run in a process (a test's CliRunner, a tool that calls the app twice) never writes at the
    width or to the streams an earlier one had."""
    global _stdout, _stderr
    _stdout = _stderr = None


def err_console() -> Console:
    global _stderr
    if _stderr is None:
        _stderr = console(stderr=True, highlight=False)
    return _stderr


def out_console() -> Console:
    global _stdout
    if _stdout is None:
        _stdout = console(highlight=False)
    return _stdout


def say(line: str) -> None:
    """One line of a report on stdout: on a terminal wrapped at words, as the session's events
    are (the terminal itself would cut words in two); elsewhere (a pipe, a file) as it is."""
    out = out_console()
    if out.is_terminal:
        out.print(line, markup=False, highlight=False)
    else:
        typer.echo(line)


def fold_for_stderr(text: str) -> str:
    """``text`` for stderr: on a terminal each of its lines folded at words to the terminal's
    width (the terminal itself cut a question mid-word: "noth|ing"), continuation lines
    indented under the line's own indent, a trailing space kept (a prompt's); a line that
    gives a command to copy (it holds "liftcli ") is left whole, as is everything off a
    terminal."""
    import textwrap

    try:
        if not sys.stderr.isatty():
            return text
        width = max(20, os.get_terminal_size(sys.stderr.fileno()).columns)
    except (AttributeError, ValueError, OSError):
        return text

    def fold(line: str) -> str:
        if len(line) <= width or "liftcli " in line:
            return line
        indent = " " * (len(line) - len(line.lstrip(" ")) + 2)
        folded = textwrap.fill(
            line, width - 1, subsequent_indent=indent, break_long_words=False,
            break_on_hyphens=False,
        )  # fmt: skip
        return folded + (" " if line.endswith(" ") else "")

    return "\n".join(fold(line) for line in text.split("\n"))


def warn(message: str) -> None:
    """A warning: one line on stderr, never a failure (not even with stderr closed)."""
    try:
        typer.echo(f"liftcli: warning: {' '.join(message.split())}", err=True)
    except OSError:
        silence(sys.stderr)


def table_console() -> Console:
    """The console for tables: the terminal's width on a terminal; in a pipe or a file as wide
    as the table needs, so that no name is cut or wrapped (rich would fold it to 80 columns)."""
    out = out_console()
    if out.is_terminal:
        return out
    return console(highlight=False, width=100_000)


def plotext_figure() -> Any:
    """plotext, with a new figure. Its own ``clear_figure()`` leaves state behind (plotext
    5.3: a second plot in one process drew its axes over the first's), which a test run, or
    any caller that plots twice, meets."""
    import plotext as plt
    import plotext._core as core
    import plotext._global as glob
    from plotext._figure import _figure_class

    core._figure = glob.figure = _figure_class()
    return plt


def label_y_by_data(plt: Any, values: list[float], digits: int) -> None:
    """The current subplot's y axis from the data's least to its greatest, labelled at both:
    plotext's own labels sit at its rows' values, so a plot a few rows high read 414 mm at its
    bottom row where the lift ends at 347 mm. (Only the ends: a plot two rows high has no row
    for a third label, and plotext drew it over the top one.)"""
    lo, hi = min(values), max(values)
    if hi - lo < 10.0**-digits:
        lo, hi = lo - 10.0**-digits, hi + 10.0**-digits
    ticks = [lo, hi]
    plt.ylim(lo, hi)
    plt.yticks(ticks, [f"{v:.{digits}f}" for v in ticks])


def utc_time(stamp: str) -> str:
    """An ISO time from a record (``2026-12-24T08:57:20.163910+00:00``, ``...Z``) as every
    command shows one: ``2026-12-24 08:57:20 UTC``; text that is not one, made printable."""
    from datetime import UTC, datetime

    from liftcli.fileio import printable

    try:
        when = datetime.fromisoformat(stamp).astimezone(UTC)
    except ValueError:
        return printable(stamp)
    return f"{when:%Y-%m-%d %H:%M:%S} UTC"
