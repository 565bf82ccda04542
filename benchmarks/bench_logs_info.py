"""Speed of ``liftcli logs info`` on a complete 10-minute recording against reading the same
file's summary with the ``mcap`` library (issue 11 point 6: within 3x). Prints; asserts nothing.

The recording is made first (not timed) by ``liftcli session run demo --robot mock --duration
600 --speed max --quiet`` into a temporary logs folder. Then, each ``--repeat`` times:

* ``liftcli logs info FILE``, a whole process as a user runs it;
* the ``mcap`` library's summary read, a whole process too (``make_reader(f).get_summary()``
  and the metadata records, which is what ``logs info`` shows), so both pay for Python's start;
* the same two in one process, after a first warm-up call: :func:`read_info` against
  ``get_summary()`` + ``iter_metadata()``, without the start-up and import cost.

``logs info`` also shows the session's events: it decompresses the chunks that hold ``/events``
(found through the chunk indexes), and nothing else. With small flushed chunks that is a few KB;
in a file re-chunked into large chunks it is every large chunk an event fell in, unless the
writer keeps the events in a chunk of their own.

Each figure is the median of the runs; the ratios are ``logs info`` over ``mcap``. The two
processes take turns, so that a busy moment of a shared machine falls on both; compare the
ratios, not the seconds.

Both run with Python's bytecode cache on (in a temporary ``PYTHONPYCACHEPREFIX``), after one
untimed run each: an installed liftcli has its modules compiled, as ``mcap`` has. Without it
(``PYTHONDONTWRITEBYTECODE=1``, as on some CI machines) every run of liftcli compiles its own
modules again, about 60 ms that a user never pays.

Run: ``python benchmarks/bench_logs_info.py [--repeat N] [--keep DIR]``
"""

from __future__ import annotations

import argparse
import atexit
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
# the console script a user runs (``.venv/bin/liftcli``), or the module where it is not installed
SCRIPT = Path(sys.executable).with_name("liftcli")
LIFTCLI = [str(SCRIPT)] if SCRIPT.exists() else [sys.executable, "-m", "liftcli"]
MCAP_SUMMARY = (
    "import sys\n"
    "from mcap.reader import make_reader\n"
    "with open(sys.argv[1], 'rb') as f:\n"
    "    r = make_reader(f)\n"
    "    s = r.get_summary()\n"
    "    meta = list(r.iter_metadata())\n"
    "print(s.statistics.message_count, len(meta))\n"
)


PYCACHE = tempfile.mkdtemp(prefix="bench-logs-info-pyc-")
atexit.register(shutil.rmtree, PYCACHE, True)


def env() -> dict[str, str]:
    out = {**os.environ, "PYTHONPATH": str(REPO), "PYTHONPYCACHEPREFIX": PYCACHE}
    out.pop("PYTHONDONTWRITEBYTECODE", None)
    return out


def record(logs: Path) -> Path:
    start = time.perf_counter()
    args = ["session", "run", "demo", "--profiles-dir", str(REPO / "profiles"), "--robot",
            "mock", "--duration", "600", "--speed", "max", "--quiet"]  # fmt: skip
    logs.mkdir(parents=True, exist_ok=True)
    # into ``logs/`` of a temporary working folder: the default place of a session's recording
    done = subprocess.run(
        [*LIFTCLI, *args], capture_output=True, text=True, cwd=logs.parent, env=env()
    )
    found = sorted(logs.rglob("*.mcap"))
    if done.returncode != 0 or not found:
        raise SystemExit(f"could not record ({done.returncode}): {done.stderr}")
    size = found[0].stat().st_size / 1e6
    print(f"recorded {found[0].name}: 600 s lift, {size:.1f} MB "
          f"({time.perf_counter() - start:.1f} s, not timed)")  # fmt: skip
    return found[0]


def processes(cmds: list[list[str]], repeat: int) -> list[float]:
    """The median wall time of each command as a whole process, the commands taking turns."""
    times: list[list[float]] = [[] for _ in cmds]
    for n in range(repeat + 1):
        for cmd, got in zip(cmds, times, strict=True):
            start = time.perf_counter()
            subprocess.run(cmd, check=True, capture_output=True, cwd=REPO, env=env())
            if n:  # the first round compiles and caches: not timed
                got.append(time.perf_counter() - start)
    return [statistics.median(t) for t in times]


def in_process(path: Path, repeat: int) -> tuple[float, float]:
    from mcap.reader import make_reader

    from liftcli.recording.reader import read_info

    def mcap_summary() -> None:
        with path.open("rb") as f:
            r = make_reader(f)
            r.get_summary()
            list(r.iter_metadata())

    out = []
    for fn in (lambda: read_info(path), mcap_summary):
        fn()  # warm: imports and the OS's file cache
        times = []
        for _ in range(repeat):
            start = time.perf_counter()
            fn()
            times.append(time.perf_counter() - start)
        out.append(statistics.median(times))
    return out[0], out[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=15)
    parser.add_argument("--keep", type=Path, help="record into this folder and keep it")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        logs = (args.keep or Path(tmp)) / "logs"
        path = record(logs)
        from liftcli.recording.reader import read_info

        info = read_info(path)
        print(f"logs info reads it from the {'summary' if info.from_summary else 'scan'}; "
              f"{sum(info.counts.values())} messages")  # fmt: skip
        ours, theirs = processes(
            [
                [*LIFTCLI, "logs", "info", str(path)],
                [sys.executable, "-c", MCAP_SUMMARY, str(path)],
            ],
            args.repeat,
        )
        print(f"{'liftcli logs info (process)':<40} median {ours * 1000:7.1f} ms")
        print(f"{'mcap summary read (process)':<40} median {theirs * 1000:7.1f} ms")
        print(f"{'ratio (process)':<40} {ours / theirs:.2f}x (target <= 3x)")
        ours, theirs = in_process(path, args.repeat)
        print(f"{'read_info (in process)':<40} median {ours * 1000:7.1f} ms")
        print(f"{'mcap summary read (in process)':<40} median {theirs * 1000:7.1f} ms")
        print(f"{'ratio (in process)':<40} {ours / theirs:.2f}x")


if __name__ == "__main__":
    main()
