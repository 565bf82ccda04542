"""``liftcli model ...`` and ``trajectory generate`` with the force model, through CliRunner."""

from __future__ import annotations

import dataclasses
import json
import os
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import REPO, SUBJECTS, assert_bad_input, python_process
from typer.testing import CliRunner

import liftcli.forces
from liftcli.cli.app import app
from liftcli.forces.cohort import bundled_cohort_path, read_cohort_csv
from liftcli.forces.model import (
    DEFAULT_MAX_DISTANCE,
    MODEL_FILE,
    CohortSummary,
    load_model,
    predict,
    save_model,
)
from liftcli.mechanics.statics import FORCE_FIELDS

COHORT = str(bundled_cohort_path())
QUICK = ["--members", "2", "--hidden", "6", "--max-epochs", "120", "--patience", "40"]


def invoke(runner: CliRunner, *args: str):  # type: ignore[no-untyped-def]
    return runner.invoke(app, list(args))


def write_profile(folder: Path, pid: str, height_mm: float, weight_kg: float) -> None:
    (folder / f"{pid}.toml").write_text(
        f'schema = 1\nid = "{pid}"\nheight_mm = {height_mm}\nweight_kg = {weight_kg}\n'
    )


# The bundled cohort covers its whole rectangle; a clinic's cohort without short heavy people
# (these three pseudo-subjects left out) keeps the same ranges but leaves that corner empty.
SHORT_HEAVY = ("D04", "D05", "D10")
EMPTY_CORNER = ("1650", "83")  # height mm, weight kg


@pytest.fixture(scope="module")
def gappy_model_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The shipped network with the guard of the bundled cohort less SHORT_HEAVY."""
    folder = tmp_path_factory.mktemp("gappy")
    lines = bundled_cohort_path().read_text().splitlines()
    clinic = folder / "clinic.csv"
    clinic.write_text("\n".join(x for x in lines if x.split(",")[0] not in SHORT_HEAVY) + "\n")
    cohort = read_cohort_csv(clinic)
    assert len(cohort.subjects) == 17
    assert (cohort.height_range_mm, cohort.weight_range_kg) == ((1650, 1820), (58, 83))
    model = dataclasses.replace(load_model(), cohort=CohortSummary.of(cohort)).with_id()
    save_model(model, folder / "m")
    height_mm, weight_kg = map(float, EMPTY_CORNER)
    assert float(model.nearest_distance(height_mm / 1000, weight_kg)) > DEFAULT_MAX_DISTANCE
    return folder / "m"


# ---------------------------------------------------------------------------------------------
# model train


@pytest.mark.slow
def test_train_writes_a_model_and_prints_the_three_errors(
    runner: CliRunner, tmp_path: Path
) -> None:
    pytest.importorskip("torch")
    out = tmp_path / "m"
    result = invoke(runner, "model", "train", COHORT, "--out", str(out), *QUICK)
    assert result.exit_code == 0, result.stderr
    for word in ("train", "validation", "test", "MAE (N)", "wrote"):
        assert word in result.stdout
    model = load_model(out)
    assert model.members == 2 and model.hidden == 6
    assert model.model_id in result.stdout
    for split in ("train", "validation", "test"):
        assert f"{model.metrics[f'{split}_mae_n']:.2f}" in result.stdout
    # Again: refused without --force, done with it.
    line = assert_bad_input(invoke(runner, "model", "train", COHORT, "--out", str(out), *QUICK))
    assert "already exists" in line and "--force" in line
    again = invoke(runner, "model", "train", COHORT, "--out", str(out), *QUICK, "--force")
    assert again.exit_code == 0, again.stderr
    assert load_model(out).model_id == model.model_id  # same cohort and settings: same model


@pytest.mark.slow
def test_a_cohort_without_split_column_trains_and_evaluates_on_the_drawn_split(
    runner: CliRunner, tmp_path: Path
) -> None:
    pytest.importorskip("torch")
    rows = [line for line in bundled_cohort_path().read_text().splitlines() if line[0] != "#"]
    plain = tmp_path / "plain.csv"
    plain.write_text("\n".join(line.rsplit(",", 1)[0] for line in rows) + "\n")
    result = invoke(runner, "model", "train", str(plain), "--out", str(tmp_path / "m"), *QUICK)
    assert result.exit_code == 0, result.stderr
    model = load_model(tmp_path / "m")
    assert model.cohort.splits == {"train": 16, "validation": 2, "test": 2}
    evaluation = invoke(
        runner, "model", "evaluate", str(plain), "--model", str(tmp_path / "m"), "--json"
    )
    doc = json.loads(evaluation.stdout)
    for split in ("train", "validation", "test"):
        assert doc["mae_n"][split] == pytest.approx(model.metrics[f"{split}_mae_n"], rel=1e-12)


@pytest.fixture
def no_torch(monkeypatch: pytest.MonkeyPatch) -> None:
    """The test runs as in an environment without torch installed."""

    class NoTorch:
        def find_spec(self, name: str, path: object, target: object = None) -> None:
            if name == "torch":
                raise ModuleNotFoundError(f"No module named {name!r}", name=name)

    monkeypatch.delitem(sys.modules, "torch", raising=False)
    monkeypatch.delitem(sys.modules, "liftcli.forces.network", raising=False)
    monkeypatch.delattr(liftcli.forces, "network", raising=False)
    monkeypatch.setattr(sys, "meta_path", [NoTorch(), *sys.meta_path])


# Bad input is refused before torch is imported (1.5 s): without torch, the same line.
def test_train_refuses_a_bad_cohort_naming_the_subject(
    runner: CliRunner, tmp_path: Path, no_torch: None
) -> None:
    lines = bundled_cohort_path().read_text().splitlines()
    kept = [line for line in lines if line.split(",")[:4:3] != ["D07", "3"]]  # subject, posture
    assert len(kept) == len(lines) - 1  # exactly D07's posture-3 row is gone
    bad = tmp_path / "clinic.csv"
    bad.write_text("\n".join(kept))
    line = assert_bad_input(invoke(runner, "model", "train", str(bad), "--out", str(tmp_path)))
    assert "subject D07" in line and "lacks posture 3" in line
    assert not (tmp_path / MODEL_FILE).exists()


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["model", "train", "{w}/none.csv", "--out", "{w}/m"], "no such file"),
        (["model", "train", COHORT, "--out", "{w}/m", "--members", "0"], "members must be"),
        (["model", "train", COHORT, "--out", "{w}/m", "--max-epochs", "x"], "--max-epochs"),
        (["model", "train", COHORT], "--out"),
        (["model", "train", COHORT, "--out", "{w}/file.txt"], "not a directory"),
    ],
)
def test_train_bad_input(
    runner: CliRunner, tmp_path: Path, args: list[str], message: str, no_torch: None
) -> None:
    (tmp_path / "file.txt").write_text("x")
    args = [a.replace("{w}", str(tmp_path)) for a in args]
    assert message in assert_bad_input(invoke(runner, *args))


def test_train_without_torch_says_what_to_install(
    runner: CliRunner, tmp_path: Path, no_torch: None
) -> None:
    line = assert_bad_input(invoke(runner, "model", "train", COHORT, "--out", str(tmp_path)))
    assert "needs torch" in line and "liftcli[model]" in line


# ---------------------------------------------------------------------------------------------
# model evaluate, info


def test_evaluate_the_shipped_model_on_the_bundled_cohort(runner: CliRunner) -> None:
    result = invoke(runner, "model", "evaluate", COHORT)
    assert result.exit_code == 0, result.stderr
    assert result.stderr == ""
    model = load_model()
    assert "D01" in result.stdout and "D20" in result.stdout
    assert f"train {model.metrics['train_mae_n']:.2f}" in result.stdout
    doc = json.loads(invoke(runner, "model", "evaluate", COHORT, "--json").stdout)
    assert doc["model_id"] == model.model_id
    assert len(doc["subjects"]) == 20
    assert doc["mae_n"]["test"] == pytest.approx(model.metrics["test_mae_n"], rel=1e-12)


def test_evaluate_warns_about_subjects_outside_the_training_cohort(
    runner: CliRunner, tmp_path: Path
) -> None:
    clinic = tmp_path / "clinic.csv"
    rows = ["subject,height_mm,weight_kg,posture,chest_n,armpit_n,foot_x_n,foot_y_n"]
    rows += [
        f"S3,1610,45.3,{k},{row}"
        for k, row in enumerate(
            [
                "257.59,20.79,5.69,89.09",
                "259.89,15.06,2.05,78.87",
                "269.50,12.65,2.97,76.99",
                "252.63,14.25,5.44,102.50",
                "239.44,16.24,7.23,100.03",
            ]
        )
    ]
    clinic.write_text("\n".join(rows) + "\n")
    result = invoke(runner, "model", "evaluate", str(clinic), "--json")
    assert result.exit_code == 0
    assert result.stderr.startswith("liftcli: warning: 1 subject(s) lie outside")
    assert json.loads(result.stdout)["subjects"][0]["in_training_range"] is False


def test_info_describes_the_model_without_its_weights(runner: CliRunner) -> None:
    model = load_model()
    result = invoke(runner, "model", "info")
    assert result.exit_code == 0
    for text in (model.model_id, "1650-1820 mm", "58-83 kg", "16 train", "test MAE"):
        assert text in result.stdout
    doc = json.loads(invoke(runner, "model", "info", "--json").stdout)
    assert doc["model_id"] == model.model_id
    assert "weights" not in doc and "subjects_mm_kg" not in doc["cohort"]
    assert doc["cohort"]["sha256"] == model.cohort.sha256
    # The range sweeping tools read (../shared/tools/lift-sweep): the cohort's own.
    assert doc["training_ranges"] == {"height_mm": [1650.0, 1820.0], "weight_kg": [58.0, 83.0]}


@pytest.mark.parametrize("command", ["info", "predict"])
def test_a_missing_or_damaged_model_is_bad_input(
    runner: CliRunner, tmp_path: Path, command: str
) -> None:
    extra = ["--height-mm", "1700", "--weight-kg", "70"] if command == "predict" else []
    line = assert_bad_input(invoke(runner, "model", command, "--model", str(tmp_path), *extra))
    assert "no such model file" in line
    (tmp_path / MODEL_FILE).write_text('{"format": "something else"}')
    line = assert_bad_input(invoke(runner, "model", command, "--model", str(tmp_path), *extra))
    assert "not a liftcli force model" in line


# ---------------------------------------------------------------------------------------------
# model predict


def test_predict_table_shows_five_postures_with_spread(
    runner: CliRunner, profiles_dir: Path
) -> None:
    result = invoke(runner, "model", "predict", "subject1", "--profiles-dir", str(profiles_dir))
    assert result.exit_code == 0, result.stderr
    assert result.stderr == ""
    for k in range(5):
        assert f"C{k}" in result.stdout
    assert result.stdout.count("±") == 20 + 1  # and the title
    p = predict(load_model(), 1.727, 64.3)
    assert f"{p.forces[0].chest_n:.2f} ± {p.spread[0].chest_n:.2f}" in result.stdout


def test_predict_json(runner: CliRunner) -> None:
    result = invoke(
        runner, "model", "predict", "--height-mm", "1736", "--weight-kg", "68.8", "--json"
    )
    assert result.exit_code == 0, result.stderr
    doc = json.loads(result.stdout)
    assert doc["in_training_range"] is True and doc["warnings"] == []
    assert [f["posture"] for f in doc["forces"]] == [0, 1, 2, 3, 4]
    p = predict(load_model(), 1.736, 68.8)
    for row, f, sd in zip(doc["forces"], p.forces, p.spread, strict=True):
        assert set(row) == {"posture", *FORCE_FIELDS, *(n[:-2] + "_sd_n" for n in FORCE_FIELDS)}
        assert row["chest_n"] == f.chest_n and row["foot_y_sd_n"] == sd.foot_y_n


@pytest.mark.parametrize(
    "args",
    [
        ["demo"],  # an invented person inside the training range
        ["--height-mm", "1650", "--weight-kg", "83"],  # corners: the grid cohort reaches them
        ["--height-mm", "1820", "--weight-kg", "58"],
    ],
)
def test_predict_inside_the_cohort_does_not_warn(
    runner: CliRunner, profiles_dir: Path, args: list[str]
) -> None:
    result = invoke(
        runner, "model", "predict", *args, "--json", "--profiles-dir", str(profiles_dir)
    )
    assert result.exit_code == 0, result.stderr
    assert result.stderr == ""
    doc = json.loads(result.stdout)
    assert doc["in_training_range"] is True and doc["warnings"] == []
    table = invoke(runner, "model", "predict", *args, "--profiles-dir", str(profiles_dir))
    assert table.exit_code == 0 and "EXTRAPOLATED" not in table.stdout


@pytest.mark.parametrize(
    ("args", "gappy"),
    [
        (["subject3"], False),
        (["--height-mm", "1610", "--weight-kg", "45.3"], False),
        (["--height-mm", EMPTY_CORNER[0], "--weight-kg", EMPTY_CORNER[1]], True),  # far
    ],
)
def test_predict_outside_the_cohort_warns_and_says_so_in_json(
    runner: CliRunner, profiles_dir: Path, gappy_model_dir: Path, args: list[str], gappy: bool
) -> None:
    if gappy:  # inside the ranges, far from every subject of the clinic's cohort
        args = [*args, "--model", str(gappy_model_dir)]
    result = invoke(
        runner, "model", "predict", *args, "--json", "--profiles-dir", str(profiles_dir)
    )
    assert result.exit_code == 0, result.stderr
    assert result.stderr.startswith("liftcli: warning:")
    assert "extrapolated" in result.stderr
    assert ("far from every subject" in result.stderr) is gappy
    doc = json.loads(result.stdout)
    assert doc["in_training_range"] is False and doc["warnings"]
    table = invoke(runner, "model", "predict", *args, "--profiles-dir", str(profiles_dir))
    assert "EXTRAPOLATED" in table.stdout


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["subject1", "--height-mm", "1700"], "not both"),
        (["--height-mm", "1700"], "both --height-mm and --weight-kg"),
        ([], "give a profile ID"),
        (["--height-mm", "5000", "--weight-kg", "70"], "height_mm 5000"),
        (["--height-mm", "1700", "--weight-kg", "-4"], "weight_kg -4"),
        (["--height-mm", "tall", "--weight-kg", "70"], "--height-mm"),
        (["nobody"], "profile 'nobody' not found"),
        (["bad id!"], "not valid"),
    ],
)
def test_predict_bad_input(
    runner: CliRunner, profiles_dir: Path, args: list[str], message: str
) -> None:
    result = invoke(runner, "model", "predict", *args, "--profiles-dir", str(profiles_dir))
    assert message in assert_bad_input(result)


# ---------------------------------------------------------------------------------------------
# trajectory generate with the model


def test_generate_uses_the_model_without_forces(
    runner: CliRunner, profiles_dir: Path, tmp_path: Path
) -> None:
    out = tmp_path / "t.json"
    result = invoke(
        runner,
        "trajectory",
        "generate",
        "subject2",
        "--profiles-dir",
        str(profiles_dir),
        "--out",
        str(out),
    )
    assert result.exit_code == 0, result.stderr
    assert "extrapolated" not in result.stderr
    doc = json.loads(out.read_text())
    assert doc["in_training_range"] is True
    p = predict(load_model(), *(v / d for v, d in zip(SUBJECTS[2], (1000, 1), strict=True)))
    got = [[f[name] for name in FORCE_FIELDS] for f in doc["forces"]]
    np.testing.assert_array_equal(got, [f.as_tuple() for f in p.forces])


def test_generate_with_forces_file_keeps_in_training_range_null(
    runner: CliRunner, profiles_dir: Path, forces_file: Path
) -> None:
    result = invoke(
        runner,
        "trajectory",
        "generate",
        "subject3",
        "--forces",
        str(forces_file),
        "--profiles-dir",
        str(profiles_dir),
    )
    assert result.exit_code == 0, result.stderr
    assert json.loads(result.stdout)["in_training_range"] is None


def test_generate_far_from_the_cohort_warns_and_marks_the_json(
    runner: CliRunner, profiles_dir: Path, gappy_model_dir: Path
) -> None:
    write_profile(profiles_dir, "corner", *map(float, EMPTY_CORNER))
    args = ["trajectory", "generate", "corner", "--profiles-dir", str(profiles_dir)]
    result = invoke(runner, *args, "--model", str(gappy_model_dir))
    assert result.exit_code == 0, result.stderr
    assert "far from every subject" in result.stderr
    assert json.loads(result.stdout)["in_training_range"] is False
    # The bundled cohort reaches that corner: the shipped model does not warn there.
    shipped = invoke(runner, *args)
    assert shipped.exit_code == 0, shipped.stderr
    assert "extrapolated" not in shipped.stderr
    assert json.loads(shipped.stdout)["in_training_range"] is True


def test_generate_failure_for_an_extrapolated_person_says_it_was_extrapolated(
    runner: CliRunner, profiles_dir: Path
) -> None:
    # Subject 3's extrapolated forces give a lift faster than this slower robot allows.
    slow = profiles_dir.parent / "slow-robot.toml"
    slow.write_text("[axes.x]\nmax_speed_m_s = 0.15\n", encoding="utf-8")
    args = ["--profiles-dir", str(profiles_dir), "--robot-config", str(slow)]
    line = assert_bad_input(invoke(runner, "trajectory", "generate", "subject3", *args))
    assert "breaks the robot's limit" in line and "height 1610 mm is outside" in line


def test_generate_with_a_model_directory(
    runner: CliRunner, profiles_dir: Path, tmp_path: Path
) -> None:
    (tmp_path / "m").mkdir()
    (tmp_path / "m" / MODEL_FILE).write_text((REPO / "liftcli/data/model/model.json").read_text())
    args = ["trajectory", "generate", "subject1", "--profiles-dir", str(profiles_dir)]
    good = invoke(runner, *args, "--model", str(tmp_path / "m"))
    assert good.exit_code == 0, good.stderr
    assert json.loads(good.stdout)["in_training_range"] is True
    line = assert_bad_input(invoke(runner, *args, "--model", str(tmp_path / "none")))
    assert "no such model file" in line


@pytest.mark.subprocess
def test_generate_with_the_model_imports_neither_torch_nor_scipy(
    profiles_dir: Path, tmp_path: Path
) -> None:
    probe = (
        "import sys\n"
        "from liftcli.cli import main\n"
        "code = main(['trajectory', 'generate', 'subject1',"
        f" '--profiles-dir', {str(profiles_dir)!r}, '--out', {str(tmp_path / 't.csv')!r}])\n"
        "print(code, 'torch' in sys.modules, 'scipy' in sys.modules)\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "LIFTCLI_PROFILES"}
    out = python_process("-c", probe, env=env, timeout=None)
    assert out.stdout.strip().splitlines()[-1] == "0 False False", out.stderr
    assert (tmp_path / "t.csv").exists()


@pytest.mark.subprocess
def test_help_lists_the_model_group_and_imports_nothing_heavy() -> None:
    probe = (
        "import contextlib, io, sys\n"
        "from liftcli.cli import main\n"
        "buf = io.StringIO()\n"
        "with contextlib.redirect_stdout(buf):\n"
        "    main(['--help'])\n"
        "    main(['model', '--help'])\n"
        "    main(['trajectory', '--help'])\n"
        "print('model' in buf.getvalue(), 'envelope' in buf.getvalue(),"
        " [m for m in ('torch', 'numpy', 'scipy') if m in sys.modules])\n"
    )
    out = python_process("-c", probe, check=True, timeout=None)
    assert out.stdout.strip().splitlines()[-1] == "True True []"
