"""``liftcli model``: train, evaluate, inspect and run the comfort-force model."""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from liftcli.cli.common import (
    JsonOption,
    ModelOption,
    ProfilesDirOption,
    err_console,
    out_console,
    warn,
)

if TYPE_CHECKING:
    from collections.abc import Callable, Sequence

    from liftcli.comfort.learning import Trained
    from liftcli.forces.cohort import CohortSubject
    from liftcli.forces.model import (
        Deviation,
        Evaluation,
        ForceModel,
        Prediction,
        TunedEvaluation,
    )

app = typer.Typer(
    help="The comfort-force model: train, evaluate, inspect, predict.", no_args_is_help=True
)

CohortArgument = Annotated[
    Path,
    typer.Argument(
        metavar="COHORT.csv",
        help="Cohort CSV: subject,height_mm,weight_kg,posture,chest_n,armpit_n,foot_x_n,foot_y_n"
        "[,split][,origin].",
        show_default=False,
    ),
]


TunedOption = Annotated[
    Path | None,
    typer.Option(
        "--tuned",
        metavar="PROFILES_DIR",
        help="Folder of profiles: every person with an accepted tuning in their comfort log "
        "counts as a row of measured comfortable forces.",
        show_default=False,
    ),
]
# The CLI writes the core's default itself, so that --help never imports torch; a test keeps
# them equal (tests/test_forces_tuned.py).
DERIVED_WEIGHT = 0.5


HoldOutOption = Annotated[
    int,
    typer.Option(
        "--hold-out",
        metavar="N",
        help="Tuned people (drawn with --seed) kept out of training, as the test split, for "
        "model evaluate --tuned.",
    ),
]
DerivedWeightOption = Annotated[
    float,
    typer.Option(
        "--derived-weight",
        metavar="W",
        help="Weight in the loss of a derived row (the bundled cohort's, or origin=derived), "
        "a measured or tuned row's being 1.",
    ),
]


@app.command("train", short_help="Train a model on a cohort and a clinic's tuned people.")
def train(
    cohort: CohortArgument,
    out: Annotated[
        Path, typer.Option("--out", help="Directory to write model.json into.", show_default=False)
    ],
    members: Annotated[int, typer.Option("--members", help="Networks in the ensemble.")] = 5,
    hidden: Annotated[int, typer.Option("--hidden", help="Hidden units per network.")] = 16,
    seed: Annotated[int, typer.Option("--seed", help="Seed of the first member.")] = 0,
    max_epochs: Annotated[int, typer.Option("--max-epochs", help="Epochs at most.")] = 3000,
    patience: Annotated[
        int, typer.Option("--patience", help="Epochs without validation progress before stopping.")
    ] = 300,
    tuned: TunedOption = None,
    hold_out: HoldOutOption = 0,
    derived_weight: DerivedWeightOption = DERIVED_WEIGHT,
    force: Annotated[bool, typer.Option("--force", help="Replace an existing model.json.")] = False,
) -> None:
    """Train an ensemble on a cohort, and on a clinic's tuned people (early stopping on the
    validation split)."""
    from liftcli.comfort.learning import train_file
    from liftcli.errors import InputError
    from liftcli.forces.training import TrainConfig

    if hold_out and tuned is None:
        raise InputError("--hold-out holds tuned people out: give --tuned PROFILES_DIR too")
    config = TrainConfig(
        members=members,
        hidden=hidden,
        seed=seed,
        max_epochs=max_epochs,
        patience=patience,
        derived_weight=derived_weight,
    )
    with _EpochBar() as on_epoch:
        trained = train_file(
            cohort, out, config, on_epoch, tuned_folder=tuned, hold_out=hold_out, overwrite=force
        )
    if tuned is not None and not trained.tuned:
        warn(f"no profile in {tuned} has an accepted tuning: trained on {cohort.name} alone")
    _render_trained(trained, config.weight_of()["tuned"], tuned)


class _EpochBar:
    """The training's progress on stderr, as ``on_epoch(done, total)``: shown from the first
    epoch (a refused cohort leaves stderr its one line) and gone when the training ends."""

    def __init__(self) -> None:
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            TextColumn,
            TimeElapsedColumn,
        )

        self._bar = Progress(
            TextColumn("training"),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn("epochs"),
            TimeElapsedColumn(),
            console=err_console(),
            transient=True,
        )
        self._task: Any = None

    def __enter__(self) -> Callable[[int, int], None]:
        return self._on_epoch

    def __exit__(self, *exc: object) -> None:
        if self._task is not None:
            self._bar.stop()

    def _on_epoch(self, done: int, total: int) -> None:
        if self._task is None:
            self._bar.start()
            self._task = self._bar.add_task("train", total=total)
        self._bar.update(self._task, completed=done)


def _render_trained(trained: Trained, tuned_weight: float, tuned: Path | None) -> None:
    """What was trained: the ensemble and its epochs, the cohort's rows, the tuned people
    and their weight in the loss, the errors per split, where it was written."""
    model, run = trained.model, trained.model.training
    typer.echo(
        f"trained {model.members} networks 2-{model.hidden}-20 on {model.cohort.source}"
        f"{_tuned_words(trained.tuned, tuned)}: "
        f"{run['epochs_run']} epochs (best {', '.join(map(str, run['best_epochs']))})"
    )
    for row in model.cohort.rows:
        if row.kind != "tuned":
            typer.echo(f"  {row.describe()}")
    if trained.tuned:
        typer.echo(f"  {_split_counts(trained.tuned)} tuned people, weight {tuned_weight:g}")
    _metrics_table(model)
    typer.echo(f"wrote {trained.path} (model {model.model_id})")


def _tuned_words(people: Sequence[CohortSubject], folder: Path | None) -> str:
    if folder is None:
        return ""
    return f" and {len(people)} tuned {'person' if len(people) == 1 else 'people'} of {folder}"


def _split_counts(people: Sequence[CohortSubject]) -> str:
    counts = {name: sum(1 for p in people if p.split == name) for name in ("train", "validation")}
    held = sum(1 for p in people if p.split == "test")
    words = [f"{n} {name}" for name, n in counts.items() if n]
    if held:
        words.append(f"{held} held out (test)")
    return ", ".join(words)


def _metrics_table(model: ForceModel) -> None:
    from rich.table import Table

    table = Table("split", "subjects", "MAE (N)", title="mean absolute error over the 20 forces")
    for name in ("train", "validation", "test"):
        value = model.metrics.get(f"{name}_mae_n")
        table.add_row(
            name, str(model.cohort.splits.get(name, 0)), "-" if value is None else f"{value:.2f}"
        )
    out_console().print(table)


@app.command("evaluate", short_help="A model's errors on a cohort (and on tuned people).")
def evaluate(
    cohort: CohortArgument,
    model: ModelOption = None,
    tuned: TunedOption = None,
    against: Annotated[
        Path | None,
        typer.Option(
            "--against",
            metavar="DIR",
            help="With --tuned: the model the evaluated one replaces (default: the model "
            "shipped with liftcli).",
            show_default=False,
        ),
    ] = None,
    as_json: JsonOption = False,
) -> None:
    """Errors of a model on every subject of a cohort (a clinic's own, or the bundled one);
    with --tuned, how far its first lift is from each tuned person, against the model it
    replaces."""
    from liftcli.comfort.learning import evaluate_tuned_folder
    from liftcli.errors import InputError
    from liftcli.forces.model import evaluate_file

    if against is not None and tuned is None:
        raise InputError("--against compares on tuned people: give --tuned PROFILES_DIR too")
    result = evaluate_file(cohort, model)
    people = evaluate_tuned_folder(tuned, model, against) if tuned is not None else None
    outside = [s.subject for s in result.subjects if not s.in_training_range]
    if outside:
        warn(
            f"{len(outside)} subject(s) lie outside the model's training cohort "
            f"({', '.join(outside)}): their forces are extrapolated"
        )
    if as_json:
        typer.echo(json.dumps(evaluation_document(result, people), indent=1))
        return
    _evaluation_table(result)
    typer.echo(
        "MAE (N): " + ", ".join(f"{name} {value:.2f}" for name, value in result.by_split.items())
    )
    if people is not None:
        _tuned_table(people)


def evaluation_document(result: Evaluation, people: TunedEvaluation | None) -> dict[str, Any]:
    """``model evaluate --json``: the errors per split and per subject; with --tuned, the
    first lifts against the tuned people's forces (:func:`tuned_document`)."""
    doc: dict[str, Any] = {
        "model_id": result.model_id,
        "cohort": result.cohort_source,
        "mae_n": result.by_split,
        "subjects": [
            {
                "subject": s.subject,
                "split": s.split,
                "height_mm": s.height_mm,
                "weight_kg": s.weight_kg,
                "mae_n": s.mae_n,
                "relative_mae": s.relative_mae,
                "in_training_range": s.in_training_range,
            }
            for s in result.subjects
        ],
    }
    if people is not None:
        doc["tuned"] = tuned_document(people)
    return doc


def _evaluation_table(result: Evaluation) -> None:
    from rich.table import Table

    table = Table(
        "subject",
        "split",
        "height (mm)",
        "weight (kg)",
        "MAE (N)",
        "MAE (%)",
        "in range",
        title=f"model {result.model_id} on {result.cohort_source}",
    )
    for s in result.subjects:
        table.add_row(
            s.subject,
            s.split or "-",
            f"{s.height_mm:.0f}",
            f"{s.weight_kg:g}",
            f"{s.mae_n:.2f}",
            f"{s.relative_mae * 100:.1f}",
            "yes" if s.in_training_range else "NO",
        )
    out_console().print(table)


def _deviation_doc(d: Deviation | None) -> dict[str, float] | None:
    if d is None:
        return None
    return {"chest_pct": d.chest_pct, "armpit_pct": d.armpit_pct, "mean_pct": d.mean_pct}


def tuned_document(t: TunedEvaluation) -> dict[str, Any]:
    return {
        "model_id": t.model_id,
        "against_id": t.against_id,
        "held_out": t.n_held_out,
        "first_lift_deviation": _deviation_doc(t.held_out),
        "against_first_lift_deviation": _deviation_doc(t.against_held_out),
        "against_trained_on_held_out": t.against_saw,
        "people": [
            {
                "profile_id": p.subject,
                "tuning_seq": p.seq,
                "height_mm": p.height_mm,
                "weight_kg": p.weight_kg,
                "seen": p.seen,
                "deviation": _deviation_doc(p.deviation),
                "in_training_range": p.in_training_range,
                "against_seen": p.against_seen,
                "against_deviation": _deviation_doc(p.against_deviation),
            }
            for p in t.people
        ],
    }


def _tuned_table(t: TunedEvaluation) -> None:
    from rich.table import Table

    table = Table(
        "person",
        "mm",
        "kg",
        "trained on",
        "chest %",
        "armpit %",
        "was: chest %",
        "armpit %",
        title=f"first lift vs tuned forces (Table 7 deviation, C0-C4): model {t.model_id}, "
        f"was {t.against_id}",
    )
    for p in t.people:
        table.add_row(
            p.subject,
            f"{p.height_mm:.0f}",
            f"{p.weight_kg:g}",
            "no" if p.seen == "held out" else p.seen,
            f"{p.deviation.chest_pct:.1f}",
            f"{p.deviation.armpit_pct:.1f}",
            f"{p.against_deviation.chest_pct:.1f}",
            f"{p.against_deviation.armpit_pct:.1f}",
        )
    out_console().print(table)
    if t.held_out is None or t.against_held_out is None:
        warn(
            f"no tuned person here was held out of model {t.model_id}'s training: no first "
            "lift to measure (train with --hold-out N)"
        )
        return
    n = t.n_held_out
    typer.echo(
        f"first-lift deviation over {n} held-out tuned {'person' if n == 1 else 'people'}: "
        f"model {t.model_id} chest {t.held_out.chest_pct:.1f} %, armpit "
        f"{t.held_out.armpit_pct:.1f} %; replaced model {t.against_id} chest "
        f"{t.against_held_out.chest_pct:.1f} %, armpit {t.against_held_out.armpit_pct:.1f} %"
    )
    if t.against_saw:
        warn(
            f"the replaced model {t.against_id} was trained on {t.against_saw} of them: its "
            "figure is not a first lift for those"
        )


@app.command("info", short_help="What a model is: id, cohort, ranges, training.")
def info(model: ModelOption = None, as_json: JsonOption = False) -> None:
    """What a model is: id, versions, architecture, training cohort, metrics."""
    from liftcli.forces.model import load_model

    m = load_model(model)
    doc = m.to_dict()
    doc.pop("weights")
    doc.pop("normalisation")
    doc["cohort"].pop("subjects_mm_kg")
    # The range the model serves, for tools that sweep it (the cohort's own, not a guess).
    doc["training_ranges"] = {
        "height_mm": list(m.cohort.height_range_mm),
        "weight_kg": list(m.cohort.weight_range_kg),
    }
    if as_json:
        typer.echo(json.dumps(doc, indent=1))
        return
    c = m.cohort
    lines = [
        ("model id", m.model_id),
        ("liftcli version", m.liftcli_version),
        ("networks", f"{m.members} x 2-{m.hidden}-20 ({m.activation})"),
        ("cohort", f"{c.source} (sha256 {c.sha256[:16]}...)"),
        ("subjects", ", ".join(f"{n} {k}" for k, n in c.splits.items())),
        ("height range", f"{c.height_range_mm[0]:.0f}-{c.height_range_mm[1]:.0f} mm"),
        ("weight range", f"{c.weight_range_kg[0]:g}-{c.weight_range_kg[1]:g} kg"),
        ("guard distance", f"{m.max_distance:g} (of the ranges)"),
        ("torch", str(m.training.get("torch_version", "?"))),
        ("epochs", f"{m.training.get('epochs_run', '?')} (seed {m.training.get('seed', '?')})"),
    ]
    for name in ("train", "validation", "test"):
        value = m.metrics.get(f"{name}_mae_n")
        lines.append((f"{name} MAE", "-" if value is None else f"{value:.2f} N"))
    for n, row in enumerate(c.rows):
        lines.append(("rows" if n == 0 else "", row.describe()))
    width = max(len(k) for k, _ in lines)
    for key, value in lines:
        typer.echo(f"{key:<{width}}  {value}")


@app.command("predict", short_help="A person's comfort forces at the five postures.")
def predict(
    profile_id: Annotated[
        str | None,
        typer.Argument(
            metavar="[ID]",
            help="Profile id (or give --height-mm and --weight-kg).",
            show_default=False,
        ),
    ] = None,
    height_mm: Annotated[
        float | None, typer.Option("--height-mm", help="Height in mm.", show_default=False)
    ] = None,
    weight_kg: Annotated[
        float | None, typer.Option("--weight-kg", help="Weight in kg.", show_default=False)
    ] = None,
    model: ModelOption = None,
    as_json: JsonOption = False,
    profiles_dir: ProfilesDirOption = None,
) -> None:
    """The five postures' comfort forces for a person, with the ensemble's spread."""
    from liftcli.errors import InputError
    from liftcli.forces.model import predict_person

    if profile_id is not None and (height_mm is not None or weight_kg is not None):
        raise InputError("give a profile ID or --height-mm and --weight-kg, not both")
    if profile_id is None and (height_mm is None or weight_kg is None):
        raise InputError("give a profile ID, or both --height-mm and --weight-kg")
    result = predict_person(
        profile_id=profile_id,
        height_mm=height_mm,
        weight_kg=weight_kg,
        model_path=model,
        profiles_folder=profiles_dir,
    )
    for message in result.warnings:
        warn(message)
    if as_json:
        typer.echo(json.dumps(prediction_document(result), indent=1))
        return
    _prediction_table(result)


def prediction_document(p: Prediction) -> dict[str, Any]:
    from liftcli.mechanics.statics import FORCE_FIELDS

    forces = []
    for k, (f, sd) in enumerate(zip(p.forces, p.spread, strict=True)):
        row: dict[str, Any] = {"posture": k}
        row.update(dict(zip(FORCE_FIELDS, f.as_tuple(), strict=True)))
        row.update(
            {f"{name[:-2]}_sd_n": v for name, v in zip(FORCE_FIELDS, sd.as_tuple(), strict=True)}
        )
        forces.append(row)
    return {
        "model_id": p.model_id,
        "height_mm": round(p.height_m * 1000.0, 6),
        "weight_kg": p.weight_kg,
        "forces": forces,
        "in_training_range": p.in_training_range,
        "warnings": list(p.warnings),
    }


def _prediction_table(p: Prediction) -> None:
    from rich.table import Table

    table = Table(
        "posture",
        "chest (N)",
        "armpit (N)",
        "foot x (N)",
        "foot y (N)",
        title=f"{p.height_m * 1000:.0f} mm, {p.weight_kg:g} kg: model {p.model_id} "
        f"(mean ± ensemble SD){'' if p.in_training_range else ' EXTRAPOLATED'}",
    )
    for k, (f, sd) in enumerate(zip(p.forces, p.spread, strict=True)):
        table.add_row(
            f"C{k}",
            *(f"{v:.2f} ± {s:.2f}" for v, s in zip(f.as_tuple(), sd.as_tuple(), strict=True)),
        )
    out_console().print(table)
