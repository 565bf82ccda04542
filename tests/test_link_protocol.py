"""The wire protocol (``docs/hardware-link.md``): codec, test vectors, decoder, budget, faults.

The test vectors printed in the document are checked here against the codec, so the document
and the code cannot drift apart.
"""

from __future__ import annotations

import dataclasses
import math
import random
import re
import struct
from pathlib import Path

import pytest
from hypothesis import example, given
from hypothesis import strategies as st

from liftcli.errors import InputError, ProtocolError
from liftcli.link import protocol as p
from liftcli.link.stats import LinkCounter, percentile

DOC = Path(__file__).resolve().parents[1] / "docs" / "hardware-link.md"

# The document's section 10 PLAN, as a 2.0 robot is sent it (no key postures).
PLAN_2_0 = p.PlanMsg(
    request=0x0A0B0C0E,
    direction=p.Direction.LIFT,
    sex=2,
    height_m=1.75,
    weight_kg=70.0,
    duration_s=26.0,
    profile="subject3",
    forces_n=(
        (257.5, 20.75, 5.5, 89.0),
        (260.0, 15.0, 2.0, 79.0),
        (269.5, 12.5, 3.0, 77.0),
        (252.5, 14.25, 5.5, 102.5),
        (239.5, 16.25, 7.25, 100.0),
    ),
)
# ... and as a 2.1 robot is: with this person's knots on the default robot.
PLAN_2_1 = dataclasses.replace(
    PLAN_2_0,
    keys=(
        p.KeyPosture(0.0, 0.3559, 1.3219, 0.4752),
        p.KeyPosture(5.0, 0.3544, 1.4161, 0.4388),
        p.KeyPosture(10.0, 0.3329, 1.4888, 0.431),
        p.KeyPosture(18.0, 0.318, 1.2898, 0.4516),
        p.KeyPosture(26.0, 0.2906, 1.2939, 0.4715),
    ),
)

# The examples of the document's section 10, as (seq, t_us, message). HELLO and HELLO_ACK are
# 2.0 peers' (minor 0): their bytes are the same in 2.1 but for that byte.
EXAMPLES = [
    (1, 0, p.Hello(rate_hz=100, nonce=0x12345678, minor=0)),
    (
        1,
        1500,
        p.HelloAck(
            nonce=0x12345678,
            firmware="fw 1.2.0",
            name="default piggyback robot",
            max_rate_hz=1000,
            watchdog_ms=100,
            sensors=p.Sensor(0xF),
            ankle_x_m=0.75,
            ankle_y_m=0.08,
            saddle_height_m=0.62,
            x=p.AxisInfo(-0.2, 0.8, 0.15, 0.3),
            y=p.AxisInfo(0.3, 1.5, 0.15, 0.3),
            alpha=p.AxisInfo(0.0, math.radians(80), math.radians(15), math.radians(30)),
            minor=0,
        ),
    ),
    (2, 2000, p.Tare(request=0x0A0B0C0D)),
    (3, 3000, PLAN_2_1),
    (5, 10000, p.Setpoint(0.5, 1.25, 0.5, 0.01, -0.02, 0.0, session_t_us=250000)),
    (
        4,
        10250,
        p.State(
            ack_seq=5,
            ack_result=p.Ack.OK,
            mode=p.Mode.ENABLED,
            fault=p.Fault.NONE,
            sample_seq=42,
            flags=p.StateFlag.TARED,
            rx_corrupt=0,
            rx_lost=0,
            x_m=0.5,
            y_m=1.25,
            alpha_rad=0.5,
            vx_m_s=0.01,
            vy_m_s=-0.02,
            valpha_rad_s=0.0,
            chest_n=250.0,
            armpit_n=20.0,
            foot_x_n=5.0,
            foot_y_n=90.0,
        ),
    ),
    (6, 20000, p.Heartbeat(session_t_us=260000)),
    (7, 30000, p.Stop(p.StopCause.SAFETY_LIMIT)),
    (1, 0, p.Busy(nonce=0x12345678)),
    (3, 3000, PLAN_2_0),  # last: the tests index the examples above
]


def _hex(data: bytes) -> str:
    return data.hex(" ")


def _f32(x: float) -> float:
    return struct.unpack("<f", struct.pack("<f", x))[0]


# --- checksum, COBS, the document's vectors --------------------------------------------------


def test_crc32_is_iso_hdlc() -> None:
    assert p.crc32(b"123456789") == 0xCBF43926
    assert p.crc32(b"") == 0


COBS_VECTORS = [
    (b"\x00", b"\x01\x01"),
    (b"\x00\x00", b"\x01\x01\x01"),
    (b"\x00\x11\x00", b"\x01\x02\x11\x01"),
    (b"\x11\x22\x00\x33", b"\x03\x11\x22\x02\x33"),
    (b"\x11\x22\x33\x44", b"\x05\x11\x22\x33\x44"),
    (b"\x11\x00\x00\x00", b"\x02\x11\x01\x01\x01"),
    (bytes(range(1, 255)), b"\xff" + bytes(range(1, 255))),
    (bytes(range(255)), b"\x01\xff" + bytes(range(1, 255))),
    (bytes(range(1, 256)), b"\xff" + bytes(range(1, 255)) + b"\x02\xff"),
    (b"", b"\x01"),
]


def _cobs_decode_by_groups(data: bytes) -> bytes | None:
    """COBS decoding as the standard states it, one group at a time (None: not valid COBS:
    a code byte of zero or past the end, or a zero anywhere, which COBS never writes)."""
    if b"\x00" in data:
        return None
    out, i = bytearray(), 0
    while i < len(data):
        code = data[i]
        if code == 0 or i + code > len(data):
            return None
        out += data[i + 1 : i + code]
        if code != 0xFF and i + code < len(data):
            out.append(0)
        i += code
    return bytes(out)


@given(st.binary(max_size=300))
@example(b"\x07\x00\x00\x00\x00\x00\x00")  # zeros inside a group: the reference took them
def test_cobs_decoding_is_the_standards_on_any_bytes(data: bytes) -> None:
    """Both of the decoder's paths (a frame under 255 bytes, and any longer run) read any
    bytes as the group-by-group definition does, and refuse what it refuses."""
    expected = _cobs_decode_by_groups(data)
    try:
        got: bytes | None = p.cobs_decode(data)
    except ProtocolError:
        got = None
    assert got == expected
    if expected is not None or b"\x00" in data:
        return
    assert p.cobs_decode(p.cobs_encode(data)) == data


@pytest.mark.parametrize(("data", "encoded"), COBS_VECTORS)
def test_cobs_matches_the_reference_vectors(data: bytes, encoded: bytes) -> None:
    assert p.cobs_encode(data) == encoded
    assert p.cobs_decode(encoded) == data
    assert b"\x00" not in encoded


@pytest.mark.parametrize(("seq", "t_us", "message"), EXAMPLES)
def test_document_vectors_are_what_the_codec_writes(seq: int, t_us: int, message: object) -> None:
    doc = DOC.read_text(encoding="utf-8")
    wire = p.encode(seq, t_us, message)  # type: ignore[arg-type]
    body = p.cobs_decode(wire[1:-1])
    assert f"body {_hex(body)}\n" in doc
    assert f"wire {_hex(wire)}\n" in doc
    frame = p.decode(wire[1:-1])  # floats come back as f32: compare what they encode to
    assert (frame.seq, frame.t_us) == (seq, t_us)
    assert p.encode(frame.seq, frame.t_us, frame.message) == wire


def test_every_vector_in_the_document_decodes_and_matches_its_body() -> None:
    doc = DOC.read_text(encoding="utf-8")
    bodies = re.findall(r"^    body ([0-9a-f ]+)$", doc, flags=re.M)
    wires = re.findall(r"^    wire ([0-9a-f ]+)$", doc, flags=re.M)
    assert len(bodies) == len(wires) == len(EXAMPLES)
    for body_hex, wire_hex in zip(bodies, wires, strict=True):
        wire = bytes.fromhex(wire_hex)
        assert wire[0] == 0 and wire[-1] == 0
        assert p.cobs_decode(wire[1:-1]) == bytes.fromhex(body_hex)
        p.decode(wire[1:-1])


def test_payload_sizes_are_the_documented_ones() -> None:
    doc = DOC.read_text(encoding="utf-8")
    sizes = {
        p.Hello: 8,
        p.HelloAck: 112,
        p.Setpoint: 28,
        p.Heartbeat: 4,
        p.Enable: 4,
        p.Disable: 4,
        p.Stop: 1,
        p.Tare: 4,
        p.PlanMsg: 204,  # 2.1's, with the key postures (2.0's 124: FORMAT, without them)
        p.State: 60,
        p.Busy: 4,
    }
    for cls, size in sizes.items():
        assert len(_default(cls).pack()) == size, cls
        assert cls.FORMAT.format.startswith("<")
        name = cls.TYPE.name
        row = re.search(
            rf"^\| 0x{int(cls.TYPE):02x} \| {name} \| [^|]+ \| (\d+) \| (\d+) \|", doc, re.M
        )
        assert row is not None, name
        assert int(row.group(1)) == size
        assert int(row.group(2)) == len(p.encode(1, 0, _default(cls)))
        if size:
            assert f"Struct `{cls.FORMAT.format}`" in doc, name
    assert p.PlanMsg.FORMAT.size + p.PlanMsg.KEYS_FORMAT.size == sizes[p.PlanMsg]
    assert f"Struct `{p.PlanMsg.KEYS_FORMAT.format}`, 80 bytes, 204 in all" in doc
    assert "| 0x08 | PLAN | host → robot | 204 | 220 | STATE (to a 2.0 robot: 124 and 140 " in doc
    assert len(p.encode(1, 0, PLAN_2_0)) == 140


def _default(cls: type) -> p.Message:
    for _, _, message in EXAMPLES:
        if type(message) is cls:
            return message
    return cls()


# --- decoding: errors are ProtocolError, with a reason ----------------------------------------


def _body(seq: int, t_us: int, message: p.Message) -> bytearray:
    return bytearray(p.cobs_decode(p.encode(seq, t_us, message)[1:-1]))


def _reframe(body: bytes, *, fix_crc: bool) -> bytes:
    if fix_crc:
        body = body[:-4] + struct.pack("<I", p.crc32(body[:-4]))
    return p.cobs_encode(body)


def test_a_flipped_bit_fails_the_checksum() -> None:
    body = _body(3, 0, p.Setpoint(0.1, 0.2, 0.3, 0.0, 0.0, 0.0))
    body[12] ^= 0x10
    with pytest.raises(ProtocolError, match="checksum"):
        p.decode(_reframe(bytes(body), fix_crc=False))


def test_short_frames_and_short_payloads_are_refused() -> None:
    with pytest.raises(ProtocolError, match="shorter than header"):
        p.decode(p.cobs_encode(b"\x03\x00\x00"))
    body = _body(3, 0, p.Setpoint(0.1, 0.2, 0.3, 0.0, 0.0, 0.0))
    cut = body[:-8] + body[-4:]  # four payload bytes fewer
    with pytest.raises(ProtocolError, match="SETPOINT payload of 24 bytes, expected 28"):
        p.decode(_reframe(bytes(cut), fix_crc=True))


def test_a_longer_payload_from_a_newer_minor_version_is_read() -> None:
    body = _body(9, 5, p.Setpoint(0.1, 0.2, 0.3, 0.0, 0.0, 0.0, -5))
    longer = body[:-4] + b"\x01\x02\x03\x04" + body[-4:]
    frame = p.decode(_reframe(bytes(longer), fix_crc=True))
    assert frame == p.Frame(9, 5, p.Setpoint(_f32(0.1), _f32(0.2), _f32(0.3), 0.0, 0.0, 0.0, -5))


def test_an_unknown_type_is_passed_on_not_refused() -> None:
    frame = p.decode(p.encode(4, 7, p.Unknown(0x42, b"abc"))[1:-1])
    assert frame == p.Frame(4, 7, p.Unknown(0x42, b"abc"))


def test_non_finite_numbers_and_bad_codes_are_malformed() -> None:
    nan = _body(1, 0, p.Setpoint(0.1, 0.2, 0.3, 0.0, 0.0, 0.0))
    nan[9:13] = struct.pack("<f", math.nan)
    with pytest.raises(ProtocolError, match=r"SETPOINT: x_m is not a finite number \(nan\)"):
        p.decode(_reframe(bytes(nan), fix_crc=True))
    inf = _body(1, 1500, EXAMPLES[1][2])
    inf[9 + 68 : 9 + 72] = struct.pack("<f", math.inf)  # x_max_m
    with pytest.raises(ProtocolError, match=r"HELLO_ACK: x_max_m is not a finite number \(inf\)"):
        p.decode(_reframe(bytes(inf), fix_crc=True))
    state = _body(1, 0, EXAMPLES[5][2])
    state[9 + 5] = 9  # mode
    with pytest.raises(ProtocolError, match="unknown mode 9"):
        p.decode(_reframe(bytes(state), fix_crc=True))
    ack = _body(1, 0, EXAMPLES[1][2])
    ack[9 + 12] = 0xC3  # firmware
    with pytest.raises(ProtocolError, match="firmware is not printable ASCII"):
        p.decode(_reframe(bytes(ack), fix_crc=True))


def test_the_link_clock_wraps_modulo_two_to_the_32() -> None:
    assert p.decode(p.encode(1, (1 << 32) + 7, p.Heartbeat())[1:-1]).t_us == 7
    assert p.t_us_elapsed(0xFFFFFFF0, 0x10) == 0x20


def test_encode_refuses_what_a_frame_cannot_hold() -> None:
    with pytest.raises(struct.error):
        p.encode(1, 0, p.Heartbeat(1 << 31))  # session_t_us is an i32
    with pytest.raises(ProtocolError, match="longer than 16"):
        p.encode(1, 0, p.HelloAck(**{**EXAMPLES[1][2].__dict__, "firmware": "x" * 17}))
    with pytest.raises(ProtocolError, match="exceeds 250"):
        p.encode(1, 0, p.Unknown(0x42, bytes(300)))


def test_seq_wraps_modulo_two_to_the_32() -> None:
    assert p.decode(p.encode(1 << 32, 0, p.Heartbeat())[1:-1]).seq == 0
    assert p.seq_gap(0xFFFFFFFF, 0) == 0
    assert p.seq_gap(0xFFFFFFFE, 1) == 2
    assert p.seq_gap(5, 6) == 0


# --- the stream decoder --------------------------------------------------------------------


def test_decoder_takes_a_stream_one_byte_at_a_time() -> None:
    wire = b"".join(p.encode(s, t, m) for s, t, m in EXAMPLES)
    decoder = p.FrameDecoder()
    got = [f for i in range(len(wire)) for f in decoder.feed(wire[i : i + 1])]
    assert b"".join(p.encode(f.seq, f.t_us, f.message) for f in got) == wire
    assert decoder.corrupt == 0


def test_decoder_counts_line_noise_once_and_recovers() -> None:
    decoder = p.FrameDecoder()
    assert decoder.feed(b"\x55" * 1000) == []
    assert decoder.feed(b"\x55" * 1000) == []
    assert decoder.corrupt == 1
    assert decoder.last_error is not None and "no delimiter" in str(decoder.last_error)
    frame = p.Frame(8, 1, p.Heartbeat())
    assert decoder.feed(p.encode(8, 1, p.Heartbeat())) == [frame]
    assert decoder.corrupt == 1


def test_decoder_skips_idle_delimiters_silently() -> None:
    decoder = p.FrameDecoder()
    assert decoder.feed(b"\x00" * 10 + p.encode(1, 0, p.Enable()) + b"\x00" * 3) == [
        p.Frame(1, 0, p.Enable())
    ]
    assert decoder.corrupt == 0


def test_decoder_reset_drops_a_partial_frame() -> None:
    decoder = p.FrameDecoder()
    wire = p.encode(1, 0, p.Disable())
    decoder.feed(wire[:-1])
    decoder.reset()
    assert decoder.feed(b"\x00") == []
    assert decoder.corrupt == 0


# --- statistics and the tolerance budget -------------------------------------------------------


def test_percentile_is_numpys_linear_rule() -> None:
    numpy = pytest.importorskip("numpy")
    values = sorted([3.0, 1.0, 4.0, 1.5, 9.0, 2.6, 5.0])
    for q in (0, 10, 50, 90, 99, 100):
        assert percentile(values, q) == pytest.approx(float(numpy.percentile(values, q)))
    assert math.isnan(percentile([], 50))


def test_budget_allows_twelve_unanswered_in_a_hundred_not_thirteen() -> None:
    counter = LinkCounter()
    for i in range(100):
        counter.on_sent()
        if i % 8 == 0 and i < 96:  # 0, 8, ..., 88: twelve
            counter.on_lost()
        else:
            counter.on_answered(0.001)
    assert counter.lost == 12
    assert counter.budget_problem() is None
    counter.on_sent()
    counter.on_answered(0.001)  # the first loss leaves the window ...
    assert counter.budget_problem() is None
    for _ in range(2):  # ... two more come in
        counter.on_sent()
        counter.on_lost()
    problem = counter.budget_problem()
    assert problem == "13 of the last 100 frames went unanswered (budget 12 in 100)"
    # ... and a window later it has passed.
    for _ in range(100):
        counter.on_sent()
        counter.on_answered(0.001)
    assert counter.budget_problem() is None
    assert counter.lost == 14 and counter.sent == 203


def test_budget_for_corrupt_frames_looks_at_the_last_hundred_sent() -> None:
    counter = LinkCounter()
    for _ in range(12):
        counter.on_sent()
        counter.on_corrupt()
    assert counter.budget_problem() is None
    counter.on_sent()
    counter.on_corrupt()
    assert counter.budget_problem() == ("13 corrupt frames arrived within the last 100 (budget 12)")
    for _ in range(100):
        counter.on_sent()
    assert counter.budget_problem() is None


def test_stats_snapshot_and_metadata() -> None:
    counter = LinkCounter()
    for rtt in (0.001, 0.002, 0.003):
        counter.on_sent()
        counter.on_received()
        counter.on_answered(rtt)
    stats = counter.snapshot()
    assert (stats.sent, stats.received, stats.answered, stats.lost) == (3, 3, 3, 0)
    assert stats.rtt_p50_ms == pytest.approx(2.0)
    assert stats.rtt_max_ms == pytest.approx(3.0)
    meta = stats.to_metadata()
    assert meta["link_frames_sent"] == "3" and meta["link_rtt_p50_ms"] == "2.0000"
    assert all(k.startswith("link_") and isinstance(v, str) for k, v in meta.items())
    assert LinkCounter().snapshot().to_metadata()["link_rtt_p99_ms"] == "nan"


# --- the emulator's fault syntax (the mock's parser, plus the link's kinds) --------------------


def test_link_faults_parse_with_the_mocks_syntax() -> None:
    from liftcli.link.emulator import LinkFault, parse_emulator_faults
    from liftcli.robot.faults import Fault

    link, robot = parse_emulator_faults(
        [
            "drop:0.05@2",
            "corrupt",
            "delay:0.03",
            "disconnect@4.5",
            "silence@3",
            "sensor-freeze@1",
            "axis-fault:x@2",
        ]
    )
    assert link == (
        LinkFault("drop", 2.0, 0.05),
        LinkFault("corrupt", -math.inf, 0.1),  # without @T_S: from the start, before the lift
        LinkFault("delay", -math.inf, 0.03),
        LinkFault("disconnect", 4.5),
        LinkFault("silence", 3.0),
    )
    assert robot == (Fault("sensor-freeze", 1.0), Fault("axis-fault", 2.0, axis="x"))
    assert [f.spec() for f in link] == [
        "drop:0.05@2",
        "corrupt:0.1",
        "delay:0.03",
        "disconnect@4.5",
        "silence@3",
    ]


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("drop:1.5", "fraction 1.5 is outside 0-1"),
        ("drop:x", "fraction 'x' is not a number"),
        ("delay:-1", "delay -1 s is outside 0-10 s"),
        ("silence:3", "silence takes no value"),
        ("disconnect@inf", "not a finite number"),
        ("jam@2", "fault kind 'jam' is not one of: drop, corrupt"),
        ("io-error@2", "belongs to the recording"),
        ("axis-fault:z", "axis 'z' is not one of"),
        ("@@", "is not valid"),
    ],
)
def test_bad_link_faults_are_input_errors(text: str, message: str) -> None:
    from liftcli.link.emulator import parse_emulator_fault

    with pytest.raises(InputError, match=re.escape(message)):
        parse_emulator_fault(text)


@pytest.mark.parametrize(
    ("url", "expected"),
    [
        ("tcp://127.0.0.1:5757", ("127.0.0.1", 5757)),
        ("tcp://localhost:0", ("localhost", 0)),
        ("tcp://[::1]:80", ("::1", 80)),
    ],
)
def test_listen_addresses(url: str, expected: tuple[str, int]) -> None:
    from liftcli.link.emulator import parse_listen

    assert parse_listen(url) == expected


@pytest.mark.parametrize(
    ("url", "message"),
    [
        ("127.0.0.1:5757", "write tcp://HOST:PORT"),
        ("tcp://127.0.0.1", "give a port"),
        ("tcp://127.0.0.1:99999", "0-65535"),
        ("tcp://10.0.0.2:5757", "loopback only"),
        ("tcp://robot.local:5757", "not an IP address"),
    ],
)
def test_bad_listen_addresses(url: str, message: str) -> None:
    from liftcli.link.emulator import parse_listen

    with pytest.raises(InputError, match=re.escape(message)):
        parse_listen(url)


def test_a_remote_listen_address_needs_allow_remote() -> None:
    from liftcli.link.emulator import parse_listen

    assert parse_listen("tcp://0.0.0.0:5757", allow_remote=True) == ("0.0.0.0", 5757)


@pytest.mark.parametrize(
    ("url", "expected"),
    [
        ("socket://127.0.0.1:5757", ("socket://127.0.0.1:5757", None)),
        ("/dev/ttyUSB0", ("/dev/ttyUSB0", 921600)),
        ("/dev/ttyUSB0@115200", ("/dev/ttyUSB0", 115200)),
        ("COM3", ("COM3", 921600)),
    ],
)
def test_port_addresses(url: str, expected: tuple[str, int | None]) -> None:
    from liftcli.link.client import parse_port

    assert parse_port(url) == expected


@pytest.mark.parametrize(
    ("url", "message"),
    [
        ("", "link is empty"),
        ("tcp://127.0.0.1:5757", "write socket://HOST:PORT"),
        ("/dev/ttyUSB0@fast", "baud rate 'fast' is not a positive integer"),
    ],
)
def test_bad_port_addresses(url: str, message: str) -> None:
    from liftcli.link.client import parse_port

    with pytest.raises(InputError, match=re.escape(message)):
        parse_port(url)


# --- the document's C code, compiled with AddressSanitizer -----------------------------------


def _c_function(doc: str, signature: str) -> str:
    start = doc.index(signature)
    end = doc.index("\n}\n", start) + 3
    return doc[start:end]


_C_HARNESS = r"""
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <stdbool.h>

%(functions)s

static size_t bound(size_t n) { size_t g = (n + 253) / 254; return n + (g > 1 ? g : 1); }

/* One case per line on stdin: "hex-data hex-cobs"; prints one verdict per case. */
int main(void) {
    char a[2048], b[2048];
    while (scanf("%%2047s %%2047s", a, b) == 2) {
        size_t n = strcmp(a, "-") ? strlen(a) / 2 : 0, m = strlen(b) / 2;
        uint8_t *src = malloc(n ? n : 1), *want = malloc(m);
        for (size_t i = 0; i < n; i++) sscanf(a + 2 * i, "%%2hhx", &src[i]);
        for (size_t i = 0; i < m; i++) sscanf(b + 2 * i, "%%2hhx", &want[i]);
        uint8_t *dst = malloc(bound(n));            /* exactly the documented bound */
        size_t out = cobs_encode(src, n, dst);
        int enc_ok = out == m && out <= bound(n) && memcmp(dst, want, m) == 0;
        uint8_t *buf = malloc(m);                   /* decode in place, exact size */
        memcpy(buf, want, m);
        int len = cobs_decode(buf, m);
        int dec_ok = len == (int)n && memcmp(buf, src, n) == 0;
        printf("%%d %%d\n", enc_ok, dec_ok);
        free(src); free(want); free(dst); free(buf);
    }
    uint8_t zero_code[3] = {0x02, 0x11, 0x00};      /* a 0x00 code byte: rejected, no hang */
    uint8_t bad[3] = {0x02, 0x11, 0x00};
    memcpy(bad, zero_code, 3);
    uint8_t *tail = malloc(2); tail[0] = 0x00; tail[1] = 0x05;
    printf("zero %%d %%d\n", cobs_decode(tail, 2), cobs_decode(bad + 2, 1));
    free(tail);
    uint8_t check[9] = {'1','2','3','4','5','6','7','8','9'};
    printf("crc %%08x\n", crc32(check, 9));
    return 0;
}
"""


@pytest.mark.subprocess
def test_the_documents_c_code_is_memory_safe_and_matches_the_vectors(tmp_path: Path) -> None:
    import shutil
    import subprocess

    gcc = shutil.which("gcc")
    if gcc is None:
        pytest.skip("gcc is not installed")
    doc = DOC.read_text(encoding="utf-8")
    functions = "\n".join(
        _c_function(doc, sig)
        for sig in (
            "int cobs_decode(uint8_t *p, size_t n) {",
            "uint32_t crc32(const uint8_t *p, size_t n) {",
            "size_t cobs_encode(const uint8_t *src, size_t n, uint8_t *dst) {",
        )
    )
    source = tmp_path / "cobs.c"
    source.write_text(_C_HARNESS % {"functions": functions}, encoding="utf-8")
    exe = tmp_path / "cobs"
    subprocess.run(
        [gcc, "-std=c99", "-Wall", "-Werror", "-g", "-fsanitize=address,undefined",
         "-fno-sanitize-recover=all", str(source), "-o", str(exe)],
        check=True, capture_output=True, text=True,
    )  # fmt: skip
    rng = random.Random(12)
    cases = [(data, p.cobs_encode(data)) for data, _ in COBS_VECTORS]
    cases += [(bytes(rng.choice((0, 1, 255)) for _ in range(n)), b"") for n in (1, 253, 254)]
    cases += [(bytes(rng.randrange(1, 256) for _ in range(n)), b"") for n in (253, 254, 255, 508)]
    cases += [(bytes(rng.randrange(256) for _ in range(n)), b"") for n in range(0, 600, 7)]
    cases = [(d, e or p.cobs_encode(d)) for d, e in cases]
    stdin = "".join(f"{d.hex() or '-'} {e.hex()}\n" for d, e in cases)
    run = subprocess.run(
        [str(exe)], input=stdin, capture_output=True, text=True, timeout=30,
        env={"ASAN_OPTIONS": "detect_leaks=1:abort_on_error=0"},
    )  # fmt: skip
    assert run.returncode == 0, run.stderr
    lines = run.stdout.splitlines()
    assert lines[: len(cases)] == ["1 1"] * len(cases)
    assert lines[len(cases)] == "zero -1 -1"
    assert lines[len(cases) + 1] == "crc cbf43926"


@given(st.binary(max_size=1200))
def test_cobs_stays_within_the_documented_bound(data: bytes) -> None:
    encoded = p.cobs_encode(data)
    assert len(encoded) <= p.cobs_max_len(len(data))
    assert len(encoded) <= len(data) + 1 + len(data) // 254
    assert p.cobs_decode(encoded) == data


def test_the_bound_is_reached_by_the_255_byte_vector() -> None:
    data = bytes(range(1, 256))
    assert len(p.cobs_encode(data)) == 257 == p.cobs_max_len(255)
    assert len(p.cobs_encode(bytes(range(1, 255)))) == 255 == p.cobs_max_len(254)


def test_a_zero_code_byte_is_rejected() -> None:
    with pytest.raises(ProtocolError):
        p.cobs_decode(b"\x00\x05")
