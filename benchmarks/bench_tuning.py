"""How fast personal tuning converges (issue 19, points 3 and 4). Prints figures; asserts nothing.

**Tuning** (point 3). ``--people`` simulated care-receivers (``liftcli.comfort.simulated``), their
heights and weights drawn uniformly over the force model's training range (what ``liftcli model
info --json`` gives), each with comfortable chest and armpit forces off the model's by their own
factor per phase, within +-25 %. Each round is a real mock session
(``liftcli.session.runner.run_session``, the mock robot at ``--speed max``, the paper's 26 s lift
at ``--rate`` Hz: 50 unless told, half the default, to halve the time; the phases' mean forces,
all the person reads, differ by under 0.5 % between the two rates), then the person's rating
(``ComfortLog.rate``), then ``propose`` and ``accept``, until a lift is rated right everywhere
(at most ``--max-lifts``; a person not there by then counts as not converged). Printed: lifts
until a lift is right everywhere (median, 95th percentile, worst); the paper's Table 7 deviation
of each lift's planned forces from the person's comfortable ones (mean |planned - comfortable| /
comfortable over the five keyframes, chest and armpit, averaged over the people; a person
already comfortable keeps their forces); refused proposals and stopped sessions (targets: 0);
the wall time. Target: median <= 4 lifts, p95 <= 8.

**The clinic's model** (point 4, ``--retrain``). A population that wants 15 % less chest force
than the bundled cohort (plus each person's own +-10 % per phase, chest and armpit) is tuned from
the shipped model; the model is retrained on the bundled cohort with their tuned forces
(``liftcli model train COHORT.csv --tuned PROFILES_DIR --out DIR``, torch needed); new people of
the same population are then tuned twice, from the shipped model and from the retrained one.
Printed: their first lift's deviation and their lifts to comfort, before and after.

Run: ``.venv/bin/python benchmarks/bench_tuning.py [--people N] [--seed S] [--retrain]``
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from liftcli.comfort.simulated import Feels, TuningRun

REPO = Path(__file__).resolve().parents[1]
BY = "bench_tuning"
RETRAIN_SHIFT = {"chest": -0.15}  # the clinic's population: 15 % less chest force
RETRAIN_SPREAD = 0.10
NOISY = (0.10, 0.20)  # wrong, unnamed: the noisier answerers, printed beside the default ones


@dataclass(frozen=True)
class Job:
    index: int
    height_mm: float
    weight_kg: float
    seed: int
    folder: str  # the run's scratch folder (profiles and logs under it)
    spread: float
    shift: Mapping[str, float]
    max_lifts: int
    rate_hz: float
    model_path: str | None
    tag: str  # keeps the profile ids of the runs in one folder apart
    feels: str = "measured"  # what the people compare: "measured" or "plan"
    habits: tuple[float, float, float] = (0.06, 0.05, 0.10)  # band, wrong, unnamed


def training_range(
    model_path: Path | None = None,
) -> tuple[tuple[float, float], tuple[float, float]]:
    """Height (mm) and weight (kg) ranges, from ``liftcli model info --json``."""
    cmd = [sys.executable, "-m", "liftcli", "model", "info", "--json"]
    if model_path is not None:
        cmd += ["--model", str(model_path)]
    out = subprocess.run(cmd, check=True, capture_output=True, text=True, cwd=REPO).stdout
    cohort = json.loads(out)["cohort"]
    h, w = cohort["height_range_mm"], cohort["weight_range_kg"]
    return (float(h[0]), float(h[1])), (float(w[0]), float(w[1]))


def jobs_for(
    n: int,
    seed: int,
    folder: Path,
    *,
    spread: float,
    shift: Mapping[str, float],
    max_lifts: int,
    rate_hz: float,
    tag: str,
    model_path: Path | None = None,
    feels: str = "measured",
    habits: tuple[float, float, float] = (0.06, 0.05, 0.10),
) -> list[Job]:
    (h0, h1), (w0, w1) = training_range()
    rng = np.random.default_rng(seed)
    heights = rng.uniform(h0, h1, n).round()
    weights = rng.uniform(w0, w1, n).round(1)
    return [
        Job(
            i,
            float(heights[i]),
            float(weights[i]),
            seed * 100_003 + i,
            str(folder),
            spread,
            dict(shift),
            max_lifts,
            rate_hz,
            None if model_path is None else str(model_path),
            tag,
            feels,
            habits,
        )
        for i in range(n)
    ]


def run_one(job: Job) -> TuningRun:
    from liftcli.comfort.simulated import Habits, make_person, tune_person
    from liftcli.profiles import make_profile, save_profile

    folder = Path(job.folder)
    profiles, logs = folder / "profiles", folder / "logs"
    profile = make_profile(f"{job.tag}{job.index:04d}", job.height_mm, job.weight_kg)
    save_profile(profile, profiles)
    feels: Feels = "plan" if job.feels == "plan" else "measured"
    person = make_person(
        profile, job.seed, spread=job.spread, shift=job.shift, feels=feels,
        habits=Habits(*job.habits),
    )  # fmt: skip
    model = None if job.model_path is None else Path(job.model_path)
    return tune_person(
        person, profiles, logs, max_lifts=job.max_lifts, rate_hz=job.rate_hz, model_path=model
    )


def run_all(jobs: Sequence[Job], workers: int) -> list[TuningRun]:
    for sub in ("profiles", "logs"):
        (Path(jobs[0].folder) / sub).mkdir(parents=True, exist_ok=True)
    if workers <= 1:
        return [run_one(j) for j in jobs]
    with multiprocessing.get_context("spawn").Pool(workers) as pool:
        return list(pool.imap(run_one, jobs, chunksize=1))


def percentile(values: Sequence[float], q: float) -> float:
    return float(np.percentile(np.asarray(values, dtype=float), q, method="higher"))


def lifts_line(runs: Sequence[TuningRun], cap: int) -> str:
    done = [r.lifts_to_comfort for r in runs if r.lifts_to_comfort is not None]
    left = len(runs) - len(done)
    # A person not converged within the cap counts as cap + 1 lifts: the percentiles stay
    # honest about them instead of dropping them.
    counted = [float(d) for d in done] + [float(cap + 1)] * left
    worst = f"{max(done)}" if not left else f"> {cap} ({left} not converged)"
    return (
        f"median {statistics.median(counted):g}, p95 {percentile(counted, 95):g}, worst {worst}"
        f" (n={len(runs)}; target median <= 4, p95 <= 8)"
    )


def deviation_rows(runs: Sequence[TuningRun], upto: int) -> list[str]:
    rows = []
    for lift in range(upto):
        chest, armpit, kf_chest, kf_armpit, still = [], [], [], [], 0
        for r in runs:
            d = r.deviation[min(lift, len(r.deviation) - 1)]  # comfortable: their forces stay
            k = r.keyframe_deviation[min(lift, len(r.keyframe_deviation) - 1)]
            chest.append(d[0])
            armpit.append(d[1])
            kf_chest.append(k[0])
            kf_armpit.append(k[1])
            still += r.lifts_to_comfort is None or r.lifts_to_comfort > lift + 1
        rows.append(
            f"  lift {lift + 1:2d}: felt chest {100 * np.mean(chest):5.1f} %  armpit "
            f"{100 * np.mean(armpit):5.1f} %  (max {100 * max(chest):5.1f} / "
            f"{100 * max(armpit):5.1f} %)   keyframes chest {100 * np.mean(kf_chest):5.1f} %  "
            f"armpit {100 * np.mean(kf_armpit):5.1f} %   {still} not yet right everywhere"
        )
    return rows


def print_tuning(runs: Sequence[TuningRun], cap: int) -> None:
    print(f"lifts until a lift is rated right everywhere: {lifts_line(runs, cap)}")
    longest = max(len(r.deviation) for r in runs)
    print(
        "Table 7 deviation from the comfortable forces, mean over the people: felt (the mean "
        "|felt / comfortable - 1| over the four phases, what they compare) and keyframes (the "
        "plan's five keyframe forces against the comfortable ones, each phase's factor "
        "averaged onto its keyframes):"
    )
    for row in deviation_rows(runs, min(longest, 10)):
        print(row)
    refused = sum(r.refused for r in runs)
    stopped = sum(r.stopped for r in runs)
    held = sum(r.held_back for r in runs)
    unchanged = sum(r.unchanged for r in runs)
    lifts = sum(len(r.deviation) for r in runs)
    print(
        f"refused proposals: {refused}; stopped sessions: {stopped} (targets 0); "
        f"{lifts} sessions in all; steps the verdict held back to a smaller one: {held}; "
        f"proposals that changed nothing: {unchanged}"
    )
    for r in runs:
        for p in r.problems:
            print(f"  {r.profile_id}: {p}")


def retrain(args: argparse.Namespace, root: Path, workers: int) -> None:
    print(
        f"\nthe clinic's model: a population wanting {-RETRAIN_SHIFT['chest']:.0%} less chest "
        f"force (each person +-{RETRAIN_SPREAD:.0%} per phase around it)"
    )
    common = {
        "spread": RETRAIN_SPREAD,
        "shift": RETRAIN_SHIFT,
        "max_lifts": args.max_lifts,
        "rate_hz": args.rate,
        "feels": args.feels,
        "habits": (args.band, args.wrong, args.unnamed),
    }
    start = time.perf_counter()
    clinic = root / "clinic"
    tuned = run_all(
        jobs_for(args.clinic_people, args.seed + 1, clinic, tag="clinic", **common), workers
    )
    print(
        f"  {len(tuned)} clinic people tuned from the shipped model: "
        f"{lifts_line(tuned, args.max_lifts)} [{time.perf_counter() - start:.0f} s]"
    )
    model_dir = root / "retrained"
    cmd = [
        sys.executable,
        "-m",
        "liftcli",
        "model",
        "train",
        str(REPO / "liftcli" / "data" / "cohort.csv"),
        "--tuned",
        str(clinic / "profiles"),
        "--out",
        str(model_dir),
    ]
    start = time.perf_counter()
    done = subprocess.run(cmd, capture_output=True, text=True, cwd=REPO)
    if done.returncode != 0:
        raise SystemExit(
            "bench_tuning: retraining failed (liftcli model train COHORT.csv --tuned DIR --out "
            f"DIR, exit {done.returncode}): {done.stderr.strip() or done.stdout.strip()}"
        )
    print(f"  retrained with their tuned forces [{time.perf_counter() - start:.0f} s]")
    model_path = model_dir / "model.json"
    new = {"before": root / "new-before", "after": root / "new-after"}
    results = {}
    for name, folder in new.items():
        start = time.perf_counter()
        results[name] = run_all(
            jobs_for(
                args.new_people,
                args.seed + 2,  # the same new people both times
                folder,
                tag="new",
                model_path=None if name == "before" else model_path,
                **common,
            ),
            workers,
        )
        print(f"  [{name}: {time.perf_counter() - start:.0f} s]")
    for name, label in (("before", "shipped model"), ("after", "retrained model")):
        runs = results[name]
        chest = 100 * np.mean([r.deviation[0][0] for r in runs])
        armpit = 100 * np.mean([r.deviation[0][1] for r in runs])
        print(
            f"  {len(runs)} new people from the {label:<15}: first lift's deviation chest "
            f"{chest:5.1f} %, armpit {armpit:5.1f} %; lifts to comfort "
            f"{lifts_line(runs, args.max_lifts)}"
        )
        refused = sum(r.refused for r in runs)
        stopped = sum(r.stopped for r in runs)
        print(f"    refused proposals: {refused}; stopped sessions: {stopped}")


def tune_population(
    args: argparse.Namespace,
    folder: Path,
    people: int,
    habits: tuple[float, float, float],
    tag: str,
) -> None:
    (h0, h1), (w0, w1) = training_range()
    band, wrong, unnamed = habits
    print(
        f"{people} simulated people over the training range {h0:.0f}-{h1:.0f} mm, "
        f"{w0:g}-{w1:g} kg; comfort +-25 % per part and phase; indifference band {band:.0%}, "
        f"{wrong:.0%} of named phases named the wrong way, {unnamed:.0%} of phases off left "
        f"unnamed; sessions on the mock at --speed max, 26 s at {args.rate:g} Hz; they compare "
        f"the {args.feels} forces; {args.workers} workers"
    )
    start = time.perf_counter()
    runs = run_all(
        jobs_for(
            people,
            args.seed,
            folder,
            spread=0.25,
            shift={},
            max_lifts=args.max_lifts,
            rate_hz=args.rate,
            tag=tag,
            feels=args.feels,
            habits=habits,
        ),
        args.workers,
    )
    print_tuning(runs, args.max_lifts)
    print(f"[{time.perf_counter() - start:.0f} s]")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--people", type=int, default=200)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--max-lifts", type=int, default=20)
    parser.add_argument("--rate", type=float, default=50.0, help="the sessions' rate (Hz)")
    parser.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1))
    parser.add_argument(
        "--feels",
        choices=("measured", "plan"),
        default="measured",
        help="what the people compare with their comfort: the recording's measured forces "
        "per phase (default) or the plan's keyframe forces",
    )
    parser.add_argument("--band", type=float, default=0.06, help="their indifference band")
    parser.add_argument("--wrong", type=float, default=0.05, help="named the wrong way round")
    parser.add_argument("--unnamed", type=float, default=0.10, help="phases off left unnamed")
    parser.add_argument(
        "--noisy-people",
        type=int,
        default=100,
        # argparse formats help with %: the percentages' signs are doubled
        help=f"also tune this many people who answer worse ({NOISY[0] * 100:.0f}%% wrong, "
        f"{NOISY[1] * 100:.0f}%% unnamed); 0: not",
    )
    parser.add_argument("--retrain", action="store_true", help="also point 4's benchmark")
    parser.add_argument("--clinic-people", type=int, default=60)
    parser.add_argument("--new-people", type=int, default=40)
    parser.add_argument("--skip-tuning", action="store_true", help="only --retrain's part")
    args = parser.parse_args()
    wall = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="bench-tuning-") as tmp:
        root = Path(tmp)
        if not args.skip_tuning:
            habits = (args.band, args.wrong, args.unnamed)
            tune_population(args, root / "tuning", args.people, habits, "sim")
            if args.noisy_people:
                print()
                noisy = (args.band, NOISY[0], NOISY[1])
                tune_population(args, root / "noisy", args.noisy_people, noisy, "noisy")
            print(f"wall time: {time.perf_counter() - wall:.0f} s")
        if args.retrain:
            retrain(args, root, args.workers)
            print(f"wall time in all: {time.perf_counter() - wall:.0f} s")


if __name__ == "__main__":
    main()
