"""Speed of the CLI's start-up and of trajectory generation (issue 2's targets).

Prints figures; it asserts nothing (speed is judged from these figures, not from unit tests).

* ``liftcli --help`` as a whole process: target <= 0.25 s and < 2.5x ``python -c "import typer"``;
  also which heavy modules it imported (must be none of torch, rerun, meshcat, scipy).
* ``liftcli trajectory generate`` as a whole process: target < 1 s.
* trajectory generation in-process (26 s lift at 100 Hz, limits checked): target < 20 ms.

Run: ``.venv/bin/python benchmarks/bench_cli.py [--repeat N]``
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import REPO, report, wall

HEAVY = ("torch", "rerun", "meshcat", "scipy", "numpy")


def heavy_modules_after_help() -> list[str]:
    probe = (
        "import contextlib, io, sys\n"
        "from liftcli.cli import main\n"
        "with contextlib.redirect_stdout(io.StringIO()):\n    main(['--help'])\n"
        f"print(','.join(m for m in {HEAVY!r} if m in sys.modules))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", probe], check=True, capture_output=True, text=True, cwd=REPO
    )
    return [m for m in out.stdout.strip().split(",") if m]


def in_process(repeat: int) -> list[float]:
    from liftcli.forces.table import read_forces_csv
    from liftcli.mechanics.trajectory import generate
    from liftcli.profiles import make_profile
    from liftcli.robotconfig import load_robot_config

    profile = make_profile("bench", 1610, 45.3)
    forces = read_forces_csv(REPO / "examples" / "forces" / "subject3.csv")
    robot = load_robot_config()
    generate(profile, forces, robot, 26.0, 100.0)  # warm up
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        generate(profile, forces, robot, 26.0, 100.0)
        times.append(time.perf_counter() - start)
    return times


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=15)
    args = parser.parse_args()
    py = sys.executable
    liftcli = [py, "-m", "liftcli"]

    typer_t = wall([py, "-c", "import typer"], args.repeat)
    help_t = wall([*liftcli, "--help"], args.repeat)
    report("python -c 'import typer'", typer_t, "baseline")
    report("liftcli --help", help_t, "<= 250 ms and < 2.5x baseline")
    ratio = statistics.median(help_t) / statistics.median(typer_t)
    print(f"{'':<44} ratio to baseline {ratio:.2f}x")
    heavy = heavy_modules_after_help()
    print(f"{'heavy modules imported by --help':<44} {', '.join(heavy) or 'none'}")

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "traj.csv"
        cmd = [
            *liftcli,
            "trajectory",
            "generate",
            "demo",
            "--forces",
            "examples/forces/subject3.csv",
            "--out",
            str(out),
            "--force",  # each repetition replaces the last one's file (never a recording)
        ]
        env = dict(os.environ, LIFTCLI_PROFILES=str(REPO / "profiles"))
        gen_t = wall(cmd, max(3, args.repeat // 2), env)
    report("liftcli trajectory generate (whole process)", gen_t, "< 1000 ms")

    inproc = in_process(max(50, args.repeat))
    report("generate in-process (26 s at 100 Hz)", inproc, "< 20 ms")


if __name__ == "__main__":
    main()
