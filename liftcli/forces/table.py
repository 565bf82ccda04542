"""The comfort-forces file: CSV with the header ``posture,chest_n,armpit_n,foot_x_n,foot_y_n``.

Five rows, postures 0-4 (C0..C4), each once, in any order. Values are newtons, none negative,
with the directions of :class:`liftcli.mechanics.statics.ComfortForces`. Every problem is refused
with
the row named.
"""

from __future__ import annotations

from pathlib import Path

from liftcli.errors import ForcesFileError
from liftcli.forces import csvrows
from liftcli.mechanics.statics import FORCE_FIELDS, ComfortForces

N_POSTURES = 5
HEADER = ("posture", *FORCE_FIELDS)
MAX_FORCES_BYTES = 1024 * 1024  # six short lines; anything this big is not a forces file


def parse_forces_csv(text: str, source: str) -> tuple[ComfortForces, ...]:
    """Parse and check a forces file's text; ``source`` names it in messages, every row by
    its line in the file (see :mod:`liftcli.forces.csvrows` for the rules shared with cohorts)."""
    table = csvrows.read_table(
        text, source, (HEADER,), ",".join(HEADER), ForcesFileError, "empty file"
    )
    if len(table.rows) != N_POSTURES:
        raise ForcesFileError(
            f"{source}: needs {N_POSTURES} rows (postures 0-4), got {len(table.rows)}"
        )
    by_posture: dict[int, ComfortForces] = {}
    for row in table.rows:
        where = f"{source} line {row.line_no}"
        if len(row.cells) != len(HEADER):
            raise ForcesFileError(f"{where}: expected {len(HEADER)} values")
        posture = csvrows.posture(row.cells[0], where, ForcesFileError)
        if posture in by_posture:
            raise ForcesFileError(f"{where}: posture {posture} appears twice")
        by_posture[posture] = ComfortForces(*_forces(row.cells[1:], where))
    return tuple(by_posture[i] for i in range(N_POSTURES))


def _forces(cells: tuple[str, ...], where: str) -> list[float]:
    values = []
    for name, cell in zip(FORCE_FIELDS, cells, strict=True):
        value = csvrows.number(cell, name, where, ForcesFileError)
        if value < 0:
            # The file holds each force in its stated direction (see the module docstring).
            raise ForcesFileError(f"{where}: {name} {value:g} N is negative")
        values.append(value)
    return values


def read_forces_csv(path: str | Path) -> tuple[ComfortForces, ...]:
    """Read and check a forces file; one larger than :data:`MAX_FORCES_BYTES`, or not a
    regular file, is refused before it is read."""
    p = Path(path)
    _, text = csvrows.read_capped_csv(p, MAX_FORCES_BYTES, "comfort-forces file", ForcesFileError)
    return parse_forces_csv(text, str(p))


def render_forces_csv(forces: tuple[ComfortForces, ...]) -> str:
    lines = [",".join(HEADER)]
    for i, f in enumerate(forces):
        lines.append(",".join([str(i), *(f"{v:.6g}" for v in f.as_tuple())]))
    return "\n".join(lines) + "\n"
