"""Link statistics and the tolerance budget for sporadic lost and corrupt frames.

The host counts, per session:

* ``sent``: frames it wrote; ``received``: valid frames it decoded;
* ``corrupt``: byte runs between delimiters the decoder threw away (bad checksum, bad COBS,
  wrong length): corruption on the robot-to-host direction;
* ``lost``: host frames that never got their answer (every host frame after HELLO is answered
  by exactly one STATE, in order): a frame lost or corrupted in either direction. A frame is
  known lost as soon as a later frame's answer arrives, or once it is a watchdog period old;
* ``rtt``: the time from writing a frame to decoding its answer, for the answers the host was
  reading for as they came (every cycle's HEARTBEAT, and commands).

The budget (``docs/hardware-link.md`` §8, "Tolerance budget"): within any 100 consecutive host
frames at most 12 may go unanswered, and at most 12 corrupt frames may arrive. It is sized
against a whole transfer (up to 20,000 host frames): a sound link, at most 1 % of its frames
hit, breaks it with a probability below 10^-7 per transfer (:func:`trip_probability`), and a
broken one, 10 % of its frames hit, within about a second; a link that loses more is not fit to
carry a lift, and the session makes a protective stop.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

BUDGET_WINDOW_FRAMES = 100
BUDGET_LOST_FRAMES = 12  # the smallest count a sound link breaks less than once in 10^6 transfers
BUDGET_CORRUPT_FRAMES = 12
SOUND_SHARE = 0.01  # what a sound link may lose, or corrupt: 1 % of its frames (§8)
TRANSFER_FRAMES = 20_000  # a whole transfer's host frames: 100 s at 100 Hz, two a cycle (§8)


def trip_probability(
    share: float,
    *,
    frames: int = TRANSFER_FRAMES,
    budget: int = BUDGET_LOST_FRAMES,
    window: int = BUDGET_WINDOW_FRAMES,
) -> float:
    """An upper bound on the chance that ``frames`` frames, each hit independently with
    probability ``share``, break the budget somewhere (§8's derivation).

    A sliding window first holds more than ``budget`` either at its first full position or
    when it moves on by one frame from exactly ``budget`` (the frame that enters is hit, the one
    that leaves is not): the union of those events bounds the chance from above, and is tight
    when it is small."""
    from scipy.stats import binom  # only for the derivation: never on a session's way

    first = float(binom.sf(budget, window, share))
    step = share * (1.0 - share) * float(binom.pmf(budget, window - 1, share))
    return min(1.0, first + max(0, frames - window) * step)


@dataclass(frozen=True)
class LinkStats:
    """One session's link figures, for the recording's metadata and ``robot check``."""

    sent: int
    received: int
    lost: int
    corrupt: int
    answered: int
    timed: int  # answers whose round trip was measured
    robot_rx_lost: int  # the robot's own count of host frames missing from the sequence
    robot_rx_corrupt: int  # the robot's own count of corrupt frames from the host
    rtt_p50_ms: float
    rtt_p99_ms: float
    rtt_max_ms: float

    def to_metadata(self) -> dict[str, str]:
        """Flat string values, ``link_`` prefixed: the form MCAP metadata records take."""
        return {
            "link_frames_sent": str(self.sent),
            "link_frames_received": str(self.received),
            "link_frames_lost": str(self.lost),
            "link_frames_corrupt": str(self.corrupt),
            "link_frames_answered": str(self.answered),
            "link_rtt_samples": str(self.timed),
            "link_robot_rx_lost": str(self.robot_rx_lost),
            "link_robot_rx_corrupt": str(self.robot_rx_corrupt),
            "link_rtt_p50_ms": _ms(self.rtt_p50_ms),
            "link_rtt_p99_ms": _ms(self.rtt_p99_ms),
            "link_rtt_max_ms": _ms(self.rtt_max_ms),
        }


def _ms(value: float) -> str:
    return "nan" if math.isnan(value) else f"{value:.4f}"


def percentile(sorted_values: list[float], q: float) -> float:
    """Linear interpolation between closest ranks (numpy's default); nan when empty."""
    if not sorted_values:
        return math.nan
    pos = (len(sorted_values) - 1) * q / 100.0
    lo = math.floor(pos)
    hi = min(lo + 1, len(sorted_values) - 1)
    return sorted_values[lo] + (sorted_values[hi] - sorted_values[lo]) * (pos - lo)


class LinkCounter:
    """Counts one session's frames and judges them against the budget."""

    def __init__(self) -> None:
        self.sent = 0
        self.received = 0
        self.lost = 0
        self.corrupt = 0
        self.answered = 0
        self.robot_rx_lost = 0
        self.robot_rx_corrupt = 0
        self._rtt_s: list[float] = []
        self._outcomes: deque[bool] = deque(maxlen=BUDGET_WINDOW_FRAMES)  # True: lost
        self._corrupt_at: deque[int] = deque()  # self.sent when each corrupt frame arrived

    def on_sent(self) -> None:
        self.sent += 1

    def on_received(self) -> None:
        self.received += 1

    def on_answered(self, rtt_s: float | None) -> None:
        """An answer came; ``rtt_s`` None when it could not be timed (it sat unread)."""
        self.answered += 1
        if rtt_s is not None:
            self._rtt_s.append(rtt_s)
        self._outcomes.append(False)

    def on_lost(self, count: int = 1) -> None:
        self.lost += count
        self._outcomes.extend([True] * count)

    def on_corrupt(self, count: int = 1) -> None:
        self.corrupt += count
        self._corrupt_at.extend([self.sent] * count)

    def budget_problem(self) -> str | None:
        """None within the budget; else what broke it, in one line."""
        lost = sum(self._outcomes)
        if lost > BUDGET_LOST_FRAMES:
            return (
                f"{lost} of the last {len(self._outcomes)} frames went unanswered "
                f"(budget {BUDGET_LOST_FRAMES} in {BUDGET_WINDOW_FRAMES})"
            )
        while self._corrupt_at and self.sent - self._corrupt_at[0] >= BUDGET_WINDOW_FRAMES:
            self._corrupt_at.popleft()
        if len(self._corrupt_at) > BUDGET_CORRUPT_FRAMES:
            return (
                f"{len(self._corrupt_at)} corrupt frames arrived within the last "
                f"{BUDGET_WINDOW_FRAMES} (budget {BUDGET_CORRUPT_FRAMES})"
            )
        return None

    def snapshot(self) -> LinkStats:
        rtt = sorted(self._rtt_s)
        return LinkStats(
            sent=self.sent,
            received=self.received,
            lost=self.lost,
            corrupt=self.corrupt,
            answered=self.answered,
            timed=len(rtt),
            robot_rx_lost=self.robot_rx_lost,
            robot_rx_corrupt=self.robot_rx_corrupt,
            rtt_p50_ms=percentile(rtt, 50) * 1e3,
            rtt_p99_ms=percentile(rtt, 99) * 1e3,
            rtt_max_ms=rtt[-1] * 1e3 if rtt else math.nan,
        )
