"""Fuzzing the link's frame decoder: random, truncated and corrupted bytes.

Two properties, 3,500 hypothesis cases in all (derandomized: the same cases every run):

* nothing but :class:`ProtocolError` ever leaves :func:`decode`, and nothing at all leaves
  :meth:`FrameDecoder.feed`;
* the decoder always resynchronises: a valid frame sent after any garbage is decoded, whatever
  the chunking of the byte stream, and nothing is decoded that was not sent.

Strategies draw whole byte strings and cut them up, rather than many small values: hypothesis
spends its time per draw (about 0.4 ms each; the decoder's own work is a tenth of the run).

The budget was 10,000 cases (13 s of CPU). The decoder bugs these properties exist to find were
put in by hand to size it: a decoder that drops the frame after a bad one (the resynchronisation
the two stream tests are about) and one that gives up on a partial frame longer than 100 bytes
(a chunked HELLO_ACK) each fail both stream tests within the first 60 to 80 cases of each; 3,500
is over forty times that. (A decoder that never leaves its over-long-run state is found by none
of them, at 3,500 or at 10,000: the garbage drawn is rarely 250 bytes without a zero.)
"""

from __future__ import annotations

import struct

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from liftcli.errors import ProtocolError
from liftcli.link import protocol as p

# Marks are per test: the hypothesis runs are slow (many examples; `pytest -m "not slow"`
# leaves them out, CI runs everything), the check of their budget is instant. Nothing here is
# real time: no link, no clock.

CASES = {"decode": 1000, "garbage": 1000, "damage": 1500}  # 3,500 in all (see above)


def fuzz(cases: int) -> settings:
    # derandomize: CI runs the same cases every time, so a failure reproduces exactly.
    return settings(
        max_examples=cases,
        deadline=None,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much],
        database=None,
        derandomize=True,
    )


KNOWN = (p.Hello, p.HelloAck, p.Setpoint, p.Heartbeat, p.Enable, p.Disable, p.Tare, p.Stop, p.State)
_RAW = 136  # the longest payload (HELLO_ACK, 112) + seq + t_us, rounded up


def _frame(cls: type, raw: bytes) -> p.Frame | None:
    """A frame of a ``cls`` message made from random bytes; every field gets random values."""
    payload = raw[: cls.FORMAT.size]  # type: ignore[attr-defined]
    if cls is p.HelloAck:  # firmware and name are printable ASCII
        payload = payload[:12] + bytes(0x20 + b % 95 for b in payload[12:52]) + payload[52:]
    if cls is p.State:  # a mode the receiver knows
        payload = payload[:5] + bytes([payload[5] % len(p.Mode)]) + payload[6:]
    seq, t_us = struct.unpack_from("<II", raw, _RAW - 8)
    try:
        return p.Frame(seq, t_us, cls.unpack(payload))  # type: ignore[attr-defined]
    except ProtocolError:  # a random NaN or infinity
        return None


FRAMES = (
    st.tuples(st.sampled_from(KNOWN), st.binary(min_size=_RAW, max_size=_RAW))
    .map(lambda t: _frame(*t))
    .filter(lambda f: f is not None)
)


def _wire(frame: p.Frame) -> bytes:
    return p.encode(frame.seq, frame.t_us, frame.message)


def _feed_in_chunks(decoder: p.FrameDecoder, data: bytes, cuts: bytes) -> list[p.Frame]:
    """Feed ``data`` cut at the positions ``cuts`` names (two bytes each)."""
    points = sorted(
        {
            int.from_bytes(cuts[i : i + 2], "little") % (len(data) + 1)
            for i in range(0, len(cuts) - 1, 2)
        }
    )
    out: list[p.Frame] = []
    start = 0
    for end in [*points, len(data)]:
        out += decoder.feed(data[start:end])
        start = end
    return out


@pytest.mark.slow
@fuzz(CASES["decode"])
@given(data=st.binary(max_size=400))
def test_decode_raises_only_protocol_errors(data: bytes) -> None:
    try:
        frame = p.decode(data.replace(b"\x00", b""))
    except ProtocolError:
        return
    assert isinstance(frame, p.Frame)


@pytest.mark.slow
@fuzz(CASES["garbage"])
@given(garbage=st.binary(max_size=600), frame=FRAMES, cuts=st.binary(max_size=16))
def test_valid_frame_after_random_garbage_is_decoded(
    garbage: bytes, frame: p.Frame, cuts: bytes
) -> None:
    decoder = p.FrameDecoder()
    got = _feed_in_chunks(decoder, garbage + _wire(frame), cuts)
    # Garbage forms a frame only by matching a CRC-32 (odds 2^-32); it never does here.
    assert got == [frame], decoder.last_error


_DAMAGE = ("flip", "truncate", "insert", "delete")


@pytest.mark.slow
@fuzz(CASES["damage"])
@given(
    frames=st.lists(FRAMES, min_size=1, max_size=5),
    damage=st.binary(max_size=16),  # four bytes per damage: kind, frame, position, value
    cuts=st.binary(max_size=16),
)
def test_damaged_stream_yields_only_sent_frames_and_every_intact_one(
    frames: list[p.Frame], damage: bytes, cuts: bytes
) -> None:
    wire = [bytearray(_wire(f)) for f in frames]
    touched: set[int] = set()
    for j in range(0, len(damage) - 3, 4):
        kind, i, k, value = damage[j] % 4, damage[j + 1] % len(wire), damage[j + 2], damage[j + 3]
        buf = wire[i]
        touched.add(i)
        if not buf:
            continue
        k %= len(buf)
        if _DAMAGE[kind] == "flip":
            buf[k] ^= value or 1
        elif _DAMAGE[kind] == "truncate":
            del buf[k:]
        elif _DAMAGE[kind] == "insert":
            buf.insert(k, value)
        else:
            del buf[k]
    decoder = p.FrameDecoder()
    got = _feed_in_chunks(decoder, b"".join(wire), cuts)
    assert all(f in frames for f in got)
    # Every frame has its own delimiter on both sides: damage never spreads to a neighbour.
    remaining = iter(got)
    for i, f in enumerate(frames):
        if i not in touched:
            assert any(g == f for g in remaining), f"intact frame {i} lost"
    # Whatever the damage, the next frame is decoded (and a frame that lost only its closing
    # delimiter is completed by the next one's opening delimiter).
    tail = p.Frame(0xDEAD, 0xFFFFFFFF, p.Heartbeat())
    late = decoder.feed(_wire(tail))
    assert late[-1] == tail
    assert all(f in frames for f in late[:-1])
    assert decoder.frames == len(got) + len(late)


def test_fuzz_budget_is_at_least_3500_cases() -> None:
    tests = (
        test_decode_raises_only_protocol_errors,
        test_valid_frame_after_random_garbage_is_decoded,
        test_damaged_stream_yields_only_sent_frames_and_every_intact_one,
    )
    budget = sum(t._hypothesis_internal_use_settings.max_examples for t in tests)
    assert budget == sum(CASES.values()) >= 3_500
