"""``liftcli logs recover``: a truncated recording (killed process) to a complete, indexed file."""

from __future__ import annotations

import json
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

from liftcli.recording.mcapio import scan, write_indexed
from liftcli.recording.writer import METADATA_END, METADATA_RECOVERY, library_id


@dataclass(frozen=True)
class RecoveryReport:
    source: Path
    out: Path
    was_complete: bool
    kept: dict[str, int]  # messages per topic
    dropped_bytes: int
    problem: str
    first_s: float | None  # log time span of what was kept, from the first message
    last_s: float | None

    @property
    def kept_total(self) -> int:
        return sum(self.kept.values())


def default_out(path: Path) -> Path:
    return path.with_name(f"{path.stem}.recovered.mcap")


def recover(path: str | Path, out: str | Path | None = None) -> RecoveryReport:
    """Keep every whole chunk and record of ``path``; write them as ``out`` (never over an
    existing file). A session that never wrote its end gets an end record saying so."""
    src = Path(path)
    dest = Path(out) if out is not None else default_out(src)
    found = scan(src)
    metadata = list(found.metadata)
    messages = found.messages
    if found.metadata_named(METADATA_END) is None:
        metadata.append(
            (
                METADATA_END,
                {
                    "outcome": "interrupted",
                    "reason": "the session did not finish writing its recording (recovered)",
                },
            )
        )
    metadata.append(
        (
            METADATA_RECOVERY,
            {
                "source": str(src),
                "source_complete": json.dumps(found.complete),
                "kept_messages": str(len(messages)),
                "dropped_bytes": str(found.dropped_bytes),
                "problem": found.problem,
            },
        )
    )
    write_indexed(dest, found.channels, messages, metadata, library=library_id())
    t0 = min((m.log_time_ns for m in messages), default=None)
    t1 = max((m.log_time_ns for m in messages), default=None)
    return RecoveryReport(
        source=src,
        out=dest,
        was_complete=found.complete,
        kept=dict(Counter(m.topic for m in messages)),
        dropped_bytes=found.dropped_bytes,
        problem=found.problem,
        first_s=None if t0 is None else 0.0,
        last_s=None if t0 is None or t1 is None else (t1 - t0) * 1e-9,
    )
