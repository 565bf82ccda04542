"""Training the comfort-force ensemble with torch: the only module of liftcli that imports torch.

Each member is a BP network as in the paper's Section 4.2: height and weight in (z-scored with
the training split's mean and SD), one tanh hidden layer, the 20 forces out (z-scored the same
way). Members differ only in their seed. The members are trained side by side as one batched
model (their losses are summed, so each member's gradient is its own), full batch, with Adam and
an L2 penalty on the weights; float64 throughout.

Rows are weighted in the loss by their kind: a derived row (the bundled cohort's, built from a
law and two published subjects, not measured) counts ``derived_weight`` (default 0.5) of a
measured or tuned row, in training and in validation alike. The weights are normalised to mean
1 over a split; when every row weighs the same the loss is the plain mean, as it was before
weights, so a cohort of one kind trains bit for bit as it did.

Early stopping: after every epoch each member's loss on the validation split is measured; the
member keeps its best weights, and training ends when no member has improved for ``patience``
epochs (or at ``max_epochs``).

Reproducibility: every member's initial weights come from its own seeded generator, torch runs
with deterministic algorithms on one thread, so training twice on the same cohort with the same
settings gives the same weights bit for bit (on the same torch build).
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, replace

import numpy as np
import torch

from liftcli import __version__
from liftcli.errors import ModelError
from liftcli.forces.cohort import (
    N_OUTPUTS,
    SPLITS,
    Cohort,
    CohortSubject,
    assign_splits,
    check_trainable,
    inputs_array,
    targets_array,
)
from liftcli.forces.model import CohortSummary, ForceModel, mae_n
from liftcli.forces.training import ProgressCallback, TrainConfig


def forward(
    w1: torch.Tensor, b1: torch.Tensor, w2: torch.Tensor, b2: torch.Tensor, z: torch.Tensor
) -> torch.Tensor:
    """Normalised inputs (N, 2) -> every member's normalised outputs (M, N, 20)."""
    hidden = torch.tanh(torch.matmul(z, w1) + b1[:, None, :])
    return torch.matmul(hidden, w2) + b2[:, None, :]


def torch_forward_n(model: ForceModel, height_m: np.ndarray, weight_kg: np.ndarray) -> np.ndarray:
    """``model``'s members run through :func:`forward` (the training pass): (M, N, 20) newtons.

    For checking that numpy inference (:meth:`ForceModel.member_outputs_n`) equals it.
    """
    t = {k: torch.as_tensor(getattr(model, k), dtype=torch.float64) for k in _ARRAYS}
    x = torch.as_tensor(np.stack([height_m, weight_kg], axis=-1), dtype=torch.float64)
    with torch.no_grad():
        z = (x - t["input_offset"]) / t["input_scale"]
        y = forward(t["w1"], t["b1"], t["w2"], t["b2"], z)
        return (y * t["output_scale"] + t["output_offset"]).numpy()


_ARRAYS = (
    "w1",
    "b1",
    "w2",
    "b2",
    "input_offset",
    "input_scale",
    "output_offset",
    "output_scale",
)


def _init_member(seed: int, hidden: int) -> tuple[torch.Tensor, ...]:
    """Glorot-uniform weights and zero biases, from the member's own generator."""
    gen = torch.Generator().manual_seed(seed)

    def glorot(fan_in: int, fan_out: int) -> torch.Tensor:
        bound = math.sqrt(6.0 / (fan_in + fan_out))
        return (torch.rand(fan_in, fan_out, generator=gen, dtype=torch.float64) * 2 - 1) * bound

    return (
        glorot(2, hidden),
        torch.zeros(hidden, dtype=torch.float64),
        glorot(hidden, N_OUTPUTS),
        torch.zeros(N_OUTPUTS, dtype=torch.float64),
    )


def _scales(values: np.ndarray, what: str) -> tuple[np.ndarray, np.ndarray]:
    offset = values.mean(axis=0)
    scale = values.std(axis=0)
    if what == "inputs" and np.any(scale <= 0):
        raise ModelError("the training subjects all have the same height or the same weight")
    return offset, np.where(scale > 0, scale, 1.0)  # a constant force needs no scaling


@dataclass(frozen=True)
class _Rows:
    """A split as the loop sees it: normalised inputs (N, 2) and targets (N, 20), and each row's
    weight (N,), mean 1, or None when every row weighs the same (the plain mean)."""

    z: torch.Tensor
    t: torch.Tensor
    w: torch.Tensor | None

    def loss(self, prediction: torch.Tensor) -> torch.Tensor:
        """Every member's (weighted) mean squared error: (M,)."""
        squared = (prediction - self.t) ** 2
        if self.w is None:
            return squared.mean(dim=(1, 2))
        return (squared.mean(dim=2) * self.w).mean(dim=1)


def _row_weights(subjects: Sequence[CohortSubject], config: TrainConfig) -> torch.Tensor | None:
    weight_of = config.weight_of()
    w = np.array([weight_of[s.kind] for s in subjects], dtype=float)
    if w.size == 0 or np.all(w == w[0]):
        return None  # one weight for all: the plain mean, bit for bit as without weights
    return torch.as_tensor(w / w.mean())


@dataclass(frozen=True)
class _Fitted:
    """What the training loop hands back: each member's best weights and when it had them."""

    arrays: list[np.ndarray]  # w1, b1, w2, b2, each stacked over the members
    member_seeds: list[int]
    epochs_run: int
    best_epochs: list[int]


def train(
    cohort: Cohort, config: TrainConfig | None = None, progress: ProgressCallback | None = None
) -> ForceModel:
    """Train an ensemble on ``cohort``'s train split, early-stopped on its validation split."""
    config = config or TrainConfig()
    config.check()
    cohort = assign_splits(cohort)
    check_trainable(cohort)
    train_s, val_s = cohort.split("train"), cohort.split("validation")
    x_train, y_train = inputs_array(train_s), targets_array(train_s)
    in_offset, in_scale = _scales(x_train, "inputs")
    out_offset, out_scale = _scales(y_train, "outputs")

    def normalised(subjects: tuple[CohortSubject, ...]) -> _Rows:
        x = (inputs_array(subjects) - in_offset) / in_scale
        y = (targets_array(subjects) - out_offset) / out_scale
        return _Rows(torch.as_tensor(x), torch.as_tensor(y), _row_weights(subjects, config))

    with _deterministic_torch():
        torch.manual_seed(config.seed)
        fitted = _fit_members(config, normalised(train_s), normalised(val_s), progress)
    w1, b1, w2, b2 = fitted.arrays
    model = ForceModel(
        w1=w1,
        b1=b1,
        w2=w2,
        b2=b2,
        input_offset=in_offset,
        input_scale=in_scale,
        output_offset=out_offset,
        output_scale=out_scale,
        cohort=CohortSummary.of(cohort, config.weight_of()),
        training=_training_record(config, fitted),
        liftcli_version=__version__,
    )
    metrics = {f"{name}_mae_n": mae_n(model, cohort.split(name)) for name in SPLITS}
    return replace(model, metrics=metrics).with_id()


@contextmanager
def _deterministic_torch() -> Iterator[None]:
    """One thread and deterministic algorithms while training (the same weights bit for bit
    on every run), torch's own settings restored after."""
    threads = torch.get_num_threads()
    deterministic = torch.are_deterministic_algorithms_enabled()
    torch.set_num_threads(1)
    torch.use_deterministic_algorithms(True)
    try:
        yield
    finally:
        torch.use_deterministic_algorithms(deterministic)
        torch.set_num_threads(threads)


def _fit_members(
    config: TrainConfig, train_rows: _Rows, val_rows: _Rows, progress: ProgressCallback | None
) -> _Fitted:
    """Adam on all members side by side, each keeping its best weights on the validation
    split; stops when none has improved for ``patience`` epochs, or at ``max_epochs``."""
    member_seeds = [config.seed * 1000 + m for m in range(config.members)]
    inits = [_init_member(s, config.hidden) for s in member_seeds]
    params = [torch.stack([p[i] for p in inits]).requires_grad_() for i in range(4)]
    optimiser = torch.optim.Adam(params, lr=config.learning_rate)
    best_loss = torch.full((config.members,), math.inf, dtype=torch.float64)
    best = [p.detach().clone() for p in params]
    best_epoch = [0] * config.members
    waited = torch.zeros(config.members, dtype=torch.int64)
    epoch = 0
    for epoch in range(1, config.max_epochs + 1):
        optimiser.zero_grad()
        w1, b1, w2, b2 = params
        fit = train_rows.loss(forward(w1, b1, w2, b2, train_rows.z))
        penalty = config.weight_decay * ((w1**2).sum(dim=(1, 2)) + (w2**2).sum(dim=(1, 2)))
        (fit + penalty).sum().backward()
        optimiser.step()
        with torch.no_grad():
            val = val_rows.loss(forward(w1, b1, w2, b2, val_rows.z))
            better = val < best_loss - config.min_delta
            best_loss = torch.where(better, val, best_loss)
            waited = torch.where(better, torch.zeros_like(waited), waited + 1)
            for m in torch.nonzero(better).flatten().tolist():
                for b, p in zip(best, params, strict=True):
                    b[m] = p[m]
                best_epoch[m] = epoch
        if progress is not None:
            progress(epoch, config.max_epochs)
        if bool((waited >= config.patience).all()):
            break
    return _Fitted([b.numpy().copy() for b in best], member_seeds, epoch, best_epoch)


def _training_record(config: TrainConfig, fitted: _Fitted) -> dict[str, object]:
    """How the model was trained, as the model file records it (enough to train it again)."""
    return {
        "optimiser": "adam",
        "seed": config.seed,
        "member_seeds": fitted.member_seeds,
        "max_epochs": config.max_epochs,
        "patience": config.patience,
        "learning_rate": config.learning_rate,
        "weight_decay": config.weight_decay,
        "derived_weight": config.derived_weight,
        "epochs_run": fitted.epochs_run,
        "best_epochs": fitted.best_epochs,
        "torch_version": torch.__version__,
    }
