"""Speed of replay, previews and review (issue 6's targets). Prints figures; asserts nothing.

Whole processes, as a user runs them:

* ``liftcli replay`` of a 10-minute session at 100 Hz into an .rrd: target < 3 s;
* ``liftcli replay`` of a 26 s session into meshcat HTML: target < 2 s;
* also: the 26 s session into an .rrd, the 10-minute one into HTML (decimated to 6000 frames),
  ``trajectory preview --viewer rerun|meshcat --save``, ``review`` of the 10-minute session,
  ``logs list``.

The sessions are recorded first (not timed) by ``liftcli session run --robot mock --speed max``
(the mock robot and the real recorder), the 10-minute one with ``--duration 600``. Each figure
is the median of ``--repeat`` runs, with the minimum and the CPU time (user + system) of the
fastest run: on a shared machine wall time also counts the other processes.

Run: ``python benchmarks/bench_replay.py [--repeat N] [--keep DIR]``
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
LIFTCLI = [sys.executable, "-m", "liftcli"]
PLAN = [
    "demo",
    "--profiles-dir",
    str(REPO / "profiles"),
]


def run(args: list[str]) -> tuple[float, float]:
    """Wall time and CPU time (user + system) of one whole process."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    result = subprocess.run([*LIFTCLI, *args], capture_output=True, text=True, cwd=REPO)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if result.returncode != 0:
        raise SystemExit(f"failed ({result.returncode}): {' '.join(args)}\n{result.stderr}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu


def measure(name: str, args: list[str], repeat: int, target_s: float | None) -> None:
    runs = [run(args) for _ in range(repeat)]
    walls = [w for w, _ in runs]
    cpu = min(c for _, c in runs)
    median = statistics.median(walls)
    verdict = ""
    if target_s is not None:
        verdict = f"target < {target_s:g} s: {'ok' if median < target_s else 'OVER'}"
    print(
        f"{name:<52} median {median:6.2f} s  min {min(walls):6.2f} s  "
        f"cpu {cpu:5.2f} s  (n={repeat}) {verdict}"
    )


def record(out: Path, duration_s: int) -> None:
    start = time.perf_counter()
    args = ["session", "run", *PLAN, "--robot", "mock", "--speed", "max", "--quiet"]
    args += ["--duration", str(duration_s), "--out", str(out)]
    result = subprocess.run([*LIFTCLI, *args], capture_output=True, text=True, cwd=REPO)
    if not out.is_file():
        raise SystemExit(f"could not record {out}: {result.stderr}")
    size = out.stat().st_size / 1e6
    print(f"recorded {out.name}: {duration_s} s lift, {size:.1f} MB "
          f"({time.perf_counter() - start:.1f} s, not timed below)")  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--keep", type=Path, help="Keep the recordings and outputs here.")
    opts = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = opts.keep or Path(tmp_name)
        tmp.mkdir(parents=True, exist_ok=True)
        logs = tmp / "logs" / "demo"
        logs.mkdir(parents=True, exist_ok=True)
        long, short = logs / "long.mcap", logs / "short.mcap"
        for path, duration in ((long, 600), (short, 26)):
            if not path.exists():
                record(path, duration)
        print(f"python {sys.version.split()[0]}, {os.cpu_count()} cpus, load "
              f"{os.getloadavg()[0]:.2f}")  # fmt: skip
        r = opts.repeat
        measure("replay 600 s session -> .rrd", ["replay", str(long), "--viewer", "rerun",
                "--save", str(tmp / "long.rrd"), "--force"], r, 3.0)  # fmt: skip
        measure("replay 26 s session -> meshcat .html", ["replay", str(short), "--viewer",
                "meshcat", "--save", str(tmp / "short.html"), "--force"], r, 2.0)  # fmt: skip
        measure("replay 26 s session -> .rrd", ["replay", str(short), "--viewer", "rerun",
                "--save", str(tmp / "short.rrd"), "--force"], r, None)  # fmt: skip
        measure("replay 600 s session -> .html (6000 frames)", ["replay", str(long), "--viewer",
                "meshcat", "--save", str(tmp / "long.html"), "--force"], r, None)  # fmt: skip
        measure("trajectory preview --viewer rerun --save", ["trajectory", "preview", *PLAN,
                "--viewer", "rerun", "--save", str(tmp / "p.rrd"), "--force"], r, None)  # fmt: skip
        measure("trajectory preview --viewer meshcat --save", ["trajectory", "preview", *PLAN,
                "--viewer", "meshcat", "--save", str(tmp / "p.html"), "--force"],
                r, None)  # fmt: skip
        measure("review 600 s session --json", ["review", str(long), "--json"], r, None)
        measure("logs list (2 sessions)", ["logs", "list", str(tmp / "logs")], r, None)
        sizes = {p.name: p.stat().st_size / 1e6 for p in sorted(tmp.glob("*.*")) if p.is_file()}
        print("outputs: " + ", ".join(f"{n} {mb:.1f} MB" for n, mb in sizes.items()))


if __name__ == "__main__":
    main()
