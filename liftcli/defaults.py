"""Defaults the core and the CLI's options share, in a module that imports nothing.

The CLI reads them while it builds its options (at import, for ``liftcli --help`` too), so they
live here rather than beside the numpy code that uses them; the core modules import them from
here, so a default is written once.
"""

from __future__ import annotations

PAPER_DURATION_S = 26.0  # the paper's lift, and the default duration of every command
DEFAULT_RATE_HZ = 100.0  # samples and control steps per second
