"""The suite's time by mark, and the tests whose mark their CPU time disagrees with (issue 22,
point 5). Prints figures; asserts nothing.

Runs pytest (README's test command unless told: the whole suite on three workers; ``--quick``:
the quick loop, ``-m "not slow"`` on pyproject's two) with ``_markcpu`` charging each test its
CPU and wall seconds, fixtures included. Then, for the quick tests, the tests marked ``slow`` by
hand, ``realtime`` and ``subprocess`` (the last two are ``slow`` as well, by conftest): how many,
their CPU and their wall seconds summed; and every test on the wrong side of ``--threshold``
(pyproject's rule for ``slow``: over 0.3 s of CPU in the test's own process):

* a quick test over it (it belongs in ``slow``), and
* a test marked ``slow`` by hand under a tenth of it (it may belong in the quick loop). A module's
  or session's fixture is charged to whichever of its tests runs first on a worker, so a test
  near the line can fall on either side from run to run; these are leads, not verdicts.

Run: ``.venv/bin/python benchmarks/bench_marks.py [--quick] [--threshold 0.3] [--rows F] [-- ARGS]``
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def kind(marks: list[str]) -> str:
    for name in ("subprocess", "realtime", "slow"):
        if name in marks:
            return name
    return "quick"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help='the quick loop, -m "not slow"')
    parser.add_argument("--threshold", type=float, default=0.3, help="slow's CPU line, s")
    parser.add_argument("--rows", type=Path, help="also write each test's figures here (JSONL)")
    parser.add_argument("pytest_args", nargs="*", help="instead of the default selection")
    args = parser.parse_args()
    selection = args.pytest_args or (["-m", "not slow"] if args.quick else ["-n", "3"])
    with tempfile.TemporaryDirectory(prefix="liftcli-marks-") as rows_dir:
        env = {
            **os.environ,
            "LIFTCLI_MARKCPU_DIR": rows_dir,
            "PYTHONPATH": os.pathsep.join(
                p for p in (str(REPO / "benchmarks"), os.environ.get("PYTHONPATH")) if p
            ),
        }
        cmd = [sys.executable, "-m", "pytest", "-q", "-p", "_markcpu", *selection]
        started = time.perf_counter()
        done = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True)
        took = time.perf_counter() - started
        rows = [
            json.loads(line)
            for path in sorted(Path(rows_dir).glob("rows-*.jsonl"))
            for line in path.read_text(encoding="utf-8").splitlines()
        ]
    if args.rows:
        args.rows.write_text("".join(json.dumps(r) + "\n" for r in rows), encoding="utf-8")
    summary = done.stdout.strip().splitlines()[-1] if done.stdout.strip() else "(no output)"
    print(f"pytest {' '.join(selection)}: {took:.1f} s wall, exit {done.returncode}: {summary}")
    print(f"{'mark':<11} {'tests':>6} {'CPU s':>8} {'wall s':>8}  (each test's, summed; a test")
    print("            that starts a process and waits for the clock counts as subprocess)")
    for name in ("quick", "slow", "realtime", "subprocess"):
        group = [r for r in rows if kind(r["marks"]) == name]
        cpu = sum(r["cpu_s"] for r in group)
        wall = sum(r["wall_s"] for r in group)
        print(f"{name:<11} {len(group):>6} {cpu:>8.1f} {wall:>8.1f}")
    over = sorted(
        (r for r in rows if kind(r["marks"]) == "quick" and r["cpu_s"] > args.threshold),
        key=lambda r: -r["cpu_s"],
    )
    under = sorted(
        (r for r in rows if kind(r["marks"]) == "slow" and r["cpu_s"] < args.threshold / 10),
        key=lambda r: r["cpu_s"],
    )
    print(f"quick tests over {args.threshold:g} s of CPU: {len(over)}")
    for r in over:
        print(f"  {r['cpu_s']:6.2f} s  {r['id']}")
    print(f"tests marked slow by hand under {args.threshold / 10:g} s of CPU: {len(under)}")
    for r in under:
        print(f"  {r['cpu_s']:6.3f} s  {r['id']}")
    if done.returncode not in (0, 5):
        print(done.stdout[-3000:], done.stderr[-2000:], sep="\n")


if __name__ == "__main__":
    main()
