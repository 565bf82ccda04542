"""The comfort-forces file: CSV with the header ``posture,chest_n,armpit_n,foot_x_n,foot_y_n``.

Five rows, postures 0-4 (C0..C4), each once, in any order. Values are newtons, none negative,
with the directions of :class:`liftcli.statics.ComfortForces`. Every problem is refused with
the row named.
"""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path

from liftcli.errors import ForcesFileError
from liftcli.statics import FORCE_FIELDS, ComfortForces

N_POSTURES = 5
HEADER = ("posture", *FORCE_FIELDS)
MAX_FORCES_BYTES = 1024 * 1024  # six short lines; anything this big is not a forces file


def parse_forces_csv(text: str, source: str) -> tuple[ComfortForces, ...]:
    rows = list(csv.reader(io.StringIO(text)))
    rows = [r for r in rows if r and any(cell.strip() for cell in r)]
    if not rows:
        raise ForcesFileError(f"{source}: empty file")
    header = tuple(cell.strip() for cell in rows[0])
    if header != HEADER:
        raise ForcesFileError(
            f"{source}: header must be {','.join(HEADER)}, got {','.join(header)}"
        )
    body = rows[1:]
    if len(body) != N_POSTURES:
        raise ForcesFileError(f"{source}: needs {N_POSTURES} rows (postures 0-4), got {len(body)}")
    by_posture: dict[int, ComfortForces] = {}
    for line_no, row in enumerate(body, start=2):
        if len(row) != len(HEADER):
            raise ForcesFileError(f"{source} line {line_no}: expected {len(HEADER)} values")
        try:
            posture = int(row[0].strip())
        except ValueError:
            raise ForcesFileError(
                f"{source} line {line_no}: posture {row[0].strip()!r} is not 0-4"
            ) from None
        if not 0 <= posture < N_POSTURES:
            raise ForcesFileError(f"{source} line {line_no}: posture {posture} is not 0-4")
        if posture in by_posture:
            raise ForcesFileError(f"{source} line {line_no}: posture {posture} appears twice")
        values = []
        for name, cell in zip(FORCE_FIELDS, row[1:], strict=True):
            try:
                value = float(cell.strip())
            except ValueError:
                raise ForcesFileError(
                    f"{source} line {line_no}: {name} {cell.strip()!r} is not a number"
                ) from None
            if not math.isfinite(value):
                raise ForcesFileError(f"{source} line {line_no}: {name} is {cell.strip()}")
            if value < 0:
                # The file holds each force in its stated direction (see the module docstring).
                raise ForcesFileError(f"{source} line {line_no}: {name} {value:g} N is negative")
            values.append(value)
        by_posture[posture] = ComfortForces(*values)
    return tuple(by_posture[i] for i in range(N_POSTURES))


def read_forces_csv(path: str | Path) -> tuple[ComfortForces, ...]:
    """Read and check a forces file; one larger than :data:`MAX_FORCES_BYTES`, or not a
    regular file, is refused before it is read."""
    from liftcli import fileio

    p = Path(path)
    try:
        # a spreadsheet's "CSV UTF-8" starts with a byte-order mark: dropped here
        text = fileio.read_text_capped(p, MAX_FORCES_BYTES, "comfort-forces file")
    except fileio.FileAccessError as exc:
        raise ForcesFileError(str(exc)) from None
    return parse_forces_csv(text, str(p))


def render_forces_csv(forces: tuple[ComfortForces, ...]) -> str:
    lines = [",".join(HEADER)]
    for i, f in enumerate(forces):
        lines.append(",".join([str(i), *(f"{v:.6g}" for v in f.as_tuple())]))
    return "\n".join(lines) + "\n"
