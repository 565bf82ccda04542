#!/usr/bin/env python3
"""Generate liftcli's bundled cohort, ``liftcli/data/cohort.csv``: DERIVED, not measured.

The paper (Liu et al., Machines 10(6):441, 2022) trained its BP network on 20 subjects whose
measurements are not published. This script builds a stand-in from published facts only:

* the cohort's description (Sections 4.1-4.2): 20 adults, 4 women and 16 men, heights
  1650-1820 mm, weights 58-83 kg, split 16 train / 2 validation / 2 test;
* Table 4 and Table 5: the network's predicted comfort forces for verification Subjects 1
  (1727 mm, 64.3 kg) and 2 (1736 mm, 68.8 kg). Subject 3 (1610 mm, 45.3 kg) lies outside the
  cohort's ranges and is not used.

The law (one per posture k and force j, 20 in all) makes every force proportional to body weight:

    F_kj(G) = r_kj * G,    r_kj = mean of F_kj / G over Subjects 1 and 2

Why this law: the statics postures depend on the forces divided by body weight, not on the
forces themselves (every moment balance is homogeneous in G and in the height), so a law with
constant ratios gives every pseudo-subject the postures of the anchors' mean, which the statics
can lift (knees flexed, straightening through the lift). A law that lets the ratios drift with
weight, such as a power law through the two anchors, amplifies their small difference (4.5 kg,
9 mm) across the whole 58-83 kg range and invents heavy people whose vertical foot force a flexed
knee cannot carry. The anchors are reproduced within a few percent, not exactly (the test asks
for 10 % mean absolute error). Height does not enter: two anchors 9 mm apart cannot identify it.

Twenty pseudo-subjects cover the published ranges as a jittered 4 x 5 grid (4 heights, 5 weights;
seeded): the paper states the ranges, not how height and weight go together in its cohort, and
a cohort that covers the whole rectangle lets the extrapolation guard treat the whole published
range as seen (every point of it lies within 0.23 of the ranges from a subject; the guard's limit
is 0.25). Points on an edge stay on it, so the ranges are exactly the published ones; the others
move by up to 15 % of the grid's spacing. Sex is not a column (the paper found no effect of
gender); the four lightest of the shortest stand for the four women. Each force gets
seeded multiplicative noise (3 %, standing in for the inter-subject variation the law leaves out).
Validation and test subjects are drawn from those not at an edge of either range, so the training
split spans the ranges. The result is read back with liftcli's own loader, which refuses any row
the statics cannot use.

Usage: ``python scripts/make_cohort.py`` (rewrites the file), ``--check`` (exit 1 if the file in
the repository differs from what this script generates).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from liftcli.forces.cohort import (
    CohortSubject,
    bundled_cohort_path,
    check_trainable,
    parse_cohort_csv,
    render_cohort_csv,
)
from liftcli.mechanics.body import GRAVITY_M_S2
from liftcli.mechanics.statics import ComfortForces
from liftcli.mechanics.trajectory import build_trajectory
from liftcli.profiles import make_profile
from liftcli.robotconfig import load_robot_config

SEED = 441  # the paper's article number
N_SUBJECTS = 20
N_WOMEN = 4
HEIGHT_RANGE_MM = (1650.0, 1820.0)
WEIGHT_RANGE_KG = (58.0, 83.0)
GRID = (4, 5)  # heights x weights
JITTER = 0.15  # of the grid's spacing, for levels not on an edge
NOISE_SD = 0.03
N_VALIDATION = 2
N_TEST = 2

# Table 4 (height mm, weight kg) and Table 5 (posture rows: chest, armpit, foot x, foot y; N).
ANCHORS = {
    "Subject 1": (
        1727.0,
        64.3,
        (
            (195.60, 18.06, 34.31, 214.09),
            (214.09, 18.42, 22.50, 180.91),
            (207.81, 20.59, 20.91, 172.76),
            (228.23, 17.33, 17.79, 157.58),
            (224.28, 19.78, 14.49, 166.07),
        ),
    ),
    "Subject 2": (
        1736.0,
        68.8,
        (
            (183.99, 20.45, 32.20, 236.29),
            (206.33, 19.46, 24.51, 204.50),
            (205.52, 21.41, 23.84, 206.32),
            (223.06, 18.13, 19.66, 191.19),
            (216.74, 20.26, 11.51, 183.80),
        ),
    ),
}


def force_ratios() -> np.ndarray:
    """r_kj: the anchors' mean force per body weight (5, 4), dimensionless (N per N)."""
    ratios = [np.array(f) / (w * GRAVITY_M_S2) for _, w, f in ANCHORS.values()]
    return np.mean(ratios, axis=0)


def law_forces_n(weight_kg: np.ndarray) -> np.ndarray:
    """The law at ``weight_kg`` (shape (n,)): forces (n, 5, 4) in newtons."""
    weight_n = np.asarray(weight_kg, dtype=float)[:, None, None] * GRAVITY_M_S2
    return force_ratios() * weight_n


def _jittered(lo: float, hi: float, n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` levels from ``lo`` to ``hi``; interior ones moved by up to JITTER of the spacing."""
    levels = np.linspace(lo, hi, n)
    spacing = (hi - lo) / (n - 1)
    levels[1:-1] += rng.uniform(-JITTER, JITTER, size=n - 2) * spacing
    return levels


def pseudo_subjects(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    heights = _jittered(*HEIGHT_RANGE_MM, GRID[0], rng)
    # Each height column gets its own jitter of the weight levels.
    weights = np.concatenate([_jittered(*WEIGHT_RANGE_KG, GRID[1], rng) for _ in heights])
    return np.round(np.repeat(heights, GRID[1])), np.round(weights, 1)


def build_subjects() -> list[CohortSubject]:
    rng = np.random.default_rng(SEED)
    heights, weights = pseudo_subjects(rng)
    forces = law_forces_n(weights) * np.exp(rng.normal(0.0, NOISE_SD, size=(N_SUBJECTS, 5, 4)))
    forces = np.round(forces, 2)
    edge = (
        (heights == heights.min())
        | (heights == heights.max())
        | (weights == weights.min())
        | (weights == weights.max())
    )
    held_out = rng.choice(np.flatnonzero(~edge), size=N_VALIDATION + N_TEST, replace=False)
    split = ["train"] * N_SUBJECTS
    for rank, i in enumerate(held_out):
        split[i] = "validation" if rank < N_VALIDATION else "test"
    return [
        CohortSubject(
            f"D{i + 1:02d}",
            float(heights[i]) / 1000.0,
            float(weights[i]),
            tuple(ComfortForces(*map(float, forces[i, k])) for k in range(5)),
            split[i],
        )
        for i in range(N_SUBJECTS)
    ]


def header_comments(subjects: list[CohortSubject]) -> list[str]:
    women = ", ".join(s.subject for s in subjects[:N_WOMEN])
    return [
        "liftcli bundled cohort: DERIVED, NOT MEASURED. Generated by scripts/make_cohort.py;",
        "do not edit by hand. The raw data of the paper's 20 subjects (Liu et al., Machines",
        "10(6):441, 2022) are not published; these 20 pseudo-subjects are built from published",
        "facts only: the cohort's ranges (20 adults, 4 women, 1650-1820 mm, 58-83 kg), its",
        "16/2/2 split, and Table 5's predicted forces for Subjects 1 (1727 mm, 64.3 kg) and 2",
        "(1736 mm, 68.8 kg): each force is body weight times the two subjects' mean force per",
        f"body weight (F = r G, one r per posture and force), plus {NOISE_SD:.0%} seeded",
        f"noise (seed {SEED}). The subjects cover the published ranges as a jittered 4 x 5 grid.",
        "Subject 3 lies outside the ranges and is not used. Height does not enter the law (the",
        "anchors cannot identify it). Sex is not a column (the paper found no effect of",
        f"gender); {women} stand for the four women. Not evidence about real",
        "people: train on your own measured cohort (docs/force-model.md).",
    ]


def check_liftable(subjects: Sequence[CohortSubject]) -> None:
    """Every pseudo-subject's statics postures are plausible: the cohort stands for people the
    model can lift (a derivation that breaks this fails here, not in a user's session)."""
    robot = load_robot_config()
    for s in subjects:
        profile = make_profile(s.subject.lower(), s.height_mm, s.weight_kg)
        implausible = build_trajectory(profile, s.forces, robot).implausible
        if implausible:
            raise AssertionError(f"{s.subject}: {implausible[0].message}")


def build_cohort_text() -> str:
    subjects = build_subjects()
    text = render_cohort_csv(subjects, header_comments(subjects))
    cohort = parse_cohort_csv(text, "generated cohort")  # the loader refuses what statics can't use
    check_trainable(cohort)
    check_liftable(cohort.subjects)
    counts = {name: len(cohort.split(name)) for name in ("train", "validation", "test")}
    assert counts == {"train": 16, "validation": 2, "test": 2}, counts
    assert cohort.height_range_mm == HEIGHT_RANGE_MM, cohort.height_range_mm
    assert cohort.weight_range_kg == WEIGHT_RANGE_KG, cohort.weight_range_kg
    return text


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=bundled_cohort_path())
    parser.add_argument("--check", action="store_true", help="compare, do not write")
    args = parser.parse_args(argv)
    text = build_cohort_text()
    if args.check:
        current = args.out.read_text(encoding="utf-8") if args.out.exists() else ""
        if current != text:
            print(f"{args.out} differs from what scripts/make_cohort.py generates", file=sys.stderr)
            return 1
        print(f"{args.out} is up to date")
        return 0
    args.out.write_text(text, encoding="utf-8")
    print(f"wrote {args.out} ({N_SUBJECTS} subjects, {N_SUBJECTS * 5} rows)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
