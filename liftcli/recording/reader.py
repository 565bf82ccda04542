"""Reading a session recording back: ``liftcli logs info`` and the tests.

A recording is input: its metadata is checked against :mod:`liftcli.recording.metadata` and
its events must decode with the schema the file carries, or the read is refused with a
:class:`~liftcli.errors.RecordingError` (exit 2) naming the file and the field or topic.
"""

from __future__ import annotations

import json
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from liftcli.errors import RecordingError
from liftcli.recording import schemas
from liftcli.recording.mcapio import Scan, scan
from liftcli.recording.metadata import check_metadata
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
    the schema stored in the file itself (not liftcli's classes). A schema that does not parse,
    or a message that does not decode with it, is a :class:`RecordingError`."""
    from mcap.records import Schema
    from mcap_protobuf.decoder import DecoderFactory

    channel = found.channels.get(topic)
    if channel is None or channel.schema is None:
        return
    schema = Schema(
        id=1, name=channel.schema.name, encoding=channel.schema.encoding, data=channel.schema.data
    )
    try:
        decode = DecoderFactory().decoder_for(channel.message_encoding, schema)
    except Exception as exc:  # protobuf and mcap raise their own types on a garbage schema
        raise RecordingError(
            f"{found.path}: topic {topic}: its schema {channel.schema.name!r} does not parse "
            f"({type(exc).__name__})"
        ) from None
    if decode is None:
        return
    for m in found.messages:
        if m.topic == topic:
            try:
                msg = decode(m.data)
            except Exception as exc:  # protobuf's DecodeError, or anything a bad schema does
                raise RecordingError(
                    f"{found.path}: topic {topic}: message {m.sequence} does not decode "
                    f"({type(exc).__name__})"
                ) from None
            yield m.log_time_ns, msg


def _event(path: Path, t_ns: int, start_ns: int, msg: Any) -> Event:
    level, text = getattr(msg, "level", None), getattr(msg, "message", None)
    if isinstance(level, bool) or not isinstance(level, int) or not isinstance(text, str):
        raise RecordingError(
            f"{path}: topic {schemas.TOPIC_EVENTS}: an event is not a foxglove.Log "
            "(level and message)"
        )
    return Event((t_ns - start_ns) * 1e-9, LEVEL_NAMES.get(level, str(level)), text)


def read_info(path: str | Path) -> RecordingInfo:
    """What ``logs info`` shows; every metadata field it reads is checked for its type."""
    found = scan(path)
    session = found.metadata_named(METADATA_START) or {}
    end = found.metadata_named(METADATA_END) or {}
    recovery = found.metadata_named(METADATA_RECOVERY) or {}
    typed = check_metadata(METADATA_START, session, found.path)
    check_metadata(METADATA_END, end, found.path)
    check_metadata(METADATA_RECOVERY, recovery, found.path)
    start_ns = typed.get("start_wall_ns") or 0
    if not start_ns and found.messages:
        start_ns = min(m.log_time_ns for m in found.messages)
    events = tuple(
        _event(found.path, t, start_ns, msg) for t, msg in decoded(found, schemas.TOPIC_EVENTS)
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
        end=end,
        recovery=recovery,
        events=events,
    )
