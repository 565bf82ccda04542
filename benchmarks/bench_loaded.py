"""Lifts on a loaded machine: two CPU-bound processes beside a real-time lift (issue 10).

Prints, for each case, the outcome, the loop's jitter and overruns, and the scheduling and
memory lock the session was granted; for the faulted cases, how long after the fault the stop
was decided, against its documented bound. It asserts nothing.

* a 26 s real-time mock lift of the demo, unfaulted: must complete (no spurious stop);
* a 26 s lift over the hardware link to the emulator (a second process), unfaulted: the same;
* faulted mock lifts under the same load: chest-spike (bound: the next cycle, 10 ms),
  sensor-freeze (bound: 50 ms of stale data plus a cycle).

``--transfers N`` (issue 20, point 5) runs instead N whole real-time transfers over the link under
the same load: the emulator in its own process, then per transfer ``session run --robot link
--yes`` (approach, go given in advance, lift), ``session run --robot link --yes --lower`` (the
approach to the saddle, the lowering), and ``robot check`` on the same emulator. A transfer
passes when all three exit 0: the lift completed, the lowering was not refused for a fault the
lift left latched, and the robot after it reports no fault. Each failure prints its commands'
last lines.

Run: ``.venv/bin/python benchmarks/bench_loaded.py [--burners 2] [--lift-s 26] [--transfers N]``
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
    return _session_run(out, *extra).returncode


def _session_run(out: Path, *extra: str) -> subprocess.CompletedProcess[str]:
    cmd = [*LIFTCLI, "session", "run", "demo", "--profiles-dir", str(PROFILES), "--quiet",
           "--out", str(out), *extra]  # fmt: skip
    return subprocess.run(cmd, cwd=REPO, capture_output=True, text=True)


def _emulator(lift_s: float) -> tuple[subprocess.Popen[str], str]:
    """``robot emulate`` on a free loopback port, in its own process; (it, the host's URL). It
    needs no profile: it simulates each session's PLAN (``lift_s`` is the sessions' own)."""
    emu = subprocess.Popen(
        [*LIFTCLI, "robot", "emulate", "--listen", "tcp://127.0.0.1:0"],
        cwd=REPO, stdout=subprocess.PIPE, text=True,
    )  # fmt: skip
    assert emu.stdout is not None
    first = emu.stdout.readline()
    port = first.split("tcp://127.0.0.1:")[1].split(":")[0].split()[0]
    return emu, f"socket://127.0.0.1:{port}"


def _last(p: subprocess.CompletedProcess[str]) -> str:
    text = (p.stderr.strip() or p.stdout.strip()).splitlines()
    return text[-1] if text else ""


def _transfers(n: int, lift_s: float, folder: Path) -> None:
    emu, url = _emulator(lift_s)
    passed = 0
    try:
        for k in range(1, n + 1):
            began = time.perf_counter()
            link = ["--robot", "link", "--port", url, "--duration", f"{lift_s:g}", "--yes"]
            lift = _session_run(folder / f"lift-{k}.mcap", *link)
            lower = _session_run(folder / f"lower-{k}.mcap", *link, "--lower")
            check = subprocess.run(
                [*LIFTCLI, "robot", "check", "--port", url],
                cwd=REPO, capture_output=True, text=True,
            )  # fmt: skip
            ok = lift.returncode == lower.returncode == check.returncode == 0
            passed += ok
            took = time.perf_counter() - began
            print(f"transfer {k}: lift exit {lift.returncode}, lowering exit "
                  f"{lower.returncode}, check exit {check.returncode} ({took:.0f} s)"
                  f"{'' if ok else ' FAILURE'}", flush=True)  # fmt: skip
            if lift.returncode == 0:
                print(f"  lift: {_summary(folder / f'lift-{k}.mcap')}", flush=True)
            if lower.returncode == 0:
                print(f"  lowering: {_summary(folder / f'lower-{k}.mcap')}", flush=True)
            for name, p in (("lift", lift), ("lowering", lower), ("check", check)):
                if p.returncode != 0:
                    print(f"  {name}: {_last(p)}", flush=True)
    finally:
        emu.terminate()
        emu.wait(timeout=10)
    print(f"{passed} of {n} transfers passed (lift, lowering, no fault latched)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--burners", type=int, default=2)
    parser.add_argument("--lift-s", type=float, default=26.0)
    parser.add_argument("--transfers", type=int, default=0, help="N whole link transfers")
    args = parser.parse_args()
    burners = [mp.Process(target=_burn, daemon=True) for _ in range(args.burners)]
    for b in burners:
        b.start()
    try:
        time.sleep(1.0)
        print(f"{args.burners} CPU-bound processes running; load average {os.getloadavg()[0]:.2f}")
        with tempfile.TemporaryDirectory() as tmp:
            folder = Path(tmp)
            if args.transfers:
                _transfers(args.transfers, args.lift_s, folder)
                return
            lift = ["--robot", "mock", "--duration", f"{args.lift_s:g}"]
            code = _session(folder / "mock.mcap", *lift)
            print(f"mock lift, {args.lift_s:g} s real time: exit {code}; "
                  f"{_summary(folder / 'mock.mcap')}")  # fmt: skip
            emu, url = _emulator(args.lift_s)
            try:
                code = _session(folder / "link.mcap", "--robot", "link", "--port", url,
                                "--duration", f"{args.lift_s:g}", "--yes")  # fmt: skip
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
