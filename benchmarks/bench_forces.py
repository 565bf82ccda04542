"""Speed of the comfort-force model (issue 3's targets). Prints figures; asserts nothing.

* training on the bundled cohort (default settings, in-process; torch's import timed apart):
  target < 60 s on two cores;
* the population envelope of 10,000 people (100 x 100 grid), in-process: target < 2 s;
* ``liftcli model predict`` as a whole process (the shipped model, numpy only);
* ``liftcli trajectory generate`` with the model (no --forces) as a whole process.

Run: ``python benchmarks/bench_forces.py [--repeat N]``
"""

from __future__ import annotations

import argparse
import functools
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _timing
from _timing import REPO, wall

report = functools.partial(_timing.report, name_width=48, ms_width=8)


def training(repeat: int) -> None:
    start = time.perf_counter()
    import torch  # noqa: F401

    from liftcli.forces import network

    report("import torch and liftcli.forces.network", [time.perf_counter() - start], "-")
    from liftcli.forces.cohort import bundled_cohort_path, read_cohort_csv

    cohort = read_cohort_csv(bundled_cohort_path())
    times, epochs = [], 0
    for _ in range(repeat):
        start = time.perf_counter()
        model = network.train(cohort)
        times.append(time.perf_counter() - start)
        epochs = model.training["epochs_run"]
    report(f"train on the bundled cohort ({epochs} epochs, 5 members)", times, "< 60 s")


def envelope(repeat: int) -> None:
    from liftcli.forces.envelope import compute_envelope, grid
    from liftcli.forces.model import load_model
    from liftcli.robotconfig import load_robot_config

    model, robot = load_model(), load_robot_config()
    h, w = grid((1500, 1900), (40, 100), 100)
    compute_envelope(model, robot, h, w)  # warm up
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        compute_envelope(model, robot, h, w)
        times.append(time.perf_counter() - start)
    report(f"envelope of {h.size} people in-process", times, "< 2000 ms")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    liftcli = [sys.executable, "-m", "liftcli"]
    env = dict(os.environ, LIFTCLI_PROFILES=str(REPO / "profiles"))

    predict_t = wall([*liftcli, "model", "predict", "subject1"], args.repeat, env)
    report("liftcli model predict subject1 (whole process)", predict_t, "-")
    with tempfile.TemporaryDirectory() as tmp:
        # --force: each repetition replaces the last one's file (outputs are never replaced
        # without it)
        out = str(Path(tmp) / "t.csv")
        cmd = [*liftcli, "trajectory", "generate", "subject1", "--out", out, "--force"]
        gen_t = wall(cmd, args.repeat, env)
    report("liftcli trajectory generate, model forces", gen_t, "< 1000 ms")
    envelope(max(args.repeat, 5))
    training(max(1, args.repeat // 2))


if __name__ == "__main__":
    main()
