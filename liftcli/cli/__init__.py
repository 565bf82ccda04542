"""The command-line edge: the only place that parses arguments and prints.

Importing this package must stay cheap (``liftcli --help`` imports it): the domain core, numpy
and anything heavier are imported inside the commands that use them.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence


def main(argv: Sequence[str] | None = None) -> int:
    from liftcli.cli.app import app_for

    words = list(argv) if argv is not None else sys.argv[1:]
    try:  # typer reads sys.argv itself when given none (and expands wildcards on Windows)
        app_for(words)(args=list(argv) if argv is not None else None, prog_name="liftcli")
    except SystemExit as exc:
        code = exc.code
        return code if isinstance(code, int) else (0 if code is None else 1)
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
