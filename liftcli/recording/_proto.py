"""Protobuf's wire format read by hand, in pure Python, where importing ``protobuf`` costs more
than the work: a schema's field table (the ``FileDescriptorSet`` an MCAP schema record holds)
and the few flat messages ``logs info`` shows (its events, ``foxglove.Log``).

Why by hand: ``logs info`` on a complete file reads a few kilobytes. Importing ``protobuf``
and ``mcap_protobuf``'s decoder for them took about 18 ms of its 150 ms (issue 11 point 6:
within 3x of the ``mcap`` library's summary read, ``benchmarks/bench_logs_info.py``).

It reads only what is clean: a field in a wire type its schema type cannot have, a string that
is not UTF-8, a group, a cut varint or length: :class:`WireError`, and the caller decodes the
message with ``protobuf`` itself, so a damaged or unusual message gets protobuf's own answer.
``tests/test_proto.py`` checks it against ``protobuf`` (descriptors of every schema liftcli
writes, and random messages).
"""

from __future__ import annotations

import struct
from collections.abc import Iterator
from typing import Any

# FieldDescriptorProto.Type and .Label values
DOUBLE, FLOAT, INT64, UINT64, INT32, FIXED64, FIXED32, BOOL, STRING = 1, 2, 3, 4, 5, 6, 7, 8, 9
MESSAGE, BYTES, UINT32, ENUM, SFIXED32, SFIXED64, SINT32, SINT64 = 11, 12, 13, 14, 15, 16, 17, 18
REPEATED = 3
SCALAR = frozenset(
    {DOUBLE, FLOAT, INT64, UINT64, INT32, FIXED64, FIXED32, BOOL, UINT32, ENUM}
    | {SFIXED32, SFIXED64, SINT32, SINT64}
)
# the wire type each field type is written in (packed repeated fields aside)
WIRE_OF = {
    **dict.fromkeys((INT64, UINT64, INT32, BOOL, UINT32, ENUM, SINT32, SINT64), 0),
    **dict.fromkeys((DOUBLE, FIXED64, SFIXED64), 1),
    **dict.fromkeys((STRING, MESSAGE, BYTES), 2),
    **dict.fromkeys((FLOAT, FIXED32, SFIXED32), 5),
}
_FIXED = {DOUBLE: "<d", FIXED64: "<Q", SFIXED64: "<q", FLOAT: "<f", FIXED32: "<I", SFIXED32: "<i"}
_DEFAULTS = {STRING: "", BYTES: b"", BOOL: False, DOUBLE: 0.0, FLOAT: 0.0}

Fields = dict[str, tuple[int, int, int]]  # name -> (number, type, label)


class WireError(ValueError):
    """The bytes are not a clean protobuf message (see the module's docstring)."""


def _varint(buf: bytes, p: int) -> tuple[int, int]:
    value = shift = 0
    for i in range(p, min(p + 10, len(buf))):
        b = buf[i]
        value |= (b & 0x7F) << shift
        if b < 0x80:
            return value & 0xFFFF_FFFF_FFFF_FFFF, i + 1
        shift += 7
    raise WireError("a varint is cut or longer than 10 bytes")


def scan(buf: bytes) -> Iterator[tuple[int, int, Any]]:
    """(field number, wire type, value) of every field of the message ``buf``: an int for a
    varint, bytes for the others (8, 4 or the length-delimited payload)."""
    p, end = 0, len(buf)
    while p < end:
        tag, p = _varint(buf, p)
        number, wire = tag >> 3, tag & 7
        if number == 0:
            raise WireError("field number 0")
        if wire == 0:
            value, p = _varint(buf, p)
            yield number, wire, value
            continue
        if wire == 2:
            size, p = _varint(buf, p)
        elif wire in (1, 5):
            size = 8 if wire == 1 else 4
        else:
            raise WireError(f"wire type {wire} (groups are not read here)")
        if p + size > end:
            raise WireError("a field runs past the end of its message")
        yield number, wire, buf[p : p + size]
        p += size


def _last(buf: bytes, wanted: dict[int, int]) -> dict[int, Any]:
    """The last value of each wanted field (number -> wire type), as protobuf keeps it."""
    got: dict[int, Any] = {}
    for number, wire, value in scan(buf):
        if number in wanted:
            if wire != wanted[number]:
                raise WireError(f"field {number} in wire type {wire}")
            got[number] = value
    return got


def _text(raw: bytes) -> str:
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError:
        raise WireError("a string that is not UTF-8") from None


# ---------------------------------------------------------------------------------------------
# Schemas: descriptor.proto's numbers (FileDescriptorSet.file 1; FileDescriptorProto.package 2,
# .message_type 4; DescriptorProto.name 1, .field 2; FieldDescriptorProto.name 1, .number 3,
# .label 4, .type 5). An unset label or type reads as its enum's first value, as in protobuf.


def _field_row(buf: bytes) -> tuple[str, tuple[int, int, int]]:
    f = _last(buf, {1: 2, 3: 0, 4: 0, 5: 0})
    return _text(f.get(1, b"")), (f.get(3, 0), f.get(5, DOUBLE), f.get(4, 1))


def _message_table(buf: bytes) -> tuple[str, Fields]:
    name, table = "", {}
    for number, wire, value in scan(buf):
        if number == 1 and wire == 2:
            name = _text(value)
        elif number == 2 and wire == 2:
            field_name, row = _field_row(value)
            table[field_name] = row
        elif number in (1, 2):
            raise WireError(f"DescriptorProto field {number} in wire type {wire}")
    return name, table


def fields_of(descriptor_set: bytes, full_name: str) -> Fields | None:
    """name -> (number, type, label) of the top-level message ``full_name`` in a serialized
    ``FileDescriptorSet``; None if it has no such message. :class:`WireError` if it is not
    one."""
    for number, wire, file in scan(descriptor_set):
        if number != 1:
            continue
        if wire != 2:
            raise WireError("FileDescriptorSet.file in the wrong wire type")
        package, messages = "", []
        for num, w, value in scan(file):
            if num == 2 and w == 2:
                package = _text(value)
            elif num == 4 and w == 2:
                messages.append(value)
        for raw in messages:
            name, table = _message_table(raw)
            if (f"{package}.{name}" if package else name) == full_name:
                return table
    return None


def message_fields(schema: Any) -> Fields | None:
    """name -> (number, type, label) of an MCAP schema's message, or None if it is not a
    Protobuf schema that describes its message."""
    if schema is None or schema.encoding != "protobuf":
        return None
    try:
        return fields_of(bytes(schema.data), schema.name)
    except WireError:
        return None


# ---------------------------------------------------------------------------------------------
# Flat messages


def flat_fields(fields: Fields, names: tuple[str, ...]) -> bool:
    """True if every one of ``names`` is a singular scalar, string or bytes field (what
    :func:`decode_flat` reads)."""
    kinds = SCALAR | {STRING, BYTES}
    return all(n in fields and fields[n][1] in kinds and fields[n][2] != REPEATED for n in names)


def _signed(value: int, bits: int) -> int:
    value &= (1 << bits) - 1
    return value - (1 << bits) if value >> (bits - 1) else value


def _convert(kind: int, value: Any) -> Any:
    if kind in _FIXED:
        return struct.unpack(_FIXED[kind], value)[0]
    if kind == STRING:
        return _text(value)
    if kind == BYTES:
        return bytes(value)
    if kind == BOOL:
        return value != 0
    if kind in (INT32, ENUM):
        return _signed(value, 32)
    if kind == INT64:
        return _signed(value, 64)
    if kind == UINT32:
        return value & 0xFFFF_FFFF
    if kind in (SINT32, SINT64):
        value &= 0xFFFF_FFFF if kind == SINT32 else 0xFFFF_FFFF_FFFF_FFFF
        return (value >> 1) ^ -(value & 1)
    return value  # UINT64


def decode_flat(buf: bytes, fields: Fields, names: tuple[str, ...]) -> dict[str, Any]:
    """The fields ``names`` of the message ``buf`` (their defaults where absent), all of them
    singular scalar, string or bytes fields (:func:`flat_fields`); :class:`WireError` if the
    message is not clean."""
    wanted = {fields[n][0]: WIRE_OF[fields[n][1]] for n in names}
    got = _last(buf, wanted)
    out = {}
    for n in names:
        number, kind, _ = fields[n]
        out[n] = _convert(kind, got[number]) if number in got else _DEFAULTS.get(kind, 0)
    return out
