"""The clinic's model learns from its people: tuned people as cohort rows, weights by kind, the
guard's range, and ``model evaluate --tuned`` against the model it replaces."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from conftest import assert_bad_input
from test_cli_model import COHORT, QUICK  # the bundled cohort; a small, quick training
from typer.testing import CliRunner

from liftcli.cli.app import app
from liftcli.comfort.learning import tuned_people
from liftcli.comfort.records import ComfortLog, Entry, Tuning
from liftcli.errors import ModelError
from liftcli.forces.cohort import (
    Cohort,
    assign_splits,
    bundled_cohort_path,
    parse_cohort_csv,
    read_cohort_csv,
    render_cohort_csv,
    with_tuned,
)
from liftcli.forces.model import (
    HELD_OUT,
    ForceModel,
    deviation,
    evaluate_tuned,
    load_model,
    model_from_dict,
    predict,
)
from liftcli.mechanics.body import Body
from liftcli.mechanics.statics import ComfortForces, check_forces
from liftcli.profiles import ProfileError, make_profile, save_profile

CHEST_FACTOR = 0.85  # this clinic's people all want 15 % less chest force than the model gives
# Inside the bundled ranges (1650-1820 mm, 58-83 kg), spread over them.
PEOPLE = {
    "p01": (1660, 60.0),
    "p02": (1700, 75.0),
    "p03": (1740, 66.0),
    "p04": (1780, 80.0),
    "p05": (1810, 62.0),
    "p06": (1690, 82.0),
    "p07": (1760, 70.0),
    "p08": (1720, 59.0),
}
TALL = ("tall", 1900, 95.0)  # outside the bundled cohort's ranges in both


def tuned_forces(height_mm: float, weight_kg: float) -> tuple[ComfortForces, ...]:
    """What the person was tuned to: the shipped model's forces, chest times CHEST_FACTOR (for
    a body outside the model's ranges, its forces at the ranges' corner scaled by weight, as
    the derived cohort's law has it)."""
    model = load_model()
    h, w, scale = height_mm, weight_kg, 1.0
    if not model.guard(height_mm / 1000.0, weight_kg).in_training_range:
        h, w = 1820.0, 83.0
        scale = weight_kg / w
    forces = tuple(
        ComfortForces(
            round(f.chest_n * CHEST_FACTOR * scale, 2),
            round(f.armpit_n * scale, 2),
            round(f.foot_x_n * scale, 2),
            round(f.foot_y_n * scale, 2),
        )
        for f in predict(model, h / 1000.0, w).forces
    )
    for f in forces:
        check_forces(Body(height_mm / 1000.0, weight_kg), f)
    return forces


def add_person(
    folder: Path, pid: str, height_mm: float, weight_kg: float, tune: bool = True
) -> Entry | None:
    """A profile (kept if it exists) and, with ``tune``, an accepted tuning in its log."""
    if not (folder / f"{pid}.toml").exists():  # else: the person tuned again
        save_profile(make_profile(pid, height_mm, weight_kg), folder)
    if not tune:
        return None
    tuning = Tuning(tuned_forces(height_mm, weight_kg), "model:test", (), (), "test bound")
    return ComfortLog(folder, pid).accept_tuning(tuning, by="nurse-t")


@pytest.fixture(scope="module")
def clinic(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A profiles folder: eight tuned people, one person never tuned."""
    folder = tmp_path_factory.mktemp("clinic")
    for pid, (height_mm, weight_kg) in PEOPLE.items():
        add_person(folder, pid, height_mm, weight_kg)
    add_person(folder, "untuned", 1750, 70.0, tune=False)
    return folder


def train(*args: str) -> str:
    result = CliRunner().invoke(app, ["model", "train", *args])
    assert result.exit_code == 0, result.stderr
    return result.stdout


@pytest.fixture(scope="module")
def retrained(clinic: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str]:
    """A tiny model on the bundled cohort and the clinic, three of its people held out."""
    pytest.importorskip("torch")
    out = tmp_path_factory.mktemp("retrained")
    stdout = train(COHORT, "--tuned", str(clinic), "--hold-out", "3", "--out", str(out), *QUICK)
    return out, stdout


# ---------------------------------------------------------------------------------------------
# Rows and provenance.


def test_every_tuned_person_becomes_a_row_that_says_where_it_came_from(clinic: Path) -> None:
    people = tuned_people(clinic)
    assert [p.subject for p in people] == sorted(PEOPLE)  # the untuned person is not a row
    for p in people:
        entry = ComfortLog(clinic, p.subject).personal_forces()
        assert entry is not None and p.tuned_from is not None
        assert (p.tuned_from.profile_id, p.tuned_from.seq) == (p.subject, entry.seq)
        assert p.tuned_from.sha256 == entry.sha256
        assert (p.height_mm, p.weight_kg) == PEOPLE[p.subject]
        assert p.forces == tuned_forces(*PEOPLE[p.subject])
        assert p.kind == "tuned"
    # A tenth of them (rounded) watch early stopping with the file's validation subjects.
    assert [p.split for p in people].count("validation") == 1


def test_a_later_tuning_replaces_the_earlier_one(tmp_path: Path) -> None:
    add_person(tmp_path, "p01", 1700, 70.0)
    again = add_person(tmp_path, "p01", 1700, 70.0)
    (person,) = tuned_people(tmp_path)
    assert again is not None and person.tuned_from is not None
    assert person.tuned_from.seq == again.seq == 2


def test_held_out_people_are_the_test_split_drawn_by_the_seed(clinic: Path) -> None:
    first, again = tuned_people(clinic, hold_out=3), tuned_people(clinic, hold_out=3)
    assert first == again
    splits = [p.split for p in first]
    assert (splits.count("test"), splits.count("validation"), splits.count("train")) == (3, 0, 5)
    other = tuned_people(clinic, hold_out=3, seed=1)
    assert [p.split for p in other] != splits  # the seed draws them
    with pytest.raises(ModelError, match="cannot hold out 9 tuned people"):
        tuned_people(clinic, hold_out=9)


@pytest.mark.slow
def test_model_train_lists_the_rows_and_model_info_shows_them(
    clinic: Path, retrained: tuple[Path, str]
) -> None:
    out, stdout = retrained
    assert "cohort.csv and 8 tuned people of" in stdout
    assert "cohort.csv: 16 derived subjects, train, weight 0.5" in stdout
    assert "5 train, 3 held out (test) tuned people, weight 1" in stdout
    model = load_model(out)
    assert model.cohort.splits == {"train": 21, "validation": 2, "test": 5}
    rows = model.cohort.tuned()
    assert sorted(rows) == sorted(PEOPLE)
    for pid, row in rows.items():
        entry = ComfortLog(clinic, pid).personal_forces()
        assert entry is not None and (row.seq, row.sha256) == (entry.seq, entry.sha256)
    info = CliRunner().invoke(app, ["model", "info", "--model", str(out), "--json"])
    doc = json.loads(info.stdout)
    kinds = [(r["kind"], r["source"], r["split"]) for r in doc["cohort"]["rows"]]
    assert kinds[:3] == [("derived", "cohort.csv", s) for s in ("train", "validation", "test")]
    assert {source for kind, source, _ in kinds if kind == "tuned"} == set(PEOPLE)
    assert doc["training"]["derived_weight"] == 0.5
    text = CliRunner().invoke(app, ["model", "info", "--model", str(out)]).stdout
    entry = ComfortLog(clinic, "p01").personal_forces()
    assert entry is not None
    assert f"tuned p01 (comfort log entry {entry.seq}, sha256 {entry.sha256[:12]})" in text


@pytest.mark.slow
def test_a_model_round_trips_its_rows_and_an_old_model_has_none(
    retrained: tuple[Path, str],
) -> None:
    model = load_model(retrained[0])
    assert model_from_dict(model.to_dict(), "x").cohort.rows == model.cohort.rows
    assert load_model().cohort.rows == ()  # the shipped model predates them, its id still holds


def test_cohort_origin_column_and_the_bundled_cohort_is_derived() -> None:
    bundled = read_cohort_csv(bundled_cohort_path())
    assert {s.kind for s in bundled.subjects} == {"derived"}
    text = bundled_cohort_path().read_text()
    copy = parse_cohort_csv(text.replace("DERIVED", "derived"), "clinic.csv")  # other bytes
    assert {s.kind for s in copy.subjects} == {"measured"}
    marked = render_cohort_csv(
        [
            dataclasses.replace(s, kind="derived" if i < 5 else "measured")
            for i, s in enumerate(bundled.subjects)
        ]
    )
    assert marked.splitlines()[0].endswith(",split,origin")
    parsed = parse_cohort_csv(marked, "clinic.csv")
    assert [s.kind for s in parsed.subjects] == ["derived"] * 5 + ["measured"] * 15
    bad = marked.replace(",train,derived", ",train,guessed", 1)
    with pytest.raises(ModelError, match=r"line 2 .*origin 'guessed' is not one of"):
        parse_cohort_csv(bad, "clinic.csv")
    lines = marked.splitlines()
    lines[2] = lines[2].replace(",derived", ",measured")  # D01's second row only
    with pytest.raises(ModelError, match=r"line 3 .*origin measured differs from derived"):
        parse_cohort_csv("\n".join(lines), "clinic.csv")


def test_a_tuned_id_that_is_a_cohort_subject_is_refused(clinic: Path) -> None:
    bundled = read_cohort_csv(bundled_cohort_path())
    (person, *_) = tuned_people(clinic)
    twin = dataclasses.replace(person, subject="D01")
    with pytest.raises(ModelError, match=r"tuned person D01 is also subject D01 of cohort\.csv"):
        with_tuned(bundled, [twin])


def test_a_file_without_split_column_splits_the_same_with_tuned_people(clinic: Path) -> None:
    bundled = read_cohort_csv(bundled_cohort_path())
    plain = Cohort(tuple(dataclasses.replace(s, split=None) for s in bundled.subjects), "c", "x")
    alone = assign_splits(plain)
    together = assign_splits(with_tuned(plain, tuned_people(clinic)))
    assert together.subjects[: len(alone.subjects)] == alone.subjects


# ---------------------------------------------------------------------------------------------
# Weights.


def _tiny(cohort: Cohort, derived_weight: float) -> ForceModel:
    from liftcli.forces import network

    config = network.TrainConfig(
        members=2, hidden=6, max_epochs=120, patience=40, derived_weight=derived_weight
    )
    return network.train(cohort, config)


@pytest.mark.slow
def test_weighting_derived_rows_below_tuned_ones_moves_the_fit_toward_the_clinic(
    clinic: Path,
) -> None:
    pytest.importorskip("torch")
    cohort = with_tuned(read_cohort_csv(bundled_cohort_path()), tuned_people(clinic))
    probe = (1.74, 70.0)
    chest = {}
    for w in (1.0, 0.5, 0.1):
        mean, _ = _tiny(cohort, w).predict_arrays(*probe)
        chest[w] = float(mean[:, 0].mean())
    assert _tiny(cohort, 0.5).model_id == _tiny(cohort, 0.5).model_id  # deterministic
    # The clinic wants 15 % less chest force: the less the derived rows weigh, the lower.
    assert chest[1.0] - chest[0.5] > 1.0 and chest[0.5] - chest[0.1] > 1.0, chest


@pytest.mark.slow
def test_one_kind_of_row_trains_as_without_weights() -> None:
    """Every row derived: their weight, whatever it is, leaves the plain mean, bit for bit."""
    pytest.importorskip("torch")
    bundled = read_cohort_csv(bundled_cohort_path())
    a, b = _tiny(bundled, 0.5), _tiny(bundled, 1.0)
    for name in ("w1", "b1", "w2", "b2"):
        assert np.array_equal(getattr(a, name), getattr(b, name))


@pytest.mark.slow
def test_bad_derived_weight_and_hold_out_are_refused(clinic: Path, tmp_path: Path) -> None:
    pytest.importorskip("torch")
    runner = CliRunner()
    for value in ("0", "1.5", "nan"):
        line = assert_bad_input(
            runner.invoke(
                app,
                ["model", "train", COHORT, "--out", str(tmp_path), "--derived-weight", value],
            )
        )
        assert "derived rows' weight must be above 0 and at most 1" in line
    line = assert_bad_input(
        runner.invoke(app, ["model", "train", COHORT, "--out", str(tmp_path), "--hold-out", "2"])
    )
    assert "--tuned" in line
    line = assert_bad_input(
        runner.invoke(
            app,
            [
                "model",
                "train",
                COHORT,
                "--out",
                str(tmp_path),
                "--tuned",
                str(clinic),
                "--hold-out",
                "20",
            ],
        )
    )
    assert "cannot hold out 20 tuned people: the folder has 8" in line
    assert not (tmp_path / "model.json").exists()


def test_the_cli_default_weight_is_the_training_configs() -> None:
    from liftcli.cli.model import DERIVED_WEIGHT
    from liftcli.forces.training import TrainConfig

    assert TrainConfig().derived_weight == DERIVED_WEIGHT


# ---------------------------------------------------------------------------------------------
# The guard grows with the people it has seen.


@pytest.mark.slow
def test_the_guard_covers_a_tuned_person_outside_the_old_range(
    clinic: Path, tmp_path: Path
) -> None:
    pytest.importorskip("torch")
    folder = tmp_path / "profiles"
    folder.mkdir()
    for path in clinic.iterdir():
        (folder / path.name).write_bytes(path.read_bytes())
    pid, height_mm, weight_kg = TALL
    add_person(folder, pid, height_mm, weight_kg)
    shipped = load_model()
    assert not shipped.guard(height_mm / 1000.0, weight_kg).in_training_range
    train(COHORT, "--tuned", str(folder), "--out", str(tmp_path / "m"), *QUICK)
    model = load_model(tmp_path / "m")
    assert model.cohort.height_range_mm == (1650, height_mm)
    assert model.cohort.weight_range_kg == (58, weight_kg)
    guard = model.guard(height_mm / 1000.0, weight_kg)
    assert guard.in_training_range and guard.warnings == ()
    # The ranges grew; the empty corner between the cohort and the tall person is still far.
    assert not model.guard(1.65, 95.0).in_training_range


# ---------------------------------------------------------------------------------------------
# model evaluate --tuned.


def test_deviation_is_the_papers_table7_metric() -> None:
    ref = [ComfortForces(100.0, 20.0, 10.0, 300.0)] * 5
    off = [ComfortForces(110.0, 19.0, 0.0, 0.0)] * 4 + [ComfortForces(100.0, 20.0, 0.0, 0.0)]
    d = deviation(off, ref)
    assert d.chest_pct == pytest.approx(8.0) and d.armpit_pct == pytest.approx(4.0)
    assert d.mean_pct == pytest.approx(6.0)


@pytest.mark.slow
def test_evaluate_prints_the_retrained_and_the_replaced_models_figures(
    clinic: Path, retrained: tuple[Path, str]
) -> None:
    out, _ = retrained
    result = CliRunner().invoke(
        app, ["model", "evaluate", COHORT, "--tuned", str(clinic), "--model", str(out)]
    )
    assert result.exit_code == 0, result.stderr
    model, shipped = load_model(out), load_model()
    evaluation = evaluate_tuned(model, shipped, tuned_people(clinic))
    assert evaluation.n_held_out == 3 and evaluation.against_saw == 0
    new, old = evaluation.held_out, evaluation.against_held_out
    assert new is not None and old is not None
    line = result.stdout.splitlines()[-1]
    assert line == (
        f"first-lift deviation over 3 held-out tuned people: model {model.model_id} chest "
        f"{new.chest_pct:.1f} %, armpit {new.armpit_pct:.1f} %; replaced model "
        f"{shipped.model_id} chest {old.chest_pct:.1f} %, armpit {old.armpit_pct:.1f} %"
    )
    # The shipped model's chest is 1/0.85 of theirs: 17.6 % off; the retrained one is closer.
    assert old.chest_pct == pytest.approx(100 * (1 / CHEST_FACTOR - 1), abs=0.1)
    assert new.chest_pct < old.chest_pct - 5
    doc = json.loads(
        CliRunner()
        .invoke(
            app,
            ["model", "evaluate", COHORT, "--tuned", str(clinic), "--model", str(out), "--json"],
        )
        .stdout
    )["tuned"]
    assert doc["held_out"] == 3 and doc["against_id"] == shipped.model_id
    assert doc["first_lift_deviation"]["chest_pct"] == pytest.approx(new.chest_pct)
    seen = {p["profile_id"]: p["seen"] for p in doc["people"]}
    assert sorted(seen.values()).count(HELD_OUT) == 3 and set(seen.values()) == {HELD_OUT, "train"}


@pytest.mark.slow
def test_evaluate_against_a_given_model_says_what_that_model_saw(
    clinic: Path, retrained: tuple[Path, str]
) -> None:
    out, _ = retrained
    # The shipped model evaluated against the retrained one: it saw none of the eight.
    result = CliRunner().invoke(
        app,
        ["model", "evaluate", COHORT, "--tuned", str(clinic), "--against", str(out)],
    )
    assert result.exit_code == 0, result.stderr
    assert "first-lift deviation over 8 held-out tuned people" in result.stdout
    # The model it is compared with was trained on five of them: said, not hidden.
    assert "was trained on 5 of them" in result.stderr.replace("\n", " ")


@pytest.mark.slow
def test_a_person_tuned_again_after_training_is_not_a_held_out_first_lift(
    clinic: Path, retrained: tuple[Path, str], tmp_path: Path
) -> None:
    folder = tmp_path / "profiles"
    folder.mkdir()
    for path in clinic.iterdir():
        (folder / path.name).write_bytes(path.read_bytes())
    model = load_model(retrained[0])
    trained_on = next(pid for pid, row in model.cohort.tuned().items() if row.split == "train")
    add_person(folder, trained_on, *PEOPLE[trained_on])  # tuned again: a new entry
    people = {p.subject: p for p in tuned_people(folder)}
    evaluation = evaluate_tuned(model, load_model(), list(people.values()))
    seen = {p.subject: p.seen for p in evaluation.people}
    assert seen[trained_on] == "other tuning" and evaluation.n_held_out == 3


# ---------------------------------------------------------------------------------------------
# Bad input: one line, exit 2.


def _damage(folder: Path, pid: str) -> None:
    log = folder / f"{pid}.comfort.jsonl"
    log.write_bytes(log.read_bytes().replace(b'"chest_n": ', b'"chest_n": 1', 1))


# "train" imports torch: over 1 s alone
@pytest.mark.parametrize("command", [pytest.param("train", marks=pytest.mark.slow), "evaluate"])
def test_a_profiles_folder_that_does_not_exist_is_one_line(command: str, tmp_path: Path) -> None:
    args = ["model", command, COHORT, "--tuned", str(tmp_path / "nowhere")]
    if command == "train":
        pytest.importorskip("torch")
        args += ["--out", str(tmp_path / "m")]
    line = assert_bad_input(CliRunner().invoke(app, args))
    assert "nowhere" in line and "does not exist" in line


# "train" imports torch: over 1 s alone
@pytest.mark.parametrize("command", [pytest.param("train", marks=pytest.mark.slow), "evaluate"])
def test_a_damaged_comfort_log_is_refused_naming_it(
    command: str, clinic: Path, tmp_path: Path
) -> None:
    folder = tmp_path / "profiles"
    folder.mkdir()
    for path in clinic.iterdir():
        (folder / path.name).write_bytes(path.read_bytes())
    _damage(folder, "p03")
    args = ["model", command, COHORT, "--tuned", str(folder)]
    if command == "train":
        pytest.importorskip("torch")
        args += ["--out", str(tmp_path / "m"), *QUICK]
    line = assert_bad_input(CliRunner().invoke(app, args))
    assert "p03.comfort.jsonl" in line and "line 1" in line
    assert not (tmp_path / "m").exists()


def test_evaluate_refuses_a_folder_without_tuned_people_and_against_without_tuned(
    tmp_path: Path,
) -> None:
    add_person(tmp_path, "p01", 1700, 70.0, tune=False)
    line = assert_bad_input(
        CliRunner().invoke(app, ["model", "evaluate", COHORT, "--tuned", str(tmp_path)])
    )
    assert "no tuned person" in line
    line = assert_bad_input(
        CliRunner().invoke(app, ["model", "evaluate", COHORT, "--against", str(tmp_path)])
    )
    assert "--tuned" in line


def test_an_unreadable_profile_beside_a_comfort_log_is_refused(
    clinic: Path, tmp_path: Path
) -> None:
    folder = tmp_path / "profiles"
    folder.mkdir()
    for path in clinic.iterdir():
        (folder / path.name).write_bytes(path.read_bytes())
    (folder / "p02.toml").write_text("not = [toml")
    with pytest.raises(ProfileError, match=r"p02\.toml.*comfort log"):
        tuned_people(folder)
