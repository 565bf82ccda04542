"""Shared fixtures: the repository's bundled files, a private profiles folder, a CLI runner."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
EXAMPLES = REPO / "examples"
BUNDLED_PROFILES = REPO / "profiles"

# Table 4: the paper's three verification subjects (height mm, weight kg).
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
