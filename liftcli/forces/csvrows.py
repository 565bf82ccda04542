"""The one reading layer under liftcli's CSV inputs (comfort forces, cohorts).

One set of rules for every such file, so that a message's line number is the line an editor
shows:

* a leading byte-order mark is dropped (a spreadsheet's "CSV UTF-8" starts with one);
* a blank line, a line of empty cells only (``,,,,``: a spreadsheet's empty row) and a line
  whose first non-blank character is ``#`` are skipped;
* the first line left is the header; cells are stripped of surrounding spaces;
* every row keeps its line number in the file: 1-based, counting the header, comments and
  blank lines.

The callers check what their rows mean; they raise their own error class, handed in here, so
a forces file stays a :class:`~liftcli.errors.ForcesFileError` and a cohort a
:class:`~liftcli.errors.ModelError`.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from liftcli.errors import LiftError

COMMENT = "#"
POSTURES = range(5)  # C0..C4


@dataclass(frozen=True)
class CsvRow:
    line_no: int  # in the file, 1-based
    cells: tuple[str, ...]  # stripped


@dataclass(frozen=True)
class CsvTable:
    header: CsvRow
    rows: tuple[CsvRow, ...]


def content_rows(text: str, source: str, error: type[LiftError]) -> list[CsvRow]:
    """Every row that is neither blank nor a comment, with its line number in the file; a line
    the csv module cannot split (a cell over its 128 KiB limit) is ``error``."""
    rows = []
    # Line by line (not one csv.reader over the text), so the number is the line's own: none
    # of these formats quotes a line break into a cell.
    for line_no, line in enumerate(text.removeprefix("\ufeff").splitlines(), start=1):
        if line.lstrip().startswith(COMMENT):
            continue
        try:
            cells = tuple(cell.strip() for cell in next(csv.reader([line]), []))
        except csv.Error as exc:
            raise error(f"{source} line {line_no}: not a CSV row ({exc})") from None
        if any(cells):
            rows.append(CsvRow(line_no, cells))
    return rows


def read_table(
    text: str,
    source: str,
    headers: Sequence[tuple[str, ...]],
    shown: str,
    error: type[LiftError],
    empty: str,
) -> CsvTable:
    """The header (one of ``headers``) and the rows after it; ``shown`` is the header as a
    message spells it, ``empty`` what is said of a file with no content at all."""
    rows = content_rows(text, source, error)
    if not rows:
        raise error(f"{source}: {empty}")
    header = rows[0]
    if header.cells not in headers:
        raise error(
            f"{source} line {header.line_no}: header must be {shown}, got {','.join(header.cells)}"
        )
    return CsvTable(header, tuple(rows[1:]))


def number(cell: str, field: str, where: str, error: type[LiftError]) -> float:
    """``cell`` as a finite float; ``where`` starts the message (the file and its line)."""
    try:
        value = float(cell)
    except ValueError:
        raise error(f"{where}: {field} {cell!r} is not a number") from None
    if not math.isfinite(value):
        raise error(f"{where}: {field} is {cell}, not a finite number")
    return value


def posture(cell: str, where: str, error: type[LiftError]) -> int:
    """``cell`` as a posture index, 0-4."""
    try:
        value = int(cell)
    except ValueError:
        raise error(f"{where}: posture {cell!r} is not 0-4") from None
    if value not in POSTURES:
        raise error(f"{where}: posture {value} is not 0-4")
    return value


def read_capped_csv(
    path: Path, limit_bytes: int, what: str, error: type[LiftError]
) -> tuple[bytes, str]:
    """The bytes of a CSV file (for a hash) and its text; a file over ``limit_bytes``, not a
    regular file, or not UTF-8 is refused as ``error`` before it is parsed."""
    from liftcli import fileio

    try:
        data = fileio.read_capped(path, limit_bytes, what)
    except fileio.FileAccessError as exc:
        raise error(str(exc)) from None
    try:
        return data, data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise error(f"cannot read {path}: not UTF-8 text (byte {exc.start})") from None
