"""Reading a recording: the one way in, :func:`open_recording`.

``logs info``, ``logs list``, ``replay``, ``review`` and the tests read recordings through
:class:`Recording`; ``logs recover`` uses the recovery scan beneath it
(:func:`liftcli.recording.mcapio.scan`). A :class:`Recording` reads as little as it can:

* a complete file is read from its summary (:mod:`liftcli.recording._summary`): metadata,
  message counts, time span, and the few chunks that hold a topic asked for by
  :meth:`Recording.messages`; nothing else of the file is read (so, as with the ``mcap``
  library's summary read, a damaged chunk of a complete file goes unseen until its messages
  are read: by ``replay``, ``review`` or ``logs recover``, which then say so);
* otherwise (a truncated file, one without a summary, or a summary that does not add up) the
  whole file is walked by the columnar reader (:mod:`liftcli.recording._columns`), which keeps
  every whole record before a cut or a damaged record and says why it stopped (``problem``);
* :meth:`Recording.columns` (replay and review) always reads every message, as numpy columns.

One error policy: whatever is wrong with the file (missing, not a regular file, not MCAP, a
schema that does not parse, a message that does not decode with the schema the file carries)
is a :class:`~liftcli.errors.RecordingError` (exit 2) naming the file and the topic; damage
inside the file is not an error but a ``problem`` and an incomplete read. Absent metadata
reads as ``{}``. Metadata values are checked by the callers with
:func:`liftcli.recording.metadata.check_metadata`.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from liftcli.errors import RecordingError
from liftcli.recording import schemas
from liftcli.recording.mcapio import ChannelInfo, Scan, metadata_named, open_mcap, read_recording
from liftcli.recording.metadata import (
    METADATA_END,
    METADATA_RECOVERY,
    METADATA_START,
    check_metadata,
)
from liftcli.recording.writer import LEVELS

if TYPE_CHECKING:
    import numpy as np
    import numpy.typing as npt

    from liftcli.recording._columns import Contents, TopicMessages
    from liftcli.recording._summary import Summary

LEVEL_NAMES = {v: k for k, v in LEVELS.items()}


@dataclass(frozen=True)
class Columns:
    """Fields of every message of one topic, as float64 columns, in log-time order."""

    log_ns: npt.NDArray[np.int64]
    values: dict[str, npt.NDArray[np.float64]]


class Recording:
    """An MCAP recording opened for reading (see the module's docstring)."""

    def __init__(self, path: str | Path) -> None:
        from liftcli.recording._summary import SummaryUnusable, read_summary

        self.path = Path(path)
        self._summary: Summary | None = None
        self._light: Contents | None = None  # metadata and time span: no chunk decompressed
        self._full: Contents | None = None  # every message
        self._bytes: bytes | None = None  # the file, while only the light read has been done
        with open_mcap(self.path) as fh:  # missing, a FIFO, not MCAP: RecordingError
            self.size_bytes = fh.seek(0, 2)
            try:
                self._summary = read_summary(fh)
            except SummaryUnusable:
                self._summary = None

    # -- what the file says about itself --------------------------------------------------------

    def _contents(self, messages: bool) -> Contents:
        from liftcli.recording._columns import read_contents

        if self._full is None and messages:
            self._full = read_contents(self._bytes or read_recording(self.path), messages=True)
            self._bytes = None
        if self._full is not None:
            return self._full
        if self._light is None:
            self._bytes = read_recording(self.path)
            self._light = read_contents(self._bytes, messages=False)
        return self._light

    @property
    def from_summary(self) -> bool:
        """True while everything shown so far came from the summary of a complete file."""
        return self._usable_summary() is not None

    def _usable_summary(self) -> Summary | None:
        """The summary, unless the whole file has been read (it then says more)."""
        return self._summary if self._full is None else None

    @property
    def complete(self) -> bool:
        """The footer and the closing magic are there (and nothing read so far was damaged)."""
        return True if self.from_summary else self._contents(False).complete

    @property
    def problem(self) -> str:
        """Why reading stopped before the end of the file, if it did."""
        return "" if self.from_summary else self._contents(False).problem

    @property
    def library(self) -> str:
        s = self._usable_summary()
        return s.library if s is not None else self._contents(False).library

    @property
    def metadata_records(self) -> list[tuple[str, dict[str, str]]]:
        s = self._usable_summary()
        return s.metadata if s is not None else self._contents(False).metadata

    def metadata(self, name: str) -> dict[str, str]:
        """The metadata record called ``name`` (the last one); ``{}`` if there is none."""
        return metadata_named(self.metadata_records, name)

    @property
    def span_ns(self) -> tuple[int, int] | None:
        """The first and the last message's log time."""
        s = self._usable_summary()
        return s.span_ns if s is not None else self._contents(False).span_ns

    @property
    def counts(self) -> dict[str, int]:
        """Messages per topic (a topic with no messages is not listed)."""
        s = self._usable_summary()
        if s is not None:
            counts = s.topic_counts()
        else:
            counts = {t: len(m.log_ns) for t, m in self._contents(True).topics.items()}
        return {t: n for t, n in counts.items() if n}

    def channel(self, topic: str) -> ChannelInfo | None:
        s = self._usable_summary()
        if s is not None:
            found = [c for c in s.channels.values() if c.topic == topic]
            return found[0] if found else None
        return self._contents(True).channels.get(topic)

    # -- messages -------------------------------------------------------------------------------

    def messages(self, topic: str) -> list[tuple[int, Any]]:
        """(log time ns, protobuf message) for every message of ``topic``, in log-time order,
        decoded with the schema stored in the file (not liftcli's classes)."""
        found = self._raw(topic)
        if found is None:
            return []
        channel, raw = found
        decode = self._decoder(topic, channel)
        return [(t, decode(i, data)) for i, (t, data) in enumerate(raw)]

    def fields(self, topic: str, names: tuple[str, ...]) -> list[tuple[int, dict[str, Any]]]:
        """(log time ns, {name: value}) of the fields ``names`` of every message of ``topic``,
        as :meth:`messages` would give them. Read without ``protobuf`` where the file's schema
        makes them flat fields and the message is clean (:mod:`liftcli.recording._proto`);
        otherwise decoded by ``protobuf``, and a message lacking one of them is a
        :class:`RecordingError`."""
        from liftcli.recording._proto import WireError, decode_flat, flat_fields, message_layout

        found = self._raw(topic)
        if found is None:
            return []
        channel, raw = found
        layout = message_layout(channel.schema) if channel.message_encoding == "protobuf" else None
        flat = layout if layout is not None and flat_fields(layout.fields, names) else None
        decode = None
        out = []
        for i, (t, data) in enumerate(raw):
            if flat is not None:
                try:
                    out.append((t, decode_flat(data, flat, names)))
                    continue
                except WireError:
                    pass  # protobuf's own answer for this message
            decode = decode or self._decoder(topic, channel)
            values = self._named(topic, decode(i, data), names)
            out.append((t, dict(zip(names, values, strict=True))))
        return out

    def _named(self, topic: str, msg: Any, names: tuple[str, ...]) -> list[Any]:
        try:
            return [getattr(msg, n) for n in names]
        except AttributeError as exc:
            raise RecordingError(
                f"{self.path}: topic {topic}: a field liftcli needs is missing ({exc})"
            ) from None

    def _raw(self, topic: str) -> tuple[ChannelInfo, list[tuple[int, bytes]]] | None:
        """``topic``'s channel and its messages' (log time ns, bytes); None without it."""
        from liftcli.recording._summary import SummaryUnusable

        channel = self.channel(topic)
        if channel is None:
            return None
        s = self._usable_summary()
        if s is not None:
            try:
                with open_mcap(self.path) as fh:
                    return channel, s.messages(topic, fh)
            except SummaryUnusable:
                self._summary = None  # the whole file is read, and says what is wrong
        contents = self._contents(True)
        msgs = contents.topics.get(topic)
        if msgs is None:
            return None
        raw = [(int(t), contents.payload(msgs, i)) for i, t in enumerate(msgs.log_ns)]
        return msgs.channel, raw

    def columns(self, topic: str, names: tuple[str, ...]) -> Columns:
        """The fields ``names`` of every message of ``topic`` as float64 columns (0 where a
        message omits one), read from the whole file; no messages: empty columns."""
        import numpy as np

        contents = self._contents(True)
        msgs = contents.topics.get(topic)
        if msgs is None or len(msgs.starts) == 0:
            return Columns(np.zeros(0, np.int64), {n: np.zeros(0) for n in names})
        return Columns(msgs.log_ns, self._decode_columns(contents, msgs, names))

    def _decode_columns(
        self, contents: Contents, msgs: TopicMessages, names: tuple[str, ...]
    ) -> dict[str, npt.NDArray[np.float64]]:
        import numpy as np

        from liftcli.recording._wire import decode_wire, message_fields, scalar_fields

        fields = message_fields(msgs.channel.schema)
        if fields is not None and scalar_fields(fields, names):
            fast = decode_wire(contents.buffer, msgs.starts, msgs.lengths, fields, names)
            if fast is not None:
                return fast
        decode = self._decoder(msgs.topic, msgs.channel)
        rows = []
        for i in range(len(msgs.starts)):
            rows.append(self._named(msgs.topic, decode(i, contents.payload(msgs, i)), names))
        try:
            table = np.asarray(rows, dtype=np.float64).reshape(len(rows), len(names))
        except (TypeError, ValueError):  # a schema whose fields of these names are not numbers
            schema = msgs.channel.schema.name if msgs.channel.schema else "none"
            raise RecordingError(
                f"{self.path}: topic {msgs.topic}: the fields {', '.join(names)} are not all "
                f"numbers in its schema {schema!r}"
            ) from None
        return {name: table[:, i] for i, name in enumerate(names)}

    def _decoder(self, topic: str, channel: ChannelInfo) -> Any:
        return message_decoder(self.path, topic, channel)


def message_decoder(path: Path, topic: str, channel: ChannelInfo) -> Any:
    """``f(index, data) -> message`` for ``topic``, from the schema the file carries. A schema
    that does not parse, an encoding liftcli cannot decode, or a message that does not decode
    with its schema, is a :class:`RecordingError` naming the file and the topic."""
    from mcap.records import Schema
    from mcap_protobuf.decoder import DecoderFactory

    decode = None
    if channel.schema is not None:
        s = channel.schema
        try:
            decode = DecoderFactory().decoder_for(
                channel.message_encoding,
                Schema(id=1, name=s.name, encoding=s.encoding, data=s.data),
            )
        except Exception as exc:  # protobuf and mcap raise their own types on a garbage schema
            raise RecordingError(
                f"{path}: topic {topic}: its schema {s.name!r} does not parse "
                f"({type(exc).__name__})"
            ) from None
    if decode is None:
        raise RecordingError(
            f"{path}: topic {topic}: cannot decode {channel.message_encoding!r} messages"
        )

    def each(index: int, data: bytes) -> Any:
        try:
            return decode(data)
        except Exception as exc:  # protobuf's DecodeError, or anything a bad schema does
            raise RecordingError(
                f"{path}: topic {topic}: message {index} does not decode ({type(exc).__name__})"
            ) from None

    return each


def session_record_lost(rec: Recording) -> str | None:
    """Why a recording holds no session record, when a damaged or cut file lost it (None: it
    never had one, or has it): its messages may be whole, but nothing says whom it lifted."""
    from liftcli.recording.mcapio import cut_or_damaged
    from liftcli.recording.metadata import METADATA_RECOVERY

    if rec.metadata(METADATA_START):
        return None
    ours = rec.metadata(METADATA_END) or rec.counts.get(schemas.TOPIC_STATE)
    if not ours and not rec.metadata(METADATA_RECOVERY):
        return None  # nothing of liftcli's in it: another program's file, damaged or not

    lost = "; without it nothing says whom it lifted or with what plan"
    if rec.problem:
        return (
            f"{rec.path}: its session record ({METADATA_START}) cannot be read: the file is "
            f"{cut_or_damaged(rec.problem)} ({rec.problem}){lost}"
        )
    recovered = rec.metadata(METADATA_RECOVERY)
    problem = recovered.get("problem", "")
    if problem:  # recovered from a file that had lost it already
        return (
            f"{rec.path}: it holds no session record ({METADATA_START}): it was recovered from "
            f"{recovered.get('source', 'a file')}, which was {cut_or_damaged(problem)} "
            f"({problem}){lost}"
        )
    return None


def open_recording(path: str | Path) -> Recording:
    """``path`` opened for reading; a :class:`RecordingError` if it is missing, not a regular
    file, or not an MCAP file. Reads only its ends (the summary) until asked for more."""
    return Recording(path)


def decoded(found: Scan, topic: str) -> Iterator[tuple[int, Any]]:
    """(log time ns, decoded message) for every message of ``topic`` in a recovery scan (for
    the tests, which check the writer against the scan), decoded as :class:`Recording` does."""
    channel = found.channels.get(topic)
    if channel is None:
        return
    decode = message_decoder(found.path, topic, channel)
    for i, m in enumerate(x for x in found.messages if x.topic == topic):
        yield m.log_time_ns, decode(i, m.data)


# ---------------------------------------------------------------------------------------------
# What ``logs info`` shows.


@dataclass(frozen=True)
class Event:
    t_s: float
    level: str
    message: str


def events(rec: Recording, start_ns: int) -> tuple[Event, ...]:
    """The session's events (``/events``, foxglove.Log), times from ``start_ns``."""
    out = []
    for t_ns, f in rec.fields(schemas.TOPIC_EVENTS, ("level", "message")):
        level, text = f["level"], f["message"]
        if isinstance(level, bool) or not isinstance(level, int) or not isinstance(text, str):
            raise RecordingError(
                f"{rec.path}: topic {schemas.TOPIC_EVENTS}: an event is not a foxglove.Log "
                "(level and message)"
            )
        out.append(Event((t_ns - start_ns) * 1e-9, LEVEL_NAMES.get(level, str(level)), text))
    return tuple(out)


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
    from_summary: bool = False  # read from the summary (a complete file), not scanned

    def session_json(self, key: str) -> Any:
        value = self.session.get(key)
        return None if value is None else json.loads(value)


def read_info(path: str | Path) -> RecordingInfo:
    """What ``logs info`` shows; every metadata field it reads is checked for its type."""
    rec = open_recording(path)
    session = rec.metadata(METADATA_START)
    end = rec.metadata(METADATA_END)
    recovery = rec.metadata(METADATA_RECOVERY)
    typed = check_metadata(METADATA_START, session, rec.path)
    check_metadata(METADATA_END, end, rec.path)
    check_metadata(METADATA_RECOVERY, recovery, rec.path)
    span = rec.span_ns
    start_ns = typed.get("start_wall_ns") or (span[0] if span else 0)
    found = events(rec, start_ns)  # may fall back to reading the whole file
    counts = rec.counts
    span = rec.span_ns
    return RecordingInfo(
        path=rec.path,
        size_bytes=rec.size_bytes,
        complete=rec.complete,
        problem=rec.problem,
        library=rec.library,
        counts=counts,
        span_s=(span[1] - span[0]) * 1e-9 if span else 0.0,
        session=session,
        end=end,
        recovery=recovery,
        events=found,
        from_summary=rec.from_summary,
    )


INFO_FORMAT = "liftcli-recording-info"
INFO_FORMAT_VERSION = 1


def info_document(info: RecordingInfo) -> dict[str, Any]:
    """``logs info --json``: stable keys (docs/sessions.md). A metadata record's fields are
    its strings, those liftcli reads typed (numbers, JSON objects and lists) as it reads them;
    an absent record is null."""

    def typed(name: str, record: dict[str, str]) -> dict[str, Any] | None:
        return {**record, **check_metadata(name, record, info.path)} if record else None

    return {
        "format": INFO_FORMAT,
        "format_version": INFO_FORMAT_VERSION,
        "path": str(info.path),
        "size_bytes": info.size_bytes,
        "complete": info.complete,
        "problem": info.problem or None,
        "read_from": "summary" if info.from_summary else "scan",
        "library": info.library,
        "messages": dict(sorted(info.counts.items())),
        "span_s": info.span_s,
        "session": typed(METADATA_START, info.session),
        "end": typed(METADATA_END, info.end),
        "recovery": typed(METADATA_RECOVERY, info.recovery),
        "events": [{"t_s": e.t_s, "level": e.level, "message": e.message} for e in info.events],
    }
