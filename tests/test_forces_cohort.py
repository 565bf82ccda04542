"""Cohort files: the format, the loader's refusals, the bundled derived cohort and its script."""

from __future__ import annotations

import hashlib
import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest
from conftest import EXAMPLES, REPO, SUBJECTS, subject_forces
from hypothesis import given, settings
from hypothesis import strategies as st

from liftcli.errors import InputError, ModelError
from liftcli.forces.cohort import (
    CohortSubject,
    assign_splits,
    bundled_cohort_path,
    check_trainable,
    inputs_array,
    parse_cohort_csv,
    read_cohort_csv,
    render_cohort_csv,
    targets_array,
)
from liftcli.forces.table import read_forces_csv
from liftcli.mechanics.body import GRAVITY_M_S2, Body
from liftcli.mechanics.statics import ComfortForces, check_forces

HEADER = "subject,height_mm,weight_kg,posture,chest_n,armpit_n,foot_x_n,foot_y_n,split"
ROWS = [  # a valid two-subject cohort, lines 2-11 of the text
    "A1,1700,65,0,190,18,33,215,train",
    "A1,1700,65,1,210,18,23,185,train",
    "A1,1700,65,2,205,20,21,175,train",
    "A1,1700,65,3,225,17,18,160,train",
    "A1,1700,65,4,220,19,14,170,train",
    "B2,1760,72,0,180,21,32,240,validation",
    "B2,1760,72,1,200,19,25,210,validation",
    "B2,1760,72,2,200,21,24,210,validation",
    "B2,1760,72,3,220,18,20,195,validation",
    "B2,1760,72,4,215,20,12,185,validation",
]


def text(rows: list[str], header: str = HEADER) -> str:
    return "\n".join([header, *rows]) + "\n"


def load_make_cohort():  # type: ignore[no-untyped-def]
    spec = importlib.util.spec_from_file_location(
        "make_cohort", REPO / "scripts" / "make_cohort.py"
    )
    assert spec and spec.loader
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


# ---------------------------------------------------------------------------------------------
# The format.


def test_valid_cohort_parses_with_subjects_forces_and_splits() -> None:
    cohort = parse_cohort_csv("# a comment\n\n" + text(ROWS), "c.csv")
    assert [s.subject for s in cohort.subjects] == ["A1", "B2"]
    a1 = cohort.subjects[0]
    assert a1.height_m == pytest.approx(1.7) and a1.weight_kg == 65
    assert a1.forces[3] == ComfortForces(225, 17, 18, 160)
    assert a1.split == "train" and cohort.subjects[1].split == "validation"
    assert targets_array(cohort.subjects).shape == (2, 20)
    assert targets_array(cohort.subjects)[0, 12:16].tolist() == [225, 17, 18, 160]
    np.testing.assert_allclose(inputs_array(cohort.subjects), [[1.7, 65], [1.76, 72]])
    assert cohort.height_range_mm == (1700, 1760) and cohort.weight_range_kg == (65, 72)


def test_rows_may_come_in_any_order() -> None:
    shuffled = parse_cohort_csv(text(ROWS[::-1]), "c.csv")
    ordered = parse_cohort_csv(text(ROWS), "c.csv")
    by_id = {s.subject: s for s in shuffled.subjects}
    for s in ordered.subjects:
        assert by_id[s.subject] == s


def _replace(line_index: int, column: int, value: str) -> list[str]:
    rows = list(ROWS)
    cells = rows[line_index].split(",")
    cells[column] = value
    rows[line_index] = ",".join(cells)
    return rows


@pytest.mark.parametrize(
    ("rows", "expected"),
    [
        pytest.param(ROWS[:4] + ROWS[5:], ["subject A1", "lacks posture 4"], id="missing-posture"),
        pytest.param(
            ROWS[:3] + ROWS[5:], ["subject A1", "lacks postures 3, 4"], id="missing-postures"
        ),
        pytest.param(
            [*ROWS, ROWS[7]],
            ["line 12", "subject B2", "posture 2 appears twice", "line 9"],
            id="duplicate-row",
        ),
        pytest.param(
            _replace(2, 1, "2500"),
            ["line 4", "subject A1", "height_mm 2500", "1200-2100"],
            id="height-out-of-range",
        ),
        pytest.param(
            _replace(6, 2, "12"),
            ["line 8", "subject B2", "weight_kg 12", "30-150"],
            id="weight-out-of-range",
        ),
        pytest.param(
            _replace(0, 5, "-3"),
            ["line 2", "subject A1", "armpit_n -3", "outside"],
            id="negative-force",
        ),
        pytest.param(
            _replace(1, 4, "9000"), ["line 3", "subject A1", "chest_n 9000"], id="huge-force"
        ),
        pytest.param(
            _replace(3, 7, "abc"),
            ["line 5", "subject A1", "foot_y_n 'abc' is not a number"],
            id="non-numeric-force",
        ),
        pytest.param(
            _replace(5, 1, "tall"),
            ["line 7", "subject B2", "height_mm 'tall' is not a number"],
            id="non-numeric-height",
        ),
        pytest.param(
            _replace(0, 4, "nan"), ["line 2", "subject A1", "chest_n is nan"], id="nan-force"
        ),
        pytest.param(
            _replace(9, 8, "holdout"),
            ["line 11", "subject B2", "split 'holdout'"],
            id="bad-split",
        ),
        pytest.param(
            _replace(8, 8, "train"),
            ["line 10", "subject B2", "split train differs", "line 7"],
            id="split-differs-between-rows",
        ),
        pytest.param(
            _replace(4, 2, "66"),
            ["line 6", "subject A1", "weight_kg 66.0 differs", "line 2"],
            id="weight-differs-between-rows",
        ),
        pytest.param(
            _replace(2, 3, "5"),
            ["line 4", "subject A1", "posture 5 is not 0-4"],
            id="posture-out-of-range",
        ),
        pytest.param(
            _replace(2, 3, "two"),
            ["line 4", "subject A1", "posture 'two'"],
            id="posture-not-a-number",
        ),
        pytest.param(
            _replace(1, 6, "250"),
            ["line 3", "subject A1", "posture 1", "horizontal foot force"],
            id="infeasible-for-statics",
        ),
        pytest.param(
            _replace(0, 0, "Jane Doe"), ["line 2", "'Jane Doe' is not a valid id"], id="bad-id"
        ),
        pytest.param(
            [*ROWS[:9], "B2,1760,72,4,215,20"],
            ["line 11", "subject B2", "expected 9 values"],
            id="short-row",
        ),
    ],
)
def test_loader_refuses_bad_rows_naming_line_and_subject(
    rows: list[str], expected: list[str]
) -> None:
    with pytest.raises(ModelError) as info:
        parse_cohort_csv(text(rows), "clinic.csv")
    message = str(info.value)
    assert message.startswith("clinic.csv")
    for part in expected:
        assert part in message, (part, message)
    assert isinstance(info.value, InputError)  # exit code 2 at the CLI edge


@pytest.mark.parametrize(
    ("body", "expected"),
    [
        ("", "no header"),
        ("# only a comment\n", "no header"),
        (HEADER + "\n", "no rows"),
        ("subject,height,weight\nA1,1700,65\n", "header must be"),
    ],
)
def test_loader_refuses_empty_or_misheaded_files(body: str, expected: str) -> None:
    with pytest.raises(ModelError, match=expected):
        parse_cohort_csv(body, "c.csv")


def test_read_cohort_csv_hashes_the_file_bytes_and_names_only_the_file(tmp_path: Path) -> None:
    path = tmp_path / "clinic" / "cohort.csv"
    path.parent.mkdir()
    path.write_text(text(ROWS), encoding="utf-8")
    cohort = read_cohort_csv(path)
    assert cohort.sha256 == hashlib.sha256(path.read_bytes()).hexdigest()
    assert cohort.source == "cohort.csv"  # the clinic's folder stays out of model files


def test_read_cohort_csv_refuses_missing_and_binary_files(tmp_path: Path) -> None:
    with pytest.raises(ModelError, match="no such file"):
        read_cohort_csv(tmp_path / "nope.csv")
    bad = tmp_path / "bad.csv"
    bad.write_bytes(b"\xff\xfe\x00binary")
    with pytest.raises(ModelError, match="not UTF-8"):
        read_cohort_csv(bad)


def test_split_column_is_optional_and_assigned_reproducibly() -> None:
    ids = [f"S{i:02d}" for i in range(20)]
    rows = []
    for i, sid in enumerate(ids):
        for p, row in enumerate(ROWS[:5]):
            cells = row.split(",")[:8]
            cells[0], cells[1] = sid, str(1650 + 8 * i)
            cells[3] = str(p)
            rows.append(",".join(cells))
    cohort = parse_cohort_csv(text(rows, HEADER.removesuffix(",split")), "c.csv")
    assert all(s.split is None for s in cohort.subjects)
    first, second = assign_splits(cohort), assign_splits(cohort)
    assert first == second
    counts = {name: len(first.split(name)) for name in ("train", "validation", "test")}
    assert counts == {"train": 16, "validation": 2, "test": 2}
    check_trainable(first)
    assert assign_splits(first) is first  # a split once made (or given) is kept


def test_training_needs_train_and_validation_subjects() -> None:
    only_validation = [r.replace(",train", ",validation") for r in ROWS]
    with pytest.raises(ModelError, match="at least 2 train and 1 validation"):
        check_trainable(parse_cohort_csv(text(only_validation), "c.csv"))


@settings(max_examples=30, deadline=None)
@given(
    st.lists(
        st.tuples(
            st.integers(1500, 1950),
            st.floats(40, 120).map(lambda w: round(w, 1)),
            st.sampled_from(("train", "validation", "test")),
            st.floats(0.9, 1.1),
        ),
        min_size=1,
        max_size=6,
    )
)
def test_render_then_parse_round_trips(people: list[tuple[int, float, str, float]]) -> None:
    subjects = [
        CohortSubject(
            f"P{i}",
            h / 1000.0,
            w,
            tuple(
                ComfortForces(
                    round(200 * k, 2), round(19 * k, 2), round(25 * k, 2), round(3 * w, 2)
                )
                for _ in range(5)
            ),
            split,
        )
        for i, (h, w, split, k) in enumerate(people)
    ]
    parsed = parse_cohort_csv(render_cohort_csv(subjects, ["a comment"]), "c.csv")
    assert parsed.subjects == tuple(subjects)


# ---------------------------------------------------------------------------------------------
# The bundled, derived cohort.


def test_bundled_cohort_is_the_published_description() -> None:
    cohort = read_cohort_csv(bundled_cohort_path())
    assert len(cohort.subjects) == 20
    assert cohort.height_range_mm == (1650, 1820)
    assert cohort.weight_range_kg == (58, 83)
    counts = {name: len(cohort.split(name)) for name in ("train", "validation", "test")}
    assert counts == {"train": 16, "validation": 2, "test": 2}
    bodies = {(s.height_mm, s.weight_kg) for s in cohort.subjects}
    for height_mm, weight_kg in SUBJECTS.values():  # the verification subjects are not in it
        assert (height_mm, weight_kg) not in bodies


def test_bundled_cohort_says_plainly_that_it_is_derived() -> None:
    header = [
        line for line in bundled_cohort_path().read_text().splitlines() if line.startswith("#")
    ]
    joined = " ".join(header)
    assert "DERIVED, NOT MEASURED" in joined
    assert "not published" in joined and "scripts/make_cohort.py" in joined


def test_every_bundled_row_is_feasible_for_the_statics() -> None:
    for s in read_cohort_csv(bundled_cohort_path()).subjects:
        body = Body(s.height_m, s.weight_kg)
        for f in s.forces:
            check_forces(body, f)
            assert f.foot_x_n < f.chest_n


def test_script_regenerates_the_bundled_file_exactly(capsys: pytest.CaptureFixture[str]) -> None:
    make_cohort = load_make_cohort()
    assert make_cohort.build_cohort_text() == bundled_cohort_path().read_text(encoding="utf-8")
    assert make_cohort.main(["--check"]) == 0
    assert "up to date" in capsys.readouterr().out


def test_script_check_fails_on_a_stale_file(tmp_path: Path) -> None:
    stale = tmp_path / "cohort.csv"
    stale.write_text(text(ROWS))
    assert load_make_cohort().main(["--check", "--out", str(stale)]) == 1


def test_derivation_law_is_within_10_percent_of_both_table5_anchors() -> None:
    make_cohort = load_make_cohort()
    law = make_cohort.law_forces_n(np.array([64.3, 68.8]))
    assert law.shape == (2, 5, 4)
    for row, subject in zip(law, (1, 2), strict=True):
        table5 = np.array(
            [f.as_tuple() for f in read_forces_csv(EXAMPLES / "forces" / f"subject{subject}.csv")]
        )
        assert make_cohort.ANCHORS[f"Subject {subject}"][2] == tuple(map(tuple, table5))
        assert make_cohort.ANCHORS[f"Subject {subject}"][:2] == SUBJECTS[subject]
        mean_abs_error = float(np.mean(np.abs(row - table5) / table5))
        assert mean_abs_error < 0.10, (subject, mean_abs_error)
        # The law is a compromise between the two anchors, not a fit through either one.
        assert not np.allclose(row, table5, rtol=1e-6)


def test_derivation_law_is_the_anchors_mean_force_per_body_weight() -> None:
    make_cohort = load_make_cohort()
    per_weight = [
        np.array([f.as_tuple() for f in subject_forces(subject)])
        / (SUBJECTS[subject][1] * GRAVITY_M_S2)
        for subject in (1, 2)
    ]
    ratios = make_cohort.force_ratios()
    np.testing.assert_allclose(ratios, (per_weight[0] + per_weight[1]) / 2, rtol=1e-12)
    # Every pseudo-subject's law forces are body weight times those same ratios.
    cohort = read_cohort_csv(bundled_cohort_path())
    weights = np.array([s.weight_kg for s in cohort.subjects])
    law = make_cohort.law_forces_n(weights)
    for w, forces in zip(weights, law, strict=True):
        np.testing.assert_allclose(forces / (w * GRAVITY_M_S2), ratios, rtol=1e-12)


def test_every_bundled_subjects_force_per_weight_is_the_laws_up_to_noise() -> None:
    make_cohort = load_make_cohort()
    cohort = read_cohort_csv(bundled_cohort_path())
    ratios = make_cohort.force_ratios().reshape(20)
    for s in cohort.subjects:
        own = targets_array([s])[0] / (s.weight_kg * GRAVITY_M_S2)
        deviation = np.abs(np.log(own / ratios))
        assert float(deviation.max()) < 4 * make_cohort.NOISE_SD, (s.subject, deviation)


def test_derivation_law_is_feasible_and_positive_over_the_weight_range() -> None:
    make_cohort = load_make_cohort()
    weights = np.linspace(58, 83, 51)
    law = make_cohort.law_forces_n(weights)
    assert np.all(law > 0)
    for w, forces in zip(weights, law, strict=True):
        for f in forces:
            check_forces(Body(1.735, float(w)), ComfortForces(*f))


def test_bundled_noise_is_a_few_percent_around_the_law() -> None:
    make_cohort = load_make_cohort()
    cohort = read_cohort_csv(bundled_cohort_path())
    weights = np.array([s.weight_kg for s in cohort.subjects])
    ratio = targets_array(cohort.subjects) / make_cohort.law_forces_n(weights).reshape(-1, 20)
    log_ratio = np.log(ratio)
    assert 0.015 < float(log_ratio.std()) < 0.05
    assert abs(float(log_ratio.mean())) < 0.01
    assert math.isclose(make_cohort.NOISE_SD, 0.03)
