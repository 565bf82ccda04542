"""Reading a session recording back: ``liftcli logs info`` and the tests."""

from __future__ import annotations

import json
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from liftcli.recording import schemas
from liftcli.recording.mcapio import Scan, scan
from liftcli.recording.writer import LEVELS, METADATA_END, METADATA_RECOVERY, METADATA_START

LEVEL_NAMES = {v: k for k, v in LEVELS.items()}


@dataclass(frozen=True)
class Event:
    t_s: float
    level: str
    message: str


@dataclass(frozen=True)
class RecordingInfo:
    path: Path
    size_bytes: int
    complete: bool
    problem: str
    library: str
    counts: dict[str, int]
    span_s: float  # from the first to the last message
    session: dict[str, str] = field(default_factory=dict)
    end: dict[str, str] = field(default_factory=dict)
    recovery: dict[str, str] = field(default_factory=dict)
    events: tuple[Event, ...] = ()

    def session_json(self, key: str) -> Any:
        value = self.session.get(key)
        return None if value is None else json.loads(value)


def decoded(found: Scan, topic: str) -> Iterator[tuple[int, Any]]:
    """(log time ns, decoded protobuf message) for every message of ``topic``, decoded with
    the schema stored in the file itself (not liftcli's classes)."""
    from mcap.records import Schema
    from mcap_protobuf.decoder import DecoderFactory

    channel = found.channels.get(topic)
    if channel is None or channel.schema is None:
        return
    schema = Schema(
        id=1, name=channel.schema.name, encoding=channel.schema.encoding, data=channel.schema.data
    )
    decode = DecoderFactory().decoder_for(channel.message_encoding, schema)
    if decode is None:
        return
    for m in found.messages:
        if m.topic == topic:
            yield m.log_time_ns, decode(m.data)


def read_info(path: str | Path) -> RecordingInfo:
    found = scan(path)
    session = found.metadata_named(METADATA_START) or {}
    start_ns = int(session.get("start_wall_ns", "0") or 0)
    if not start_ns and found.messages:
        start_ns = min(m.log_time_ns for m in found.messages)
    events = tuple(
        Event((t - start_ns) * 1e-9, LEVEL_NAMES.get(msg.level, str(msg.level)), msg.message)
        for t, msg in decoded(found, schemas.TOPIC_EVENTS)
    )
    times = [m.log_time_ns for m in found.messages]
    return RecordingInfo(
        path=found.path,
        size_bytes=found.size_bytes,
        complete=found.complete,
        problem=found.problem,
        library=found.library,
        counts=dict(Counter(m.topic for m in found.messages)),
        span_s=(max(times) - min(times)) * 1e-9 if times else 0.0,
        session=session,
        end=found.metadata_named(METADATA_END) or {},
        recovery=found.metadata_named(METADATA_RECOVERY) or {},
        events=events,
    )
