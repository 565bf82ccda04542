"""Size of a session recording before and after its compaction on a clean finish (issue 11).

Prints figures; it asserts nothing. For a 15 s lift (about the shortest that the robot's
speed limits allow for the demo profile), the default 26 s lift and a 10-minute lift
against the mock robot
(``--speed max``, 100 Hz): the crash-safe file the recorder writes while the session runs
(flushed every 50 ms), then the same file compacted without the Foxglove 3-D topics and with
them (what a clean finish leaves), with the compaction's time (wall and CPU), the number of
chunks, and whether ``rerun rrd stats`` flags the ``rerun mcap convert`` of it for chunk excess.

Run: ``.venv/bin/python benchmarks/bench_recording_size.py [--long-s 600] [--no-rerun]``
"""

from __future__ import annotations

import argparse
import functools
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
RERUN = Path(sys.executable).with_name("rerun")


def crash_safe_session(out: Path, duration_s: float) -> None:
    """A mock session whose recording is left as the recorder writes it (no compaction)."""
    import liftcli.recording.writer as writer
    from liftcli.session.request import SessionRequest
    from liftcli.session.runner import run_session

    real = writer.SessionRecorder
    writer.SessionRecorder = functools.partial(real, compact=False)  # type: ignore[misc]
    try:
        result = run_session(
            SessionRequest(
                "demo",
                profiles_folder=REPO / "profiles",
                duration_s=duration_s,
                speed="max",
                out=out,
            )
        )
    finally:
        writer.SessionRecorder = real  # type: ignore[misc]
    assert result.outcome == "completed" and result.recording_ok, result


def chunks(path: Path) -> int:
    from mcap.reader import make_reader

    with path.open("rb") as fh:
        summary = make_reader(fh).get_summary()
    return len(summary.chunk_indexes) if summary else -1


def rerun_flag(path: Path, tmp: Path) -> str:
    rrd = tmp / f"{path.stem}.rrd"
    subprocess.run(
        [str(RERUN), "mcap", "convert", str(path), "-o", str(rrd)],
        capture_output=True,
        check=True,
        timeout=600,
    )
    stats = subprocess.run(
        [str(RERUN), "rrd", "stats", str(rrd)], capture_output=True, text=True, timeout=600
    )
    rrd.unlink()
    text = stats.stdout + stats.stderr
    effective = next((ln.strip() for ln in text.splitlines() if "effective:" in ln), "?")
    verdict = "FLAGGED unoptimized" if "unoptimized" in text else "not flagged"
    return f"rerun rrd stats: {verdict} ({effective})"


def measure(label: str, duration_s: float, tmp: Path, with_rerun: bool) -> None:
    from liftcli.recording.compaction import compact
    from liftcli.replay.foxglove_view import scene_from_recording

    raw = tmp / f"{label}.mcap"
    start = time.perf_counter()
    crash_safe_session(raw, duration_s)
    took = time.perf_counter() - start
    size = raw.stat().st_size
    print(f"{label} lift ({duration_s:g} s, session {took:.1f} s wall):")
    print(f"  crash-safe      {size / 1e6:8.3f} MB, {chunks(raw):6d} chunks")
    if with_rerun:
        print(f"    {rerun_flag(raw, tmp)}")
    for scene in (False, True):
        copy = tmp / f"{label}-{'scene' if scene else 'plain'}.mcap"
        shutil.copyfile(raw, copy)
        cpu0 = time.process_time()
        done = compact(copy, scene=scene_from_recording if scene else None)
        cpu = time.process_time() - cpu0
        assert done.ok, done.problem
        after = copy.stat().st_size
        what = "with 3-D topics" if scene else "compacted      "
        print(
            f"  {what} {after / 1e6:8.3f} MB, {chunks(copy):6d} chunks, "
            f"{100 * (1 - after / size):5.1f} % smaller; compaction {done.seconds:.2f} s wall, "
            f"{cpu:.2f} s CPU; {done.messages} messages ({done.scene_messages} of the scene)"
        )
        if with_rerun:
            print(f"    {rerun_flag(copy, tmp)}")
        copy.unlink()
    raw.unlink()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--long-s", type=float, default=600.0, help="the long lift (s)")
    parser.add_argument("--no-rerun", action="store_true", help="skip the rerun chunk check")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        # about the shortest lift the robot's speed limits allow for demo (14.7 s)
        measure("short", 15.0, Path(tmp), not args.no_rerun)
        measure("default", 26.0, Path(tmp), not args.no_rerun)  # the paper's (and README's) lift
        measure("long", args.long_s, Path(tmp), not args.no_rerun)


if __name__ == "__main__":
    main()
