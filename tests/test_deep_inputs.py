"""Small files built to break a parser rather than to be read: arrays nested a thousand deep
(TOML, JSON) and a CSV cell over the csv module's 128 KiB limit. Each is bad input, exit 2 in
one line naming the file; never an internal error (found by attacking the tool: 2 KB of
nested TOML was a RecursionError, exit 1, and broke ``profile list`` for the whole folder)."""

from __future__ import annotations

import shutil
from collections.abc import Callable
from pathlib import Path

import pytest
from conftest import BUNDLED_PROFILES, assert_bad_input
from typer.testing import CliRunner

from liftcli.cli.app import app

DEEP_TOML = "a = " + "[" * 1000 + "]" * 1000 + "\n"
DEEP_JSON = "[" * 100_000 + "]" * 100_000 + "\n"
LONG_CELL = "a" * 200_000 + "\n"


def _file(name: str, text: str) -> Callable[[Path], Path]:
    def write(folder: Path) -> Path:
        path = folder / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
        return path

    return write


CASES = {
    "profile validate": (_file("deep.toml", DEEP_TOML), ["profile", "validate", "{f}"]),
    "robot config": (
        _file("robot.toml", DEEP_TOML),
        ["trajectory", "generate", "demo", "--json", "--robot-config", "{f}"],
    ),
    "forces file": (
        _file("forces.csv", LONG_CELL),
        ["trajectory", "generate", "demo", "--json", "--forces", "{f}"],
    ),
    "cohort file": (_file("cohort.csv", LONG_CELL), ["model", "evaluate", "{f}"]),
    "model file": (_file("m/model.json", DEEP_JSON), ["model", "info", "--model", "{d}"]),
}
WORDS = {
    "profile validate": "not valid TOML (nested too deeply)",
    "robot config": "not valid TOML (nested too deeply)",
    "forces file": "line 1: not a CSV row (field larger than field limit",
    "cohort file": "line 1: not a CSV row (field larger than field limit",
    "model file": "not valid JSON (nested too deeply)",
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_a_file_built_to_break_the_parser_is_bad_input(case: str, tmp_path: Path) -> None:
    make, template = CASES[case]
    path = make(tmp_path)
    args = [a.format(f=path, d=path.parent) for a in template]
    profiles = tmp_path / "profiles"
    shutil.copytree(BUNDLED_PROFILES, profiles)
    if args[0] in ("trajectory",):
        args += ["--profiles-dir", str(profiles)]
    line = assert_bad_input(CliRunner().invoke(app, args))
    assert path.name in line and WORDS[case] in line, line


def test_a_deeply_nested_profile_is_skipped_by_the_listing(tmp_path: Path) -> None:
    """One such file in the folder does not take the others with it."""
    profiles = tmp_path / "profiles"
    shutil.copytree(BUNDLED_PROFILES, profiles)
    (profiles / "deep.toml").write_text(DEEP_TOML)
    result = CliRunner().invoke(app, ["profile", "list", "--json", "--profiles-dir", str(profiles)])
    assert result.exit_code == 0, result.stderr
    assert "demo" in result.stdout
    assert "skipped deep.toml" in result.stderr and "nested too deeply" in result.stderr
