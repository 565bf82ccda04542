"""Cohort files: the measured comfort forces a force model is trained on.

Format (CSV, UTF-8), one row per subject and posture::

    # comment lines start with '#'; blank lines are ignored
    subject,height_mm,weight_kg,posture,chest_n,armpit_n,foot_x_n,foot_y_n,split
    S01,1727,64.3,0,195.60,18.06,34.31,214.09,train
    ...

* ``subject``: a pseudonymous id (1-64 letters, digits, ``-`` or ``_``); never a name;
* ``height_mm``, ``weight_kg``: the subject's body, within the profile ranges
  (:data:`liftcli.profiles.HEIGHT_RANGE_MM`, :data:`liftcli.profiles.WEIGHT_RANGE_KG`), the
  same on every row of the subject;
* ``posture``: 0-4 (C0..C4); every subject has all five, each once;
* the four forces in newtons, in the directions of :class:`liftcli.mechanics.statics.ComfortForces`,
  non-negative, at most :data:`MAX_FORCE_N`, and feasible for the statics
  (:func:`liftcli.mechanics.statics.check_forces`: a row the inverse cannot turn into a posture
  would
  teach the network forces no trajectory can use);
* ``split`` (optional column): ``train``, ``validation`` or ``test``, the same on every row of
  the subject. Without the column, :func:`assign_splits` draws one, seeded;
* ``origin`` (optional column, after ``split`` when both are given): ``measured`` or
  ``derived``, the same on every row of the subject. Without the column every row is
  ``measured``, except in the bundled cohort (the file whose bytes are
  :func:`bundled_cohort_path`'s), which is ``derived``. Training weighs derived rows below
  measured ones (``liftcli.forces.training.TrainConfig.derived_weight``).

A third kind of row, ``tuned``, never comes from a file: it is a person's accepted personal
forces, read from their comfort log (``liftcli.comfort.learning``), with the entry it came from
(:class:`TunedFrom`).

Every problem is refused with the line (of the file, counting comments and blank lines) and
the subject named. The file's SHA-256 identifies
the cohort a model was trained on.
"""

from __future__ import annotations

import functools
import hashlib
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from liftcli.errors import InfeasibleForcesError, ModelError
from liftcli.forces import csvrows
from liftcli.mechanics.body import Body
from liftcli.mechanics.statics import FORCE_FIELDS, ComfortForces, check_forces
from liftcli.profiles import HEIGHT_RANGE_MM, ID_PATTERN, WEIGHT_RANGE_KG

N_POSTURES = 5
N_OUTPUTS = N_POSTURES * len(FORCE_FIELDS)  # 20: posture-major, FORCE_FIELDS within a posture
SPLITS = ("train", "validation", "test")
FILE_KINDS = ("measured", "derived")  # what a cohort file's origin column may say
KINDS = (*FILE_KINDS, "tuned")  # and a person's tuned forces, from their comfort log
HEADER = ("subject", "height_mm", "weight_kg", "posture", *FORCE_FIELDS)
HEADER_WITH_SPLIT = (*HEADER, "split")
HEADERS = (HEADER, HEADER_WITH_SPLIT, (*HEADER, "origin"), (*HEADER_WITH_SPLIT, "origin"))
MAX_FORCE_N = 2000.0  # about three times the heaviest accepted body weight (150 kg)
DEFAULT_SPLIT_SEED = 0
# About 80 bytes a line, five lines a subject: 8 MiB holds some 20 000 subjects, far more than
# a clinic measures; a bigger file is refused before it is read.
MAX_COHORT_BYTES = 8 * 1024 * 1024


@dataclass(frozen=True)
class TunedFrom:
    """Where a tuned row came from: the person's comfort log entry that accepted the forces."""

    profile_id: str
    seq: int  # the entry's seq in the log
    sha256: str  # the entry's line hash: the row is that entry's forces, and no other's


@dataclass(frozen=True)
class CohortSubject:
    """One subject: body and the comfort forces at the five postures, and what kind of row it is
    (``measured``, ``derived`` or ``tuned``; a tuned row says which log entry it is)."""

    subject: str
    height_m: float
    weight_kg: float
    forces: tuple[ComfortForces, ...]  # postures 0-4
    split: str | None = None  # train, validation, test; None before assign_splits
    kind: str = "measured"  # one of KINDS
    tuned_from: TunedFrom | None = None  # set exactly when kind is "tuned"

    @property
    def height_mm(self) -> float:
        return self.height_m * 1000.0

    def targets_n(self) -> tuple[float, ...]:
        """The 20 forces, posture-major: posture 0's chest, armpit, foot x, foot y, then 1's..."""
        return tuple(v for f in self.forces for v in f.as_tuple())


@dataclass(frozen=True)
class Cohort:
    """A cohort file's subjects, and any tuned people added to them (:func:`with_tuned`)."""

    subjects: tuple[CohortSubject, ...]
    source: str  # the file's name (never its folder: a clinic's path says where it is)
    sha256: str  # of the file's bytes

    def split(self, name: str) -> tuple[CohortSubject, ...]:
        return tuple(s for s in self.subjects if s.split == name)

    def of_kind(self, kind: str) -> tuple[CohortSubject, ...]:
        return tuple(s for s in self.subjects if s.kind == kind)

    @property
    def height_range_mm(self) -> tuple[float, float]:
        heights = [s.height_mm for s in self.subjects]
        return (min(heights), max(heights))

    @property
    def weight_range_kg(self) -> tuple[float, float]:
        weights = [s.weight_kg for s in self.subjects]
        return (min(weights), max(weights))


def inputs_array(subjects: Sequence[CohortSubject]) -> np.ndarray:
    """(n, 2): height_m, weight_kg."""
    return np.array([(s.height_m, s.weight_kg) for s in subjects], dtype=float).reshape(-1, 2)


def targets_array(subjects: Sequence[CohortSubject]) -> np.ndarray:
    """(n, 20) newtons, posture-major (see :meth:`CohortSubject.targets_n`)."""
    return np.array([s.targets_n() for s in subjects], dtype=float).reshape(-1, N_OUTPUTS)


# ---------------------------------------------------------------------------------------------
# Reading.


@dataclass(frozen=True)
class _Row:
    """One line of the file, checked on its own."""

    line_no: int
    subject: str
    height_mm: float
    weight_kg: float
    posture: int
    forces: ComfortForces
    split: str | None
    kind: str | None  # the origin column's, None without it


@dataclass
class _Pending:
    line_no: int
    height_mm: float
    weight_kg: float
    split: str | None
    kind: str | None
    forces: dict[int, tuple[ComfortForces, int]]  # posture -> (forces, line)


def parse_cohort_csv(text: str, source: str, sha256: str | None = None) -> Cohort:
    """Parse and validate a cohort; ``source`` names it in messages, every row by its line in
    the file (see :mod:`liftcli.forces.csvrows` for the rules shared with forces files)."""
    if sha256 is None:
        sha256 = hashlib.sha256(text.encode("utf-8")).hexdigest()
    table = csvrows.read_table(
        text,
        source,
        HEADERS,
        f"{','.join(HEADER)}[,split][,origin]",
        ModelError,
        "no header and no rows",
    )
    columns = table.header.cells
    pending: dict[str, _Pending] = {}
    for csv_row in table.rows:
        _add_row(pending, _parse_row(csv_row, source, columns), source)
    if not pending:
        raise ModelError(f"{source}: no rows after the header")
    # Without an origin column a file is measured, unless it is the bundled (derived) cohort.
    default_kind = "derived" if sha256 == _bundled_sha256() else "measured"
    return Cohort(tuple(_complete_subjects(pending, source, default_kind)), source, sha256)


def _parse_row(csv_row: csvrows.CsvRow, source: str, columns: tuple[str, ...]) -> _Row:
    """One row's cells, each in range, its forces feasible for its body: what a line can say
    on its own, before it is compared with the subject's other lines."""
    row, line_no = csv_row.cells, csv_row.line_no
    subject = row[0]
    width = len(columns)
    if len(row) != width:
        raise ModelError(
            f"{source} line {line_no} (subject {subject or '?'}): expected {width} "
            f"values, got {len(row)}"
        )
    if not ID_PATTERN.fullmatch(subject):
        raise ModelError(
            f"{source} line {line_no}: subject {subject!r} is not a valid id (1-64 letters, "
            "digits, '-' or '_')"
        )
    where = f"{source} line {line_no} (subject {subject})"
    height_mm = _bounded(row[1], "height_mm", where, *HEIGHT_RANGE_MM)
    weight_kg = _bounded(row[2], "weight_kg", where, *WEIGHT_RANGE_KG)
    posture = csvrows.posture(row[3], where, ModelError)
    forces = ComfortForces(
        *(
            _bounded(cell, name, where, 0.0, MAX_FORCE_N)
            for name, cell in zip(FORCE_FIELDS, row[4:8], strict=True)
        )
    )
    try:
        # a row the statics cannot turn into a posture would teach forces no lift can use
        check_forces(Body(height_mm / 1000.0, weight_kg), forces)
    except InfeasibleForcesError as exc:
        raise ModelError(
            f"{source} line {line_no} (subject {subject}, posture {posture}): {exc}"
        ) from None
    cell = dict(zip(columns[8:], row[8:], strict=True))
    split = cell.get("split")
    if split is not None and split not in SPLITS:
        raise ModelError(f"{where}: split {split!r} is not one of {', '.join(SPLITS)}")
    kind = cell.get("origin")
    if kind is not None and kind not in FILE_KINDS:
        raise ModelError(f"{where}: origin {kind!r} is not one of {', '.join(FILE_KINDS)}")
    return _Row(line_no, subject, height_mm, weight_kg, posture, forces, split, kind)


def _bounded(cell: str, field: str, where: str, low: float, high: float) -> float:
    value = csvrows.number(cell, field, where, ModelError)
    if not low <= value <= high:
        raise ModelError(
            f"{where}: {field} {value:g} is outside the accepted range {low:g}-{high:g}"
        )
    return value


def _add_row(pending: dict[str, _Pending], row: _Row, source: str) -> None:
    """File ``row`` under its subject; the body and split must match the subject's first
    line, and a posture may appear once."""
    where = f"{source} line {row.line_no} (subject {row.subject})"
    entry = pending.get(row.subject)
    if entry is None:
        entry = pending[row.subject] = _Pending(
            row.line_no, row.height_mm, row.weight_kg, row.split, row.kind, {}
        )
    else:
        for field, value, first in (
            ("height_mm", row.height_mm, entry.height_mm),
            ("weight_kg", row.weight_kg, entry.weight_kg),
            ("split", row.split, entry.split),
            ("origin", row.kind, entry.kind),
        ):
            if value != first:
                raise ModelError(
                    f"{where}: {field} {value} differs from {first} on line {entry.line_no}"
                )
    if row.posture in entry.forces:
        raise ModelError(
            f"{where}: posture {row.posture} appears twice "
            f"(first on line {entry.forces[row.posture][1]})"
        )
    entry.forces[row.posture] = (row.forces, row.line_no)


def _complete_subjects(
    pending: dict[str, _Pending], source: str, default_kind: str
) -> list[CohortSubject]:
    """The subjects in file order, each with all five postures."""
    subjects = []
    for subject, entry in pending.items():
        missing = [p for p in range(N_POSTURES) if p not in entry.forces]
        if missing:
            raise ModelError(
                f"{source}: subject {subject} (from line {entry.line_no}) lacks posture"
                f"{'s' if len(missing) > 1 else ''} {', '.join(map(str, missing))}"
            )
        subjects.append(
            CohortSubject(
                subject,
                entry.height_mm / 1000.0,
                entry.weight_kg,
                tuple(entry.forces[p][0] for p in range(N_POSTURES)),
                entry.split,
                entry.kind or default_kind,
            )
        )
    return subjects


def read_cohort_csv(path: str | Path) -> Cohort:
    """Read and check a cohort file; one larger than :data:`MAX_COHORT_BYTES`, or not a
    regular file, is refused before it is read."""
    p = Path(path)
    data, text = csvrows.read_capped_csv(p, MAX_COHORT_BYTES, "cohort file", ModelError)
    return parse_cohort_csv(text, p.name, hashlib.sha256(data).hexdigest())


def bundled_cohort_path() -> Path:
    """The derived cohort shipped with liftcli (see its header and ``docs/force-model.md``)."""
    return Path(__file__).resolve().parent.parent / "data" / "cohort.csv"


@functools.cache
def _bundled_sha256() -> str | None:
    """The bundled cohort's SHA-256: a file with these bytes is the derived cohort, wherever it
    lies (its generator writes no origin column; adding one would change the shipped model's
    cohort hash). None when the package holds no cohort file."""
    try:
        return hashlib.sha256(bundled_cohort_path().read_bytes()).hexdigest()
    except OSError:
        return None


def with_tuned(cohort: Cohort, tuned: Sequence[CohortSubject]) -> Cohort:
    """``cohort`` with the tuned people added after its own subjects. Each must be a tuned row
    with a split; an id that is already a subject of the cohort is refused (one person twice
    would count twice, or two people would be mixed up)."""
    ids = {s.subject: s for s in cohort.subjects}
    for person in tuned:
        if person.kind != "tuned" or person.tuned_from is None or person.split is None:
            raise ModelError(f"{person.subject}: not a tuned row with a split")
        if person.subject in ids:
            other = ids[person.subject]
            where = (
                f"subject {person.subject} of {cohort.source}"
                if other.kind != "tuned"
                else f"tuned person {person.subject}"
            )
            raise ModelError(
                f"tuned person {person.subject} is also {where}: one id, two rows; rename the "
                "cohort's subject or leave the person out"
            )
        ids[person.subject] = person
    return replace(cohort, subjects=(*cohort.subjects, *tuned))


# ---------------------------------------------------------------------------------------------
# Splits.


def assign_splits(cohort: Cohort, seed: int = DEFAULT_SPLIT_SEED) -> Cohort:
    """The cohort with every subject in a split; a file's own split column is kept as it is,
    and so is the split of every tuned person added to it.

    For a file without one: 10 % validation and 10 % test (at least one validation subject,
    and one test subject from five subjects up), drawn with ``seed`` from the file's subjects
    sorted by id, so the same file always splits the same way, with or without tuned people.
    """
    unsplit = [s for s in cohort.subjects if s.split is None]
    if not unsplit:
        return cohort
    if any(s.split is not None and s.kind != "tuned" for s in cohort.subjects):
        raise ModelError(f"{cohort.source}: some subjects have a split and some do not")
    n = len(unsplit)
    n_val = max(1, round(0.1 * n))
    n_test = max(1, round(0.1 * n)) if n >= 5 else 0
    ids = sorted(s.subject for s in unsplit)
    order = np.random.default_rng(seed).permutation(n)
    split_of = {}
    for rank, i in enumerate(order):
        split_of[ids[i]] = (
            "validation" if rank < n_val else "test" if rank < n_val + n_test else "train"
        )
    return replace(
        cohort,
        subjects=tuple(
            s if s.split is not None else replace(s, split=split_of[s.subject])
            for s in cohort.subjects
        ),
    )


def check_trainable(cohort: Cohort) -> None:
    """A network needs at least two training subjects and one validation subject."""
    n_train, n_val = len(cohort.split("train")), len(cohort.split("validation"))
    if n_train < 2 or n_val < 1:
        raise ModelError(
            f"{cohort.source}: training needs at least 2 train and 1 validation subject, got "
            f"{n_train} train and {n_val} validation ({len(cohort.subjects)} subjects in all)"
        )


def render_cohort_csv(subjects: Sequence[CohortSubject], comments: Sequence[str] = ()) -> str:
    """The CSV text of ``subjects``; ``comments`` become ``#`` lines above the header. The
    origin column is written when a subject is not measured (a tuned row is written as
    ``measured``: a file cannot carry the log entry it came from)."""
    with_split = all(s.split is not None for s in subjects)
    with_origin = any(s.kind == "derived" for s in subjects)
    header = HEADER_WITH_SPLIT if with_split else HEADER
    out = [f"# {c}".rstrip() for c in comments]
    out.append(",".join((*header, "origin") if with_origin else header))
    for s in subjects:
        for posture, f in enumerate(s.forces):
            cells = [s.subject, f"{s.height_mm:.0f}", f"{s.weight_kg:g}", str(posture)]
            cells += [f"{v:.2f}" for v in f.as_tuple()]
            if with_split:
                cells.append(str(s.split))
            if with_origin:
                cells.append("derived" if s.kind == "derived" else "measured")
            out.append(",".join(cells))
    return "\n".join(out) + "\n"
