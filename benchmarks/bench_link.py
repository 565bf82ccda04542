"""Speed of the hardware link over loopback TCP (issue 5's targets).

Prints figures; it asserts nothing (speed is judged from these figures, not from unit tests).

The emulator runs as its own process (``liftcli robot emulate``), as it would in use; this
process drives it the way a session does: every cycle, on a sleep-then-spin clock, one
``read_state`` (a HEARTBEAT and its STATE) and one ``command`` (a SETPOINT and its STATE) of
the demo lift.

* at 100 Hz: the round trip's p99 (write a frame -> decode its answer): target < 2 ms;
* at 500 Hz: sustained without frame loss (every frame answered, none corrupt, every cycle a
  fresh sample, the link healthy throughout): target yes. Loop overruns (a cycle that ended
  after the next one's deadline) are printed too: they measure this process's scheduling.

Run: ``.venv/bin/python benchmarks/bench_link.py [--seconds S]``
"""

from __future__ import annotations

import argparse
import queue
import subprocess
import sys
import threading
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PROFILES = REPO / "profiles"
LIFT_S = 15.0  # the demo's shortest lift on the default robot is 14.7 s


def start_emulator() -> tuple[subprocess.Popen[str], int]:
    cmd = [
        sys.executable, "-m", "liftcli", "robot", "emulate", "--listen", "tcp://127.0.0.1:0",
    ]  # fmt: skip
    proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE, text=True)
    lines: queue.Queue[str] = queue.Queue()
    assert proc.stdout is not None
    threading.Thread(target=lambda: [lines.put(x) for x in proc.stdout], daemon=True).start()  # type: ignore[union-attr]
    first = lines.get(timeout=60)
    if not first.startswith("listening on tcp://127.0.0.1:"):
        raise SystemExit(f"the emulator did not start: {first!r}")
    return proc, int(first.split("tcp://127.0.0.1:")[1].split(":")[0])


def drive(port: int, rate_hz: float, seconds: float) -> dict[str, float]:
    from liftcli.link.client import LinkRobot
    from liftcli.pipeline import plan
    from liftcli.robot.interface import Setpoint
    from liftcli.session.clock import RealtimeClock

    lift = plan("demo", profiles_folder=PROFILES, duration_s=LIFT_S)
    clock = RealtimeClock()
    # plan: the session's lift, sent as PLAN; the emulator enables only a host that sent one
    robot = LinkRobot(f"socket://127.0.0.1:{port}", clock.now_s, rate_hz=rate_hz, plan=lift)
    robot.connect()
    robot.tare()
    robot.enable()
    period_ns = round(1e9 / rate_hz)
    n = round(seconds * rate_hz)
    overruns = 0
    stale = 0
    last_seq = -1
    clock.start()
    for k in range(n):
        deadline = k * period_ns
        clock.wait_until_ns(deadline)
        state = robot.read_state()
        stale += state.seq == last_seq
        last_seq = state.seq
        t_s = min(k / rate_hz, LIFT_S)
        pos, vel, _ = lift.trajectory.evaluate(t_s)
        robot.command(Setpoint(t_s, *(float(v) for v in pos), *(float(v) for v in vel)))
        if clock.now_ns() > deadline + period_ns:
            overruns += 1
    health = robot.health()
    robot.disable()
    robot.close()
    s = robot.link_stats()
    return {
        "cycles": n,
        "sent": s.sent,
        "answered": s.answered,
        "lost": s.lost,
        "corrupt": s.corrupt,
        "robot_rx_lost": s.robot_rx_lost,
        "p50_ms": s.rtt_p50_ms,
        "p99_ms": s.rtt_p99_ms,
        "max_ms": s.rtt_max_ms,
        "overruns": overruns,
        "stale": stale,
        "healthy": float(health is None),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=10.0, help="length of each run")
    args = ap.parse_args()
    proc, port = start_emulator()
    try:
        for rate in (100.0, 500.0):
            r = drive(port, rate, args.seconds)
            lossless = r["lost"] == 0 and r["corrupt"] == 0 and r["robot_rx_lost"] == 0
            print(
                f"{rate:5.0f} Hz, {r['cycles']:.0f} cycles: round trip p50 {r['p50_ms']:.3f} ms, "
                f"p99 {r['p99_ms']:.3f} ms, max {r['max_ms']:.3f} ms; {r['sent']:.0f} frames "
                f"sent, {r['answered']:.0f} answered, {r['lost']:.0f} lost, {r['corrupt']:.0f} "
                f"corrupt; {r['overruns']:.0f} overruns, {r['stale']:.0f} repeated samples"
            )
            if rate == 100.0:
                verdict = "met" if r["p99_ms"] < 2.0 else "MISSED"
                print(f"      100 Hz round-trip p99 < 2 ms: {verdict}")
            else:
                sustained = lossless and r["healthy"] == 1.0 and r["stale"] == 0
                print(f"      500 Hz sustained without frame loss: {'yes' if sustained else 'NO'}"
                      f" (loop overruns {r['overruns']:.0f} of {r['cycles']:.0f}: this "
                      "process's scheduling, not the link)")  # fmt: skip
    finally:
        proc.terminate()
        proc.wait(timeout=10)


if __name__ == "__main__":
    main()
