"""Every command has --help, and ``liftcli --help`` stays light (no numpy, scipy, torch, ...)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
import typer
from typer.testing import CliRunner

from liftcli import __version__
from liftcli.cli.app import app

HEAVY = ("torch", "scipy", "rerun", "meshcat", "numpy")


def _command_paths() -> list[list[str]]:
    """Every group and command of the typer app, as the words that invoke it."""
    paths: list[list[str]] = []

    def walk(command: object, path: list[str]) -> None:
        paths.append(path)
        for name, sub in sorted(getattr(command, "commands", {}).items()):
            if not getattr(sub, "hidden", False):
                walk(sub, [*path, name])

    walk(typer.main.get_command(app), [])
    return paths


COMMANDS = _command_paths()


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


def test_help_imports_nothing_heavy() -> None:
    """In a fresh interpreter: import the app, run ``liftcli --help``, inspect sys.modules."""
    done = subprocess.run(
        [sys.executable, "-c", DRIVER], capture_output=True, text=True, timeout=60, check=False
    )
    result_line = [ln for ln in done.stderr.splitlines() if ln.startswith("RESULT ")]
    assert result_line, done.stderr
    result = json.loads(result_line[-1].removeprefix("RESULT "))
    assert result["code"] in (0, None)
    assert result["heavy"] == []
    assert "Usage: liftcli" in done.stdout


def test_python_m_liftcli_help_import_time() -> None:
    """``python -m liftcli --help`` as a whole process: it works, and -X importtime shows no
    heavy package (a second look, independent of the driver above)."""
    done = subprocess.run(
        [sys.executable, "-X", "importtime", "-m", "liftcli", "--help"],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    assert "Usage: liftcli" in done.stdout
    imported = {
        line.split("|")[-1].strip().split(".")[0]
        for line in done.stderr.splitlines()
        if line.startswith("import time:") and "|" in line
    }
    assert "typer" in imported  # the parse works (it saw the imports)
    assert not imported & set(HEAVY), sorted(imported & set(HEAVY))
