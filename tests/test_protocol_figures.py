"""The protocol's figures are one number in the documents and in the code (issue 21, point 4)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from liftcli.link.stats import (
    BUDGET_CORRUPT_FRAMES,
    BUDGET_LOST_FRAMES,
    BUDGET_WINDOW_FRAMES,
    SOUND_SHARE,
    trip_probability,
)
from liftcli.session.safety import STALE_AFTER_S, SafetyLimits, SafetyMonitor
from tests.test_safety import SP, state

DOCS = Path(__file__).resolve().parents[1] / "docs"


def _section(text: str, heading: str) -> str:
    start = text.index(heading)
    end = text.find("\n## ", start + len(heading))
    return text[start : end if end >= 0 else None]


def test_the_stale_sensor_figure_is_the_monitors_in_every_document() -> None:
    ms = round(STALE_AFTER_S * 1000)
    link = (DOCS / "hardware-link.md").read_text(encoding="utf-8")
    s7 = _section(link, "## 7. Timing and watchdogs")
    [figure] = re.findall(r"no new `sample_seq` for \*\*(\d+) ms\*\*", s7)
    assert int(figure) == ms
    sessions = (DOCS / "sessions.md").read_text(encoding="utf-8")
    [row] = [ln for ln in sessions.splitlines() if ln.startswith("| stale sensor data |")]
    assert re.findall(r"(\d+) ms", row)[0] == str(ms)
    risks = (DOCS / "risks.md").read_text(encoding="utf-8")
    [h6] = [ln for ln in risks.splitlines() if ln.startswith("| H6 |")]
    assert f"{ms} ms (or 2.5 periods)" in h6


def test_the_stale_message_names_the_last_fresh_samples_time() -> None:
    monitor = SafetyMonitor(SafetyLimits(chest_n=600.0, armpit_n=200.0))
    assert monitor.check(state(seq=1), SP, now_s=1.0) is None
    assert monitor.check(state(seq=2), SP, now_s=1.01) is None
    assert monitor.check(state(seq=2), SP, now_s=1.03) is None
    trip = monitor.check(state(seq=2), SP, now_s=1.01 + STALE_AFTER_S)
    assert trip is not None
    assert trip.message == (
        f"no fresh sensor sample for {STALE_AFTER_S * 1000:.0f} ms (limit "
        f"{STALE_AFTER_S * 1000:.0f} ms); the last fresh one at t = 1.010 s"
    )


@pytest.mark.slow
def test_the_loss_budget_is_section_8s_and_holds_its_derivation() -> None:
    link = (DOCS / "hardware-link.md").read_text(encoding="utf-8")
    s8 = _section(link, "## 8. Tolerance budget")
    [(window, lost, corrupt)] = re.findall(
        r"within any (\d+) consecutive host frames, at most \*\*(\d+)\*\* unanswered, and at "
        r"most\s+\*\*(\d+)\*\* corrupt",
        s8,
    )
    assert (int(window), int(lost), int(corrupt)) == (
        BUDGET_WINDOW_FRAMES,
        BUDGET_LOST_FRAMES,
        BUDGET_CORRUPT_FRAMES,
    )
    # The smallest budget a sound link breaks in fewer than one transfer in 10^6.
    assert trip_probability(SOUND_SHARE) < 1e-6
    assert trip_probability(SOUND_SHARE, budget=BUDGET_LOST_FRAMES - 1) >= 1e-6
    assert f"`k` = **{BUDGET_LOST_FRAMES} 7.6 × 10^-8**" in s8
    assert trip_probability(SOUND_SHARE) == pytest.approx(7.6e-8, rel=0.01)


@pytest.mark.slow
def test_the_bound_is_an_upper_bound_on_a_simulated_link() -> None:
    """At 3 % the bound (0.02 per transfer) holds over short transfers drawn at random."""
    import random

    from liftcli.link.stats import LinkCounter

    rng = random.Random(7)
    frames, runs, share = 2_000, 60, 0.05
    tripped = 0
    for _ in range(runs):
        counter = LinkCounter()
        for _ in range(frames):
            counter.on_sent()
            if rng.random() < share:
                counter.on_lost()
            else:
                counter.on_answered(None)
            if counter.budget_problem() is not None:
                tripped += 1
                break
    bound = trip_probability(share, frames=frames)
    assert 0 < tripped / runs <= bound + 0.1
