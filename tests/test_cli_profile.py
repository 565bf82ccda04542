"""``liftcli profile``: every command's happy path, and every bad input in one table.

A bad input exits 2 with exactly one stderr line starting ``liftcli: error:``, no traceback,
and leaves every file as it was.
"""

from __future__ import annotations

import json
import stat
from collections.abc import Callable
from pathlib import Path

import pytest
from conftest import assert_bad_input, snapshot
from typer.testing import CliRunner

from liftcli.cli.app import app
from liftcli.profiles import load_profile

# ---------------------------------------------------------------------------------------------
# Happy paths.


def test_create_writes_private_profile(runner: CliRunner, tmp_path: Path) -> None:
    folder = tmp_path / "profiles"
    result = runner.invoke(
        app,
        [
            "profile", "create", "p-07", "--height-mm", "1736", "--weight-kg", "68.8",
            "--sex", "female", "--note", 'no "names" here', "--profiles-dir", str(folder),
        ],
    )  # fmt: skip
    assert result.exit_code == 0, result.stderr
    assert result.stdout.strip() == f"wrote {folder / 'p-07.toml'}"
    assert result.stderr == ""
    path = folder / "p-07.toml"
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    p = load_profile("p-07", folder)
    assert (p.height_mm, p.weight_kg, p.sex, p.note) == (1736, 68.8, "female", 'no "names" here')


def test_create_force_overwrites(runner: CliRunner, profiles_dir: Path) -> None:
    args = ["profile", "create", "demo", "--height-mm", "1800", "--weight-kg", "80"]
    result = runner.invoke(app, [*args, "--force", "--profiles-dir", str(profiles_dir)])
    assert result.exit_code == 0, result.stderr
    assert load_profile("demo", profiles_dir).weight_kg == 80
    assert stat.S_IMODE((profiles_dir / "demo.toml").stat().st_mode) == 0o600


def test_profiles_dir_from_environment(runner: CliRunner, tmp_path: Path) -> None:
    env_dir, flag_dir = tmp_path / "env", tmp_path / "flag"
    args = ["profile", "create", "p1", "--height-mm", "1700", "--weight-kg", "70"]
    result = runner.invoke(app, args, env={"LIFTCLI_PROFILES": str(env_dir)})
    assert result.exit_code == 0, result.stderr
    assert (env_dir / "p1.toml").is_file()
    result = runner.invoke(
        app, [*args, "--profiles-dir", str(flag_dir)], env={"LIFTCLI_PROFILES": str(env_dir)}
    )
    assert result.exit_code == 0, result.stderr
    assert (flag_dir / "p1.toml").is_file()  # the flag wins over the variable
    result = runner.invoke(app, ["profile", "show", "p1"], env={"LIFTCLI_PROFILES": str(env_dir)})
    assert result.exit_code == 0 and "p1" in result.stdout


def test_default_folder_is_cwd_profiles(
    runner: CliRunner, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    result = runner.invoke(
        app, ["profile", "create", "p1", "--height-mm", "1700", "--weight-kg", "70"]
    )
    assert result.exit_code == 0, result.stderr
    assert (tmp_path / "profiles" / "p1.toml").is_file()


def test_list(runner: CliRunner, profiles_dir: Path) -> None:
    result = runner.invoke(app, ["profile", "list", "--profiles-dir", str(profiles_dir)])
    assert result.exit_code == 0, result.stderr
    for pid in ("demo", "subject1", "subject2", "subject3"):
        assert pid in result.stdout
    assert "1610" in result.stdout and "68.8" in result.stdout
    result = runner.invoke(app, ["profile", "list", "--json", "--profiles-dir", str(profiles_dir)])
    assert result.exit_code == 0, result.stderr
    listed = {p["id"]: p for p in json.loads(result.stdout)}
    assert listed["subject2"] == {
        "id": "subject2",
        "height_mm": 1736,
        "weight_kg": 68.8,
        "sex": "male",
        "note": "paper Table 4, subject2",
    }


def test_list_warns_about_invalid_files(runner: CliRunner, profiles_dir: Path) -> None:
    (profiles_dir / "broken.toml").write_text("id = [", encoding="utf-8")
    result = runner.invoke(app, ["profile", "list", "--json", "--profiles-dir", str(profiles_dir)])
    assert result.exit_code == 0
    assert result.stderr.startswith("liftcli: warning: skipped broken.toml:")
    assert len(result.stderr.splitlines()) == 1
    assert "demo" in {p["id"] for p in json.loads(result.stdout)}


def test_show(runner: CliRunner, profiles_dir: Path) -> None:
    result = runner.invoke(
        app, ["profile", "show", "subject1", "--profiles-dir", str(profiles_dir)]
    )
    assert result.exit_code == 0, result.stderr
    assert "subject1" in result.stdout and "1727 mm" in result.stdout
    assert "calf_length_mm: 411" in result.stdout  # 0.238 x 1727 mm
    result = runner.invoke(
        app, ["profile", "show", "subject1", "--json", "--profiles-dir", str(profiles_dir)]
    )
    doc = json.loads(result.stdout)
    assert doc["height_mm"] == 1727 and doc["weight_kg"] == 64.3
    assert doc["derived"]["calf_length_mm"] == round(0.238 * 1727)
    assert doc["derived"]["modelled_weight_n"] == round(0.904 * 64.3 * 9.81, 1)
    assert doc["derived"]["bmi_kg_m2"] == 21.6  # Table 4


def test_validate(runner: CliRunner, profiles_dir: Path) -> None:
    path = profiles_dir / "subject3.toml"
    result = runner.invoke(app, ["profile", "validate", str(path)])
    assert result.exit_code == 0, result.stderr
    assert result.stdout.strip() == f"{path}: valid profile subject3 (1610 mm, 45.3 kg)"


@pytest.mark.parametrize(
    ("mode", "access"),
    [
        (0o644, "readable"),
        (0o640, "readable"),
        (0o604, "readable"),
        (0o620, "writable"),
        (0o666, "readable and writable"),
    ],
)
def test_validate_warns_about_a_profile_others_can_open(
    runner: CliRunner, tmp_path: Path, mode: int, access: str
) -> None:
    """Health data open to the group or others: valid (exit 0), one warning line with the fix."""
    path = tmp_path / "open.toml"
    path.write_text('id = "open"\nheight_mm = 1700\nweight_kg = 70\n', encoding="utf-8")
    path.chmod(mode)
    result = runner.invoke(app, ["profile", "validate", str(path)])
    assert result.exit_code == 0, result.stderr
    assert result.stdout == f"{path}: valid profile open (1700 mm, 70 kg)\n"
    assert result.stderr == (
        f"liftcli: warning: {path}: {access} by others (mode {mode:04o}): it holds health data;"
        f" chmod 600 {path}\n"
    )


@pytest.mark.parametrize("mode", [0o600, 0o400, 0o700])
def test_validate_is_quiet_about_a_private_profile(
    runner: CliRunner, tmp_path: Path, mode: int
) -> None:
    from liftcli.profiles import exposure_problem

    path = tmp_path / "private.toml"
    path.write_text('id = "private"\nheight_mm = 1700\nweight_kg = 70\n', encoding="utf-8")
    path.chmod(mode)
    result = runner.invoke(app, ["profile", "validate", str(path)])
    assert result.exit_code == 0 and result.stderr == ""
    assert exposure_problem(path) is None
    assert exposure_problem(tmp_path / "missing.toml") is None  # the reader reports that one


# ---------------------------------------------------------------------------------------------
# Bad input, one table.

Setup = Callable[[Path], None]


def _write(name: str, text: str) -> Setup:
    def setup(folder: Path) -> None:
        (folder / name).write_text(text, encoding="utf-8")

    return setup


def _nothing(folder: Path) -> None:
    pass


CREATE = ["profile", "create"]
BAD_INPUTS: dict[str, tuple[Setup, list[str], str]] = {
    # (set-up in the profiles folder, arguments after which --profiles-dir DIR is appended
    #  unless the arguments hold "{dir}", a phrase the error message must contain)
    "height too low": (_nothing, [*CREATE, "p1", "--height-mm", "1199", "--weight-kg", "70"],
                       "height_mm 1199.0 mm is outside the accepted range 1200-2100 mm"),
    "height too high": (_nothing, [*CREATE, "p1", "--height-mm", "2101", "--weight-kg", "70"],
                        "height_mm 2101.0 mm is outside the accepted range 1200-2100 mm"),
    "height nan": (_nothing, [*CREATE, "p1", "--height-mm", "nan", "--weight-kg", "70"],
                   "height_mm nan mm is outside"),
    "height text": (_nothing, [*CREATE, "p1", "--height-mm", "tall", "--weight-kg", "70"],
                    "--height-mm"),
    "weight too low": (_nothing, [*CREATE, "p1", "--height-mm", "1700", "--weight-kg", "29.9"],
                       "weight_kg 29.9 kg is outside the accepted range 30-150 kg"),
    "weight too high": (_nothing, [*CREATE, "p1", "--height-mm", "1700", "--weight-kg", "151"],
                        "weight_kg 151.0 kg is outside the accepted range 30-150 kg"),
    "weight negative": (_nothing, [*CREATE, "p1", "--height-mm", "1700", "--weight-kg=-70"],
                        "weight_kg -70.0 kg is outside"),
    "missing height": (_nothing, [*CREATE, "p1", "--weight-kg", "70"], "--height-mm"),
    "bad id space": (_nothing, [*CREATE, "a b", "--height-mm", "1700", "--weight-kg", "70"],
                     "profile id 'a b' is not valid"),
    "bad id path": (_nothing, [*CREATE, "../up", "--height-mm", "1700", "--weight-kg", "70"],
                    "profile id '../up' is not valid"),
    "bad id long": (_nothing, [*CREATE, "x" * 65, "--height-mm", "1700", "--weight-kg", "70"],
                    "is not valid"),
    "exists without force": (_nothing, [*CREATE, "demo", "--height-mm", "1700",
                                        "--weight-kg", "70"], "already exists; pass --force"),
    "unknown sex": (_nothing, [*CREATE, "p1", "--height-mm", "1700", "--weight-kg", "70",
                               "--sex", "other"], "--sex"),
    "unknown option create": (_nothing, [*CREATE, "p1", "--height-mm", "1700", "--weight-kg", "70",
                                         "--age", "30"], "No such option: --age"),
    "unwritable folder": (_write("file", "x"), [*CREATE, "p1", "--height-mm", "1700",
                                                "--weight-kg", "70", "--profiles-dir",
                                                "{dir}/file"], "cannot write"),
    "show missing": (_nothing, ["profile", "show", "nobody"], "profile 'nobody' not found"),
    "show bad id": (_nothing, ["profile", "show", "a/b"], "is not valid"),
    "show malformed toml": (_write("broken.toml", "id = [\n"), ["profile", "show", "broken"],
                            "not valid TOML"),
    "show out of range": (_write("tall.toml", 'id = "tall"\nheight_mm = 2500\nweight_kg = 70\n'),
                          ["profile", "show", "tall"], "height_mm 2500 mm is outside"),
    "show unknown field": (_write("x.toml", 'id = "x"\nheight_mm = 1700\nweight_kg = 70\n'
                                            'name = "Jane"\n'), ["profile", "show", "x"],
                           "unknown field 'name'"),
    "show other id": (_write("alias.toml", 'id = "demo"\nheight_mm = 1700\nweight_kg = 70\n'),
                      ["profile", "show", "alias"], "holds id 'demo'"),
    "show unknown option": (_nothing, ["profile", "show", "demo", "--yaml"], "No such option"),
    "list missing folder": (_nothing, ["profile", "list", "--profiles-dir", "{dir}/none"],
                            "does not exist"),
    "validate missing": (_nothing, ["profile", "validate", "{dir}/none.toml"], "no such file"),
    "validate malformed": (_write("broken.toml", "height_mm = = 3"),
                           ["profile", "validate", "{dir}/broken.toml"], "not valid TOML"),
    "validate out of range": (_write("light.toml", 'id = "l"\nheight_mm = 1700\nweight_kg = 20\n'),
                              ["profile", "validate", "{dir}/light.toml"],
                              "weight_kg 20 kg is outside the accepted range 30-150 kg"),
    "validate missing field": (_write("half.toml", 'id = "h"\nheight_mm = 1700\n'),
                               ["profile", "validate", "{dir}/half.toml"],
                               "missing field 'weight_kg'"),
    "validate bad schema": (_write("s.toml", 'schema = 9\nid = "s"\nheight_mm = 1700\n'
                                             "weight_kg = 70\n"),
                            ["profile", "validate", "{dir}/s.toml"], "schema 9"),
}  # fmt: skip


@pytest.mark.parametrize("case", sorted(BAD_INPUTS))
def test_bad_input(case: str, runner: CliRunner, profiles_dir: Path) -> None:
    setup, args, phrase = BAD_INPUTS[case]
    setup(profiles_dir)
    if any("{dir}" in a for a in args):
        args = [a.replace("{dir}", str(profiles_dir)) for a in args]
    else:
        args = [*args, "--profiles-dir", str(profiles_dir)]
    root = profiles_dir.parent
    before = snapshot(root)
    line = assert_bad_input(runner.invoke(app, args))
    assert phrase in line
    assert snapshot(root) == before  # nothing written, nothing overwritten


# ---------------------------------------------------------------------------------------------
# Ids, notes and files that would trouble a terminal or a listing.

CREATE_P1 = ["profile", "create", "--height-mm", "1700", "--weight-kg", "70"]


@pytest.mark.parametrize("profile_id", ["-x", "--force", "-", "-rf"])
def test_an_id_with_a_leading_dash_is_refused_at_creation(
    profile_id: str, runner: CliRunner, tmp_path: Path
) -> None:
    """After '--' typer takes it as the id; no command could name it again."""
    result = runner.invoke(app, [*CREATE_P1, "--profiles-dir", str(tmp_path), "--", profile_id])
    line = assert_bad_input(result)
    assert f"profile id {profile_id!r} is not valid: it starts with '-'" in line
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    "note",
    ["\x1b[2J\x1b[Hcleared", "bell\x07", "two\nlines", "back\rwrite", "tab\there", "rtl\u202eevil"],
)
def test_a_note_with_a_control_character_is_refused_at_creation(
    note: str, runner: CliRunner, tmp_path: Path
) -> None:
    result = runner.invoke(app, [*CREATE_P1, "p1", "--note", note, "--profiles-dir", str(tmp_path)])
    line = assert_bad_input(result)
    assert "holds a control character" in line
    assert not any(ch in line for ch in "\x1b\x07\n\r\t\u202e")  # the message shows it escaped
    assert list(tmp_path.iterdir()) == []


def test_a_hand_made_note_is_shown_escaped(runner: CliRunner, tmp_path: Path) -> None:
    """A file edited by hand may hold anything: it loads, and what is shown cannot act on the
    terminal (no escape sequence, no rich markup)."""
    (tmp_path / "p1.toml").write_text(
        'id = "p1"\nheight_mm = 1700\nweight_kg = 70\n'
        'note = "a\\u001b[31mred\\u0007 [bold]x[/] [/]"\n',
        encoding="utf-8",
    )
    for args in (["profile", "show", "p1"], ["profile", "list"]):
        result = runner.invoke(
            app, [*args, "--profiles-dir", str(tmp_path)], env={"COLUMNS": "200"}
        )
        assert result.exit_code == 0, result.stderr
        assert "\x1b" not in result.stdout and "\x07" not in result.stdout
        assert "a\\x1b[31mred\\x07 [bold]x[/] [/]" in result.stdout
    shown = runner.invoke(app, ["profile", "show", "p1", "--json", "--profiles-dir", str(tmp_path)])
    assert json.loads(shown.stdout)["note"] == "a\x1b[31mred\x07 [bold]x[/] [/]"  # data intact
    assert "\x1b" not in shown.stdout  # JSON escapes it


@pytest.mark.subprocess
def test_a_fifo_or_folder_in_the_profile_folder_is_skipped_with_a_note(
    profiles_dir: Path, tmp_path: Path
) -> None:
    """In a subprocess: a listing that opened the FIFO would wait for a writer for ever."""
    import os
    import subprocess
    import sys

    os.mkfifo(profiles_dir / "pipe.toml")
    (profiles_dir / "dir.toml").mkdir()
    (profiles_dir / "esc\x1b[2J.toml").write_text("x = 1\n", encoding="utf-8")
    done = subprocess.run(
        [sys.executable, "-m", "liftcli", "profile", "list", "--profiles-dir", str(profiles_dir)],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    assert "demo" in done.stdout
    notes = done.stderr.splitlines()
    assert any("skipped pipe.toml:" in n and "FIFO (named pipe), not a regular file" in n
               for n in notes), notes  # fmt: skip
    assert any("skipped dir.toml:" in n and "folder, not a regular file" in n for n in notes)
    assert any("skipped esc\\x1b[2J.toml" in n for n in notes) and "\x1b" not in done.stderr
    for args in (
        ["profile", "show", "pipe"],
        ["profile", "validate", str(profiles_dir / "pipe.toml")],
    ):
        done = subprocess.run(
            [sys.executable, "-m", "liftcli", *args, "--profiles-dir", str(profiles_dir)]
            if args[1] == "show"
            else [sys.executable, "-m", "liftcli", *args],
            capture_output=True,
            text=True,
            timeout=60,
            check=False,
        )
        assert done.returncode == 2 and "FIFO" in done.stderr, done.stderr
        assert len(done.stderr.splitlines()) == 1


def test_a_huge_profile_is_refused_before_it_is_read(runner: CliRunner, tmp_path: Path) -> None:
    with (tmp_path / "big.toml").open("wb") as fh:
        fh.truncate(1 << 30)  # sparse
    line = assert_bad_input(runner.invoke(app, ["profile", "show", "big", "--profiles-dir",
                                                str(tmp_path)]))  # fmt: skip
    assert "1024 MiB is more than a profile may hold (1 MiB)" in line
    result = runner.invoke(app, ["profile", "list", "--profiles-dir", str(tmp_path)])
    assert result.exit_code == 0 and "skipped big.toml" in result.stderr
