"""Hostile recordings: well-formed MCAP files whose content is wrong, written with the mcap library.

:func:`hostile_copy` rewrites a real recording record by record with ``mcap.writer.Writer``
(not with liftcli's writer, so liftcli's own assumptions are not baked in), changing what it is
told to: a metadata field's value (or removing it), a topic's schema data or name, or the
payload of a topic's messages. The result is a complete, indexed, CRC-correct MCAP file that
only liftcli's checks can refuse.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path

from liftcli.recording.mcapio import scan

DELETE = object()  # as a metadata value: remove the field

MetadataEdits = Mapping[str, Mapping[str, object]]  # record name -> field -> value or DELETE


def hostile_copy(
    source: Path,
    dest: Path,
    *,
    metadata: MetadataEdits | None = None,
    schema_data: Mapping[str, bytes] | None = None,
    schema_name: Mapping[str, str] | None = None,
    payload: Mapping[str, Callable[[int, bytes], bytes]] | None = None,
) -> Path:
    """``source`` rewritten to ``dest`` with the edits applied.

    ``metadata``: ``{"liftcli.session": {"start_wall_ns": "abc", "faults": DELETE}}``;
    ``schema_data`` / ``schema_name``: by topic, the schema record's new data or name;
    ``payload``: by topic, ``f(index, data) -> data`` applied to each message of the topic.
    """
    from mcap.writer import CompressionType, Writer

    found = scan(source)
    edits = metadata or {}
    with dest.open("wb") as fh:
        w = Writer(fh, compression=CompressionType.ZSTD)
        w.start(profile=found.profile, library=found.library)
        for name, data in found.metadata:
            changed = dict(data)
            for key, value in edits.get(name, {}).items():
                if value is DELETE:
                    changed.pop(key, None)
                else:
                    changed[key] = str(value)
            w.add_metadata(name, changed)
        channel_ids: dict[str, int] = {}
        for topic, ch in found.channels.items():
            assert ch.schema is not None
            sid = w.register_schema(
                (schema_name or {}).get(topic, ch.schema.name),
                ch.schema.encoding,
                (schema_data or {}).get(topic, ch.schema.data),
            )
            channel_ids[topic] = w.register_channel(topic, ch.message_encoding, sid, ch.metadata)
        counts: dict[str, int] = {}
        for m in found.messages:
            data = m.data
            if payload and m.topic in payload:
                data = payload[m.topic](counts.get(m.topic, 0), data)
            counts[m.topic] = counts.get(m.topic, 0) + 1
            w.add_message(channel_ids[m.topic], m.log_time_ns, data, m.publish_time_ns, m.sequence)
        w.finish()
    return dest


def record_boundaries(path: Path) -> list[tuple[int, int, int]]:
    """(offset, opcode, total length) of every top-level record after the magic, in order."""
    import struct

    data = path.read_bytes()
    out = []
    offset = 8
    while offset + 9 <= len(data):
        opcode, length = struct.unpack_from("<BQ", data, offset)
        out.append((offset, opcode, 9 + length))
        offset += 9 + length
        if opcode == 0x02:  # the footer; the closing magic follows
            break
    return out
