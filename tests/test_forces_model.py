"""The force model: torch training, numpy inference, the shipped artefact, the guard."""

from __future__ import annotations

import dataclasses
import functools
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from conftest import EXAMPLES, SUBJECTS, python_process
from hypothesis import given, settings
from hypothesis import strategies as st

from liftcli.errors import ModelError
from liftcli.forces.cohort import bundled_cohort_path, read_cohort_csv
from liftcli.forces.model import (
    DEFAULT_MAX_DISTANCE,
    MODEL_FILE,
    default_model_dir,
    evaluate,
    load_model,
    model_from_dict,
    predict,
    render_model_json,
    save_model,
)
from liftcli.forces.table import read_forces_csv
from liftcli.mechanics.body import Body
from liftcli.mechanics.statics import ComfortForces, check_forces


@pytest.fixture(scope="module")
def network() -> Any:
    """liftcli's torch training (a test of it skips without torch), imported by the first test
    that trains, not at collection: importing torch alone is over 1.5 s."""
    return pytest.importorskip("liftcli.forces.network")


@functools.cache
def _shipped():  # type: ignore[no-untyped-def]
    return load_model()


@pytest.fixture(scope="module")
def shipped():  # type: ignore[no-untyped-def]
    return _shipped()


@pytest.fixture(scope="module")
def retrained(shipped, network: Any):  # type: ignore[no-untyped-def]
    """The default model trained again from the bundled cohort with the shipped settings."""
    t = shipped.training
    config = network.TrainConfig(
        members=shipped.members,
        hidden=shipped.hidden,
        seed=t["seed"],
        max_epochs=t["max_epochs"],
        patience=t["patience"],
        learning_rate=t["learning_rate"],
        weight_decay=t["weight_decay"],
    )
    return network.train(read_cohort_csv(bundled_cohort_path()), config)


def table5(subject: int) -> np.ndarray:
    return np.array(
        [f.as_tuple() for f in read_forces_csv(EXAMPLES / "forces" / f"subject{subject}.csv")]
    )


# ---------------------------------------------------------------------------------------------
# Training and the shipped artefact.


@pytest.mark.slow
def test_numpy_inference_equals_the_torch_forward_pass(shipped, retrained, network: Any) -> None:  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(3)
    h = rng.uniform(1.4, 2.0, 200)
    w = rng.uniform(35, 120, 200)
    for model in (shipped, retrained):
        np.testing.assert_allclose(
            model.member_outputs_n(h, w), network.torch_forward_n(model, h, w), rtol=0, atol=1e-6
        )


@pytest.mark.slow  # the retraining alone is over 2 s
def test_retraining_from_the_bundled_cohort_reproduces_the_shipped_model(
    shipped,
    retrained,  # type: ignore[no-untyped-def]
) -> None:
    h, w = np.meshgrid(np.linspace(1.55, 1.9, 15), np.linspace(40, 95, 15))
    np.testing.assert_allclose(
        retrained.predict_arrays(h, w)[0], shipped.predict_arrays(h, w)[0], rtol=1e-9, atol=1e-9
    )
    assert retrained.cohort.sha256 == shipped.cohort.sha256
    assert retrained.training["best_epochs"] == shipped.training["best_epochs"]


@pytest.mark.slow
def test_training_twice_gives_identical_weights(network: Any) -> None:
    cohort = read_cohort_csv(bundled_cohort_path())
    config = network.TrainConfig(members=2, hidden=6, max_epochs=150, patience=50, seed=7)
    first, second = network.train(cohort, config), network.train(cohort, config)
    for name in ("w1", "b1", "w2", "b2"):
        assert np.array_equal(getattr(first, name), getattr(second, name))
    assert first.model_id == second.model_id
    other = network.train(cohort, dataclasses.replace(config, seed=8))
    assert not np.array_equal(first.w1, other.w1)  # the seed matters


@pytest.mark.slow  # over 1 s alone: the first training imports torch's compiler
def test_training_restores_torch_global_settings(network: Any) -> None:
    import torch

    threads, deterministic = torch.get_num_threads(), torch.are_deterministic_algorithms_enabled()
    network.train(
        read_cohort_csv(bundled_cohort_path()),
        network.TrainConfig(members=1, hidden=4, max_epochs=5, patience=5),
    )
    assert torch.get_num_threads() == threads
    assert torch.are_deterministic_algorithms_enabled() == deterministic


def test_early_stopping_ends_training_before_max_epochs(shipped) -> None:  # type: ignore[no-untyped-def]
    t = shipped.training
    assert t["epochs_run"] < t["max_epochs"]
    assert max(t["best_epochs"]) + t["patience"] == t["epochs_run"]
    assert len(set(t["member_seeds"])) == shipped.members >= 3


@pytest.mark.slow  # over 1 s alone: the first training imports torch's compiler
def test_progress_is_reported_every_epoch(network: Any) -> None:
    seen: list[tuple[int, int]] = []
    model = network.train(
        read_cohort_csv(bundled_cohort_path()),
        network.TrainConfig(members=1, hidden=4, max_epochs=40, patience=1000),
        lambda done, total: seen.append((done, total)),
    )
    assert seen == [(i, 40) for i in range(1, 41)]
    assert model.training["epochs_run"] == 40


@pytest.mark.parametrize(
    ("field", "value"), [("members", 0), ("hidden", 0), ("max_epochs", 0), ("learning_rate", -1.0)]
)
def test_bad_training_settings_are_refused(field: str, value: float) -> None:
    from liftcli.forces.training import TrainConfig  # no torch: refused before it is imported

    with pytest.raises(ModelError):
        TrainConfig(**{field: value}).check()


def test_shipped_artefact_records_what_the_issue_asks_for(shipped) -> None:  # type: ignore[no-untyped-def]
    doc = json.loads((default_model_dir() / MODEL_FILE).read_text())
    assert doc["format"] == "liftcli-force-model" and doc["liftcli_version"]
    assert doc["model_id"] == shipped.model_id and len(shipped.model_id) == 16
    assert doc["cohort"]["sha256"] == read_cohort_csv(bundled_cohort_path()).sha256
    assert doc["cohort"]["height_range_mm"] == [1650, 1820]
    assert doc["cohort"]["weight_range_kg"] == [58, 83]
    assert set(doc["normalisation"]) == {
        "input_offset",
        "input_scale",
        "output_offset",
        "output_scale",
    }
    for split in ("train", "validation", "test"):
        assert doc["metrics"][f"{split}_mae_n"] > 0
    assert (default_model_dir() / MODEL_FILE).stat().st_size < 200_000


def test_metrics_equal_an_evaluation_on_the_bundled_cohort(shipped) -> None:  # type: ignore[no-untyped-def]
    result = evaluate(shipped, read_cohort_csv(bundled_cohort_path()))
    for split in ("train", "validation", "test"):
        assert result.by_split[split] == pytest.approx(shipped.metrics[f"{split}_mae_n"], rel=1e-12)
    assert all(s.in_training_range for s in result.subjects)


@pytest.mark.parametrize("subject", [1, 2])
def test_shipped_model_reproduces_table5_within_10_percent(shipped, subject: int) -> None:  # type: ignore[no-untyped-def]
    height_mm, weight_kg = SUBJECTS[subject]
    predicted = np.array(
        [f.as_tuple() for f in predict(shipped, height_mm / 1000, weight_kg).forces]
    )
    error = np.abs(predicted - table5(subject))
    assert error.mean() / np.abs(table5(subject)).mean() < 0.10  # mean absolute error, relative
    assert (error / table5(subject)).mean() < 0.10  # and the mean of the relative errors


def test_predictions_across_the_cohort_range_are_feasible_for_the_statics(shipped) -> None:  # type: ignore[no-untyped-def]
    for h in np.linspace(1650, 1820, 12):
        for w in np.linspace(58, 83, 12):
            p = predict(shipped, h / 1000, w)
            body = Body(h / 1000, w)
            for f in p.forces:
                check_forces(body, f)
            assert not any("unusable" in m for m in p.warnings)


def test_spread_is_reported_and_grows_away_from_the_cohort(shipped) -> None:  # type: ignore[no-untyped-def]
    inside = predict(shipped, 1.73, 66.0)
    outside = predict(shipped, 1.45, 120.0)
    sd_in = np.array([s.as_tuple() for s in inside.spread])
    sd_out = np.array([s.as_tuple() for s in outside.spread])
    assert np.all(sd_in >= 0) and sd_in.max() > 0
    assert sd_out.mean() > 3 * sd_in.mean()


# ---------------------------------------------------------------------------------------------
# The extrapolation guard.


def test_subject3_is_outside_the_cohort(shipped) -> None:  # type: ignore[no-untyped-def]
    p = predict(shipped, 1.610, 45.3)
    assert p.in_training_range is False
    assert any("height 1610 mm is outside" in m for m in p.warnings)
    assert any("weight 45.3 kg is outside" in m for m in p.warnings)


@pytest.mark.parametrize("subject", [1, 2])
def test_subjects_1_and_2_are_inside_without_warnings(shipped, subject: int) -> None:  # type: ignore[no-untyped-def]
    height_mm, weight_kg = SUBJECTS[subject]
    p = predict(shipped, height_mm / 1000, weight_kg)
    assert p.in_training_range is True and p.warnings == ()


def test_the_bundled_cohort_covers_its_whole_rectangle(shipped) -> None:  # type: ignore[no-untyped-def]
    # The pseudo-subjects are a grid over the published ranges, so every point of the
    # rectangle (corners such as 1650 mm/83 kg and 1820 mm/58 kg included) is near one.
    (h0, h1), (w0, w1) = shipped.cohort.height_range_mm, shipped.cohort.weight_range_kg
    h, w = np.meshgrid(np.linspace(h0, h1, 171), np.linspace(w0, w1, 126))
    assert float(shipped.nearest_distance(h / 1000, w).max()) <= DEFAULT_MAX_DISTANCE
    assert shipped.in_training_range(h / 1000, w).all()
    for height_mm, weight_kg in [(1650, 83), (1820, 58), (h0, w0), (h1, w1)]:
        p = predict(shipped, height_mm / 1000, weight_kg)
        assert p.in_training_range is True and p.warnings == (), (height_mm, weight_kg)


def _diagonal_cohort_model(shipped):  # type: ignore[no-untyped-def]
    """The shipped network with a guard that knows only subjects along the rectangle's diagonal
    (tall people heavy, short people light), as a cohort that leaves two corners empty."""
    diagonal = tuple((1650 + 170 * t, 58 + 25 * t) for t in np.linspace(0, 1, 6))
    cohort = dataclasses.replace(
        shipped.cohort,
        height_range_mm=(1650.0, 1820.0),
        weight_range_kg=(58.0, 83.0),
        subjects_mm_kg=diagonal,
    )
    return dataclasses.replace(shipped, cohort=cohort)


@pytest.mark.parametrize(("height_mm", "weight_kg"), [(1650, 83), (1820, 58)])
def test_inside_the_ranges_but_far_from_every_subject_warns(
    shipped,
    height_mm: float,
    weight_kg: float,  # type: ignore[no-untyped-def]
) -> None:
    model = _diagonal_cohort_model(shipped)
    (h0, h1), (w0, w1) = model.cohort.height_range_mm, model.cohort.weight_range_kg
    assert h0 <= height_mm <= h1 and w0 <= weight_kg <= w1
    assert float(model.nearest_distance(height_mm / 1000, weight_kg)) > DEFAULT_MAX_DISTANCE
    p = predict(model, height_mm / 1000, weight_kg)
    assert p.in_training_range is False
    assert len(p.warnings) == 1 and "far from every subject" in p.warnings[0]
    assert not bool(model.in_training_range(height_mm / 1000, weight_kg))
    # A point on the diagonal, between two of its subjects, is near enough.
    assert predict(model, 1.735, 70.5).warnings == ()


def test_every_cohort_subject_is_in_range(shipped) -> None:  # type: ignore[no-untyped-def]
    for h_mm, w in shipped.cohort.subjects_mm_kg:
        assert shipped.guard(h_mm / 1000, w).in_training_range
        assert float(shipped.nearest_distance(h_mm / 1000, w)) == pytest.approx(0, abs=1e-12)


@pytest.mark.slow
@settings(max_examples=200, deadline=None)
@given(st.floats(1.2, 2.1), st.floats(30, 150))
def test_vectorised_guard_agrees_with_the_scalar_guard(height_m: float, weight_kg: float) -> None:
    model = _shipped()
    scalar = model.guard(height_m, weight_kg)
    batch = model.in_training_range(np.array([height_m, 1.73]), np.array([weight_kg, 66.0]))
    assert bool(batch[0]) == scalar.in_training_range
    assert bool(batch[1])
    assert scalar.in_training_range == (scalar.warnings == ())


# ---------------------------------------------------------------------------------------------
# Artefact files.


@pytest.mark.slow  # needs the retraining, over 2 s
def test_save_and_load_round_trip(tmp_path: Path, retrained) -> None:  # type: ignore[no-untyped-def]
    path = save_model(retrained, tmp_path / "m")
    loaded = load_model(tmp_path / "m")
    assert load_model(path).model_id == loaded.model_id == retrained.model_id
    h, w = np.array([1.6, 1.7, 1.8]), np.array([50.0, 70.0, 90.0])
    assert np.array_equal(loaded.predict_arrays(h, w)[0], retrained.predict_arrays(h, w)[0])
    assert render_model_json(loaded) == path.read_text()


def _doc() -> dict:  # type: ignore[type-arg]
    return json.loads((default_model_dir() / MODEL_FILE).read_text())


def _tampered_weight() -> dict:  # type: ignore[type-arg]
    doc = _doc()
    doc["weights"]["w1"][0][0][0] += 0.5
    return doc


def _wrong_shape() -> dict:  # type: ignore[type-arg]
    doc = _doc()
    doc["weights"]["b2"] = doc["weights"]["b2"][:-1]
    return doc


def _missing_cohort() -> dict:  # type: ignore[type-arg]
    doc = _doc()
    del doc["cohort"]
    return doc


def _not_finite() -> dict:  # type: ignore[type-arg]
    doc = _doc()
    doc["normalisation"]["input_scale"][0] = float("inf")
    return doc


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda: [1, 2], "not a liftcli force model"),
        (lambda: {**_doc(), "format_version": 99}, "format version 99"),
        (_tampered_weight, "does not match its contents"),
        (_wrong_shape, "'b2' has shape"),
        (_missing_cohort, "malformed model file"),
        (_not_finite, "not finite"),
    ],
)
def test_damaged_artefacts_are_refused(make, message: str) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(ModelError, match=message):
        model_from_dict(make(), "model.json")


def test_load_model_refuses_missing_and_non_json_files(tmp_path: Path) -> None:
    with pytest.raises(ModelError, match="no such model file"):
        load_model(tmp_path)
    (tmp_path / MODEL_FILE).write_text("{not json")
    with pytest.raises(ModelError, match="not valid JSON"):
        load_model(tmp_path)


@pytest.mark.subprocess
def test_inference_needs_no_torch() -> None:
    probe = (
        "import sys\n"
        "from liftcli.forces.model import load_model, predict\n"
        "p = predict(load_model(), 1.727, 64.3)\n"
        "assert len(p.forces) == 5\n"
        "print('torch' in sys.modules, 'scipy' in sys.modules)\n"
    )
    out = python_process("-c", probe, check=True, timeout=None)
    assert out.stdout.strip() == "False False"


def test_prediction_warns_when_forces_are_unusable(shipped) -> None:  # type: ignore[no-untyped-def]
    # A model whose foot-x output is shifted above the chest force: the statics cannot use it.
    offset = shipped.output_offset.copy()
    offset[2::4] += 1000.0
    broken = dataclasses.replace(shipped, output_offset=offset)
    p = predict(broken, 1.73, 66.0)
    assert sum("unusable for the statics" in m for m in p.warnings) == 5
    assert isinstance(p.forces[0], ComfortForces)
