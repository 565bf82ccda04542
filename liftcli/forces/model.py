"""The comfort-force model: a saved ensemble of small BP networks, run in numpy.

Training (``liftcli.forces.network``) needs torch; everything here needs only numpy, so that
``trajectory generate`` never imports torch. Each member is the paper's BP network, widened to
an ensemble:

    x = (height_m, weight_kg),  z = (x - input_offset) / input_scale
    y_n = tanh(z @ w1 + b1) @ w2 + b2,  forces_n = y_n * output_scale + output_offset

with 20 outputs, posture-major (posture 0's chest, armpit, foot x, foot y, then posture 1's...).
A prediction is the members' mean; their standard deviation is the ensemble spread.

The artefact is one JSON file, ``DIR/model.json``: format and version, liftcli version, weights
and normalisation, the training cohort (file name, SHA-256, ranges, every subject's height and
weight for the distance guard; no ids, no forces; and where its rows came from: the file's
rows counted by kind, and each tuned person by profile id and comfort log entry), the training
settings and the metrics.
``model_id`` is the first 16 hex digits of the SHA-256 of everything else, so two artefacts with
the same id hold the same model.

Extrapolation guard (:meth:`ForceModel.guard`): a person is outside the training cohort when
height or weight lies outside the cohort's ranges, or when, in the plane where the cohort's
ranges are the unit square, the nearest cohort subject is farther than ``max_distance``
(default :data:`DEFAULT_MAX_DISTANCE`). Subjects of every split count: the validation and test
subjects are part of what the model was chosen and checked on.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from liftcli.errors import InfeasibleForcesError, ModelError, Remedy
from liftcli.forces.cohort import N_OUTPUTS, N_POSTURES, Cohort, CohortSubject
from liftcli.mechanics.body import Body
from liftcli.mechanics.statics import FORCE_FIELDS, ComfortForces, check_forces

FORMAT = "liftcli-force-model"
FORMAT_VERSION = 1
MODEL_FILE = "model.json"
MAX_MODEL_BYTES = 16 * 1024 * 1024
DEFAULT_MAX_DISTANCE = 0.25  # a quarter of the cohort's range in the normalised plane
ACTIVATIONS = ("tanh",)


@dataclass(frozen=True)
class RowSource:
    """Where some of a model's training rows came from.

    A cohort file's rows of one kind and split are one source (``source`` the file's name,
    ``sha256`` its bytes', ``subjects`` how many); a tuned person is one source of their own
    (``source`` their profile id, ``seq`` and ``sha256`` the comfort log entry that accepted the
    forces). ``weight`` is the weight of each of its rows in the training loss.
    """

    kind: str  # measured, derived or tuned
    source: str
    split: str
    subjects: int
    weight: float
    sha256: str
    seq: int | None = None  # tuned: the log entry's seq

    def describe(self) -> str:
        if self.kind == "tuned":
            return (
                f"tuned {self.source} (comfort log entry {self.seq}, sha256 {self.sha256[:12]}), "
                f"{self.split}, weight {self.weight:g}"
            )
        return (
            f"{self.source}: {self.subjects} {self.kind} subject{'s' if self.subjects != 1 else ''}"
            f", {self.split}, weight {self.weight:g}"
        )

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {
            "kind": self.kind,
            "source": self.source,
            "split": self.split,
            "subjects": self.subjects,
            "weight": self.weight,
            "sha256": self.sha256,
        }
        if self.seq is not None:
            d["seq"] = self.seq
        return d


def row_sources(cohort: Cohort, weight_of: dict[str, float]) -> tuple[RowSource, ...]:
    """The provenance of ``cohort``'s rows, ``weight_of`` giving each kind's loss weight: the
    file's subjects counted per kind and split (no ids: the artefact keeps none of a cohort
    file's), then every tuned person by profile id and log entry."""
    counts: dict[tuple[str, str], int] = {}
    tuned = []
    for s in cohort.subjects:
        if s.tuned_from is not None:
            tuned.append(
                RowSource(
                    "tuned",
                    s.tuned_from.profile_id,
                    str(s.split),
                    1,
                    weight_of["tuned"],
                    s.tuned_from.sha256,
                    s.tuned_from.seq,
                )
            )
        else:
            key = (s.kind, str(s.split))
            counts[key] = counts.get(key, 0) + 1
    own = [
        RowSource(kind, cohort.source, split, n, weight_of[kind], cohort.sha256)
        for (kind, split), n in sorted(counts.items(), key=lambda kv: _SPLIT_ORDER[kv[0][1]])
    ]
    return (*own, *tuned)


_SPLIT_ORDER = {"train": 0, "validation": 1, "test": 2, "None": 3}


@dataclass(frozen=True)
class CohortSummary:
    """What a model knows of the cohort it was trained on."""

    source: str  # file name
    sha256: str
    height_range_mm: tuple[float, float]
    weight_range_kg: tuple[float, float]
    subjects_mm_kg: tuple[tuple[float, float], ...]  # (height_mm, weight_kg) of every subject
    splits: dict[str, int] = field(default_factory=dict)  # subjects per split
    rows: tuple[RowSource, ...] = ()  # empty in a model trained before rows were recorded

    @classmethod
    def of(cls, cohort: Cohort, weight_of: dict[str, float] | None = None) -> CohortSummary:
        """``cohort`` as a model keeps it; with ``weight_of`` (each kind's loss weight) it
        records where the rows came from."""
        splits = {name: len(cohort.split(name)) for name in ("train", "validation", "test")}
        return cls(
            cohort.source,
            cohort.sha256,
            cohort.height_range_mm,
            cohort.weight_range_kg,
            tuple((s.height_mm, s.weight_kg) for s in cohort.subjects),
            splits,
            row_sources(cohort, weight_of) if weight_of is not None else (),
        )

    def tuned(self) -> dict[str, RowSource]:
        """The tuned people among the rows, by profile id."""
        return {r.source: r for r in self.rows if r.kind == "tuned"}

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {
            "source": self.source,
            "sha256": self.sha256,
            "height_range_mm": list(self.height_range_mm),
            "weight_range_kg": list(self.weight_range_kg),
            "subjects_mm_kg": [list(p) for p in self.subjects_mm_kg],
            "splits": dict(self.splits),
        }
        if self.rows:  # absent from older models, whose id must still match their contents
            d["rows"] = [r.to_dict() for r in self.rows]
        return d


@dataclass(frozen=True)
class Guard:
    """The extrapolation guard's verdict for one person."""

    in_training_range: bool
    nearest_distance: float  # to the nearest cohort subject, normalised plane
    warnings: tuple[str, ...]


@dataclass(frozen=True, eq=False)
class ForceModel:
    """An ensemble of M members; arrays float64."""

    w1: np.ndarray  # (M, 2, H)
    b1: np.ndarray  # (M, H)
    w2: np.ndarray  # (M, H, 20)
    b2: np.ndarray  # (M, 20)
    input_offset: np.ndarray  # (2,): height_m, weight_kg
    input_scale: np.ndarray  # (2,)
    output_offset: np.ndarray  # (20,) N
    output_scale: np.ndarray  # (20,) N
    cohort: CohortSummary
    activation: str = "tanh"
    max_distance: float = DEFAULT_MAX_DISTANCE
    training: dict[str, Any] = field(default_factory=dict)  # settings and per-member epochs
    metrics: dict[str, Any] = field(default_factory=dict)
    liftcli_version: str = ""
    model_id: str = ""

    @property
    def members(self) -> int:
        return int(self.w1.shape[0])

    @property
    def hidden(self) -> int:
        return int(self.w1.shape[2])

    # -- inference -------------------------------------------------------------------------

    def member_outputs_n(self, height_m: Any, weight_kg: Any) -> np.ndarray:
        """Every member's 20 forces: shape (M, *batch, 20), newtons."""
        h, w = np.broadcast_arrays(
            np.asarray(height_m, dtype=float), np.asarray(weight_kg, dtype=float)
        )
        x = np.stack([h, w], axis=-1)
        z = (x - self.input_offset) / self.input_scale
        flat = z.reshape(-1, 2)
        hidden = np.tanh(np.einsum("ni,mih->mnh", flat, self.w1) + self.b1[:, None, :])
        y = np.einsum("mnh,mho->mno", hidden, self.w2) + self.b2[:, None, :]
        y = y * self.output_scale + self.output_offset
        return y.reshape((self.members, *h.shape, N_OUTPUTS))

    def predict_arrays(self, height_m: Any, weight_kg: Any) -> tuple[np.ndarray, np.ndarray]:
        """Mean and spread (population SD over members): each (*batch, 5, 4), newtons."""
        y = self.member_outputs_n(height_m, weight_kg)
        shape = (*y.shape[1:-1], N_POSTURES, len(FORCE_FIELDS))
        return y.mean(axis=0).reshape(shape), y.std(axis=0).reshape(shape)

    # -- extrapolation guard ---------------------------------------------------------------

    def _normalised(self, height_mm: Any, weight_kg: Any) -> tuple[np.ndarray, np.ndarray]:
        (h0, h1), (w0, w1) = self.cohort.height_range_mm, self.cohort.weight_range_kg
        return (
            (np.asarray(height_mm, dtype=float) - h0) / max(h1 - h0, 1e-9),
            (np.asarray(weight_kg, dtype=float) - w0) / max(w1 - w0, 1e-9),
        )

    def nearest_distance(self, height_m: Any, weight_kg: Any) -> np.ndarray:
        """Distance to the nearest cohort subject in the normalised plane, broadcasting."""
        pts = np.array(self.cohort.subjects_mm_kg, dtype=float).reshape(-1, 2)
        ph, pw = self._normalised(pts[:, 0], pts[:, 1])
        qh, qw = self._normalised(np.asarray(height_m, dtype=float) * 1000.0, weight_kg)
        d = np.hypot(qh[..., None] - ph, qw[..., None] - pw)
        return np.asarray(d.min(axis=-1))

    def in_training_range(self, height_m: Any, weight_kg: Any) -> np.ndarray:
        """The guard's verdict, broadcasting over people."""
        h_mm = np.asarray(height_m, dtype=float) * 1000.0
        w = np.asarray(weight_kg, dtype=float)
        (h0, h1), (w0, w1) = self.cohort.height_range_mm, self.cohort.weight_range_kg
        inside = (h_mm >= h0) & (h_mm <= h1) & (w >= w0) & (w <= w1)
        return np.asarray(
            inside & (self.nearest_distance(height_m, weight_kg) <= self.max_distance)
        )

    def guard(self, height_m: float, weight_kg: float) -> Guard:
        h_mm = height_m * 1000.0
        (h0, h1), (w0, w1) = self.cohort.height_range_mm, self.cohort.weight_range_kg
        distance = float(self.nearest_distance(height_m, weight_kg))
        warnings = []
        if not h0 <= h_mm <= h1:
            warnings.append(
                f"height {h_mm:.0f} mm is outside the model's training cohort ({h0:.0f}-"
                f"{h1:.0f} mm): forces extrapolated"
            )
        if not w0 <= weight_kg <= w1:
            warnings.append(
                f"weight {weight_kg:g} kg is outside the model's training cohort ({w0:g}-"
                f"{w1:g} kg): forces extrapolated"
            )
        if not warnings and distance > self.max_distance:
            warnings.append(
                f"{h_mm:.0f} mm, {weight_kg:g} kg is inside the training cohort's ranges but far "
                f"from every subject in it (nearest at {distance:.2f} of the ranges, limit "
                f"{self.max_distance:.2f}): forces extrapolated"
            )
        return Guard(not warnings, distance, tuple(warnings))

    # -- serialisation ---------------------------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        d = self._content_dict()
        d["model_id"] = self.model_id or content_id(d)
        return d

    def _content_dict(self) -> dict[str, Any]:
        return {
            "format": FORMAT,
            "format_version": FORMAT_VERSION,
            "liftcli_version": self.liftcli_version,
            "architecture": {
                "inputs": ["height_m", "weight_kg"],
                "outputs": [f"{name}@{p}" for p in range(N_POSTURES) for name in FORCE_FIELDS],
                "members": self.members,
                "hidden": self.hidden,
                "activation": self.activation,
            },
            "normalisation": {
                "input_offset": self.input_offset.tolist(),
                "input_scale": self.input_scale.tolist(),
                "output_offset": self.output_offset.tolist(),
                "output_scale": self.output_scale.tolist(),
            },
            "weights": {
                "w1": self.w1.tolist(),
                "b1": self.b1.tolist(),
                "w2": self.w2.tolist(),
                "b2": self.b2.tolist(),
            },
            "cohort": self.cohort.to_dict(),
            "guard": {"max_distance": self.max_distance},
            "training": self.training,
            "metrics": self.metrics,
        }

    def with_id(self) -> ForceModel:
        """This model with ``model_id`` computed from its contents."""
        from dataclasses import replace

        return replace(self, model_id=content_id(self._content_dict()))


def content_id(content: dict[str, Any]) -> str:
    body = {k: v for k, v in content.items() if k != "model_id"}
    text = json.dumps(body, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:16]


# ---------------------------------------------------------------------------------------------
# Predictions.


@dataclass(frozen=True)
class Prediction:
    height_m: float
    weight_kg: float
    forces: tuple[ComfortForces, ...]  # ensemble mean, postures 0-4
    spread: tuple[ComfortForces, ...]  # ensemble SD, same fields
    in_training_range: bool
    warnings: tuple[str, ...]  # extrapolation, then forces the statics cannot use
    model_id: str


def predict(model: ForceModel, height_m: float, weight_kg: float) -> Prediction:
    """The five postures' forces for one person, with spread and the guard's warnings."""
    mean, sd = model.predict_arrays(height_m, weight_kg)
    forces = tuple(ComfortForces(*map(float, mean[k])) for k in range(N_POSTURES))
    spread = tuple(ComfortForces(*map(float, sd[k])) for k in range(N_POSTURES))
    guard = model.guard(height_m, weight_kg)
    warnings = list(guard.warnings)
    body = Body(height_m, weight_kg)
    for k, f in enumerate(forces):
        try:
            check_forces(body, f)
        except InfeasibleForcesError as exc:
            warnings.append(f"posture {k}: predicted forces are unusable for the statics: {exc}")
    return Prediction(
        height_m,
        weight_kg,
        forces,
        spread,
        guard.in_training_range,
        tuple(warnings),
        model.model_id,
    )


@dataclass(frozen=True)
class SubjectError:
    subject: str
    split: str | None
    height_mm: float
    weight_kg: float
    mae_n: float  # mean absolute error over the 20 forces
    relative_mae: float  # mae_n / mean |measured force|
    in_training_range: bool


@dataclass(frozen=True)
class Evaluation:
    model_id: str
    cohort_source: str
    subjects: tuple[SubjectError, ...]
    by_split: dict[str, float]  # MAE (N) per split present, and "all"


def mae_n(model: ForceModel, subjects: Sequence[CohortSubject]) -> float | None:
    """Mean absolute error of the ensemble mean over the subjects' 20 forces (None if empty)."""
    if not subjects:
        return None
    from liftcli.forces.cohort import inputs_array, targets_array

    x = inputs_array(subjects)
    mean, _ = model.predict_arrays(x[:, 0], x[:, 1])
    return float(np.mean(np.abs(mean.reshape(-1, N_OUTPUTS) - targets_array(subjects))))


def evaluate(model: ForceModel, cohort: Cohort) -> Evaluation:
    """Errors of ``model`` on every subject of ``cohort`` (any cohort: a clinic's own too)."""
    rows = []
    for s in cohort.subjects:
        err = mae_n(model, [s])
        assert err is not None
        rows.append(
            SubjectError(
                s.subject,
                s.split,
                s.height_mm,
                s.weight_kg,
                err,
                err / float(np.mean(np.abs(s.targets_n()))),
                bool(model.in_training_range(s.height_m, s.weight_kg)),
            )
        )
    by_split: dict[str, float] = {}
    for name in ("train", "validation", "test"):
        value = mae_n(model, cohort.split(name))
        if value is not None:
            by_split[name] = value
    all_value = mae_n(model, cohort.subjects)
    assert all_value is not None
    by_split["all"] = all_value
    return Evaluation(model.model_id, cohort.source, tuple(rows), by_split)


# ---------------------------------------------------------------------------------------------
# Tuned people: how far a model's first lift is from the forces they were tuned to.


@dataclass(frozen=True)
class Deviation:
    """The paper's Table 7 metric at the five keyframes, per part: 100 * mean_k |model_k -
    tuned_k| / mean_k |tuned_k| (the tuned forces the reference), in %."""

    chest_pct: float
    armpit_pct: float

    @property
    def mean_pct(self) -> float:
        return (self.chest_pct + self.armpit_pct) / 2.0


# A reference whose forces sum to less than this counts as this much, so that a part tuned to
# no force at all (possible for the armpits) keeps a finite deviation.
_MIN_REFERENCE_N = 1.0


def deviation(forces: Sequence[ComfortForces], reference: Sequence[ComfortForces]) -> Deviation:
    """``forces`` against ``reference`` (both C0..C4), in the paper's Table 7 metric."""
    a = np.array([(f.chest_n, f.armpit_n) for f in forces], dtype=float)
    r = np.array([(f.chest_n, f.armpit_n) for f in reference], dtype=float)
    pct = 100.0 * np.abs(a - r).mean(axis=0) / np.maximum(np.abs(r).mean(axis=0), _MIN_REFERENCE_N)
    return Deviation(float(pct[0]), float(pct[1]))


def first_lift_deviation(model: ForceModel, person: CohortSubject) -> Deviation:
    """How far ``model``'s forces for ``person`` (what their first lift would be planned on)
    are from the forces they were tuned to."""
    mean, _ = model.predict_arrays(person.height_m, person.weight_kg)
    return deviation(
        [ComfortForces(*map(float, mean[k])) for k in range(N_POSTURES)], person.forces
    )


HELD_OUT = "held out"


def seen_by(model: ForceModel, person: CohortSubject) -> str:
    """Whether ``model`` was trained on this tuned person: ``held out`` (never in its rows, or in
    its test split), ``train`` or ``validation`` (fitted on, or chosen on, these very forces),
    or ``other tuning`` (trained on other forces under this id: tuned before or since, or
    another person of another folder under the same id)."""
    row = model.cohort.tuned().get(person.subject)
    if row is None:
        return HELD_OUT
    if person.tuned_from is None or row.sha256 != person.tuned_from.sha256:
        return "other tuning"
    return HELD_OUT if row.split == "test" else row.split


@dataclass(frozen=True)
class TunedPerson:
    """One tuned person, and how far each model's first lift is from their tuned forces."""

    subject: str  # the profile id
    seq: int  # the comfort log entry of the tuning
    height_mm: float
    weight_kg: float
    seen: str  # by the evaluated model (see seen_by)
    deviation: Deviation
    in_training_range: bool
    against_seen: str  # by the model it replaces
    against_deviation: Deviation


@dataclass(frozen=True)
class TunedEvaluation:
    """A model against the model it replaces, on a clinic's tuned people. ``held_out`` and
    ``against_held_out``: the mean deviations over the people the evaluated model was not
    trained on (None if there are none); ``against_saw`` counts those of them the replaced model
    was trained on, which makes its figure look better than a first lift would be."""

    model_id: str
    against_id: str
    people: tuple[TunedPerson, ...]
    held_out: Deviation | None
    against_held_out: Deviation | None
    against_saw: int

    @property
    def n_held_out(self) -> int:
        return sum(1 for p in self.people if p.seen == HELD_OUT)


def _mean_deviation(values: Sequence[Deviation]) -> Deviation | None:
    if not values:
        return None
    return Deviation(
        float(np.mean([v.chest_pct for v in values])),
        float(np.mean([v.armpit_pct for v in values])),
    )


def evaluate_tuned(
    model: ForceModel, against: ForceModel, people: Sequence[CohortSubject]
) -> TunedEvaluation:
    """``model``'s first-lift deviation from each tuned person's forces, and ``against``'s."""
    rows = []
    for person in people:
        if person.tuned_from is None:
            raise ModelError(f"{person.subject}: not a tuned person")
        rows.append(
            TunedPerson(
                person.subject,
                person.tuned_from.seq,
                person.height_mm,
                person.weight_kg,
                seen_by(model, person),
                first_lift_deviation(model, person),
                bool(model.in_training_range(person.height_m, person.weight_kg)),
                seen_by(against, person),
                first_lift_deviation(against, person),
            )
        )
    held = [p for p in rows if p.seen == HELD_OUT]
    return TunedEvaluation(
        model.model_id,
        against.model_id,
        tuple(rows),
        _mean_deviation([p.deviation for p in held]),
        _mean_deviation([p.against_deviation for p in held]),
        sum(1 for p in held if p.against_seen != HELD_OUT),
    )


# ---------------------------------------------------------------------------------------------
# Files.


def default_model_dir() -> Path:
    """The model trained on the bundled (derived) cohort, shipped in the package."""
    return Path(__file__).resolve().parent.parent / "data" / "model"


def _model_file(path: Path) -> Path:
    return path / MODEL_FILE if path.is_dir() or path.suffix != ".json" else path


def _array(d: dict[str, Any], key: str, shape: tuple[int, ...], where: str) -> np.ndarray:
    try:
        a = np.asarray(d[key], dtype=float)
    except KeyError:
        raise ModelError(f"{where}: missing {key!r}") from None
    except (TypeError, ValueError):
        raise ModelError(f"{where}: {key!r} is not an array of numbers") from None
    if a.shape != shape:
        raise ModelError(f"{where}: {key!r} has shape {a.shape}, expected {shape}")
    if not np.all(np.isfinite(a)):
        raise ModelError(f"{where}: {key!r} holds a value that is not finite")
    return a


def model_from_dict(d: Any, where: str) -> ForceModel:
    _check_format(d, where)
    try:
        arch, norm, weights, cohort = (
            d["architecture"],
            d["normalisation"],
            d["weights"],
            d["cohort"],
        )
        members, hidden, activation = int(arch["members"]), int(arch["hidden"]), arch["activation"]
        summary = _cohort_summary(cohort)
        max_distance = float(d["guard"]["max_distance"])
    except (KeyError, TypeError, ValueError) as exc:
        raise ModelError(f"{where}: malformed model file ({type(exc).__name__}: {exc})") from None
    if activation not in ACTIVATIONS:
        raise ModelError(f"{where}: activation {activation!r} is not one of {ACTIVATIONS}")
    if members < 1 or hidden < 1 or not summary.subjects_mm_kg:
        raise ModelError(f"{where}: needs at least one member, hidden unit and cohort subject")
    if not (math.isfinite(max_distance) and max_distance > 0):
        raise ModelError(f"{where}: guard max_distance must be positive")
    model = ForceModel(
        w1=_array(weights, "w1", (members, 2, hidden), where),
        b1=_array(weights, "b1", (members, hidden), where),
        w2=_array(weights, "w2", (members, hidden, N_OUTPUTS), where),
        b2=_array(weights, "b2", (members, N_OUTPUTS), where),
        input_offset=_array(norm, "input_offset", (2,), where),
        input_scale=_array(norm, "input_scale", (2,), where),
        output_offset=_array(norm, "output_offset", (N_OUTPUTS,), where),
        output_scale=_array(norm, "output_scale", (N_OUTPUTS,), where),
        cohort=summary,
        activation=activation,
        max_distance=max_distance,
        training=dict(d.get("training", {})),
        metrics=dict(d.get("metrics", {})),
        liftcli_version=str(d.get("liftcli_version", "")),
        model_id=str(d.get("model_id", "")),
    )
    if np.any(model.input_scale <= 0) or np.any(model.output_scale <= 0):
        raise ModelError(f"{where}: normalisation scales must be positive")
    expected = content_id(model._content_dict())
    if model.model_id != expected:
        raise ModelError(
            f"{where}: model_id {model.model_id!r} does not match its contents ({expected}); "
            "the file was edited or damaged"
        )
    return model


def _check_format(d: Any, where: str) -> None:
    """Refuse what is not a model file of this format version before reading any field."""
    if not isinstance(d, dict) or d.get("format") != FORMAT:
        raise ModelError(f"{where}: not a liftcli force model (format must be {FORMAT!r})")
    if d.get("format_version") != FORMAT_VERSION:
        raise ModelError(
            f"{where}: format version {d.get('format_version')!r} is not supported "
            f"(expected {FORMAT_VERSION})"
        )


def _cohort_summary(cohort: Any) -> CohortSummary:
    """The file's ``cohort`` object; a missing or ill-typed field raises for the caller to
    name as a malformed file."""
    return CohortSummary(
        str(cohort["source"]),
        str(cohort["sha256"]),
        _pair(cohort["height_range_mm"]),
        _pair(cohort["weight_range_kg"]),
        tuple(_pair(p) for p in cohort["subjects_mm_kg"]),
        {str(k): int(v) for k, v in cohort.get("splits", {}).items()},
        tuple(_row_source(r) for r in cohort.get("rows", ())),
    )


def _row_source(d: Any) -> RowSource:
    if not isinstance(d, dict):
        raise TypeError(f"a cohort row source is {type(d).__name__}, not an object")
    seq = d.get("seq")
    return RowSource(
        str(d["kind"]),
        str(d["source"]),
        str(d["split"]),
        int(d["subjects"]),
        float(d["weight"]),
        str(d["sha256"]),
        None if seq is None else int(seq),
    )


def _pair(value: Any) -> tuple[float, float]:
    a, b = value
    return (float(a), float(b))


def load_model(path: str | Path | None = None) -> ForceModel:
    """A model directory (or its ``model.json``); None loads the default shipped model."""
    from liftcli.fileio import FileAccessError, read_text_capped

    file = _model_file(Path(path) if path is not None else default_model_dir())
    if not file.exists():
        raise ModelError(f"{file}: no such model file")
    try:
        # The shipped model is 55 kB; a FIFO or a huge file is refused before it is read.
        text = read_text_capped(file, MAX_MODEL_BYTES, "model file")
    except FileAccessError as exc:
        raise ModelError(str(exc)) from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ModelError(f"{file}: not valid JSON ({exc.msg}, line {exc.lineno})") from None
    except RecursionError:  # arrays in arrays, deeper than the parser goes
        raise ModelError(f"{file}: not valid JSON (nested too deeply)") from None
    return model_from_dict(data, str(file))


def render_model_json(model: ForceModel) -> str:
    return json.dumps(model.to_dict(), indent=1) + "\n"


def save_model(model: ForceModel, directory: str | Path, *, force: bool = False) -> Path:
    """Write ``DIR/model.json`` with :mod:`liftcli.fileio` (atomic, mode 0600: a model is
    derived from a cohort's health data); returns the file's path. Without ``force`` an
    existing ``model.json`` is never replaced, even by a concurrent writer.

    ``force`` defaults to True only because :func:`liftcli.forces.training.training_rows` checks
    for an existing file itself before training; it should pass its ``overwrite`` through.
    """
    from liftcli import fileio

    folder = Path(directory)
    if folder.exists() and not folder.is_dir():
        raise ModelError(f"{folder}: exists and is not a directory")
    file = folder / MODEL_FILE
    fileio.create_file(
        file,
        render_model_json(model),
        force=force,
        make_folder=True,
        exists_message=(
            f"{file} already exists; ",
            Remedy("force", text="pass {option} to replace it"),
        ),
    )
    return file


# ---------------------------------------------------------------------------------------------
# Whole jobs for the CLI.


def predict_person(
    *,
    profile_id: str | None = None,
    height_mm: float | None = None,
    weight_kg: float | None = None,
    model_path: Path | None = None,
    profiles_folder: Path | None = None,
) -> Prediction:
    """``model predict``: a profile's, or a height's and weight's, forces (ranges checked)."""
    from liftcli.profiles import load_profile, make_profile, profiles_dir

    if profile_id is not None:
        profile = load_profile(profile_id, profiles_dir(profiles_folder))
    else:
        if height_mm is None or weight_kg is None:
            raise ModelError("need a profile id, or a height and a weight")
        profile = make_profile("person", height_mm, weight_kg)
    return predict(load_model(model_path), profile.height_m, profile.weight_kg)


def evaluate_file(cohort_path: Path, model_path: Path | None = None) -> Evaluation:
    """``model evaluate``: a model's errors on a cohort file.

    On the model's own training file without a split column, the subjects get the split that
    training drew, so the per-split errors are the ones in the artefact.
    """
    from liftcli.forces.cohort import assign_splits, read_cohort_csv

    cohort = read_cohort_csv(cohort_path)
    model = load_model(model_path)
    if cohort.sha256 == model.cohort.sha256:
        cohort = assign_splits(cohort)
    return evaluate(model, cohort)
