"""A flipped byte costs its chunk, not the rest of the file: the recovery scan
(:func:`liftcli.recording.mcapio.scan`) and the columnar reader (``review``, ``replay``) skip a
damaged chunk and read the records after it, and say so; any other damaged record still ends
the read. One policy, :class:`liftcli.recording.mcapio.Skipped`, for both walkers."""

from __future__ import annotations

import struct
from pathlib import Path
from types import SimpleNamespace

import pytest
from conftest import START_WALL_NS, demo_start_metadata
from mcap.reader import make_reader

from liftcli.recording import schemas
from liftcli.recording.mcapio import (
    OP_METADATA,
    PREFIX,
    cut_or_damaged,
    ended_by_damage,
    read_past_damage,
    scan,
)
from liftcli.recording.reader import Recording, open_recording
from liftcli.recording.recovery import recover
from liftcli.recording.writer import SessionRecorder

CYCLES = 100  # 1 s at 100 Hz: 20 chunks of 50 ms


@pytest.fixture(scope="module")
def crash_safe(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A second of states as the recorder writes them while a session runs: a chunk every
    50 ms, uncompressed, complete and not compacted."""
    path = tmp_path_factory.mktemp("damaged") / "s.mcap"
    rec = SessionRecorder(path, compact=False)
    rec.begin(START_WALL_NS, demo_start_metadata(1.0))
    for k in range(CYCLES):
        t_ns = k * 10_000_000
        state = SimpleNamespace(t_s=k / 100, seq=k, x_m=0.4 + k * 1e-4, y_m=1.2, alpha_rad=0.45,
                                vx_m_s=0.0, vy_m_s=0.0, valpha_rad_s=0.0, chest_n=250.0,
                                armpit_n=10.0, foot_x_n=5.0, foot_y_n=90.0, flags=0)  # fmt: skip
        rec.state(t_ns, state, True)
        rec.maybe_flush(t_ns)
    rec.finish({"outcome": "completed", "reason": "lift complete"})
    return path


def _chunks(path: Path) -> list[tuple[int, int]]:
    """(offset, length) of every chunk record, from the file's index."""
    with path.open("rb") as fh:
        summary = make_reader(fh).get_summary()
    assert summary is not None
    return [(c.chunk_start_offset, c.chunk_length) for c in summary.chunk_indexes]


def _flipped(source: Path, out: Path, *offsets: int) -> Path:
    data = bytearray(source.read_bytes())
    for at in offsets:
        data[at] ^= 0x55
    out.write_bytes(bytes(data))
    return out


def _state_seqs(path: Path) -> list[int]:
    return [int(m.sequence) for m in scan(path).messages if m.topic == schemas.TOPIC_STATE]


def _middle(chunk: tuple[int, int]) -> int:
    return chunk[0] + chunk[1] - 8  # inside the chunk's records, before its end


def test_a_damaged_chunk_costs_its_own_messages_and_no_others(
    crash_safe: Path, tmp_path: Path
) -> None:
    chunks = _chunks(crash_safe)
    assert len(chunks) >= 10
    offset, length = chunks[len(chunks) // 2]
    damaged = _flipped(crash_safe, tmp_path / "d.mcap", _middle((offset, length)))
    whole, found = scan(crash_safe), scan(damaged)
    assert whole.complete and not found.complete
    assert found.problem.startswith(f"the record at offset {offset} is damaged (")
    assert read_past_damage(found.problem) and cut_or_damaged(found.problem) == "damaged"
    assert found.dropped_bytes == length  # the chunk record, and nothing else
    # the end record is past the damage, and read
    assert found.metadata_named("liftcli.session.end")["outcome"] == "completed"
    lost = sorted(set(_state_seqs(crash_safe)) - set(_state_seqs(damaged)))
    assert 0 < len(lost) <= 6 and lost == list(range(lost[0], lost[-1] + 1))  # one 50 ms
    assert _state_seqs(damaged)[-1] == CYCLES  # the last state (seq 1-based) is kept
    # the columnar reader (review, replay) reads the same messages and says the same
    rec = open_recording(damaged)
    columns = rec.columns(schemas.TOPIC_STATE, ("seq",))
    assert [int(s) for s in columns.values["seq"]] == [
        k for k in range(CYCLES) if k + 1 not in lost
    ]
    assert not rec.complete and read_past_damage(rec.problem)


def test_recover_keeps_what_follows_a_damaged_chunk(crash_safe: Path, tmp_path: Path) -> None:
    chunks = _chunks(crash_safe)
    damaged = _flipped(crash_safe, tmp_path / "d.mcap", _middle(chunks[3]))
    done = recover(damaged, tmp_path / "r.mcap")
    assert not done.was_complete and done.dropped_bytes == chunks[3][1]
    assert scan(tmp_path / "r.mcap").complete
    assert _state_seqs(tmp_path / "r.mcap") == _state_seqs(damaged)
    assert len(_state_seqs(damaged)) >= CYCLES - 6


def test_two_damaged_chunks_are_both_skipped_and_counted(crash_safe: Path, tmp_path: Path) -> None:
    chunks = _chunks(crash_safe)
    damaged = _flipped(crash_safe, tmp_path / "d.mcap", _middle(chunks[2]), _middle(chunks[7]))
    found = scan(damaged)
    assert found.problem.startswith(f"2 records are damaged (the first at offset {chunks[2][0]}")
    assert found.dropped_bytes == chunks[2][1] + chunks[7][1]
    assert _read_whole(damaged).problem.startswith("2 records are damaged")


def test_a_damaged_chunk_then_a_cut_says_both(crash_safe: Path, tmp_path: Path) -> None:
    chunks = _chunks(crash_safe)
    damaged = _flipped(crash_safe, tmp_path / "d.mcap", _middle(chunks[2]))
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(damaged.read_bytes()[: chunks[9][0] + 20])  # inside chunk 9's record
    for problem in (scan(cut).problem, _read_whole(cut).problem):
        skipped, stopped = problem.split("; ")
        assert read_past_damage(skipped)
        assert stopped == f"the last record ({chunks[9][1] - PREFIX.size} bytes at offset " + (
            f"{chunks[9][0]}) is cut off"
        )
    assert cut_or_damaged(scan(cut).problem) == "damaged"


def _read_whole(path: Path) -> Recording:
    """The recording as review and replay read it: every message (a summary's light read
    decompresses no chunk, and cannot see a damaged one)."""
    rec = open_recording(path)
    rec.columns(schemas.TOPIC_STATE, ("seq",))
    return rec


def _without_summary(path: Path, out: Path) -> Path:
    """``path`` as a killed session leaves it: cut before its summary (no index to resume at)."""
    data = path.read_bytes()
    out.write_bytes(data[: _chunks(path)[-1][0] + _chunks(path)[-1][1]])
    return out


def test_a_damaged_record_that_is_not_a_chunk_ends_the_read_without_an_index(
    crash_safe: Path, tmp_path: Path
) -> None:
    """Past a damaged record that is not a chunk (here the start metadata, whose name's length
    runs past its record) the framing is not to be trusted: without the file's index nothing
    after it is read; with it, the read resumes at the next chunk the index names."""
    data = bytearray(crash_safe.read_bytes())
    at = 8 + PREFIX.size + PREFIX.unpack_from(data, 8)[1]  # the record after the header
    assert data[at] == OP_METADATA
    struct.pack_into("<I", data, at + PREFIX.size, 0xFFFFFF)  # the name's length
    indexed = tmp_path / "d.mcap"
    indexed.write_bytes(bytes(data))
    cut = _without_summary(indexed, tmp_path / "cut.mcap")
    for problem in (scan(cut).problem, _read_whole(cut).problem):
        assert problem.startswith(f"record at offset {at} is damaged (")
        assert not read_past_damage(problem) and ended_by_damage(problem)
    assert scan(cut).messages == []
    resumed = scan(indexed)
    assert resumed.problem.startswith(f"the record at offset {at} is damaged (")
    assert read_past_damage(resumed.problem)
    assert _state_seqs(indexed) == list(range(1, CYCLES + 1))  # the metadata alone is lost


def test_a_damaged_first_chunk_loses_its_own_messages_not_the_channels_it_held(
    crash_safe: Path, tmp_path: Path
) -> None:
    """The crash-safe file's first chunk holds the schema and channel records; a flipped byte
    in it costs its messages, and the summary's copies of the channels name the rest, in the
    recovery scan as in the columnar reader."""
    chunks = _chunks(crash_safe)
    damaged = _flipped(crash_safe, tmp_path / "d.mcap", _middle(chunks[0]))
    kept = _state_seqs(damaged)
    assert kept and kept[-1] == CYCLES and len(kept) >= CYCLES - 6
    columns = _read_whole(damaged).columns(schemas.TOPIC_STATE, ("seq",))
    assert [int(s) + 1 for s in columns.values["seq"]] == kept


# -- a hostile reviewer's flips (one bit each), in the fields that say how big a chunk is ------


@pytest.fixture(scope="module")
def compacted(tmp_path_factory: pytest.TempPathFactory, crash_safe: Path) -> Path:
    """The same second, compacted: zstd chunks (a chunk of 1 MiB holds it all, so here the
    compaction's chunks are made small enough to be several)."""
    import liftcli.recording.compaction as compaction

    path = tmp_path_factory.mktemp("compacted") / "c.mcap"
    path.write_bytes(crash_safe.read_bytes())
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(compaction, "CHUNK_SIZE_BYTES", 4096)
        assert compaction.compact(path).ok
    return path


def _chunk_fields(path: Path, k: int) -> int:
    """Where chunk ``k``'s fields begin (its record's start plus the 9-byte prefix)."""
    return _chunks(path)[k][0] + PREFIX.size


def _both_read(path: Path) -> tuple[list[int], Recording]:
    """The recovery scan's /state sequences and the columnar reader (which must agree)."""
    rec = _read_whole(path)
    scanned = _state_seqs(path)
    columns = rec.columns(schemas.TOPIC_STATE, ("seq",))
    assert [int(s) + 1 for s in columns.values["seq"]] == scanned
    return scanned, rec


@pytest.mark.parametrize(
    ("what", "at", "mask"),
    [
        ("the top bit of the declared size", 16 + 7, 0x80),  # was OverflowError, exit 1
        ("the zstd frame's content-size flag", 32 + 4 + 8 + 4, 0x40),  # was MemoryError
        ("the compression name", 32 + 1, 0x01),
    ],
)
def test_a_flipped_size_or_name_of_a_chunk_costs_that_chunk_and_no_traceback(
    compacted: Path, tmp_path: Path, what: str, at: int, mask: int
) -> None:
    assert len(_chunks(compacted)) >= 4
    damaged = _flipped(compacted, tmp_path / "d.mcap", _chunk_fields(compacted, 2) + at)
    data = bytearray(damaged.read_bytes())  # _flipped flips with 0x55: this mask instead
    data[_chunk_fields(compacted, 2) + at] ^= 0x55 ^ mask
    damaged.write_bytes(bytes(data))
    scanned, rec = _both_read(damaged)
    assert read_past_damage(rec.problem) and read_past_damage(scan(damaged).problem), what
    assert 0 < len(scanned) < CYCLES and scanned[-1] == CYCLES


def test_a_flipped_message_index_never_moves_a_message_to_another_topic(
    compacted: Path, tmp_path: Path
) -> None:
    """The index names a channel and points at a record; the record's own channel wins (the
    index has no CRC): a flipped bit made /tf's messages /state's, and review found tracking
    errors of 667 mm in a file it called complete."""
    data = bytearray(compacted.read_bytes())
    offset, length = _chunks(compacted)[1]
    at = offset + length  # the chunk's message indexes follow it
    while data[at] == 0x07:  # MESSAGE_INDEX: channel id u16 after the prefix
        (channel,) = struct.unpack_from("<H", data, at + PREFIX.size)
        if channel != 1:  # not /state's own: make it claim to be another topic's
            struct.pack_into("<H", data, at + PREFIX.size, channel ^ 1)
            break
        at += PREFIX.size + PREFIX.unpack_from(data, at)[1]
    else:
        pytest.skip("no index of another channel after chunk 1")
    damaged = tmp_path / "d.mcap"
    damaged.write_bytes(bytes(data))
    whole = _read_whole(compacted)
    rec = _read_whole(damaged)
    for topic in whole.counts:
        assert len(rec.columns(topic, ()).log_ns) == len(whole.columns(topic, ()).log_ns), topic


@pytest.mark.parametrize(("bit", "runs_past"), [(0x01, False), (0x80, True)])
def test_a_chunk_whose_length_is_flipped_is_damage_not_a_cut(
    crash_safe: Path, tmp_path: Path, bit: int, runs_past: bool
) -> None:
    """A skip trusts a chunk's length only when its own fields add up to it: a flipped length
    walked on from the wrong byte and called the file cut short. Without the file's index the
    read ends there, as damage; with it, it resumes at the next chunk the index names."""
    offset, _ = _chunks(crash_safe)[4]
    data = bytearray(crash_safe.read_bytes())
    data[offset + 1 + (4 if runs_past else 0)] ^= bit  # one byte more, or far past the file
    indexed = tmp_path / "d.mcap"
    indexed.write_bytes(bytes(data))
    cut = _without_summary(indexed, tmp_path / "cut.mcap")
    if not runs_past:
        for problem in (scan(cut).problem, _read_whole(cut).problem):
            assert problem.startswith(f"record at offset {offset} is damaged (the chunk"), problem
            assert not read_past_damage(problem) and ended_by_damage(problem)
    for problem in (scan(indexed).problem, _read_whole(indexed).problem):
        assert problem.startswith(f"the record at offset {offset} is damaged ("), problem
        assert read_past_damage(problem) and cut_or_damaged(problem) == "damaged"
    lost = set(range(1, CYCLES + 1)) - set(_state_seqs(indexed))
    assert 0 < len(lost) <= 6  # one chunk's


def test_two_damaged_chunks_are_said_as_damage(crash_safe: Path, tmp_path: Path) -> None:
    chunks = _chunks(crash_safe)
    damaged = _flipped(crash_safe, tmp_path / "d.mcap", _middle(chunks[2]), _middle(chunks[5]))
    assert cut_or_damaged(scan(damaged).problem) == "damaged"
    assert not ended_by_damage(scan(damaged).problem)


def test_messages_whose_channels_were_lost_are_said_and_counted(
    crash_safe: Path, tmp_path: Path
) -> None:
    """A killed session's file (no summary) whose first chunk, with every channel record, is
    damaged: nothing can be named, and the scan says so and counts what it drops."""
    chunks = _chunks(crash_safe)
    damaged = _flipped(crash_safe, tmp_path / "d.mcap", _middle(chunks[0]))
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(damaged.read_bytes()[: chunks[-1][0]])  # the end, summary and footer gone
    found = scan(cut)
    assert found.messages == [] and found.unnamed > 0
    assert "messages name a channel that no record of the file defines" in found.problem
    assert found.dropped_bytes > found.skipped.total_bytes + 20 * found.unnamed
    assert "messages name a channel" in _read_whole(cut).problem
