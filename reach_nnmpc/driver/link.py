"""The serial link to the arm: a pyserial port that paces writes, reads what is waiting, and reopens after an unplug.

This module moves bytes and nothing else; framing and meaning live in protocol.py / decoder.py, requests and replies
in client.py (the split pyserial's URL handlers and nmea_navsat_driver use: the transport knows no protocol).

Link settings are fixed by the arm: 115200 baud, 8N1, no flow control (docs/protocol.md §3.3). The port is opened with
``serial.serial_for_url`` so ``loop://``, ``socket://`` and any URL handler registered with pyserial work unchanged.
This module registers none and imports nothing above it: the project's ``replay://BAG`` handler is named in pyserial's
``protocol_handler_packages`` by ``reach_nnmpc/__init__.py``, and pyserial imports it when such a URL is opened.

Failure model: any OSError / SerialException (pyserial's is an OSError) on read or write marks the link down and
closes the port. It is reopened by path, at most once per ``reconnect_interval``, from ``ensure_open()``, which
``read_available()`` and ``write()`` call by themselves. ``epoch`` counts successful opens, so a reader can tell that
the byte stream restarted (mid-frame: docs/protocol.md §5.4) and reset its decoder.
"""

from __future__ import annotations

import contextlib
import errno
import os
import threading
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import serial

try:  # pyserial wraps most termios failures, but not all (e.g. in_waiting on a vanished tty)
    import termios

    _PORT_ERRORS: tuple[type[BaseException], ...] = (OSError, serial.SerialException, termios.error)
except ImportError:  # pragma: no cover - Windows
    _PORT_ERRORS = (OSError, serial.SerialException)

BAUD_RATE = 115200
BITS_PER_BYTE_8N1 = 10  # start + 8 data + stop: 115200 baud carries 11,520 byte/s (docs/protocol.md §3.4)
WRITE_PAUSE_S = 1e-4  # the vendor library sleeps 0.1 ms after each write: "back-to-back writes fail" (§5.10)


def open_failure_reason(port: str, exc: BaseException) -> str:
    """Why ``port`` could not be opened, in a few words a user can act on (no such device, permission denied, not a
    tty...). pyserial words these in many ways (errno sometimes lost in a message), so a plain path is also looked
    at directly."""
    code = getattr(exc, "errno", None)
    if "://" not in port:
        path = Path(port)
        if not path.exists():
            return "no such device" + (" (a dangling link)" if path.is_symlink() else "")
        if path.is_dir():
            return "not a tty (a directory)"
        if not (path.is_char_device()):
            return "not a tty (a regular file)" if path.is_file() else "not a tty"
        if code in (errno.EACCES, errno.EPERM) or not os.access(path, os.R_OK | os.W_OK):
            return "permission denied"
    reasons = {errno.ENOENT: "no such device", errno.ENODEV: "no such device", errno.ENXIO: "no such device",
               errno.EACCES: "permission denied", errno.EPERM: "permission denied", errno.ENOTTY: "not a tty",
               errno.EISDIR: "not a tty (a directory)", errno.EBUSY: "device busy"}
    if code in reasons:
        return reasons[code]
    text = str(exc)
    if "Inappropriate ioctl" in text:
        return "not a tty"
    return text.splitlines()[0] if text else type(exc).__name__


class LinkDownError(ConnectionError):
    """A write was asked for while the port is closed (unplugged, not yet reopened)."""


@dataclass(slots=True)
class LinkStats:
    """Counters of one SerialLink over its whole life (all reconnects included)."""

    bytes_in: int = 0
    bytes_out: int = 0
    writes: int = 0
    disconnects: int = 0  # read/write errors that took the link down
    reconnects: int = 0  # successful reopens after a disconnect
    open_failures: int = 0  # attempts to (re)open that failed

    def as_dict(self) -> dict[str, int]:
        return asdict(self)


ByteCallback = Callable[[bytes], None]


class SerialLink:
    """One serial port to the arm. Writes are thread-safe; reads are meant for one reader thread at a time."""

    def __init__(
        self,
        port: str,
        baud: int = BAUD_RATE,
        *,
        read_timeout: float = 0.005,
        write_timeout: float = 0.5,
        reconnect_interval: float = 1.0,
        write_pause: float = WRITE_PAUSE_S,
        on_rx: ByteCallback | None = None,
        on_tx: ByteCallback | None = None,
    ) -> None:
        if baud <= 0 or read_timeout < 0 or reconnect_interval < 0 or write_pause < 0:
            raise ValueError("baud must be positive; timeouts and intervals non-negative")
        self.port = port
        self.baud = baud
        self.read_timeout = read_timeout
        self.write_timeout = write_timeout
        self.reconnect_interval = reconnect_interval
        self.write_pause = write_pause
        self.on_rx = on_rx
        self.on_tx = on_tx
        self.stats = LinkStats()
        self._serial: Any = None  # serial.SerialBase; pyserial ships no type hints
        self._epoch = 0
        self._ever_opened = False
        self._last_attempt = -float("inf")
        self._wire_free_at = 0.0  # monotonic time at which the bytes already written have left at the baud rate
        self.open_error: str | None = None  # why the last attempt to open failed (None: open, or not tried)
        self._port_lock = threading.RLock()  # open / close / reconnect
        self._write_lock = threading.Lock()  # one frame at a time on the wire, in order

    # --- state -------------------------------------------------------------------------------------------------

    @property
    def connected(self) -> bool:
        return self._serial is not None

    @property
    def serial(self) -> Any:
        """The open pyserial port (``serial.SerialBase``), None while the link is down."""
        return self._serial

    @property
    def epoch(self) -> int:
        """Number of successful opens so far; changes whenever the byte stream restarts."""
        return self._epoch

    def byte_time(self, count: int) -> float:
        """Seconds the wire needs for ``count`` bytes at this baud rate, 8N1."""
        return count * BITS_PER_BYTE_8N1 / self.baud

    # --- open / close ------------------------------------------------------------------------------------------

    def open(self) -> None:
        """Open the port now; raises serial.SerialException (an OSError) if it cannot be opened (``open_error``
        then says why), ValueError for a URL pyserial does not know (``bogus://x``)."""
        with self._port_lock:
            if self._serial is not None:
                return
            self._last_attempt = time.monotonic()
            try:
                port = serial.serial_for_url(
                    self.port,
                    baudrate=self.baud,
                    bytesize=serial.EIGHTBITS,
                    parity=serial.PARITY_NONE,
                    stopbits=serial.STOPBITS_ONE,
                    xonxoff=False,
                    rtscts=False,
                    dsrdtr=False,
                    timeout=self.read_timeout,
                    write_timeout=self.write_timeout,
                )
            except _PORT_ERRORS as exc:
                self.stats.open_failures += 1
                self.open_error = open_failure_reason(self.port, exc)
                raise
            self.open_error = None
            self._serial = port
            self._epoch += 1
            if self._ever_opened:
                self.stats.reconnects += 1
            self._ever_opened = True
            self._wire_free_at = 0.0

    def open_or_retry(self) -> bool:
        """Try to open now; on failure return False and let ensure_open() retry every ``reconnect_interval``."""
        with self._port_lock:
            try:
                self.open()
            except _PORT_ERRORS:
                return False
            return True

    def ensure_open(self) -> bool:
        """Reopen a closed port if ``reconnect_interval`` has passed since the last attempt. Never raises."""
        if self._serial is not None:
            return True
        with self._port_lock:
            if self._serial is not None:
                return True
            if time.monotonic() - self._last_attempt < self.reconnect_interval:
                return False
            try:
                self.open()
            except _PORT_ERRORS:
                return False
            return True

    def close(self) -> None:
        """Close the port (a later ensure_open() may reopen it)."""
        with self._port_lock:
            port, self._serial = self._serial, None
            if port is not None:
                with contextlib.suppress(*_PORT_ERRORS):  # the device is already gone; nothing left to release
                    port.close()

    def __enter__(self) -> SerialLink:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _mark_down(self, port: Any) -> None:
        with self._port_lock:
            if self._serial is port:  # another thread may already have reopened it
                self.stats.disconnects += 1
                self.close()
                # Wait a full interval before the first reopen: a vanished USB adapter reappears only after a moment,
                # and an immediate retry would count a spurious open failure.
                self._last_attempt = time.monotonic()

    # --- I/O ---------------------------------------------------------------------------------------------------

    def read_available(self, wait: bool = True) -> bytes:
        """The bytes waiting in the input buffer. With ``wait``, block up to ``read_timeout`` for the first byte.

        Returns b"" on timeout or while the link is down (after a short sleep, so a caller's loop does not spin).
        """
        if not self.ensure_open():
            if wait:
                time.sleep(self.read_timeout)
            return b""
        port = self._serial
        if port is None:
            return b""
        try:
            waiting = port.in_waiting
            if waiting:
                data = bytes(port.read(waiting))
            elif wait:
                data = bytes(port.read(1))
                if data:
                    more = port.in_waiting
                    if more:
                        data += bytes(port.read(more))
            else:
                data = b""
        except _PORT_ERRORS:
            self._mark_down(port)
            return b""
        if data:
            self.stats.bytes_in += len(data)
            if self.on_rx is not None:
                self.on_rx(data)
        return data

    def write(self, data: bytes) -> int:
        """Write one frame (or several concatenated) in order; returns the byte count. Raises LinkDownError.

        Pacing: wait until the previous write has left at the baud rate, so the OS buffer never holds more than one
        write's worth (a pty or USB adapter would otherwise accept bytes faster than the wire carries them), then
        pause ``write_pause`` after the write as the vendor library does (docs/protocol.md §5.10).
        """
        if not data:
            return 0
        with self._write_lock:
            if not self.ensure_open():
                raise LinkDownError(f"serial port {self.port} is not open")
            port = self._serial
            if port is None:
                raise LinkDownError(f"serial port {self.port} is not open")
            delay = self._wire_free_at - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            try:
                port.write(data)
            except _PORT_ERRORS as exc:
                self._mark_down(port)
                raise LinkDownError(f"write to {self.port} failed: {exc}") from exc
            now = time.monotonic()
            self._wire_free_at = max(now, self._wire_free_at) + self.byte_time(len(data))
            self.stats.bytes_out += len(data)
            self.stats.writes += 1
            if self.on_tx is not None:
                self.on_tx(bytes(data))
            if self.write_pause > 0:
                time.sleep(self.write_pause)
        return len(data)
