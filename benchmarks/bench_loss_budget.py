"""The loss budget against a whole transfer: docs/hardware-link.md §8's table (issue 21, point 4).

Prints, for each share of frames hit, the bound on the chance that a transfer of
``TRANSFER_FRAMES`` host frames breaks the budget (``liftcli.link.stats.trip_probability``), and,
from ``--runs`` simulated transfers with each frame hit independently, how many broke it and
after how many frames (median, 99th percentile). It asserts nothing.

Run: ``.venv/bin/python benchmarks/bench_loss_budget.py [--runs N] [--seed S]``
"""

from __future__ import annotations

import argparse
import random
from collections import deque

from liftcli.link.stats import (
    BUDGET_LOST_FRAMES,
    BUDGET_WINDOW_FRAMES,
    SOUND_SHARE,
    TRANSFER_FRAMES,
    trip_probability,
)

SHARES = (SOUND_SHARE, 0.02, 0.03, 0.05, 0.1, 0.2, 0.5)


def frames_to_trip(share: float, rng: random.Random) -> int | None:
    """The frame at which one simulated transfer breaks the budget; None if it never does."""
    window: deque[bool] = deque(maxlen=BUDGET_WINDOW_FRAMES)
    hit = 0
    for frame in range(1, TRANSFER_FRAMES + 1):
        if len(window) == BUDGET_WINDOW_FRAMES:
            hit -= window[0]
        lost = rng.random() < share
        window.append(lost)
        hit += lost
        if hit > BUDGET_LOST_FRAMES:
            return frame
    return None


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--runs", type=int, default=200, help="simulated transfers per share")
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    rng = random.Random(args.seed)
    print(
        f"budget {BUDGET_LOST_FRAMES} in {BUDGET_WINDOW_FRAMES}, a transfer of "
        f"{TRANSFER_FRAMES} frames"
    )
    for k in (BUDGET_LOST_FRAMES - 2, BUDGET_LOST_FRAMES - 1, BUDGET_LOST_FRAMES):
        p = trip_probability(SOUND_SHARE, budget=k)
        print(f"  budget {k}: a sound link ({SOUND_SHARE:.0%}) trips with P <= {p:.2g}")
    for share in SHARES:
        trips = sorted(t for t in (frames_to_trip(share, rng) for _ in range(args.runs)) if t)
        when = (
            f"median after {trips[len(trips) // 2]} frames, 99 % within "
            f"{trips[max(0, round(0.99 * len(trips)) - 1)]}"
            if trips
            else "never"
        )
        print(
            f"{share:5.0%} hit: P(trip) <= {trip_probability(share):.2g}; simulated "
            f"{len(trips)} of {args.runs} tripped, {when}"
        )


if __name__ == "__main__":
    main()
