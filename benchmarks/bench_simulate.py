"""Seeded fault schedules at scale (issue 20, point 3). Prints figures; asserts nothing.

Runs ``--seeds`` schedules (10,000 unless told) from ``--seed`` on ``--workers`` processes, as
``liftcli robot simulate`` does (``liftcli.session.simulate``: a random transfer of the demo
person on the emulated link or the mock, up to three faults at random moments, a real session
in simulated time, judged against the safety invariants). Prints progress every ``--every``
schedules, then the schedules per minute, the outcomes, how many schedules had each kind of
fault, and every invariant broken with its seed and replay command.

Run: ``.venv/bin/python benchmarks/bench_simulate.py [--seeds 10000] [--seed 0] [--workers 2]``
"""

from __future__ import annotations

import argparse
import os
import time
from collections import Counter

from liftcli.cli.robot import replay_command
from liftcli.session.simulate import Run, simulate


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=10_000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1))
    parser.add_argument("--every", type=int, default=500)
    args = parser.parse_args()
    started = time.perf_counter()
    done: list[Run] = []

    def progress(r: Run) -> None:
        done.append(r)
        if not r.ok:
            print(f"  FAIL {r.schedule.describe()}: {'; '.join(r.broken)}", flush=True)
            print(f"       replay: {replay_command(r.schedule.seed)}", flush=True)
        if len(done) % args.every == 0:
            took = time.perf_counter() - started
            print(
                f"  {len(done)} schedules, {sum(not x.ok for x in done)} broke an invariant, "
                f"{60 * len(done) / took:.0f} a minute",
                flush=True,
            )

    print(f"{args.seeds} schedules from seed {args.seed} on {args.workers} workers")
    runs = simulate(args.seed, args.seeds, workers=args.workers, on_run=progress)
    took = time.perf_counter() - started
    outcomes = Counter(r.outcome for r in runs)
    kinds = Counter(i.kind for r in runs for i in set(r.schedule.injections))
    robots = Counter(str(r.schedule.robot) for r in runs)
    failed = [r for r in runs if not r.ok]
    print(
        f"{len(runs)} schedules in {took:.0f} s: {60 * len(runs) / took:.0f} a minute; "
        f"outcomes {dict(outcomes)}; robots {dict(robots)}"
    )
    print(f"schedules with each fault: {dict(sorted(kinds.items()))}")
    print(f"invariants broken: {len(failed)}")
    for r in failed:
        print(
            f"  {r.schedule.describe()}: {'; '.join(r.broken)} ({replay_command(r.schedule.seed)})"
        )


if __name__ == "__main__":
    main()
