"""The link's port: the address ``--port`` gives (:func:`parse_port`), what the link uses of a
port (:class:`PortLike`), and a pyserial port used without blocking (:class:`SerialPort`).

The port is anything pyserial's ``serial_for_url`` opens: a serial device (``/dev/ttyUSB0``,
optionally ``/dev/ttyUSB0@921600`` for another baud rate) or ``socket://HOST:PORT`` for a robot
(or ``liftcli robot emulate``) on TCP. A simulated line (:mod:`liftcli.link.virtual`) gives a
port of its own.
"""

from __future__ import annotations

import contextlib
import select
import time
from typing import Any, Protocol

from liftcli.errors import InputError, LinkError, MissingDependencyError, Remedy

DEFAULT_BAUD = 921_600
READ_CHUNK = 4096


def parse_port(url: str) -> tuple[str, int | None]:
    """``socket://HOST:PORT`` or a device, optionally ``DEVICE@BAUD`` -> (url, baud or None)."""
    url = url.strip()
    if not url:
        raise InputError(Remedy("link"), " is empty: give a serial device or socket://HOST:PORT")
    if url.startswith(("tcp://", "tcp:")):
        raise InputError(
            Remedy("link", url, "{option} {value}"), ": for TCP write socket://HOST:PORT"
        )
    if "://" in url:
        return url, None
    device, sep, baud = url.rpartition("@")
    if sep and device:
        if not baud.isdigit() or int(baud) <= 0:
            raise InputError(
                Remedy("link", url, "{option} {value}"),
                f": baud rate {baud!r} is not a positive integer",
            )
        return device, int(baud)
    return url, DEFAULT_BAUD


class PortLike(Protocol):
    """What the link uses of a port: a pyserial one (:class:`SerialPort`) or a simulated one
    (:class:`liftcli.link.virtual.VirtualPort`)."""

    description: str

    def write(self, data: bytes) -> None: ...

    def read(self, timeout_s: float) -> bytes: ...

    def close(self) -> None: ...


class SerialPort:
    """A pyserial port used without blocking: select on its descriptor, read what is there."""

    def __init__(self, url: str) -> None:
        try:
            import serial
        except ImportError:  # pragma: no cover - a dependency of liftcli
            raise MissingDependencyError("pyserial", "link") from None
        target, baud = parse_port(url)
        kwargs: dict[str, Any] = {"timeout": 0, "write_timeout": 0.5}
        if baud is not None:
            kwargs["baudrate"] = baud
        self.description = target if baud is None else f"{target}@{baud}"
        self._errors: tuple[type[BaseException], ...] = (serial.SerialException, OSError)
        try:
            self._ser = serial.serial_for_url(target, **kwargs)
        except (serial.SerialException, ValueError, OSError) as exc:
            why = str(exc).removeprefix(f"Could not open port {target}: ")
            raise LinkError(f"cannot open {self.description}: {why}") from None
        sock = getattr(self._ser, "_socket", None)
        if sock is not None:
            import socket

            # pyserial's socket:// handler leaves Nagle's algorithm on: a small frame would
            # wait for the previous one's ACK, up to 40 ms on Linux.
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        try:
            self._fd: int | None = self._ser.fileno()
        except Exception:  # a port without a descriptor: poll instead
            self._fd = None

    def write(self, data: bytes) -> None:
        try:
            self._ser.write(data)
        except self._errors as exc:
            raise LinkError(f"connection lost ({exc})") from None

    def read(self, timeout_s: float) -> bytes:
        """What has arrived, waiting up to ``timeout_s`` for the first byte."""
        try:
            if timeout_s > 0:
                if self._fd is not None:
                    select.select([self._fd], [], [], timeout_s)
                else:  # pragma: no cover - ports without a descriptor
                    time.sleep(min(timeout_s, 0.0005))
            data = self._ser.read(READ_CHUNK)
        except self._errors as exc:
            raise LinkError(f"connection lost ({exc})") from None
        return bytes(data)

    def close(self) -> None:
        sock = getattr(self._ser, "_socket", None)
        if sock is not None:
            # pyserial's close() sleeps 0.3 s after a socket "for quick reconnects"; a
            # session ends often in tests and never needs it.
            try:
                sock.close()
            finally:
                self._ser._socket = None
                self._ser.is_open = False
            return
        with contextlib.suppress(*self._errors):  # closing a vanished device
            self._ser.close()
