"""Creating output files and reading input files, safely: the one place liftcli touches a file.

**Creating.** Every file liftcli writes (profiles, exports, models, envelope CSVs, recovered
recordings, viewer files) is created by :func:`creating` (or :func:`create_file` for data in
memory, :func:`reserved_path` for a writer that opens the file itself, such as rerun's):

1. a temporary file is created *exclusively* (``O_CREAT | O_EXCL``) in the destination's own
   folder, mode 0600 where the data is personal, so no other process can open it and a rename
   never crosses a file system;
2. the data is written, flushed and ``fsync``-ed;
3. the temporary file is moved into place in one step: without ``force`` by ``os.link`` (which
   fails if the destination exists: an atomic *no-replace*, so of two processes creating the
   same file exactly one wins) and then unlinking the temporary name; with ``force`` by
   ``os.replace``;
4. the folder is ``fsync``-ed, so the new name survives a power cut.

On any error, or an interrupt, the temporary file is removed: a reader sees the old file or the
whole new one, never a part, and a failed command leaves nothing behind.

**The rule for ``--force``** (every command that writes a file: ``profile create``,
``trajectory generate --out``, ``trajectory preview --save``, ``trajectory envelope --out``,
``model train --out``, ``replay --save``, ``logs recover --out``): an existing file is never
replaced unless ``--force`` is given. Session recordings are never replaced, not even with
``--force``: a session creates its file exclusively, and ``logs recover --force`` refuses to
replace a recording that is not itself a recovered file.

**Reading.** :func:`read_capped` reads a small input file (a profile, a forces or cohort CSV, a
robot configuration) after checking that it is a regular file (a FIFO would block the reader
for ever) no larger than a documented cap, so a 1 GiB file of garbage is refused before any of
it is read.

Every failure is an :class:`~liftcli.errors.InputError` (exit 2) whose one-line message names
the path, says what went wrong and what to do.
"""

from __future__ import annotations

import contextlib
import errno
import os
import secrets
import stat
import unicodedata
from collections.abc import Iterator
from pathlib import Path
from typing import BinaryIO

from liftcli.errors import InputError, MessagePart, Remedy

# The message of an OutputExistsError: one string, or parts (strings and remedies); None: the
# default ("... already exists; pass the force option to replace it").
ExistsMessage = str | tuple[MessagePart, ...] | None

PRIVATE_MODE = 0o600  # personal data: the owner only
SHARED_MODE = 0o666  # anything else: what the umask allows
KIB = 1024
MIB = 1024 * KIB

# Errors of os.link that mean "this file system has no hard links" (FAT, some network and
# FUSE file systems), not "the destination exists".
_NO_HARD_LINKS = {errno.EPERM, errno.EOPNOTSUPP, errno.ENOTSUP, errno.EMLINK, errno.ENOSYS}
# Errors of a folder's fsync that mean "not supported here", not a failed write.
_NO_DIR_FSYNC = {errno.EINVAL, errno.EBADF, errno.EOPNOTSUPP, errno.ENOTSUP, errno.EACCES}


class OutputExistsError(InputError, FileExistsError):
    """The destination exists and ``force`` was not given (or cannot apply)."""

    def __init__(self, path: str | Path, message: ExistsMessage = None) -> None:
        self.path = Path(path)
        if message is None:
            message = (
                f"{path} already exists; ",
                Remedy("force", text="pass {option} to replace it"),
            )
        super().__init__(*((message,) if isinstance(message, str) else message))


class FileAccessError(InputError, OSError):
    """A file cannot be created, written or read: which path, why, and what to do."""


# -- messages -----------------------------------------------------------------------------------

_ADVICE = {
    errno.ENOSPC: "free some space or choose another folder",
    errno.EDQUOT: "free some space or choose another folder",
    errno.EROFS: "choose a folder you can write to",
    errno.EACCES: "choose a folder you can write to, or fix its permissions",
    errno.EPERM: "choose a folder you can write to",
    errno.ENOENT: "the folder does not exist: create it or choose another one",
    errno.ENOTDIR: "a file stands where a folder should be: choose another path",
    errno.EISDIR: "give a file name, not a folder",
    errno.EIO: "check the disk, then try again",
    errno.ENAMETOOLONG: "choose a shorter name",
    errno.EMFILE: "close some programs and try again",
}


def reason(exc: OSError) -> str:
    """What the OS said, and what to do about it: ``No space left on device: free some
    space or choose another folder``."""
    said = exc.strerror or (str(exc.args[0]) if exc.args else "") or type(exc).__name__
    advice = _ADVICE.get(exc.errno) if exc.errno is not None else None
    return f"{said}: {advice}" if advice else said


def write_error(path: str | Path, exc: OSError) -> FileAccessError:
    return FileAccessError(f"cannot write {path}: {reason(exc)}")


def read_error(path: str | Path, exc: OSError) -> FileAccessError:
    if exc.errno == errno.ENOENT:
        return FileAccessError(f"{path}: no such file")
    if exc.errno == errno.EISDIR:
        return FileAccessError(f"cannot read {path}: it is a folder, not a regular file")
    return FileAccessError(f"cannot read {path}: {reason(exc)}")


# -- creating -----------------------------------------------------------------------------------


def _temporary(folder: Path, name: str, mode: int) -> tuple[int, Path]:
    """A new, empty, exclusively created file next to the destination."""
    for _ in range(100):
        tmp = folder / f".{name}.{secrets.token_hex(6)}.tmp"
        try:
            fd = os.open(
                tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_CLOEXEC", 0), mode
            )
        except FileExistsError:
            continue
        if mode == PRIVATE_MODE:
            os.fchmod(fd, PRIVATE_MODE)  # the umask may not take bits away from 0600, but be sure
        return fd, tmp
    raise FileExistsError(errno.EEXIST, "no free temporary name", str(folder))  # pragma: no cover


def _publish(tmp: Path, dest: Path, force: bool, exists_message: ExistsMessage) -> None:
    """Move ``tmp`` to ``dest`` in one step; never over an existing ``dest`` without force."""
    if force:
        os.replace(tmp, dest)
        return
    try:
        os.link(tmp, dest)
    except FileExistsError:
        raise OutputExistsError(dest, exists_message) from None
    except OSError as exc:
        if exc.errno not in _NO_HARD_LINKS:
            raise
        # No hard links here: claim the name exclusively (still exactly one winner), then
        # move the whole file over the empty claim.
        try:
            fd = os.open(dest, os.O_WRONLY | os.O_CREAT | os.O_EXCL, PRIVATE_MODE)
        except FileExistsError:
            raise OutputExistsError(dest, exists_message) from None
        os.close(fd)
        try:
            os.replace(tmp, dest)
        except BaseException:
            with contextlib.suppress(OSError):
                os.unlink(dest)
            raise
        return
    with contextlib.suppress(OSError):  # the file is in place; a stray name is harmless
        os.unlink(tmp)


def fsync_folder(folder: Path) -> None:
    """Make a new or renamed name in ``folder`` durable (where the platform supports it)."""
    try:
        fd = os.open(folder, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError as exc:
        if exc.errno in _NO_DIR_FSYNC or os.name != "posix":
            return
        raise
    try:
        os.fsync(fd)
    except OSError as exc:
        if exc.errno not in _NO_DIR_FSYNC:
            raise
    finally:
        os.close(fd)


def _check_destination(path: Path, force: bool, exists_message: ExistsMessage) -> None:
    """Refuse early what the final move would refuse anyway (no work is wasted), and what
    ``force`` must never replace: a folder, a device, a FIFO, a socket."""
    if path.is_dir():
        raise FileAccessError(f"cannot write {path}: it is a folder: give a file name")
    try:
        mode = os.lstat(path).st_mode
    except OSError:
        return  # nothing there (or nothing we may look at): creating it decides
    if not force:
        raise OutputExistsError(path, exists_message)
    if not (stat.S_ISREG(mode) or stat.S_ISLNK(mode)):
        raise FileAccessError(
            f"cannot write {path}: it is {_kind(mode)}; liftcli replaces only regular files"
        )


def _make_folder(dest: Path) -> None:
    try:
        dest.parent.mkdir(parents=True, exist_ok=True)
    except FileExistsError:  # a file where a folder should be, at some level
        raise FileAccessError(
            f"cannot write {dest}: a file stands where a folder should be: choose another path"
        ) from None
    except OSError as exc:
        raise write_error(dest, exc) from None


@contextlib.contextmanager
def reserved_path(
    path: str | Path,
    *,
    force: bool = False,
    exists_message: ExistsMessage = None,
    make_folder: bool = False,
) -> Iterator[Path]:
    """A temporary path for a writer that opens the file itself (rerun), moved to ``path``.

    The path lies in a new folder of mode 0700 next to ``path`` (created exclusively, so
    whatever mode the writer gives its file, no one else can open it); the caller writes it
    inside the ``with`` block. On a normal exit the file is fsync-ed, made mode 0600 and moved
    into place as :func:`creating` does; on any error it is removed with its folder.
    """
    dest = Path(path)
    _check_destination(dest, force, exists_message)
    if make_folder:
        _make_folder(dest)
    try:
        box = _temporary_folder(dest.parent, dest.name)
    except OSError as exc:
        raise write_error(dest, exc) from None
    tmp = box / dest.name
    try:
        yield tmp
        fd = os.open(tmp, os.O_RDONLY)
        try:
            os.fchmod(fd, PRIVATE_MODE)
            os.fsync(fd)
        finally:
            os.close(fd)
        _publish(tmp, dest, force, exists_message)
        fsync_folder(dest.parent)
    except OSError as exc:
        if isinstance(exc, InputError):
            raise
        raise write_error(dest, exc) from None
    finally:
        _remove(tmp)
        with contextlib.suppress(OSError):
            os.rmdir(box)


def _temporary_folder(folder: Path, name: str) -> Path:
    for _ in range(100):
        box = folder / f".{name}.{secrets.token_hex(6)}.tmp"
        try:
            os.mkdir(box, 0o700)
        except FileExistsError:
            continue
        return box
    raise FileExistsError(errno.EEXIST, "no free temporary name", str(folder))  # pragma: no cover


@contextlib.contextmanager
def creating(
    path: str | Path,
    *,
    force: bool = False,
    private: bool = True,
    exists_message: ExistsMessage = None,
    make_folder: bool = False,
) -> Iterator[BinaryIO]:
    """A binary file to write ``path``'s content into; it appears whole at the end, or never.

    ``force`` allows replacing an existing ``path``; ``private`` makes it mode 0600;
    ``exists_message`` is the message of the :class:`OutputExistsError` raised when ``path``
    exists and ``force`` is not given; ``make_folder`` creates missing parent folders.
    """
    dest = Path(path)
    _check_destination(dest, force, exists_message)
    if make_folder:
        _make_folder(dest)
    try:
        fd, tmp = _temporary(dest.parent, dest.name, PRIVATE_MODE if private else SHARED_MODE)
    except OSError as exc:
        raise write_error(dest, exc) from None
    try:
        with os.fdopen(fd, "wb") as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        _publish(tmp, dest, force, exists_message)
        fsync_folder(dest.parent)
    except OSError as exc:
        _remove(tmp)
        if isinstance(exc, InputError):
            raise
        raise write_error(dest, exc) from None
    except BaseException:
        _remove(tmp)
        raise


def create_file(
    path: str | Path,
    data: bytes | str,
    *,
    force: bool = False,
    private: bool = True,
    exists_message: ExistsMessage = None,
    make_folder: bool = False,
) -> Path:
    """Write ``data`` (text is UTF-8) to ``path`` with :func:`creating`; returns the path."""
    blob = data.encode("utf-8") if isinstance(data, str) else data
    with creating(
        path,
        force=force,
        private=private,
        exists_message=exists_message,
        make_folder=make_folder,
    ) as fh:
        fh.write(blob)
    return Path(path)


def _remove(path: Path) -> None:
    with contextlib.suppress(OSError):
        os.unlink(path)


# -- reading ------------------------------------------------------------------------------------


def _kind(mode: int) -> str:
    for test, name in (
        (stat.S_ISDIR, "a folder"),
        (stat.S_ISFIFO, "a FIFO (named pipe)"),
        (stat.S_ISSOCK, "a socket"),
        (stat.S_ISCHR, "a character device"),
        (stat.S_ISBLK, "a block device"),
    ):
        if test(mode):
            return name
    return "a special file"


def size_text(n_bytes: int) -> str:
    if n_bytes >= MIB:
        return f"{n_bytes / MIB:.4g} MiB"
    if n_bytes >= KIB:
        return f"{n_bytes / KIB:.4g} KiB"
    return f"{n_bytes} bytes"


def open_regular(path: str | Path) -> BinaryIO:
    """``path`` opened for reading, refused unless it is a regular file.

    Opened non-blocking, so that a FIFO is refused at once instead of waiting for a writer.
    """
    p = Path(path)
    try:
        fd = os.open(p, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0))
    except OSError as exc:
        raise read_error(p, exc) from None
    try:
        mode = os.fstat(fd).st_mode
        if not stat.S_ISREG(mode):
            raise FileAccessError(f"cannot read {p}: it is {_kind(mode)}, not a regular file")
        if hasattr(os, "set_blocking"):
            os.set_blocking(fd, True)
        return os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise


def read_capped(path: str | Path, limit_bytes: int, what: str = "file") -> bytes:
    """The bytes of a regular file no larger than ``limit_bytes``; refused before reading
    if it is larger (``what`` names the kind of file in the message)."""
    p = Path(path)
    with open_regular(p) as fh:
        try:
            size = os.fstat(fh.fileno()).st_size
            if size > limit_bytes:
                raise FileAccessError(_too_big(p, size, limit_bytes, what))
            data = fh.read(limit_bytes + 1)
        except OSError as exc:
            if isinstance(exc, InputError):
                raise
            raise read_error(p, exc) from None
    if len(data) > limit_bytes:  # it grew while being read
        raise FileAccessError(_too_big(p, len(data), limit_bytes, what))
    return data


def _too_big(path: Path, size: int, limit: int, what: str) -> str:
    return (
        f"cannot read {path}: {size_text(size)} is more than a {what} may hold "
        f"({size_text(limit)}); is it the right file?"
    )


def read_text_capped(path: str | Path, limit_bytes: int, what: str = "file") -> str:
    """:func:`read_capped`, decoded as UTF-8 (a leading byte-order mark is dropped)."""
    data = read_capped(path, limit_bytes, what)
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise FileAccessError(f"cannot read {path}: not UTF-8 text (byte {exc.start})") from None


# -- showing text read from a file --------------------------------------------------------------


def has_control_characters(text: str) -> bool:
    """True if ``text`` holds a character a terminal would act on rather than show: C0 and C1
    controls (escape sequences, carriage returns, bells), and the bidirectional overrides
    that make text read differently than it is stored."""
    return any(_is_control(ch) for ch in text)


def _is_control(ch: str) -> bool:
    category = unicodedata.category(ch)
    return category == "Cc" or (category == "Cf" and ch in _BIDI)


_BIDI = frozenset("\u061c\u200e\u200f\u202a\u202b\u202c\u202d\u202e\u2066\u2067\u2068\u2069")


def printable(text: str) -> str:
    """``text`` with every control character escaped (``\\x1b``, ``\\n``, ``\\u202e``), so
    text from a file never moves the cursor, rewrites a line or changes the terminal."""
    if not has_control_characters(text):
        return text
    out = []
    for ch in text:
        if not _is_control(ch):
            out.append(ch)
        elif ch == "\n":
            out.append("\\n")
        elif ch == "\t":
            out.append("\\t")
        elif ch == "\r":
            out.append("\\r")
        elif ord(ch) < 0x100:
            out.append(f"\\x{ord(ch):02x}")
        else:
            out.append(f"\\u{ord(ch):04x}")
    return "".join(out)
