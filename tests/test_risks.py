"""docs/risks.md names the test that proves each control: every one of them must exist."""

from __future__ import annotations

import re

from conftest import REPO


def _defined_tests() -> set[str]:
    names: set[str] = set()
    for path in (REPO / "tests").glob("test_*.py"):
        names |= set(re.findall(r"^def (test_\w+)\(", path.read_text(encoding="utf-8"), re.M))
    return names


def test_every_test_the_risk_table_names_exists() -> None:
    table = (REPO / "docs" / "risks.md").read_text(encoding="utf-8")
    named = set(re.findall(r"`(test_\w+)`", table))
    assert len(named) >= 20
    missing = sorted(named - _defined_tests())
    assert not missing, f"docs/risks.md names tests that do not exist: {missing}"


def test_every_hazard_row_names_a_control_and_a_test() -> None:
    rows = [
        ln for ln in (REPO / "docs" / "risks.md").read_text().splitlines() if ln.startswith("| H")
    ]
    assert len(rows) >= 15
    for row in rows:
        cells = [c.strip() for c in row.strip("|").split("|")]
        assert len(cells) == 6, row  # number, hazard, cause, control, bound, proved by
        assert cells[3] and cells[4], row
        assert "`test_" in cells[5], row
