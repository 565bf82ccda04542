"""Timing helpers shared by the benchmark scripts (imported by path: they run as scripts)."""

from __future__ import annotations

import statistics
import subprocess
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def wall(cmd: list[str], repeat: int, env: dict[str, str] | None = None) -> list[float]:
    """Wall-clock seconds of ``repeat`` whole-process runs of ``cmd`` from the repository."""
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        subprocess.run(cmd, check=True, capture_output=True, cwd=REPO, env=env)
        times.append(time.perf_counter() - start)
    return times


def report(
    name: str, times: list[float], target: str, *, name_width: int = 44, ms_width: int = 7
) -> None:
    """One line: median and minimum in milliseconds, the count and the target."""
    print(
        f"{name:<{name_width}} median {statistics.median(times) * 1000:{ms_width}.1f} ms  "
        f"min {min(times) * 1000:{ms_width}.1f} ms  (n={len(times)}; target {target})"
    )
