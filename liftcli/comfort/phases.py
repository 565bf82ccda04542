"""The lift's four phases as a rating names them: ``C0-C1`` ... ``C3-C4``, the keyframes'
intervals (``review`` names them the same way); and the leaning on before them, which a
rating judges by its pace (:data:`LEAN_ANSWERS`)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal, cast

from liftcli.errors import InputError

PHASES = ("C0-C1", "C1-C2", "C2-C3", "C3-C4")
PHASE_NAMES = {
    "C0-C1": "beginning of lifting",
    "C1-C2": "rising",
    "C2-C3": "falling",
    "C3-C4": "putting on the saddle",
}


# How the leaning on felt (docs/comfort.md): the holder held the start pose while the person
# leaned on in their own time, and the lift began once they had ("leaned on", held 0.5 s).
# "rushed": it began before they were ready; "waited": they were kept leaning on the holder
# longer than they needed. A rating made before the question was asked has none (None).
Lean = Literal["right", "rushed", "waited"]
LEAN_ANSWERS: tuple[Lean, ...] = ("right", "rushed", "waited")
LEAN_WORDS = {"right": "right", "rushed": "rushed", "waited": "kept waiting"}


def parse_lean(text: str) -> Lean:
    """``"Rushed"`` -> ``"rushed"``; anything but :data:`LEAN_ANSWERS` is bad input (exit 2)."""
    word = text.strip().lower()
    if word not in LEAN_ANSWERS:
        raise InputError(f"leaning on: {text.strip()!r} is not one of: {', '.join(LEAN_ANSWERS)}")
    return cast(Lean, word)


def phase_named(text: str) -> str | None:
    """``"c1-c2"`` -> ``"C1-C2"``, and either way round: a lowering runs ``C4-C3``, which is
    ``C3-C4`` (a phase is the two keyframes it runs between); None for anything else."""
    name = text.strip().upper()
    if name in PHASES:
        return name
    turned = "-".join(reversed(name.split("-")))
    return turned if turned in PHASES else None


def knots_of(phase: str) -> tuple[int, int]:
    """The two keyframes (0-4) a phase runs between."""
    i = PHASES.index(phase)
    return i, i + 1


def phases_reached(
    direction: str, knot_times_s: Sequence[float], stopped_in_lift_at_s: float | None
) -> tuple[str, ...]:
    """The phases a lift (or lowering) went through, wholly or in part, in :data:`PHASES`'
    order: all four unless it stopped in its lift at ``stopped_in_lift_at_s``, then those that
    had begun (a lowering runs them from C3-C4 back to C0-C1)."""
    if stopped_in_lift_at_s is None or (len(knot_times_s) != len(PHASES) + 1):
        return PHASES  # completed, or nothing tells when its phases began: none refused
    in_time = PHASES[::-1] if direction == "lower" else PHASES
    begun = {p for p, t in zip(in_time, knot_times_s, strict=False) if t < stopped_in_lift_at_s}
    return tuple(p for p in PHASES if p in begun)
