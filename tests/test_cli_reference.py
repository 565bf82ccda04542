"""docs/cli.md is generated from the commands' own help by the cog block it carries (as
sqlite-utils generates docs/cli-reference.rst): regenerated here, in this process, it must be
the file as committed, and it must be exactly what ``liftcli ... --help`` prints."""

from __future__ import annotations

import os
import re

import pytest
from cogapp import Cog
from conftest import REPO, cli_command, python_process
from typer.models import CommandInfo

from liftcli.cli import profile
from liftcli.cli.app import app

DOC = REPO / "docs" / "cli.md"
REGENERATE = ".venv/bin/python -m cogapp -r docs/cli.md"
ONE_LINE = re.compile(
    r"docs/cli\.md is stale \(line \d+ differs\): run `" + re.escape(REGENERATE) + "`"
)
HEADING = re.compile(r"#{2,3} (liftcli[a-z -]*)")


def generated(text: str) -> str:
    """docs/cli.md's text with its cog block's output made anew, as ``cog -r`` writes it."""
    return Cog().process_string(text, fname=str(DOC))


def stale(committed: str, fresh: str) -> str | None:
    """The one-line instruction when ``fresh`` differs from ``committed``, else None."""
    if fresh == committed:
        return None
    old, new = committed.splitlines(), fresh.splitlines()
    line = next((i for i, (a, b) in enumerate(zip(old, new, strict=False)) if a != b), None)
    where = f"line {line + 1}" if line is not None else "its length"
    return f"docs/cli.md is stale ({where} differs): run `{REGENERATE}`"


def pages(text: str) -> dict[str, str]:
    """Each command's help as the page shows it (the fenced block under its heading), by its
    heading (``liftcli profile create``)."""
    found: dict[str, str] = {}
    lines = iter(text.splitlines())
    for line in lines:
        heading = HEADING.fullmatch(line)
        if heading:
            for opening in lines:
                if opening == "```text":
                    break
            block = list(iter(lines.__next__, "```"))
            found[heading.group(1)] = "\n".join(block)
    return found


def _command_paths() -> list[list[str]]:
    """Every command and group of the click app, the hidden ones too, walked independently of
    the page's own code."""
    paths: list[list[str]] = []

    def walk(command: object, path: list[str]) -> None:
        paths.append(path)
        for name, sub in getattr(command, "commands", {}).items():
            walk(sub, [*path, name])

    walk(cli_command(), [])
    return paths


def test_the_reference_is_current() -> None:
    committed = DOC.read_text(encoding="utf-8")
    message = stale(committed, generated(committed))
    if message:
        pytest.fail(message, pytrace=False)


def test_a_changed_help_makes_it_stale(monkeypatch: pytest.MonkeyPatch) -> None:
    """A command's own help changed and the page not regenerated: the check above fails with
    its one-line instruction, and regenerating writes the new help on that command's page."""
    committed = DOC.read_text(encoding="utf-8")
    create = next(c for c in profile.app.registered_commands if c.name == "create")
    monkeypatch.setattr(create, "help", "Write a profile, differently.")
    fresh = generated(committed)
    message = stale(committed, fresh)
    assert message is not None and ONE_LINE.fullmatch(message), message
    assert "Write a profile, differently." in pages(fresh)["liftcli profile create"]
    assert "Write a profile, differently." not in pages(fresh)["liftcli profile list"]
    assert stale(committed, committed) is None


def test_a_new_command_makes_it_stale(monkeypatch: pytest.MonkeyPatch) -> None:
    """The page walks the app: a command registered since it was made gets a page of its own
    (and a line in the contents), so the check fails until it is regenerated."""
    committed = DOC.read_text(encoding="utf-8")

    def extra() -> None:
        """A command that appeared since the page was made."""

    added = CommandInfo(name="extra", callback=extra)
    monkeypatch.setattr(app, "registered_commands", [*app.registered_commands, added])
    fresh = generated(committed)
    message = stale(committed, fresh)
    assert message is not None and ONE_LINE.fullmatch(message), message
    assert "A command that appeared since the page was made." in pages(fresh)["liftcli extra"]
    assert "- [liftcli extra](#liftcli-extra)" in fresh.splitlines()


def _help(path: list[str]) -> None:
    """Run ``liftcli ... --help`` (its text to stdout) through the command's own ``main`` as the
    ``liftcli`` script runs it (not CliRunner, which wraps help at 80 columns on any terminal)."""
    with pytest.raises(SystemExit) as done:
        cli_command().main(args=[*path, "--help"], prog_name="liftcli")
    assert done.value.code == 0, path


def test_every_page_is_what_help_prints(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """One page per command and group, the hidden ones too, each the text ``--help`` prints on
    a terminal of 80 columns, and on a wider one (click's help stops at 80 columns)."""
    written = pages(DOC.read_text(encoding="utf-8"))
    paths = _command_paths()
    assert sorted(written) == sorted(" ".join(["liftcli", *p]) for p in paths)
    for columns in ("80", "200"):
        monkeypatch.setenv("COLUMNS", columns)
        for path in paths:
            capsys.readouterr()
            _help(path)
            printed = capsys.readouterr()
            assert printed.err == "", (path, printed.err)
            assert printed.out == written[" ".join(["liftcli", *path])] + "\n", (columns, path)


def test_the_help_is_plain_on_every_machine() -> None:
    """What makes the page the same bytes everywhere: every command renders click's plain help
    (no rich panels, whose boxes and colours follow the terminal), wrapped at a fixed width."""
    commands = [cli_command()]
    while commands:
        command = commands.pop()
        assert command.rich_markup_mode is None, command.name
        commands.extend(getattr(command, "commands", {}).values())
    text = DOC.read_text(encoding="utf-8")
    assert "\x1b" not in text and not set(text) & set("─│╭╮╰╯━┃")


@pytest.mark.subprocess
def test_the_page_is_what_the_installed_command_prints() -> None:
    """In a process of its own, on a pipe (no terminal: click's fallback of 80 columns), and
    with a narrow $COLUMNS the page is not made for (so the comparison can fail)."""
    written = pages(DOC.read_text(encoding="utf-8"))
    env = {k: v for k, v in os.environ.items() if k != "COLUMNS"}
    for columns, same in ((None, True), ("60", False)):
        done = python_process(
            "-m", "liftcli", "session", "run", "--help",
            env=env if columns is None else {**env, "COLUMNS": columns}, check=True,
        )  # fmt: skip
        assert (done.stdout == written["liftcli session run"] + "\n") is same, columns
