"""The session recorder: Protobuf MCAP, flushed often enough that a crash loses little.

Crash safety: MCAP's writer buffers messages in a chunk until the chunk is full. The recorder
keeps the chunk size large and instead calls ``Writer.flush()`` (which closes the chunk,
writes it with its message indexes and flushes the file to the OS) every
:data:`FLUSH_INTERVAL_S` of session time, so a killed process loses at most that much: the
file then lacks only its summary, and ``liftcli logs recover`` rebuilds it from its whole
chunks. The OS holds the data even if the process dies; ``fsync`` happens once, at the end
(a power cut can lose more than a flush interval; fsync-ing 20 times a second would cost
the loop its timing).

I/O errors: the first ``OSError`` (a full disk, or the injected ``io-error`` fault) puts the
recorder in a failed state that the runner turns into a protective stop. Every message from
then on, and those of the flush that failed, is kept in memory; at the end the recorder
rebuilds the file from what reached the disk plus what it kept (:meth:`SessionRecorder.finish`).
If that fails too, the message gives the exact command that recovers the truncated file.

Creation: the file is created exclusively (a recording is never overwritten) and its header is
fsync-ed before the session starts. If the header or the session's metadata cannot be written
(a full disk at the start), the file is removed: a session that could not start recording
leaves nothing behind, rather than a header-less leftover that looks like a session.

A clean finish compacts the file once (:mod:`liftcli.recording.compaction`): large chunks,
tighter compression, and the Foxglove 3-D figure that the recorder's ``scene`` draws from what
it wrote (the session gives it :func:`liftcli.replay.foxglove_view.scene_from_recording`; the
recorder writes what it is given and draws nothing itself), written beside the crash-safe file
and renamed over it only once it reads back whole. If that fails the crash-safe file stays,
complete, and says so: its end record carries ``compaction_failure`` (written with the end
record, so a compaction that is killed leaves it too), and :attr:`FinishReport.compaction_failure`
says why.
A recorder opening a folder first removes the temporaries that killed compactions left there
(:func:`liftcli.recording.compaction.remove_leftovers`).
"""

from __future__ import annotations

import contextlib
import errno
import math
import os
import shlex
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, BinaryIO, Protocol

from liftcli import __version__, fileio
from liftcli.errors import RecordingError
from liftcli.recording import schemas
from liftcli.recording.mcapio import (
    ChannelInfo,
    RawMessage,
    Scan,
    SchemaInfo,
    register_channel,
    scan,
    write_indexed,
)
from liftcli.recording.metadata import METADATA_END, METADATA_START

if TYPE_CHECKING:
    from mcap.writer import Writer

    from liftcli.recording.compaction import Compaction
    from liftcli.recording.foxglove import SceneBuilder

FLUSH_INTERVAL_S = 0.05
CHUNK_SIZE_BYTES = 4 * 1024 * 1024  # never reached between two flushes
# The recorder keeps what it wrote in memory, up to this many bytes of message data (about
# 7 minutes of a 100 Hz session), so that the compaction at a clean finish need not read the
# file back before rewriting it (it still reads back, and checks, what it wrote). Past it the
# copy is dropped and the compaction scans the file as any other.
MEMORY_COPY_MAX_BYTES = 16 * 1024 * 1024


class Motion(Protocol):
    """What a setpoint and a state share (``liftcli.robot.interface``: Setpoint, RobotState),
    named here by what the recording reads: the recorder knows no robot."""

    @property
    def t_s(self) -> float: ...
    @property
    def x_m(self) -> float: ...
    @property
    def y_m(self) -> float: ...
    @property
    def alpha_rad(self) -> float: ...
    @property
    def vx_m_s(self) -> float: ...
    @property
    def vy_m_s(self) -> float: ...
    @property
    def valpha_rad_s(self) -> float: ...


class StateReading(Motion, Protocol):
    """A robot's state as recorded (``liftcli.robot.interface.RobotState``)."""

    @property
    def seq(self) -> int: ...
    @property
    def chest_n(self) -> float: ...
    @property
    def armpit_n(self) -> float: ...
    @property
    def foot_x_n(self) -> float: ...
    @property
    def foot_y_n(self) -> float: ...
    @property
    def flags(self) -> int: ...


LEVELS = {"debug": 1, "info": 2, "warning": 3, "error": 4, "fatal": 5}


def recover_command(path: str | Path) -> str:
    """The command that recovers ``path``, quoted so that it can be pasted into a shell."""
    return f"liftcli logs recover {shlex.quote(str(path))}"


def library_id() -> str:
    from mcap.writer import LIBRARY_IDENTIFIER

    return f"liftcli/{__version__} {LIBRARY_IDENTIFIER}"


class _GuardedStream:
    """The file under MCAP's writer; ``fail()`` makes it behave like a full disk."""

    def __init__(self, fh: BinaryIO) -> None:
        self._fh = fh
        self.failing = False

    def _check(self) -> None:
        if self.failing:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    def write(self, data: bytes) -> int:
        self._check()
        return int(self._fh.write(data))

    def tell(self) -> int:
        return int(self._fh.tell())

    def flush(self) -> None:
        self._check()
        self._fh.flush()


@dataclass(frozen=True)
class FinishReport:
    path: Path
    ok: bool  # the file on disk is complete and indexed
    rebuilt: bool  # it had to be rebuilt after an I/O error
    messages: int  # in the file (after a compaction: the 3-D figure's too, /tf thinned)
    problem: str = ""
    compaction: Compaction | None = None  # after a clean finish
    # one line: why the compaction failed and what the file lacks; "" if it succeeded or was
    # not attempted (the file's end record says it too: compaction.MARK)
    compaction_failure: str = ""


def _motion_fields(motion: Motion) -> dict[str, float]:
    """The pose and velocity a setpoint and a state share, as their messages spell them
    (angles in degrees, as Foxglove's plots show them)."""
    return {
        "t_s": motion.t_s,
        "x_m": motion.x_m,
        "y_m": motion.y_m,
        "alpha_deg": math.degrees(motion.alpha_rad),
        "vx_m_s": motion.vx_m_s,
        "vy_m_s": motion.vy_m_s,
        "valpha_deg_s": math.degrees(motion.valpha_rad_s),
    }


def _create_file(path: Path) -> tuple[BinaryIO, tuple[Path, ...]]:
    """The file, created exclusively (mode 0600): a recording is never overwritten. The
    folder's leftovers of killed compactions are removed first (and named: the second)."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise RecordingError(f"cannot create {path}: {fileio.reason(exc)}") from None
    from liftcli.recording.leftovers import remove_leftovers

    # before the new file: on a disk that a killed compaction filled, its copy's room
    leftovers = remove_leftovers(path.parent)
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except FileExistsError:
        raise RecordingError(f"{path} already exists; recordings are never overwritten") from None
    except OSError as exc:
        raise RecordingError(f"cannot create {path}: {fileio.reason(exc)}") from None
    return os.fdopen(fd, "wb"), leftovers


def _start_writer(stream: _GuardedStream, fh: BinaryIO, path: Path) -> Writer:
    """mcap's writer with the header on disk (and the folder's entry), or the file removed:
    a file that exists is a recording."""
    from mcap.writer import CompressionType, Writer

    try:
        writer = Writer(
            stream,  # type: ignore[arg-type]  # file-like: write, tell, flush
            chunk_size=CHUNK_SIZE_BYTES,
            # Uncompressed: a 50 ms chunk of 0.15-2.4 KB packed by only 35 %, for a compressor
            # started afresh at every flush (5 % of a session's CPU, in the loop's cycle). The
            # compaction at a clean finish compresses the whole file; CRCs guard both.
            compression=CompressionType.NONE,
        )
        writer.start(profile="", library=library_id())
        # The header on disk before anything else: a file that exists is a recording.
        stream.flush()
        os.fsync(fh.fileno())
        fileio.fsync_folder(path.parent)
    except OSError as exc:
        with contextlib.suppress(OSError):
            fh.close()
        with contextlib.suppress(OSError):
            os.unlink(path)
        raise RecordingError(
            f"cannot create {path}: {fileio.reason(exc)}; nothing was recorded"
        ) from None
    return writer


def _register_channels(
    writer: Writer, classes: dict[str, Any]
) -> tuple[dict[str, ChannelInfo], dict[str, int]]:
    """Every topic's channel and schema (as :func:`write_indexed` would copy them), and the
    writer's id of each."""
    from mcap.well_known import MessageEncoding, SchemaEncoding

    channels: dict[str, ChannelInfo] = {}
    channel_ids: dict[str, int] = {}
    schema_ids: dict[SchemaInfo, int] = {}
    for topic, cls in classes.items():
        info = SchemaInfo(
            cls.DESCRIPTOR.full_name, SchemaEncoding.Protobuf, schemas.file_descriptor_set(cls)
        )
        channels[topic] = ChannelInfo(topic, MessageEncoding.Protobuf, info)
        channel_ids[topic] = register_channel(writer, channels[topic], schema_ids)
    return channels, channel_ids


class SessionRecorder:
    """Writes one session to ``path`` (created exclusively: never overwrites); ``compact``
    False keeps the crash-safe file as it is at a clean finish (for measuring). ``scene``
    draws the 3-D figure the compaction adds, from the finished file's contents (None: the
    compacted file has no figure)."""

    def __init__(
        self, path: str | Path, *, compact: bool = True, scene: SceneBuilder | None = None
    ) -> None:
        self.path = Path(path)
        self.start_wall_ns = 0
        self._classes = {t: schemas.message_class(t) for t in schemas.TOPICS}
        self._discarded = False
        self._compact, self._scene = compact, scene
        self._limits: dict[str, float] | None = None
        self._last_t_ns = 0
        # the temporaries of killed compactions the recorder removed from its folder
        self._fh, self.leftovers_removed = _create_file(self.path)
        self._stream = _GuardedStream(self._fh)
        self._writer = _start_writer(self._stream, self._fh, self.path)
        self.channels, self._channel_ids = _register_channels(self._writer, self._classes)
        self._metadata: list[tuple[str, dict[str, str]]] = []
        self._seq = dict.fromkeys(schemas.TOPICS, 0)
        self._pending: list[RawMessage] = []
        self._kept: list[RawMessage] = []
        self._copy: list[RawMessage] | None = []  # everything written (MEMORY_COPY_MAX_BYTES)
        self._copy_bytes = 0
        self._last_flush_ns: int | None = None  # session time of the last flush
        self.failure: str | None = None
        self.failed_at_s: float | None = None
        self.count = 0
        self._Setpoint = self._classes[schemas.TOPIC_SETPOINT]
        self._State = self._classes[schemas.TOPIC_STATE]
        self._Tf = self._classes[schemas.TOPIC_TF]
        self._Log = self._classes[schemas.TOPIC_EVENTS]
        self._Limits = self._classes[schemas.TOPIC_LIMITS]

    def begin(self, start_wall_ns: int, metadata: dict[str, str]) -> None:
        """Session time zero is ``start_wall_ns`` (UTC ns): log time = it + session time.
        Writes the session's metadata record and warms up the encoders, so the first cycle
        does not pay for first-use costs."""
        self.start_wall_ns = start_wall_ns
        meta = {**metadata, "start_wall_ns": str(start_wall_ns)}
        self._metadata.append((METADATA_START, meta))
        try:
            self._writer.add_metadata(METADATA_START, meta)
            self._writer.flush()
        except OSError as exc:
            # Nothing of the session is in the file yet: remove it rather than leave a
            # header-less or metadata-less leftover that `logs list` would show.
            self._discard()
            raise RecordingError(
                f"cannot write {self.path}: {fileio.reason(exc)}; nothing was recorded (the "
                "file was removed)"
            ) from None
        for cls in self._classes.values():
            cls().SerializeToString()
        from liftcli.recording.foxglove import limits_fields

        self._limits = limits_fields(metadata)
        self.limits(0)

    def limits(self, t_ns: int) -> None:
        """The session's force limits at ``t_ns`` (at the start and at the end: a Plot panel
        draws the line between them)."""
        if self._limits is not None:
            self._add(schemas.TOPIC_LIMITS, t_ns, self._Limits(**self._limits))

    # -- messages -----------------------------------------------------------------------

    def _add(self, topic: str, t_ns: int, message: Any) -> None:
        self._seq[topic] += 1
        self._last_t_ns = max(self._last_t_ns, t_ns)
        log_time = self.start_wall_ns + t_ns
        raw = RawMessage(topic, self._seq[topic], log_time, log_time, message.SerializeToString())
        self.count += 1
        if self._copy is not None:
            self._copy.append(raw)
            self._copy_bytes += len(raw.data)
            if self._copy_bytes > MEMORY_COPY_MAX_BYTES:
                self._copy = None
        if self.failure is not None:
            self._kept.append(raw)
            return
        self._pending.append(raw)
        try:
            self._writer.add_message(
                self._channel_ids[topic], log_time, raw.data, log_time, raw.sequence
            )
        except OSError as exc:
            self._fail(exc, t_ns)

    def setpoint(
        self, t_ns: int, sp: Motion, alpha_offset_rad: float = 0.0, predicted_chest_n: float = 0.0
    ) -> None:
        self._add(
            schemas.TOPIC_SETPOINT,
            t_ns,
            self._Setpoint(
                **_motion_fields(sp),
                alpha_offset_deg=math.degrees(alpha_offset_rad),
                predicted_chest_n=predicted_chest_n,
            ),
        )

    def state(self, t_ns: int, st: StateReading, fresh: bool) -> None:
        self._add(
            schemas.TOPIC_STATE,
            t_ns,
            self._State(
                **_motion_fields(st),
                seq=st.seq,
                chest_n=st.chest_n,
                armpit_n=st.armpit_n,
                foot_x_n=st.foot_x_n,
                foot_y_n=st.foot_y_n,
                flags=st.flags,
                fresh=fresh,
            ),
        )
        self.transform(t_ns, st.x_m, st.y_m, st.alpha_rad)

    def transform(self, t_ns: int, x_m: float, y_m: float, alpha_rad: float) -> None:
        """The chest holder in the robot frame, in 3-D: x toward the person, z up (the
        planar frame's y), the holder's z axis along its normal (rotation alpha about +y)."""
        wall = self.start_wall_ns + t_ns
        msg = self._Tf(parent_frame_id=schemas.ROBOT_FRAME, child_frame_id=schemas.HOLDER_FRAME)
        msg.timestamp.seconds, msg.timestamp.nanos = divmod(wall, 1_000_000_000)
        msg.translation.x, msg.translation.y, msg.translation.z = x_m, 0.0, y_m
        half = 0.5 * alpha_rad
        msg.rotation.x, msg.rotation.y, msg.rotation.z = 0.0, math.sin(half), 0.0
        msg.rotation.w = math.cos(half)
        self._add(schemas.TOPIC_TF, t_ns, msg)

    def event(self, t_ns: int, level: str, text: str) -> None:
        wall = self.start_wall_ns + t_ns
        msg = self._Log(level=LEVELS[level], message=text, name="liftcli.session")
        msg.timestamp.seconds, msg.timestamp.nanos = divmod(wall, 1_000_000_000)
        self._add(schemas.TOPIC_EVENTS, t_ns, msg)

    # -- flushing and failure -----------------------------------------------------------

    def maybe_flush(self, t_ns: int) -> None:
        """Flush when :data:`FLUSH_INTERVAL_S` of session time has passed since the last flush.
        The session's time is negative before the lift (the approach, the go) and restarts at
        the lift's start, so the distance counts either way: a first call flushes, and a clock
        that restarted below the last flush does not hold the flushes back."""
        last = self._last_flush_ns
        if self.failure is None and (last is None or abs(t_ns - last) >= FLUSH_INTERVAL_S * 1e9):
            self.flush(t_ns)

    def flush(self, t_ns: int) -> None:
        if self.failure is not None:
            return
        try:
            self._writer.flush()
        except OSError as exc:
            self._fail(exc, t_ns)
            return
        self._pending.clear()
        self._last_flush_ns = t_ns

    @property
    def failure_injected(self) -> bool:
        return self._stream.failing

    def inject_failure(self) -> None:
        """The ``io-error`` fault: from now on the file refuses writes like a full disk."""
        self._stream.failing = True

    def discard(self) -> None:
        """Before :meth:`begin`: close and remove the file (the session never started)."""
        self._discard()

    def _discard(self) -> None:
        """Close and remove the file: it holds nothing of a session."""
        self._discarded = True
        with contextlib.suppress(OSError):
            self._fh.close()
        with contextlib.suppress(OSError):
            os.unlink(self.path)

    def _fail(self, exc: OSError, t_ns: int) -> None:
        self.failure = f"{exc.strerror or exc} ({self.path.name})"
        self.failed_at_s = t_ns * 1e-9
        self._kept = list(self._pending)
        self._pending.clear()

    # -- the end ------------------------------------------------------------------------

    def finish(self, end_metadata: dict[str, str]) -> FinishReport:
        if self._discarded:
            return FinishReport(
                self.path, False, False, 0, problem="nothing was recorded (the file was removed)"
            )
        end = (METADATA_END, dict(end_metadata))
        self._metadata.append(end)
        if self.failure is None:
            self.limits(self._last_t_ns)
        if self.failure is None:
            try:
                # a file to be compacted is marked as not yet compacted, in its one end record:
                # a compaction that fails or is killed leaves it saying so
                self._writer.add_metadata(METADATA_END, self._end_on_disk(end[1]))
                self._writer.finish()
                self._fh.flush()
                os.fsync(self._fh.fileno())
                self._fh.close()
            except OSError as exc:
                self._fail(exc, int((self.failed_at_s or 0.0) * 1e9))
            else:
                return self._compacted()
        with contextlib.suppress(OSError):  # what could not be written is in self._kept
            self._fh.close()
        return self._rebuild()

    def _end_on_disk(self, end: dict[str, str]) -> dict[str, str]:
        """The end record as the crash-safe file holds it: marked if it is to be compacted."""
        if not self._compact:
            return end
        from liftcli.recording.compaction import marked

        return marked(end)

    def _compacted(self) -> FinishReport:
        """The complete file, compacted if that succeeds (it is kept as written if not)."""
        if not self._compact:
            return FinishReport(self.path, True, False, self.count)
        from liftcli.recording.compaction import compact

        done = compact(self.path, self.count, scene=self._scene, found=self._written())
        held = done.messages if done.ok else self.count
        failure = (
            ""
            if done.ok
            else f"{self.path.name} was not compacted and lacks the 3-D figure: {done.problem}"
        )
        return FinishReport(
            self.path, True, False, held, compaction=done, compaction_failure=failure
        )

    def _written(self) -> Scan | None:
        """The complete file as a scan of it would read it, from the recorder's own copy of
        what it wrote (None when the copy was dropped, or the write failed)."""
        if self._copy is None or self.failure is not None:
            return None
        try:
            size = self.path.stat().st_size
        except OSError:
            return None
        *before, (name, end) = self._metadata
        return Scan(
            path=self.path,
            size_bytes=size,
            library=library_id(),
            profile="",
            channels=dict(self.channels),
            messages=list(self._copy),
            metadata=[*before, (name, self._end_on_disk(end))],
            complete=True,
            used_bytes=size,
        )

    def _rebuild(self) -> FinishReport:
        """What reached the disk, plus what was kept in memory, as one complete file."""
        try:
            on_disk = scan(self.path)
            seen = {(m.topic, m.sequence) for m in on_disk.messages}
            messages = on_disk.messages + [
                m for m in self._kept if (m.topic, m.sequence) not in seen
            ]
            n = write_indexed(
                self.path,
                self.channels,
                messages,
                self._metadata,
                library=library_id(),
                replace=True,
            )
        except (OSError, RecordingError) as exc:
            return FinishReport(
                self.path,
                False,
                False,
                self.count,
                problem=f"could not rebuild the recording ({exc}); it is truncated at its last "
                f"flush: recover it with {recover_command(self.path)}",
            )
        return FinishReport(self.path, True, True, n)
