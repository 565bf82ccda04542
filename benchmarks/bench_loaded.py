"""Lifts on a loaded machine: two CPU-bound processes beside a real-time lift (issue 10).

Prints, for each case, the outcome, the loop's jitter and overruns, and the scheduling and
memory lock the session was granted; for the faulted cases, how long after the fault the stop
was decided, against its documented bound. It asserts nothing.

* a 26 s real-time mock lift of the demo, unfaulted: must complete (no spurious stop);
* a 26 s lift over the hardware link to the emulator (a second process), unfaulted: the same;
* faulted mock lifts under the same load: chest-spike (bound: the next cycle, 10 ms),
  sensor-freeze (bound: 50 ms of stale data plus a cycle).

Run: ``.venv/bin/python benchmarks/bench_loaded.py [--burners 2] [--lift-s 26]``
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PROFILES = REPO / "profiles"
LIFTCLI = [sys.executable, "-m", "liftcli"]


def _burn() -> None:  # pragma: no cover - a busy loop in a child process
    x = 0
    while True:
        x = (x * 1103515245 + 12345) & 0xFFFFFFFF


def _summary(path: Path, fault_t_s: float | None = None, bound_s: float | None = None) -> str:
    from liftcli.recording.reader import read_info

    info = read_info(path)
    end, start = info.end, info.session
    line = (
        f"{end.get('outcome')}{' (' + end['reason'] + ')' if end.get('reason_code') else ''}; "
        f"jitter p99 {float(end['jitter_p99_ms']):.3f} ms, max {float(end['jitter_max_ms']):.3f} "
        f"ms, {end['overruns']} overruns; scheduler {start.get('scheduler')}; memory "
        f"{start.get('memory_lock')}"
    )
    if fault_t_s is not None and end.get("stopped_at_s"):
        late = float(end["stopped_at_s"]) - fault_t_s
        bound_ms = (bound_s or 0.0) * 1000
        line += f"; stop decided {late * 1000:.0f} ms after the fault (bound {bound_ms:.0f} ms)"
    return line


def _session(out: Path, *extra: str) -> int:
    cmd = [*LIFTCLI, "session", "run", "demo", "--profiles-dir", str(PROFILES), "--quiet",
           "--out", str(out), *extra]  # fmt: skip
    return subprocess.run(cmd, cwd=REPO, capture_output=True, text=True).returncode


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--burners", type=int, default=2)
    parser.add_argument("--lift-s", type=float, default=26.0)
    args = parser.parse_args()
    burners = [mp.Process(target=_burn, daemon=True) for _ in range(args.burners)]
    for b in burners:
        b.start()
    try:
        time.sleep(1.0)
        print(f"{args.burners} CPU-bound processes running; load average {os.getloadavg()[0]:.2f}")
        with tempfile.TemporaryDirectory() as tmp:
            folder = Path(tmp)
            lift = ["--robot", "mock", "--duration", f"{args.lift_s:g}"]
            code = _session(folder / "mock.mcap", *lift)
            print(f"mock lift, {args.lift_s:g} s real time: exit {code}; "
                  f"{_summary(folder / 'mock.mcap')}")  # fmt: skip
            emu = subprocess.Popen(
                [*LIFTCLI, "robot", "emulate", "--listen", "tcp://127.0.0.1:0",
                 "--profiles-dir", str(PROFILES), "--duration", f"{args.lift_s:g}"],
                cwd=REPO, stdout=subprocess.PIPE, text=True,
            )  # fmt: skip
            assert emu.stdout is not None
            first = emu.stdout.readline()
            port = first.split("tcp://127.0.0.1:")[1].split(":")[0].split()[0]
            try:
                url = f"socket://127.0.0.1:{port}"
                code = _session(folder / "link.mcap", "--robot", "link", "--port", url,
                                "--duration", f"{args.lift_s:g}")  # fmt: skip
                print(f"link lift to the emulator, {args.lift_s:g} s: exit {code}; "
                      f"{_summary(folder / 'link.mcap')}")  # fmt: skip
            finally:
                emu.terminate()
                emu.wait(timeout=10)
            for fault, t_fault, bound in (("chest-spike:400@5", 5.0, 0.010),
                                          ("sensor-freeze@5", 5.0, 0.060)):  # fmt: skip
                out = folder / f"{fault.split(':')[0].split('@')[0]}.mcap"
                code = _session(out, *lift, "--fault", fault)
                print(f"mock lift with --fault {fault}: exit {code}; "
                      f"{_summary(out, t_fault, bound)}")  # fmt: skip
    finally:
        for b in burners:
            b.terminate()


if __name__ == "__main__":
    main()
