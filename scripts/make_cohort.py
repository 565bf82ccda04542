#!/usr/bin/env python3
"""Generate liftcli's bundled cohort, ``liftcli/data/cohort.csv``: DERIVED, not measured.

The paper (Liu et al., Machines 10(6):441, 2022) trained its BP network on 20 subjects whose
measurements are not published. This script builds a stand-in from published facts only:

* the cohort's description (Sections 4.1-4.2): 20 adults, 4 women and 16 men, heights
  1650-1820 mm, weights 58-83 kg, split 16 train / 2 validation / 2 test;
* Table 4 and Table 5: the network's predicted comfort forces for verification Subjects 1
  (1727 mm, 64.3 kg) and 2 (1736 mm, 68.8 kg). Subject 3 (1610 mm, 45.3 kg) lies outside the
  cohort's ranges and is not used.

The law (one per posture k and force j, 20 in all) passes exactly through both anchors:

    F_kj(G) = F_kj(Subject 1) * (G / 64.3 kg) ** p_kj,
    p_kj = ln(F_kj(Subject 2) / F_kj(Subject 1)) / ln(68.8 / 64.3)

Why weight alone: two anchors fix two parameters per output, and they differ by 4.5 kg but only
9 mm, so they say how the forces change with weight and nothing about height. A height term
fitted to them (e.g. F = G (a + b h)) would need slopes that turn chest forces negative inside the
cohort's height range. The statics agree with leaving height out: the link and holder angles
depend on the forces divided by body weight, not on height, which only scales the segment lengths.
A power law keeps every force positive over the whole range.

Twenty pseudo-subjects are spread over the ranges (seeded): heights stratified over 1650-1820 mm
(the four shortest strata stand for the four women), weights from a body-mass index drawn in
19.5-25.5 kg/m^2 and rescaled so the lightest is 58 kg and the heaviest 83 kg. Each force gets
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
from pathlib import Path

import numpy as np

from liftcli.forces.cohort import (
    CohortSubject,
    bundled_cohort_path,
    check_trainable,
    parse_cohort_csv,
    render_cohort_csv,
)
from liftcli.statics import ComfortForces

SEED = 441  # the paper's article number
N_SUBJECTS = 20
N_WOMEN = 4
HEIGHT_RANGE_MM = (1650.0, 1820.0)
WEIGHT_RANGE_KG = (58.0, 83.0)
BMI_RANGE_KG_M2 = (19.5, 25.5)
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


def law_forces_n(weight_kg: np.ndarray) -> np.ndarray:
    """The anchor law at ``weight_kg`` (shape (n,)): forces (n, 5, 4) in newtons."""
    _, w1, f1 = ANCHORS["Subject 1"]
    _, w2, f2 = ANCHORS["Subject 2"]
    a1, a2 = np.array(f1), np.array(f2)
    exponent = np.log(a2 / a1) / np.log(w2 / w1)
    return a1 * (np.asarray(weight_kg, dtype=float)[:, None, None] / w1) ** exponent


def pseudo_subjects(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    lo_h, hi_h = HEIGHT_RANGE_MM
    strata = (np.arange(N_SUBJECTS) + rng.uniform(size=N_SUBJECTS)) / N_SUBJECTS
    heights = np.round(lo_h + (hi_h - lo_h) * strata)
    heights[0], heights[-1] = lo_h, hi_h  # the published range is the cohort's own
    bmi = rng.uniform(*BMI_RANGE_KG_M2, size=N_SUBJECTS)
    raw = bmi * (heights / 1000.0) ** 2
    lo_w, hi_w = WEIGHT_RANGE_KG
    weights = np.round(lo_w + (raw - raw.min()) * (hi_w - lo_w) / (raw.max() - raw.min()), 1)
    return heights, weights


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
        "(1736 mm, 68.8 kg), through which a power law in body weight passes exactly",
        f"(F = F_S1 (G / 64.3 kg)^p, one p per posture and force), plus {NOISE_SD:.0%} seeded",
        f"noise (seed {SEED}). Subject 3 lies outside the ranges and is not used. Height does",
        "not enter the law (the anchors cannot identify it). Sex is not a column (the paper found",
        f"no effect of gender); {women} stand for the four women. Not evidence about real",
        "people: train on your own measured cohort (docs/force-model.md).",
    ]


def build_cohort_text() -> str:
    subjects = build_subjects()
    text = render_cohort_csv(subjects, header_comments(subjects))
    cohort = parse_cohort_csv(text, "generated cohort")  # the loader refuses what statics can't use
    check_trainable(cohort)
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
