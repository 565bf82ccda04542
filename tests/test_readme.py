"""The README's command table is checked against the CLI (as sqlite-utils checks its docs):
every command of the CLI is in the table, and every flag and choice the table names exists on
the command it is written for."""

from __future__ import annotations

import re

import pytest
import typer
from conftest import REPO, parse_command_line

from liftcli.cli.app import app

README = REPO / "README.md"
FLAG = re.compile(r"^--?[a-z][a-z0-9-]*$")


def commands_table(text: str) -> list[str]:
    """The first cells of the table under "## Commands", one per row (header rows left out)."""
    section = text.split("\n## Commands\n", 1)[1].split("\n## ", 1)[0]
    cells = []
    for line in section.splitlines():
        if not line.startswith("|"):
            continue
        first = re.split(r"(?<!\\)\|", line)[1].strip()
        if first and not set(first) <= set("- ") and first != "command":
            cells.append(first)
    return cells


def spans(cell: str) -> list[str]:
    """The command lines of one cell: its backquoted spans, with markdown's ``\\|`` as ``|``."""
    return [s.replace("\\|", "|") for s in re.findall(r"`([^`]+)`", cell)]


def words_of(span: str) -> list[str]:
    """A span's words without the brackets and parentheses of its usage notation."""
    return [word for word, _ in bracketed(span)]


def bracketed(span: str) -> list[tuple[str, bool]]:
    """A span's words (after ``liftcli``), each with whether it is inside ``[...]``."""
    words: list[tuple[str, bool]] = []
    depth = 0
    for token in re.findall(r"[^\s\[\]()]+|[\[\]]", span):
        if token in "[]":
            depth += 1 if token == "[" else -1
        else:
            words.append((token, depth > 0))
    return words[1:] if words[:1] == [("liftcli", False)] else words


def resolve(words: list[str]) -> tuple[list[str], typer.main._click.Command]:  # type: ignore[name-defined]
    """The command a span is written for, found as the CLI finds it (``review SESSION.mcap``
    is ``review session``): its words and the click command."""
    path, ctx = parse_command_line(words, resilient=True)
    return path, ctx.command


def leaf_commands() -> set[str]:
    found: set[str] = set()

    def walk(command: object, path: list[str]) -> None:
        subs = getattr(command, "commands", None)
        if subs is None:
            found.add(" ".join(path))
            return
        for name, sub in subs.items():
            if not getattr(sub, "hidden", False):
                walk(sub, [*path, name])

    walk(typer.main.get_command(app), [])
    return found


ROWS = [span for cell in commands_table(README.read_text(encoding="utf-8")) for span in spans(cell)]


def test_the_table_is_found() -> None:
    assert len(ROWS) >= 15, ROWS


def test_every_command_is_in_the_table() -> None:
    listed = {" ".join(resolve(words_of(span))[0]) for span in ROWS}
    missing = sorted(leaf_commands() - listed)
    assert not missing, f"README.md's command table lacks: {', '.join(missing)}"


def choices_of(param: object) -> set[str]:
    """The values a choice option takes (none for another option)."""
    choices = getattr(getattr(param, "type", None), "choices", None)  # click's Choice
    if choices is None:  # typer's own descriptor (typer 0.29)
        desc = getattr(param, "type_descriptor", None)
        if desc is None or not desc.is_choice or desc.choices is None:
            return set()
        choices = desc.choices
    return {str(getattr(c, "value", c)) for c in choices}


def check_span(span: str) -> None:
    """One command line of the table against the CLI: its command exists, each flag it names
    is an option of that command (not a required one if written ``[--flag]``), and each
    ``a|b`` after a choice option names its choices."""
    marked = bracketed(span)
    words = [word for word, _ in marked]
    path, command = resolve(words)
    options = {
        opt: param
        for param in command.params
        for opt in (*param.opts, *getattr(param, "secondary_opts", ()))
        if opt.startswith("-")
    }
    where = f"README.md: `{span}` (liftcli {' '.join(path)})"
    for i, word in enumerate(words):
        if not FLAG.match(word):
            continue
        assert word in options, f"{where}: no option {word}"
        if marked[i][1]:
            assert not options[word].required, f"{where}: {word} is required, not [optional]"
        choices = choices_of(options[word])
        following = words[i + 1] if i + 1 < len(words) else ""
        if choices and following and not FLAG.match(following):
            unknown = [c for c in following.split("|") if c not in choices]
            assert not unknown, f"{where}: {word} has no choice {', '.join(unknown)}"


@pytest.mark.parametrize("span", ROWS)
def test_every_flag_the_table_names_exists(span: str) -> None:
    check_span(span)


def test_a_wrong_row_would_fail() -> None:
    """The check is the CLI's own resolution: a made-up flag, choice or command is caught."""
    assert resolve(words_of("liftcli review SESSION.mcap --json"))[0] == ["review", "session"]
    with pytest.raises(AssertionError, match="no option --no-such-flag"):
        check_span("liftcli review SESSION.mcap [--no-such-flag]")
    with pytest.raises(AssertionError, match="no choice blender"):
        check_span("liftcli trajectory preview ID [--viewer terminal|blender]")
    with pytest.raises(AssertionError, match="--port is required"):
        check_span("liftcli robot check [--port URL]")
    with pytest.raises(AssertionError, match="no such command"):
        check_span("liftcli logs no-such-command FILE")
