"""What a training of the comfort-force ensemble is given and checks before it starts, without
torch: its settings (:class:`TrainConfig`), the output folder and the rows. ``model train`` says
what is wrong with its settings, its cohort file or its output folder at once, and imports torch
(:mod:`liftcli.forces.network`, 1.5 s) only to train.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from liftcli.errors import ModelError, Remedy
from liftcli.forces.cohort import Cohort, CohortSubject, read_cohort_csv, with_tuned
from liftcli.forces.model import MODEL_FILE

ProgressCallback = Callable[[int, int], None]  # (epochs done, max_epochs)


@dataclass(frozen=True)
class TrainConfig:
    members: int = 5
    hidden: int = 16
    seed: int = 0
    max_epochs: int = 3000
    patience: int = 300
    learning_rate: float = 0.01
    weight_decay: float = 1e-3  # L2 on the weights: keeps the fit smooth between subjects
    min_delta: float = 1e-7  # a smaller fall in validation loss does not count as progress
    # A derived row's weight in the loss, a measured or tuned row's being 1: derived rows keep
    # the fit's shape across the range where a clinic has few people of its own, and give way
    # where it has them (docs/force-model.md, "Weights").
    derived_weight: float = 0.5

    def weight_of(self) -> dict[str, float]:
        """Each kind of row's weight in the loss."""
        return {"measured": 1.0, "derived": self.derived_weight, "tuned": 1.0}

    def check(self) -> None:
        for name, value, low in (
            ("members", self.members, 1),
            ("hidden", self.hidden, 1),
            ("max_epochs", self.max_epochs, 1),
            ("patience", self.patience, 1),
        ):
            if value < low:
                raise ModelError(f"{name} must be at least {low}, got {value}")
        if self.members > 50 or self.hidden > 256:
            raise ModelError("at most 50 members of at most 256 hidden units")
        if not (math.isfinite(self.learning_rate) and self.learning_rate > 0):
            raise ModelError(f"learning rate must be positive, got {self.learning_rate}")
        if not (math.isfinite(self.weight_decay) and self.weight_decay >= 0):
            raise ModelError(f"weight decay must not be negative, got {self.weight_decay}")
        if not (math.isfinite(self.derived_weight) and 0 < self.derived_weight <= 1):
            raise ModelError(
                f"the derived rows' weight must be above 0 and at most 1 (a measured row's), "
                f"got {self.derived_weight:g}"
            )


def training_rows(
    cohort_path: Path, out_dir: Path, *, overwrite: bool, tuned: Sequence[CohortSubject] = ()
) -> Cohort:
    """The rows a training into ``out_dir`` learns from: the cohort file's subjects and the
    ``tuned`` people (each with its split: ``liftcli.comfort.learning.tuned_people``). Refused
    first: an output folder that is a file, or that holds a model already (without
    ``overwrite``)."""
    target = out_dir / MODEL_FILE
    if target.exists() and not overwrite:
        raise ModelError(
            f"{target} already exists; ", Remedy("force", text="pass {option} to overwrite it")
        )
    if out_dir.exists() and not out_dir.is_dir():
        raise ModelError(f"{out_dir}: exists and is not a directory")
    return with_tuned(read_cohort_csv(cohort_path), tuned)
