"""The clinic's model learns from its people: tuned people as cohort rows.

A tuned person is a profile whose comfort log holds an accepted tuning
(:meth:`~liftcli.comfort.records.ComfortLog.personal_forces`). As a cohort row they are their
profile's height and weight and the tuning's forces at C0..C4: the forces they were found
comfortable at, what a measured cohort row is too. The row keeps where it came from (profile id,
the log entry's seq and SHA-256), and a model trained on it lists it.

Their split: ``hold_out`` of them (drawn with ``seed`` from the people sorted by id) go to the
test split, never fitted nor used to stop training, so that ``model evaluate`` can say how far
the retrained model's first lift is from people it has not seen; a tenth of the rest (rounded,
none under five people) to validation, so that early stopping also watches the clinic's own
people, not the file's alone; the others to train.

Every log is verified as it is read: a damaged one is refused, naming the file and the line,
never skipped (a clinic would train on fewer people than it thinks).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from types import ModuleType
from typing import TYPE_CHECKING

import numpy as np

from liftcli.comfort.records import LOG_SUFFIX, ComfortLog, Tuning
from liftcli.errors import InfeasibleForcesError, MissingDependencyError, ModelError
from liftcli.forces.cohort import MAX_FORCE_N, N_POSTURES, CohortSubject, TunedFrom
from liftcli.mechanics.body import Body
from liftcli.mechanics.statics import check_forces
from liftcli.profiles import ProfileError, list_profiles

if TYPE_CHECKING:
    from liftcli.forces.model import ForceModel, TunedEvaluation
    from liftcli.forces.training import ProgressCallback, TrainConfig

VALIDATION_FRACTION = 0.1


def tuned_people(
    profiles_folder: Path, *, hold_out: int = 0, seed: int = 0
) -> tuple[CohortSubject, ...]:
    """Every tuned person in ``profiles_folder`` as a cohort row with its split, sorted by id.

    A folder that does not exist, a profile that cannot be read beside a comfort log, a damaged
    log and a tuning the statics cannot use are refused (one line, exit 2).
    """
    listing = list_profiles(profiles_folder)  # refuses a folder that does not exist
    for name, reason in listing.invalid:
        if (profiles_folder / (name.removesuffix(".toml") + LOG_SUFFIX)).exists():
            raise ProfileError(f"{reason} (it has a comfort log: a tuned person left unread)")
    people = []
    for profile in sorted(listing.profiles, key=lambda p: p.id):
        entry = ComfortLog(profiles_folder, profile.id).personal_forces()
        if entry is None:
            continue
        tuning = entry.body
        assert isinstance(tuning, Tuning)  # personal_forces returns tuning entries only
        person = CohortSubject(
            profile.id,
            profile.height_m,
            profile.weight_kg,
            tuple(tuning.forces),
            kind="tuned",
            tuned_from=TunedFrom(profile.id, entry.seq, entry.sha256),
        )
        _check_row(person)
        people.append(person)
    return _with_splits(people, hold_out, seed)


def _check_row(person: CohortSubject) -> None:
    """What a cohort file's row must be, a tuned row must be: five postures, each force within
    0-MAX_FORCE_N and usable by the statics for this body."""
    assert person.tuned_from is not None
    where = f"tuned person {person.subject} (comfort log entry {person.tuned_from.seq})"
    if len(person.forces) != N_POSTURES:
        raise ModelError(f"{where}: forces at {len(person.forces)} keyframes, not at C0-C4")
    body = Body(person.height_m, person.weight_kg)
    for k, forces in enumerate(person.forces):
        if not all(0.0 <= v <= MAX_FORCE_N for v in forces.as_tuple()):
            raise ModelError(f"{where}, C{k}: a force outside 0-{MAX_FORCE_N:g} N")
        try:
            check_forces(body, forces)
        except InfeasibleForcesError as exc:
            raise ModelError(f"{where}, C{k}: {exc}") from None


def _with_splits(
    people: Sequence[CohortSubject], hold_out: int, seed: int
) -> tuple[CohortSubject, ...]:
    if hold_out < 0:
        raise ModelError(f"people to hold out must not be negative, got {hold_out}")
    if hold_out > len(people):
        raise ModelError(f"cannot hold out {hold_out} tuned people: the folder has {len(people)}")
    n_val = round(VALIDATION_FRACTION * (len(people) - hold_out)) if len(people) >= 5 else 0
    order = np.random.default_rng(seed).permutation(len(people))  # people are sorted by id
    split_of = {}
    for rank, i in enumerate(order):
        if rank < hold_out:
            split_of[i] = "test"
        elif rank < hold_out + n_val:
            split_of[i] = "validation"
        else:
            split_of[i] = "train"
    return tuple(replace(p, split=split_of[i]) for i, p in enumerate(people))


# ---------------------------------------------------------------------------------------------
# Whole jobs for the CLI.


@dataclass(frozen=True)
class Trained:
    model: ForceModel
    path: Path
    tuned: tuple[CohortSubject, ...]


def train_file(
    cohort_path: Path,
    out_dir: Path,
    config: TrainConfig | None = None,
    progress: ProgressCallback | None = None,
    *,
    tuned_folder: Path | None = None,
    hold_out: int = 0,
    overwrite: bool = False,
) -> Trained:
    """``model train``: the cohort file and every tuned person in ``tuned_folder``, trained
    into ``DIR/model.json``. The held-out people are drawn with the training seed. Settings,
    people, rows and the output folder are checked before torch is imported (1.5 s), which only
    the training needs."""
    from liftcli.forces.model import save_model
    from liftcli.forces.training import TrainConfig, training_rows

    config = config or TrainConfig()
    config.check()
    people: tuple[CohortSubject, ...] = ()
    if tuned_folder is not None:
        people = tuned_people(tuned_folder, hold_out=hold_out, seed=config.seed)
    elif hold_out:
        raise ModelError("people can be held out only from a folder of tuned people")
    rows = training_rows(cohort_path, out_dir, overwrite=overwrite, tuned=people)
    model = _torch_network().train(rows, config, progress)
    return Trained(model, save_model(model, out_dir, force=overwrite), people)


def _torch_network() -> ModuleType:
    """The torch training module, or a one-line 'install liftcli[model]' error."""
    try:
        from liftcli.forces import network
    except ModuleNotFoundError as exc:
        if exc.name == "torch":
            raise MissingDependencyError("torch", "model") from None
        raise
    return network


def evaluate_tuned_folder(
    profiles_folder: Path, model_path: Path | None = None, against_path: Path | None = None
) -> TunedEvaluation:
    """``model evaluate --tuned``: how far ``model_path``'s first lift is from each tuned person
    in the folder, against the model it replaces (``against_path``; None: the shipped one)."""
    from liftcli.forces.model import evaluate_tuned, load_model

    people = tuned_people(profiles_folder)
    if not people:
        raise ModelError(f"{profiles_folder}: no tuned person (no profile has an accepted tuning)")
    return evaluate_tuned(load_model(model_path), load_model(against_path), people)
