"""Numbers in messages that compare them: never "49 N is above its limit 49 N"."""

from __future__ import annotations

import math

MAX_DECIMALS = 6


def distinct(value: float, limit: float, decimals: int = 0) -> tuple[str, str]:
    """``value`` and ``limit`` formatted with ``decimals`` places, or more where they would print
    the same although they differ (NaN and infinities print as Python writes them)."""
    for places in range(decimals, MAX_DECIMALS + 1):
        a, b = f"{value:.{places}f}", f"{limit:.{places}f}"
        if a != b or value == limit or not (math.isfinite(value) and math.isfinite(limit)):
            return a, b
    return f"{value:.{MAX_DECIMALS}g}", f"{limit:.{MAX_DECIMALS}g}"
