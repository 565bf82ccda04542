"""The one CSV layer under forces files and cohorts: a bad value is named by its line in the file
(counting the header, comments and blank lines), the same way by both parsers."""

from __future__ import annotations

import re
from collections.abc import Callable
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from liftcli.errors import ForcesFileError, LiftError, ModelError
from liftcli.forces import csvrows
from liftcli.forces.cohort import parse_cohort_csv, read_cohort_csv
from liftcli.forces.table import parse_forces_csv, read_forces_csv

FORCES_HEADER = "posture,chest_n,armpit_n,foot_x_n,foot_y_n"
FORCES_ROWS = [
    "0,257.59,20.79,5.69,89.09",
    "1,259.89,15.06,2.05,78.87",
    "2,269.50,12.65,2.97,76.99",
    "3,252.63,14.25,5.44,102.50",
    "4,239.44,16.24,7.23,100.03",
]
COHORT_HEADER = "subject,height_mm,weight_kg,posture,chest_n,armpit_n,foot_x_n,foot_y_n,split"
COHORT_ROWS = [
    "A1,1700,65,0,190,18,33,215,train",
    "A1,1700,65,1,210,18,23,185,train",
    "A1,1700,65,2,205,20,21,175,train",
    "A1,1700,65,3,225,17,18,160,train",
    "A1,1700,65,4,220,19,14,170,train",
]

# What a file may hold between its rows without changing what it says.
FILLER = st.sampled_from(["", "   ", "# a comment", "  # indented comment", ",,,,", "#,1,2"])
FILLERS = st.lists(FILLER, max_size=3)

Parser = Callable[[str, str], object]
# (parser, header, rows, error, the column of a force, its name)
FORMATS: dict[str, tuple[Parser, str, list[str], type[LiftError], int, str]] = {
    "forces": (parse_forces_csv, FORCES_HEADER, FORCES_ROWS, ForcesFileError, 3, "foot_x_n"),
    "cohort": (parse_cohort_csv, COHORT_HEADER, COHORT_ROWS, ModelError, 5, "armpit_n"),
}


def _lay_out(header: str, rows: list[str], gaps: list[list[str]]) -> tuple[list[str], list[int]]:
    """The file's lines with ``gaps[i]`` before line i (the header first), and each row's line
    number in the file."""
    lines: list[str] = []
    numbers = []
    for gap, line in zip(gaps, [header, *rows], strict=True):
        lines += gap
        lines.append(line)
        numbers.append(len(lines))
    return lines, numbers[1:]


def _bad(row: str, column: int, value: str) -> str:
    cells = row.split(",")
    cells[column] = value
    return ",".join(cells)


@pytest.mark.parametrize("fmt", sorted(FORMATS))
@settings(max_examples=60, deadline=None)
@given(
    gaps=st.lists(FILLERS, min_size=6, max_size=6),
    which=st.integers(0, 4),
    value=st.sampled_from(["abc", "nan", "inf", "-inf", ""]),
)
def test_a_bad_value_is_named_by_its_line_in_the_file(
    fmt: str, gaps: list[list[str]], which: int, value: str
) -> None:
    parse, header, rows, error, column, name = FORMATS[fmt]
    rows = list(rows)
    rows[which] = _bad(rows[which], column, value)
    lines, numbers = _lay_out(header, rows, gaps)
    with pytest.raises(error) as info:
        parse("\n".join(lines) + "\n", "f.csv")
    message = str(info.value)
    assert message.startswith(f"f.csv line {numbers[which]}"), (message, lines)
    assert f": {name} " in message


@pytest.mark.parametrize("fmt", sorted(FORMATS))
@settings(max_examples=40, deadline=None)
@given(gaps=st.lists(FILLERS, min_size=6, max_size=6), which=st.integers(0, 4))
def test_a_bad_posture_is_named_by_its_line_in_the_file(
    fmt: str, gaps: list[list[str]], which: int
) -> None:
    parse, header, rows, error, _, _ = FORMATS[fmt]
    rows = list(rows)
    column = header.split(",").index("posture")
    rows[which] = _bad(rows[which], column, "7")
    lines, numbers = _lay_out(header, rows, gaps)
    with pytest.raises(error, match=rf"^f\.csv line {numbers[which]}\b.*posture 7 is not 0-4"):
        parse("\n".join(lines) + "\n", "f.csv")


@pytest.mark.parametrize("fmt", sorted(FORMATS))
@settings(max_examples=30, deadline=None)
@given(gaps=st.lists(FILLERS, min_size=6, max_size=6))
def test_comments_and_blank_lines_change_nothing(fmt: str, gaps: list[list[str]]) -> None:
    parse, header, rows, _, _, _ = FORMATS[fmt]
    lines, _ = _lay_out(header, rows, gaps)

    def content(text: str) -> object:  # a cohort's hash is of its text: compare the subjects
        parsed = parse(text, "f.csv")
        return getattr(parsed, "subjects", parsed)

    assert content("\n".join(lines) + "\n") == content("\n".join([header, *rows]))


def test_the_issue_case_file_line_7_is_line_7() -> None:
    """A forces file with a comment and a blank line above a bad value on line 7 was reported
    as "line 5" (its index among the rows)."""
    lines = [
        "# subject 3, Table 5",
        FORCES_HEADER,
        "",
        *FORCES_ROWS[:3],
        "3,1,1,x,1",
        FORCES_ROWS[4],
    ]
    assert lines[6] == "3,1,1,x,1"
    with pytest.raises(ForcesFileError, match=r"^f line 7: foot_x_n 'x' is not a number$"):
        parse_forces_csv("\n".join(lines), "f")


@pytest.mark.parametrize("fmt", sorted(FORMATS))
def test_a_wrong_header_is_named_by_its_line(fmt: str) -> None:
    parse, _, rows, error, _, _ = FORMATS[fmt]
    text = "# about\n\n" + "\n".join(["a,b,c", *rows])
    with pytest.raises(error, match=r"^f line 3: header must be .*, got a,b,c$"):
        parse(text, "f")


@pytest.mark.parametrize("cell", ["1e999", "-1e999", "NaN", "  nan "])
def test_number_refuses_what_is_not_finite(cell: str) -> None:
    with pytest.raises(ModelError, match=re.escape("w: x is ") + ".*not a finite number"):
        csvrows.number(cell.strip(), "x", "w", ModelError)
    assert csvrows.number("  2.5e1 ".strip(), "x", "w", ModelError) == 25.0


def test_byte_order_mark_is_dropped_for_both(tmp_path: Path) -> None:
    bom = b"\xef\xbb\xbf"
    forces = tmp_path / "forces.csv"
    forces.write_bytes(bom + ("\r\n".join([FORCES_HEADER, *FORCES_ROWS]) + "\r\n").encode())
    assert len(read_forces_csv(forces)) == 5
    cohort = tmp_path / "cohort.csv"
    rows = [
        *COHORT_ROWS,
        *(r.replace("A1", "B2").replace(",train", ",validation") for r in COHORT_ROWS),
    ]
    cohort.write_bytes(bom + ("\n".join([COHORT_HEADER, *rows]) + "\n").encode())
    assert [s.subject for s in read_cohort_csv(cohort).subjects] == ["A1", "B2"]


@pytest.mark.parametrize(
    ("read", "error"), [(read_forces_csv, ForcesFileError), (read_cohort_csv, ModelError)]
)
def test_not_utf8_is_refused_the_same_way(
    tmp_path: Path, read: Callable[[Path], object], error: type[LiftError]
) -> None:
    bad = tmp_path / "bad.csv"
    bad.write_bytes(b"posture\xff\n")
    with pytest.raises(error, match=r"cannot read .*bad\.csv: not UTF-8 text \(byte 7\)"):
        read(bad)
