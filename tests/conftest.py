"""Shared fixtures: the repository's bundled files, a private profiles folder, a CLI runner."""

from __future__ import annotations

import errno
import os
import shutil
from pathlib import Path
from typing import Any

import pytest
from typer.testing import CliRunner, Result

from liftcli.forces.table import read_forces_csv
from liftcli.mechanics.body import Body
from liftcli.mechanics.statics import ComfortForces
from liftcli.profiles import Profile, make_profile

REPO = Path(__file__).resolve().parents[1]
EXAMPLES = REPO / "examples"
BUNDLED_PROFILES = REPO / "profiles"

# The README's lift: the demo profile on the mock robot with the force model's own forces.
SESSION_RUN = [
    "session",
    "run",
    "demo",
    "--robot",
    "mock",
    "--profiles-dir",
    str(BUNDLED_PROFILES),
]

# Table 4: the paper's three verification subjects (height mm, weight kg).
# Faster axes than the default robot, so that the demo lift's 15 s (the link tests' real-time
# lifts) has room to spare.
FAST_AXES_TOML = """\
[axes.x]
max_speed_m_s = 0.40
max_accel_m_s2 = 1.0
[axes.y]
max_speed_m_s = 0.60
max_accel_m_s2 = 2.0
[axes.alpha]
max_speed_deg_s = 40.0
max_accel_deg_s2 = 120.0
"""

SUBJECTS = {1: (1727, 64.3), 2: (1736, 68.8), 3: (1610, 45.3)}


@pytest.fixture
def profiles_dir(tmp_path: Path) -> Path:
    """A copy of the bundled profiles in a temporary folder."""
    folder = tmp_path / "profiles"
    shutil.copytree(BUNDLED_PROFILES, folder)
    return folder


@pytest.fixture
def forces_file() -> Path:
    return EXAMPLES / "forces" / "subject3.csv"


def subject_profile(subject: int) -> Profile:
    """Table 4's subject as a validated profile (id ``subjectN``)."""
    height_mm, weight_kg = SUBJECTS[subject]
    return make_profile(f"subject{subject}", height_mm, weight_kg)


def subject_forces(subject: int) -> tuple[ComfortForces, ...]:
    """Table 5's comfort forces for one subject, read from the bundled example file."""
    return read_forces_csv(EXAMPLES / "forces" / f"subject{subject}.csv")


@pytest.fixture
def runner(monkeypatch: pytest.MonkeyPatch) -> CliRunner:
    """typer's CliRunner (stdout and stderr apart), with no profile folder from the environment."""
    monkeypatch.delenv("LIFTCLI_PROFILES", raising=False)
    return CliRunner()


def snapshot(root: Path) -> dict[str, bytes | None]:
    """Every file and folder under ``root`` with its content (None for a folder)."""
    return {
        str(p.relative_to(root)): (p.read_bytes() if p.is_file() else None)
        for p in sorted(root.rglob("*"))
    }


def assert_bad_input(result: Result) -> str:
    """Exit 2, exactly one stderr line ``liftcli: error: ...``, no traceback; returns the line."""
    stderr_lines = result.stderr.splitlines()
    assert result.exit_code == 2, (result.exit_code, result.stdout, result.stderr)
    assert len(stderr_lines) == 1, result.stderr
    assert stderr_lines[0].startswith("liftcli: error:"), result.stderr
    assert "Traceback" not in result.stdout + result.stderr
    assert result.stdout == ""
    return stderr_lines[0]


class FullFile:
    """A file object that takes ``room`` bytes, then fails like a full disk."""

    def __init__(self, fh: object, room: int) -> None:
        self._fh, self._room = fh, room

    def write(self, data: bytes) -> int:
        if len(data) > self._room:
            self._room = 0
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        self._room -= len(data)
        return self._fh.write(data)  # type: ignore[attr-defined,no-any-return]

    def __getattr__(self, name: str) -> object:
        return getattr(self._fh, name)

    def __enter__(self) -> FullFile:
        return self

    def __exit__(self, *exc: object) -> None:
        self._fh.close()  # type: ignore[attr-defined]


def thigh_balance_threshold_n(body: Body) -> float:
    """The vertical foot force at which the thigh's moment balance cancels (N2 = 0):
    G0 + G1 + (l22 / l2) G2. Near it the thigh's angle is poorly determined."""
    return (
        body.foot_weight_n
        + body.calf_weight_n
        + body.thigh_com_from_hip_m / body.thigh_length_m * body.thigh_weight_n
    )


def parse_command_line(argv: list[str], *, resilient: bool = False) -> tuple[list[str], Any]:
    """Resolve and parse a command line as ``liftcli`` does, without running it: the words of
    the command it runs (``review SESSION.mcap`` is ``review session``) and that command's
    parsed click context. A flag the command does not have, a bad choice or a missing argument
    raises click's UsageError (not with ``resilient``)."""
    import typer
    from typer.core import TyperGroup

    from liftcli.cli.app import app

    command = typer.main.get_command(app)
    ctx = command.make_context("liftcli", list(argv), resilient_parsing=resilient)
    path: list[str] = []
    while isinstance(command, TyperGroup):
        rest = [*ctx._protected_args, *ctx.args]
        assert rest, f"'liftcli {' '.join(argv)}' names a group, not a command"
        name, sub, args = command.resolve_command(ctx, rest)
        assert name is not None and sub is not None, f"'liftcli {' '.join(argv)}': no such command"
        path.append(name)
        command = sub
        ctx = sub.make_context(name, args, parent=ctx, resilient_parsing=resilient)
    return path, ctx
