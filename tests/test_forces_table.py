"""The comfort-forces CSV (liftcli.forces.table): Table 5's files parse; errors name the row."""

from __future__ import annotations

from pathlib import Path

import pytest
from conftest import EXAMPLES
from hypothesis import given, settings
from hypothesis import strategies as st

from liftcli.errors import ForcesFileError
from liftcli.forces.table import HEADER, parse_forces_csv, read_forces_csv, render_forces_csv
from liftcli.mechanics.statics import ComfortForces

HEADER_LINE = "posture,chest_n,armpit_n,foot_x_n,foot_y_n"
ROWS = [
    "0,257.59,20.79,5.69,89.09",
    "1,259.89,15.06,2.05,78.87",
    "2,269.50,12.65,2.97,76.99",
    "3,252.63,14.25,5.44,102.50",
    "4,239.44,16.24,7.23,100.03",
]

# Table 5 as printed (chest, armpits, foot horizontal, foot vertical), per subject and posture.
TABLE5 = {
    1: [
        (195.60, 18.06, 34.31, 214.09),
        (214.09, 18.42, 22.50, 180.91),
        (207.81, 20.59, 20.91, 172.76),
        (228.23, 17.33, 17.79, 157.58),
        (224.28, 19.78, 14.49, 166.07),
    ],
    2: [
        (183.99, 20.45, 32.20, 236.29),
        (206.33, 19.46, 24.51, 204.50),
        (205.52, 21.41, 23.84, 206.32),
        (223.06, 18.13, 19.66, 191.19),
        (216.74, 20.26, 11.51, 183.80),
    ],
    3: [
        (257.59, 20.79, 5.69, 89.09),
        (259.89, 15.06, 2.05, 78.87),
        (269.50, 12.65, 2.97, 76.99),
        (252.63, 14.25, 5.44, 102.50),
        (239.44, 16.24, 7.23, 100.03),
    ],
}


def _text(rows: list[str], header: str = HEADER_LINE) -> str:
    return "\n".join([header, *rows]) + "\n"


@pytest.mark.parametrize("subject", [1, 2, 3])
def test_table5_files_parse(subject: int) -> None:
    forces = read_forces_csv(EXAMPLES / "forces" / f"subject{subject}.csv")
    assert [f.as_tuple() for f in forces] == TABLE5[subject]


def test_rows_in_any_order_blank_lines_and_spaces() -> None:
    shuffled = [ROWS[3], "", ROWS[0], " 4 , 239.44 ,16.24,7.23,100.03", ROWS[1], ROWS[2], ""]
    forces = parse_forces_csv(_text(shuffled, " posture, chest_n,armpit_n,foot_x_n,foot_y_n "), "t")
    assert [f.as_tuple() for f in forces] == TABLE5[3]


def test_spreadsheet_bom_accepted(tmp_path: Path) -> None:
    path = tmp_path / "excel.csv"
    path.write_bytes(b"\xef\xbb\xbf" + _text(ROWS).replace("\n", "\r\n").encode("utf-8"))
    assert [f.as_tuple() for f in read_forces_csv(path)] == TABLE5[3]


@settings(max_examples=100, deadline=None)
@given(
    st.lists(
        st.tuples(*[st.floats(0.0, 1000.0)] * 4).map(lambda v: ComfortForces(*v)),
        min_size=5,
        max_size=5,
    )
)
def test_render_parse_round_trip(forces: list[ComfortForces]) -> None:
    back = parse_forces_csv(render_forces_csv(tuple(forces)), "t")
    for got, want in zip(back, forces, strict=True):
        assert got.as_tuple() == pytest.approx(want.as_tuple(), rel=1e-5, abs=1e-9)
    assert render_forces_csv(tuple(forces)).splitlines()[0] == ",".join(HEADER)


BAD = {
    "empty": ("", "t: empty file"),
    "header only": (HEADER_LINE + "\n", "needs 5 rows (postures 0-4), got 0"),
    "wrong header": (_text(ROWS, "posture,chest,armpit,foot_x,foot_y"), "header must be"),
    "header order": (_text(ROWS, "posture,armpit_n,chest_n,foot_x_n,foot_y_n"), "header must be"),
    "no header": ("\n".join(ROWS) + "\n", "header must be"),
    "four rows": (_text(ROWS[:4]), "needs 5 rows (postures 0-4), got 4"),
    "six rows": (_text([*ROWS, "4,1,1,1,1"]), "needs 5 rows (postures 0-4), got 6"),
    "duplicate posture": (_text([*ROWS[:4], "3,1,1,1,1"]), "line 6: posture 3 appears twice"),
    "posture 5": (_text([*ROWS[:4], "5,1,1,1,1"]), "line 6: posture 5 is not 0-4"),
    "posture text 2": (_text([ROWS[0], "one,1,1,1,1", *ROWS[2:]]), "line 3: posture 'one' is not"),
    "non-numeric": (
        _text([ROWS[0], "1,abc,1,1,1", *ROWS[2:]]),
        "line 3: chest_n 'abc' is not a number",
    ),
    "empty cell": (
        _text([*ROWS[:2], "2,1,,1,1", *ROWS[3:]]),
        "line 4: armpit_n '' is not a number",
    ),
    "nan": (_text([*ROWS[:3], "3,1,1,nan,1", ROWS[4]]), "line 5: foot_x_n is nan"),
    "inf": (_text([*ROWS[:4], "4,1,1,1,inf"]), "line 6: foot_y_n is inf"),
    "negative": (
        _text([*ROWS[:2], "2,1,1,-3.5,1", *ROWS[3:]]),
        "line 4: foot_x_n -3.5 N is negative",
    ),
    "too few cells": (_text([ROWS[0], "1,1,1,1", *ROWS[2:]]), "line 3: expected 5 values"),
    "too many cells": (_text([ROWS[0], "1,1,1,1,1,1", *ROWS[2:]]), "line 3: expected 5 values"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_forces_refused_with_row(case: str) -> None:
    text, match = BAD[case]
    with pytest.raises(ForcesFileError) as info:
        parse_forces_csv(text, "t")
    assert match in str(info.value)
    assert str(info.value).startswith("t")


def test_bad_posture_text_named() -> None:
    with pytest.raises(ForcesFileError, match=r"t line 2: posture 'zero' is not 0-4"):
        parse_forces_csv(_text(["zero,1,1,1,1", *ROWS[1:]]), "t")


def test_missing_and_unreadable_files(tmp_path: Path) -> None:
    with pytest.raises(ForcesFileError, match="no such file"):
        read_forces_csv(tmp_path / "missing.csv")
    binary = tmp_path / "binary.csv"
    binary.write_bytes(b"\xff\xfe\x00\x01")
    with pytest.raises(ForcesFileError, match="cannot read"):
        read_forces_csv(binary)
    with pytest.raises(ForcesFileError, match="cannot read"):
        read_forces_csv(tmp_path)  # a folder
