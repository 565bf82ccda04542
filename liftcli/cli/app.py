"""The typer application: command groups joined with ``add_typer``; errors mapped once here."""

from __future__ import annotations

import copy
import errno
import os
import sys
import traceback
from collections.abc import Sequence
from typing import Any

import typer
from typer.core import TyperGroup

try:  # typer >= 0.22 vendors click
    from typer._click import exceptions as click_exc
except ImportError:  # pragma: no cover - older typer depends on click
    # the same module under its older name; mypy sees both branches
    from click import exceptions as click_exc  # type: ignore[no-redef]

from liftcli import __version__
from liftcli.cli import examples, flags
from liftcli.cli.common import fresh_consoles, silence
from liftcli.errors import EXIT_BAD_INPUT, EXIT_INTERNAL, EXIT_OUTPUT_CLOSED, LiftError


def _one_line(text: str) -> str:
    return " ".join(text.split())


class LiftGroup(TyperGroup):
    """Runs the CLI and turns every failure into one line on stderr and an exit code.

    0 done, 1 internal error, 2 bad input (usage errors included), 3 protective stop.
    """

    # A BrokenPipeError becomes _OutputClosed before click's main sees it (it would exit 1):
    # while parsing (``--help``) and while running.

    def make_context(self, *args: Any, **kwargs: Any) -> Any:
        try:
            return super().make_context(*args, **kwargs)
        except BrokenPipeError:
            raise _OutputClosed from None

    def invoke(self, ctx: Any) -> Any:
        try:
            return super().invoke(ctx)
        except BrokenPipeError:
            raise _OutputClosed from None

    def main(self, *args: Any, **kwargs: Any) -> Any:
        kwargs["standalone_mode"] = False
        fresh_consoles()  # each invocation sees its own streams and width, in-process too
        try:
            rv = super().main(*args, **kwargs)
        except _OutputClosed:
            silence(sys.stdout)
            silence(sys.stderr)
            sys.exit(EXIT_OUTPUT_CLOSED)
        except LiftError as exc:
            _fail(f"error: {flags.message(exc)}", exc.exit_code)
        except click_exc.NoArgsIsHelpError as exc:
            typer.echo(exc.ctx.get_help() if exc.ctx else str(exc), err=True)
            sys.exit(EXIT_BAD_INPUT)
        except click_exc.UsageError as exc:
            hint = f" (see '{exc.ctx.command_path} --help')" if exc.ctx else ""
            _fail(f"error: {exc.format_message()}{hint}", EXIT_BAD_INPUT)
        except typer.Abort:
            _fail("aborted", 130)
        except click_exc.ClickException as exc:
            _fail(f"error: {exc.format_message()}", exc.exit_code)
        except KeyboardInterrupt:
            _fail("interrupted", 130)
        except Exception as exc:  # a bug: say so in one line, keep the traceback for a developer
            if isinstance(exc, OSError) and _stdout_refuses(exc):
                # stdout on a full device (or a failing one): the environment, not a bug
                silence(sys.stdout)
                said = os.strerror(exc.errno or 0)
                _fail(
                    f"error: cannot write to stdout: {said}; what the command wrote to files "
                    "before its report stays written",
                    EXIT_BAD_INPUT,
                )
            if os.environ.get("LIFTCLI_DEBUG"):
                traceback.print_exc()
            _fail(
                f"internal error: {type(exc).__name__}: {exc} (set LIFTCLI_DEBUG=1 for details)",
                EXIT_INTERNAL,
            )
        sys.exit(rv if isinstance(rv, int) else 0)


_DEVICE_ERRORS = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EFBIG, errno.EIO})


def _stdout_refuses(exc: OSError) -> bool:
    """Whether ``exc`` is stdout's: a full or failing device (``>/dev/full``, a full disk), not
    a bug elsewhere. Told by asking stdout to take one newline itself (the stream's buffer is
    gone with the error): a device that refuses it refuses the output."""
    if exc.errno not in _DEVICE_ERRORS:
        return False
    try:
        os.write(sys.stdout.fileno(), b"\n")
    except OSError as again:
        return again.errno in _DEVICE_ERRORS
    except ValueError:  # no descriptor (a test's captured stream): not a device
        return False
    return False


class _OutputClosed(Exception):
    """stdout's (or stderr's) reader went away: a ``BrokenPipeError`` while writing."""


def _fail(message: str, code: int) -> None:
    try:
        typer.echo(f"liftcli: {_one_line(message)}", err=True)
    except OSError:  # stderr closed: the code still says it
        silence(sys.stderr)
    sys.exit(code)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"liftcli {__version__}")
        raise typer.Exit()


app = typer.Typer(
    cls=LiftGroup,
    name="liftcli",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    # Plain help: rich-formatted help imports ~130 ms of rich and markdown-it on every --help.
    rich_markup_mode=None,
    # --install-completion / --show-completion: typer imports its completion code for every
    # run anyway, so offering it costs two parameters, not an import.
    add_completion=True,
    context_settings={"help_option_names": ["-h", "--help"]},
)


@app.callback()
def _root(
    version: bool = typer.Option(
        False, "--version", callback=_version, is_eager=True, help="Print the version and exit."
    ),
) -> None:
    """Comfortable lift trajectories for a piggyback patient-transfer robot.

    Exit codes: 0 done, 1 internal error, 2 bad input, 3 protective stop, 141 output closed
    before it was all written. Tab completion for
    bash, zsh, fish or PowerShell: liftcli --install-completion.
    """


def _register() -> None:
    # Each command module imports only typer at the top; the core loads inside its commands.
    from liftcli.cli import (
        envelope,
        logs,
        model,
        profile,
        replay,
        review,
        robot,
        session,
        trajectory,
    )

    app.add_typer(profile.app, name="profile")
    app.add_typer(model.app, name="model")
    app.add_typer(trajectory.app, name="trajectory")
    trajectory.app.command(
        "envelope", short_help="Which people the robot's workspace and limits serve."
    )(envelope.envelope)
    app.add_typer(session.app, name="session")
    app.command("replay", short_help="Replay a session in 3-D with its force plots.")(replay.replay)
    app.add_typer(review.app, name="review", short_help="Review, compare and rate recorded lifts.")
    app.add_typer(logs.app, name="logs")
    app.add_typer(
        robot.app, name="robot", short_help="The hardware link: check or emulate a robot."
    )


def _add_examples(typer_app: typer.Typer, path: tuple[str, ...] = ()) -> None:
    """Give every command and group the "Examples" section of its help, from one table
    (liftcli/cli/examples.py); a command the table lacks gets none (and fails its test)."""
    from typer.main import get_command_name

    def with_examples(own: Any, words: tuple[str, ...]) -> str | None:
        text = examples.epilog(" ".join(words))
        own = own if isinstance(own, str) else None  # typer's "not set" is a placeholder
        if own and text and own.endswith(text):  # applied already
            return own
        return "\n\n".join(t for t in (own, text) if t) or None

    if not path:
        typer_app.info.epilog = with_examples(typer_app.info.epilog, ())
    for command in typer_app.registered_commands:
        assert command.callback is not None
        name = command.name or get_command_name(command.callback.__name__)
        command.epilog = with_examples(command.epilog, (*path, name))
    for group in typer_app.registered_groups:
        assert group.name and group.typer_instance is not None
        words = (*path, group.name)
        group.epilog = with_examples(group.epilog, words)
        _add_examples(group.typer_instance, words)


def app_for(args: Sequence[str]) -> typer.Typer:
    """The application to run ``args`` with: when the first word names a command or a group,
    the root with that one alone; otherwise (an option, a typo, no word) the whole of it.

    typer turns every registered command into click's objects before it runs one, about 20 ms
    for all of liftcli's 28; ``logs info`` has a budget (issue 11 point 6). What runs, its help
    and its errors are the same either way (``tests/test_cli_help.py`` compares them)."""
    from typer.main import get_command_name

    if not args:
        return app
    groups = [g for g in app.registered_groups if g.name == args[0]]
    commands = [
        c
        for c in app.registered_commands
        if c.callback is not None and (c.name or get_command_name(c.callback.__name__)) == args[0]
    ]
    if not groups and not commands:
        return app
    one = copy.copy(app)
    one.registered_groups, one.registered_commands = groups, commands
    return one


_register()
_add_examples(app)
