"""The host's frame gaps, seen from the robot's side, at each control rate (issue 21, point 4).

Prints figures; it asserts nothing. ``docs/hardware-link.md`` §7 bounds the host: while
ENABLED its frames are never more than 50 ms apart. This measures that bound the way a robot
sees it: a whole ``liftcli session run demo --robot link --yes`` runs in its own process, in
real time, against ``liftcli robot emulate`` over loopback TCP, through a relay in this process
that timestamps every chunk of bytes the host writes. Per rate it prints the largest gap
between two host writes over the whole session (approach, leaning on, lift), how many gaps
passed 20 ms and 50 ms, when the largest ones came (session start = 0), and the session's
outcome, the loop's own jitter and overruns as it recorded them.

Run: ``.venv/bin/python benchmarks/bench_rate.py [--rates 100,250] [--duration S]``
"""

from __future__ import annotations

import argparse
import contextlib
import itertools
import os
import queue
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PROFILES = REPO / "profiles"
RULE_S = 0.05  # §7: host frames never more than 50 ms apart while ENABLED


def start_emulator() -> tuple[subprocess.Popen[str], int]:
    cmd = [sys.executable, "-m", "liftcli", "robot", "emulate", "--listen", "tcp://127.0.0.1:0"]
    proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE, text=True)
    lines: queue.Queue[str] = queue.Queue()
    assert proc.stdout is not None
    out = proc.stdout
    threading.Thread(target=lambda: [lines.put(x) for x in out], daemon=True).start()
    first = lines.get(timeout=60)
    if not first.startswith("listening on tcp://127.0.0.1:"):
        raise SystemExit(f"the emulator did not start: {first!r}")
    return proc, int(first.split("tcp://127.0.0.1:")[1].split(":")[0])


class Relay:
    """One host connection relayed to the emulator; the host's writes are timestamped."""

    def __init__(self, robot_port: int) -> None:
        self.robot_port = robot_port
        self.server = socket.create_server(("127.0.0.1", 0))
        self.port = self.server.getsockname()[1]
        self.host_writes_ns: list[int] = []
        self._thread = threading.Thread(target=self._serve, daemon=True)
        self._thread.start()

    def _serve(self) -> None:
        host, _ = self.server.accept()
        robot = socket.create_connection(("127.0.0.1", self.robot_port))
        for s in (host, robot):
            s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        back = threading.Thread(target=self._pump, args=(robot, host, None), daemon=True)
        back.start()
        self._pump(host, robot, self.host_writes_ns)
        back.join(timeout=5)

    @staticmethod
    def _pump(src: socket.socket, dst: socket.socket, stamps: list[int] | None) -> None:
        try:
            while data := src.recv(65536):
                if stamps is not None:
                    stamps.append(time.monotonic_ns())
                dst.sendall(data)
        except OSError:
            pass
        finally:
            for s in (src, dst):
                with contextlib.suppress(OSError):
                    s.shutdown(socket.SHUT_RDWR)

    def join(self) -> None:
        self._thread.join(timeout=10)
        self.server.close()


def run(robot_port: int, rate_hz: float, duration_s: float, display: str) -> None:
    from liftcli.recording.reader import read_info

    relay = Relay(robot_port)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "rate.mcap"
        cmd = [
            sys.executable, "-m", "liftcli", "session", "run", "demo", "--robot", "link",
            "--port", f"socket://127.0.0.1:{relay.port}", "--rate", f"{rate_hz:g}",
            "--duration", f"{duration_s:g}", "--profiles-dir", str(PROFILES), "--yes",
            "--out", str(out),
        ]  # fmt: skip
        if display == "quiet":
            cmd.append("--quiet")
        done = _session(cmd, live=display == "live")
        relay.join()
        end = read_info(out).end if out.exists() else {}
    stamps = relay.host_writes_ns
    if len(stamps) < 2:  # refused before its handshake: say why, nothing to measure
        why = (done.stderr.strip().splitlines() or ["(no stderr)"])[-1]
        print(f"{rate_hz:5.0f} Hz: exit {done.returncode}, no session to measure: {why}")
        return
    gaps = sorted(((b - a) * 1e-9, (a - stamps[0]) * 1e-9) for a, b in itertools.pairwise(stamps))
    # The handshake's and the end's waits are not ENABLED: the largest gaps are listed with
    # their times, and the lift is what the rule is about.
    worst = gaps[-5:][::-1]
    over_20 = sum(g > 0.02 for g, _ in gaps)
    over_rule = sum(g > RULE_S for g, _ in gaps)
    print(
        f"{rate_hz:5.0f} Hz: exit {done.returncode}, outcome {end.get('outcome')}, "
        f"{len(stamps)} host writes; largest gap {worst[0][0] * 1e3:.1f} ms; "
        f"{over_20} gaps > 20 ms, {over_rule} > {RULE_S * 1e3:.0f} ms"
    )
    print(
        "       largest five (ms @ s): " + ", ".join(f"{g * 1e3:.1f} @ {t:.1f}" for g, t in worst)
    )
    print(
        f"       the loop's own record: jitter p99 {end.get('jitter_p99_ms')} ms, "
        f"max {end.get('jitter_max_ms')} ms, overruns {end.get('overruns')}"
    )
    if done.returncode not in (0,):
        print("       " + (done.stderr.strip().splitlines() or ["(no stderr)"])[-1])


def _session(cmd: list[str], *, live: bool) -> subprocess.CompletedProcess[str]:
    """Run the session; ``live``: on a terminal of its own (rich's live panel), drained here."""
    if not live:
        return subprocess.run(cmd, cwd=REPO, capture_output=True, text=True)
    import pty

    master, slave = pty.openpty()
    proc = subprocess.Popen(cmd, cwd=REPO, stdin=slave, stdout=slave, stderr=subprocess.PIPE)
    os.close(slave)

    def drain() -> None:
        try:
            while os.read(master, 65536):
                pass
        except OSError:
            pass

    threading.Thread(target=drain, daemon=True).start()
    _, err = proc.communicate()
    os.close(master)
    return subprocess.CompletedProcess(cmd, proc.returncode, "", err.decode(errors="replace"))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    # 250 Hz: the most a real-time session takes (a 500 Hz one is refused, docs/hardware-link.md §7)
    ap.add_argument("--rates", default="100,250", help="comma-separated control rates, Hz")
    ap.add_argument("--duration", type=float, default=15.0, help="the lift's duration, s")
    ap.add_argument(
        "--display",
        choices=("quiet", "plain", "live"),
        default="live",
        help="the session's output: --quiet, plain lines (a pipe) or the live panel (a terminal)",
    )
    args = ap.parse_args()
    for rate in (float(r) for r in args.rates.split(",")):
        # An emulator of its own per rate: after a lift the emulated person rests on the saddle
        # (docs/sessions.md), and a second lift on the same robot rightly stops at the contact.
        proc, port = start_emulator()
        try:
            print(f"display: {args.display}")
            run(port, rate, args.duration, args.display)
        finally:
            proc.terminate()
            proc.wait(timeout=10)
    print(f"load average: {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")


if __name__ == "__main__":
    main()
