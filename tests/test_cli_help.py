"""Every command has --help ending with real examples (parsed against the CLI, the cheap ones
run), shell completion installs, and ``liftcli --help`` stays light (no numpy, torch, ...)."""

from __future__ import annotations

import json
import os
import shlex
import shutil
import subprocess
from pathlib import Path
from typing import Any

import pytest
import typer
from conftest import (
    BUNDLED_PROFILES,
    EXAMPLES,
    REPO,
    cli_command,
    parse_command_line,
    python_process,
)
from typer.testing import CliRunner

from liftcli import __version__
from liftcli.cli import examples as table
from liftcli.cli.app import app, app_for
from liftcli.cli.examples import Example

try:  # typer >= 0.22 vendors click
    from typer._click.exceptions import UsageError
except ImportError:  # pragma: no cover - older typer depends on click
    from click import UsageError  # type: ignore[no-redef,assignment]

HEAVY = ("torch", "scipy", "rerun", "meshcat", "numpy")


def _command_paths(*, hidden: bool = False) -> list[list[str]]:
    """Every group and command of the click app, as the words that invoke it (the hidden
    ones too with ``hidden``: ``review session`` is what ``review SESSION.mcap`` runs)."""
    paths: list[list[str]] = []

    def walk(command: object, path: list[str]) -> None:
        paths.append(path)
        for name, sub in sorted(getattr(command, "commands", {}).items()):
            if hidden or not getattr(sub, "hidden", False):
                walk(sub, [*path, name])

    walk(cli_command(), [])  # the app as click's objects, built once per run
    return paths


COMMANDS = _command_paths()
ALL_COMMANDS = _command_paths(hidden=True)


def test_the_walk_finds_the_commands() -> None:
    names = {" ".join(p) for p in COMMANDS}
    for expected in (
        "",
        "profile",
        "profile create",
        "profile list",
        "profile show",
        "profile validate",
        "trajectory",
        "trajectory generate",
        "trajectory preview",
    ):
        assert expected in names


@pytest.mark.parametrize("path", COMMANDS, ids=lambda p: " ".join(p) or "liftcli")
@pytest.mark.parametrize("flag", ["--help", "-h"])
def test_every_command_has_help(path: list[str], flag: str) -> None:
    result = CliRunner().invoke(app, [*path, flag])
    assert result.exit_code == 0, result.stderr
    assert result.stdout.startswith("Usage: ") or "Usage: " in result.stdout
    assert " ".join(["liftcli", *path]) in result.stdout
    assert result.stderr == ""
    assert "Traceback" not in result.stdout


GROUPS = [p for p in COMMANDS if any(q[: len(p)] == p and len(q) == len(p) + 1 for q in COMMANDS)]


@pytest.mark.parametrize("path", GROUPS, ids=lambda p: " ".join(p) or "liftcli")
def test_a_groups_listing_says_each_command_whole_at_80_columns(path: list[str]) -> None:
    """click cuts a command's first sentence to fit its listing ("Replay a session: the 3-D
    figure on the session's timeline;..."): each command says itself in a short help that fits."""
    result = CliRunner().invoke(app, [*path, "--help"], env={"COLUMNS": "80"})
    assert result.exit_code == 0, result.stderr
    listing = result.stdout.split("Commands:\n", 1)[1].split("\n\n", 1)[0]
    cut = [line.strip() for line in listing.splitlines() if line.rstrip().endswith("...")]
    assert cut == []


@pytest.mark.parametrize("path", ALL_COMMANDS[1:], ids=lambda p: " ".join(p))
def test_the_root_with_one_command_says_what_the_whole_says(path: list[str]) -> None:
    """``liftcli.cli.main`` runs a command through ``app_for``: the root with that command
    alone. Its help, and its error for a bad option, are the whole app's."""
    one = app_for(path)
    assert len(one.registered_groups) + len(one.registered_commands) == 1
    for args in ([*path, "--help"], [*path, "--no-such-option"]):
        whole, alone = CliRunner().invoke(app, args), CliRunner().invoke(one, args)
        assert (alone.exit_code, alone.stdout, alone.stderr) == (
            whole.exit_code,
            whole.stdout,
            whole.stderr,
        )


def test_a_word_that_is_no_command_gets_the_whole_app() -> None:
    for args in ([], ["--version"], ["nope"], ["--install-completion"]):
        assert app_for(args) is app
    assert len(app_for(["logs", "info"]).registered_groups) == 1


def test_version() -> None:
    result = CliRunner().invoke(app, ["--version"])
    assert result.exit_code == 0
    assert result.stdout.strip() == f"liftcli {__version__}"


DRIVER = f"""
import json, sys
import liftcli.cli.app as cli_app
try:
    cli_app.app(["--help"], prog_name="liftcli")
except SystemExit as exc:
    code = exc.code
heavy = sorted(m for m in sys.modules if m.split(".")[0] in {HEAVY!r})
sys.stderr.write("\\nRESULT " + json.dumps({{"code": code, "heavy": heavy}}) + "\\n")
"""


@pytest.mark.subprocess
def test_help_imports_nothing_heavy() -> None:
    """In a fresh interpreter: import the app, run ``liftcli --help``, inspect sys.modules."""
    done = python_process("-c", DRIVER)
    result_line = [ln for ln in done.stderr.splitlines() if ln.startswith("RESULT ")]
    assert result_line, done.stderr
    result = json.loads(result_line[-1].removeprefix("RESULT "))
    assert result["code"] in (0, None)
    assert result["heavy"] == []
    assert "Usage: liftcli" in done.stdout


@pytest.mark.subprocess
def test_python_m_liftcli_help_import_time() -> None:
    """``python -m liftcli --help`` as a whole process: it works, and -X importtime shows no
    heavy package (a second look, independent of the driver above)."""
    done = python_process("-X", "importtime", "-m", "liftcli", "--help")
    assert done.returncode == 0, done.stderr[-2000:]
    assert "Usage: liftcli" in done.stdout
    imported = {
        line.split("|")[-1].strip().split(".")[0]
        for line in done.stderr.splitlines()
        if line.startswith("import time:") and "|" in line
    }
    assert "typer" in imported  # the parse works (it saw the imports)
    assert not imported & set(HEAVY), sorted(imported & set(HEAVY))


# --- Examples: every page ends with them, every one parses, the cheap ones run ----------------


def _page_id(path: list[str]) -> str:
    return " ".join(["liftcli", *path])


@pytest.mark.parametrize("path", ALL_COMMANDS, ids=_page_id)
def test_every_help_ends_with_its_examples(path: list[str]) -> None:
    key = " ".join(path)
    assert table.EXAMPLES.get(key), (
        f"'{_page_id(path)}' has no examples: give it one or two in EXAMPLES "
        f"(liftcli/cli/examples.py) under {key!r}"
    )
    assert 1 <= len(table.EXAMPLES[key]) <= 2, f"'{_page_id(path)}': one or two examples"
    result = CliRunner().invoke(app, [*path, "--help"])
    assert result.exit_code == 0, result.stderr
    help_lines = result.stdout.rstrip("\n").splitlines()
    # the section comes after the options and the subcommands ...
    heading = help_lines.index("  Examples:")
    sections = [i for i, ln in enumerate(help_lines) if ln in ("Options:", "Commands:")]
    assert sections and max(sections) < heading, result.stdout
    # ... each example on a line of its own, exactly as written (no rewrap, brackets kept) ...
    for example in table.EXAMPLES[key]:
        assert f"    {example.line}" in help_lines[heading:], (example.line, result.stdout)
    # ... and the page ends with the section as the table renders it
    epilog = table.epilog(key)
    assert epilog is not None
    rendered = ["  " + ln for ln in epilog.splitlines()[1:]]  # minus click's no-rewrap marker
    assert help_lines[heading:] == rendered, result.stdout


def test_the_table_names_only_commands_of_the_cli() -> None:
    pages = {" ".join(p) for p in ALL_COMMANDS}
    unknown = sorted(set(table.EXAMPLES) - pages)
    assert not unknown, f"EXAMPLES has pages for commands the CLI does not have: {unknown}"


# each command line once (the same line may be told differently on two pages)
ALL_EXAMPLES = sorted(
    {(e.line, e.exit_code, e.needs): e for v in table.EXAMPLES.values() for e in v}.values()
)
RUNNABLE = [e for e in ALL_EXAMPLES if not e.needs]


def _argv(example: Example) -> list[str]:
    words = shlex.split(example.line)
    assert words[0] == "liftcli", example.line
    return words[1:]


def _check_values(path: list[str], params: dict[str, Any]) -> None:
    """For an example the test cannot run: what the command checks first, by the core's own
    parsers (the robot's kind and address, the emulator's faults and address)."""
    from liftcli.link.client import parse_port
    from liftcli.link.emulator import parse_emulator_faults, parse_listen
    from liftcli.robot.factory import check_robot_arguments

    command = " ".join(path)
    if command == "session run":
        check_robot_arguments(str(params["robot"]), params["port"], tuple(params["fault"] or ()))
    if command in ("session run", "robot check", "robot conformance") and params.get("port"):
        parse_port(params["port"])
    if command == "robot emulate":
        parse_emulator_faults(tuple(params["fault"] or ()))
        parse_listen(params["listen"], allow_remote=params["allow_remote"])


@pytest.mark.parametrize("example", ALL_EXAMPLES, ids=lambda e: e.line)
def test_every_example_parses_against_the_cli(example: Example) -> None:
    try:
        path, ctx = parse_command_line(_argv(example))
    except UsageError as exc:
        pytest.fail(f"'{example.line}' does not parse: {exc.format_message()}")
    assert path and " ".join(path) in table.EXAMPLES
    if example.needs:
        _check_values(path, ctx.params)


def test_a_bad_example_would_fail() -> None:
    """The parse above is the CLI's: a flag the command lacks and a bad choice are refused."""
    with pytest.raises(UsageError, match="--no-such-flag"):
        parse_command_line(["profile", "show", "demo", "--no-such-flag"])
    with pytest.raises(UsageError, match="blender"):
        parse_command_line(["trajectory", "preview", "demo", "--viewer", "blender"])
    with pytest.raises(UsageError, match="Missing parameter"):
        parse_command_line(["profile", "show"])


def _writes(example: Example) -> str | None:
    """The file among WRITTEN_BY that this example writes, if any."""
    return next((f for f, e in table.WRITTEN_BY.items() if e == example), None)


@pytest.fixture(scope="module")
def workspace(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A clone's bundled data (profiles copied, so that examples may write there) plus the
    files that examples write and other examples read, made by running those examples."""
    root = tmp_path_factory.mktemp("examples")
    shutil.copytree(BUNDLED_PROFILES, root / "profiles")
    (root / "examples").symlink_to(EXAMPLES)
    (root / "liftcli").mkdir()
    (root / "liftcli" / "data").symlink_to(REPO / "liftcli" / "data")
    with pytest.MonkeyPatch.context() as mp:
        mp.delenv("LIFTCLI_PROFILES", raising=False)
        mp.chdir(root)
        for name, example in table.WRITTEN_BY.items():
            result = CliRunner().invoke(app, _argv(example))
            assert result.exit_code == 0 and Path(name).is_file(), (example.line, result.stderr)
    return root


@pytest.mark.slow
@pytest.mark.parametrize("example", RUNNABLE, ids=lambda e: e.line)
def test_every_cheap_example_runs(
    example: Example, workspace: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Run as written from a fresh copy of the workspace: the exit code the table says, no
    traceback, and no file it writes was there before (its own output removed first)."""
    here = tmp_path / "clone"
    shutil.copytree(workspace, here, symlinks=True)
    own = _writes(example)
    if own is not None:
        (here / own).unlink()
    monkeypatch.delenv("LIFTCLI_PROFILES", raising=False)
    monkeypatch.chdir(here)
    result = CliRunner().invoke(app, _argv(example))
    assert result.exit_code == example.exit_code, (example.line, result.stdout, result.stderr)
    assert "Traceback" not in result.stdout + result.stderr
    if example.exit_code == 0:
        assert "error" not in result.stderr, result.stderr
    if own is not None:
        assert (here / own).is_file()


def test_examples_read_only_what_the_clone_or_another_example_has() -> None:
    """Every relative path an example names exists in the repository or is written by the
    example WRITTEN_BY names (or is the example's own output, after --out or --save)."""
    outputs = {"--out", "--save"}
    for example in ALL_EXAMPLES:
        words = _argv(example)
        for i, word in enumerate(words):
            if "/" not in word or word.startswith(("socket:", "tcp:", "/dev/")) or "://" in word:
                continue
            if i and words[i - 1] in outputs:
                continue
            written = any(Path(word) in (Path(f), *Path(f).parents) for f in table.WRITTEN_BY)
            assert (REPO / word).exists() or written, (example.line, word)


# --- Shell completion --------------------------------------------------------------------------


def test_help_offers_completion() -> None:
    result = CliRunner().invoke(app, ["--help"])
    assert "--install-completion" in result.stdout
    assert "--show-completion" in result.stdout


def _liftcli(args: list[str], env: dict[str, str]) -> subprocess.CompletedProcess[str]:
    return python_process("-m", "liftcli", *args, env={**os.environ, **env})


@pytest.mark.subprocess
@pytest.mark.parametrize(
    ("words", "expected"),
    [
        ("liftcli prof", {"profile"}),
        ("liftcli trajectory ", {"generate", "preview", "envelope"}),
        ("liftcli trajectory preview demo --viewer ", {"terminal", "rerun", "meshcat"}),
    ],
)
def test_completion_completes_commands_and_choices(words: str, expected: set[str]) -> None:
    """What bash's completion function asks liftcli (the script --show-completion prints)."""
    cword = len(words.split()) - (0 if words.endswith(" ") else 1)
    done = _liftcli(
        [], {"_LIFTCLI_COMPLETE": "complete_bash", "COMP_WORDS": words, "COMP_CWORD": str(cword)}
    )
    assert done.returncode == 0, done.stderr
    assert set(done.stdout.split()) >= expected, done.stdout


@pytest.mark.subprocess
def test_install_completion_writes_the_script(tmp_path: Path) -> None:
    env = {"HOME": str(tmp_path), "_TYPER_COMPLETE_TEST_DISABLE_SHELL_DETECTION": "1"}
    shown = _liftcli(["--show-completion", "bash"], env)
    assert shown.returncode == 0, shown.stderr
    assert "_LIFTCLI_COMPLETE=complete_bash" in shown.stdout
    done = _liftcli(["--install-completion", "bash"], env)
    assert done.returncode == 0, done.stderr
    script = tmp_path / ".bash_completions" / "liftcli.sh"
    assert "_LIFTCLI_COMPLETE=complete_bash" in script.read_text()
    assert str(script) in (tmp_path / ".bashrc").read_text()


@pytest.mark.subprocess
def test_help_imports_only_typer_beside_the_standard_library() -> None:
    """The start-up budget, as imports: --help (with completion offered) loads typer and its
    own dependencies, the CLI's modules, and nothing else from outside the standard library
    (rich alone is about 130 ms)."""
    probe = (
        "import contextlib, io, json, sys\n"
        "before = set(sys.modules)\n"
        "from liftcli.cli import main\n"
        "with contextlib.redirect_stdout(io.StringIO()):\n    main(['--help'])\n"
        "new = {m.split('.')[0] for m in set(sys.modules) - before}\n"
        "print(json.dumps(sorted(new - set(sys.stdlib_module_names))))\n"
    )
    done = python_process("-c", probe)
    assert done.returncode == 0, done.stderr
    outside = set(json.loads(done.stdout))
    assert outside <= {"liftcli", "typer", "shellingham", "annotated_doc"}, sorted(outside)


def test_examples_are_shown_as_written(monkeypatch: pytest.MonkeyPatch) -> None:
    """Through the app's own help formatting (its markup mode, the way app.py applies the
    table): line breaks kept, nothing rewrapped, and brackets shown, not read as markup."""
    from liftcli.cli.app import _add_examples

    tiny = typer.Typer(rich_markup_mode=app.rich_markup_mode, add_completion=False)

    @tiny.command("x")
    def _x() -> None:
        """A command."""

    @tiny.command("y")
    def _y() -> None:
        """Another."""

    odd = Example("liftcli x [bold]--fault[/bold] KIND[:VALUE][@T_S]", "[red]red[/red] " * 30)
    monkeypatch.setitem(table.EXAMPLES, "x", (odd,))
    _add_examples(tiny)
    result = CliRunner().invoke(tiny, ["x", "--help"])
    lines = result.stdout.splitlines()
    assert f"    {odd.line}" in lines, result.stdout
    described = [ln.strip() for ln in lines[lines.index(f"    {odd.line}") + 1 :]]
    assert " ".join(described) == odd.what.strip()
    wrapped = [ln for ln in lines if "[red]" in ln]  # the markup is shown, not applied
    assert len(wrapped) > 1 and all(len(ln) <= 78 for ln in wrapped)


def test_an_invocation_never_inherits_an_earlier_ones_width(runner: CliRunner) -> None:
    """The consoles are made afresh per invocation: a narrow run first does not fold a wide
    one's table (tests run in any order, and in one process)."""
    args = ["profile", "list", "--profiles-dir", str(BUNDLED_PROFILES)]
    narrow = runner.invoke(app, args, env={"COLUMNS": "30"})
    wide = runner.invoke(app, args, env={"COLUMNS": "200"})
    assert narrow.exit_code == wide.exit_code == 0, (narrow.stderr, wide.stderr)
    assert max(map(len, wide.stdout.splitlines())) > 30
    assert max(map(len, narrow.stdout.splitlines())) <= 30
