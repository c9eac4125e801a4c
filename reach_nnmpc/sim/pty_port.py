"""The simulated arm's USB serial adapter: a pseudo-terminal behind a stable path, paced at the wire's baud rate.

The driver opens :attr:`PtyPort.device_path` with pyserial exactly as it opens a real adapter. That path is a
symlink to the current pty slave, re-pointed atomically, so it survives :meth:`PtyPort.unplug` /
:meth:`PtyPort.replug` (a new pty, like a new ``/dev/ttyUSB*`` after a cable is pulled and pushed back).

A pty moves bytes at memory speed; a UART does not. Both directions are held to 8N1 at ``baud`` (10 bits a byte,
docs/protocol.md §3.3, §3.4): every byte written leaves no earlier than its stop bit would have left the UART, and
:meth:`PtyPort.arrivals` hands a received frame on only once its last byte would have arrived.

Thread use: one reader thread calls :meth:`read` / :meth:`arrivals`, one writer thread :meth:`send_paced`; open,
close, unplug and replug may come from any thread (the fds are under one lock).
"""

from __future__ import annotations

import contextlib
import os
import select
import shutil
import tempfile
import termios
import threading
import time
import tty
from collections.abc import Iterator
from dataclasses import dataclass, replace

from reach_nnmpc.driver.link import BITS_PER_BYTE_8N1

_MAX_TX_LATE_S = 0.005  # the writer woke this late: restart the wire schedule rather than burst to catch up
_READ_POLL_S = 0.05  # how long one read() waits for the host; bounds how late the reader sees a stop
_UNPLUGGED_POLL_S = 0.02
_EOF_BACKOFF_S = 0.01


@dataclass
class PortCounters:
    """Bytes and frames through the port; :meth:`PtyPort.counters` returns a snapshot."""

    bytes_received: int = 0
    bytes_sent: int = 0
    bytes_lost: int = 0  # written while unplugged, or the pty buffer was full (nobody reading)
    frames_sent: int = 0  # counted just before a frame's last bytes are written
    unplugs: int = 0


class PtyPort:
    """A pty with a stable symlink, baud-rate pacing both ways, and a cable that can be pulled.

    ``stopping`` is the owner's stop signal: paced waits end as soon as it is set. ``link_path`` is where the
    symlink goes (``None``: a private temporary directory). ``tx_chunk_bytes`` is how many bytes go to the pty per
    paced write. ``model_rx_wire_time=False`` hands received frames on at once.
    """

    def __init__(
        self,
        *,
        baud: int,
        stopping: threading.Event,
        link_path: str | os.PathLike[str] | None = None,
        tx_chunk_bytes: int = 8,
        model_rx_wire_time: bool = True,
    ) -> None:
        if baud <= 0 or tx_chunk_bytes <= 0:
            raise ValueError("baud and tx_chunk_bytes must be positive")
        self.baud = baud
        self.byte_time = BITS_PER_BYTE_8N1 / baud
        self._stopping = stopping
        self._tx_chunk_bytes = tx_chunk_bytes
        self._model_rx_wire_time = model_rx_wire_time
        self._link_path_arg = os.fspath(link_path) if link_path is not None else None
        self._temp_dir: str | None = None
        self.device_path: str | None = None

        self._io_lock = threading.Lock()  # the fds, the slave name and the generation
        self._master_fd: int | None = None
        self._slave_fd: int | None = None  # kept open so the tty's raw settings persist and reads never EIO
        self._slave_name: str | None = None
        self._generation = 0  # one per cable: bytes read on an older one belong to a partial frame that is gone

        self._counters_lock = threading.Lock()
        self._counters = PortCounters()
        self._rx_wire_free_at = 0.0
        self._tx_wire_free_at = 0.0

    # --- the cable -------------------------------------------------------------------------------------------------

    def open(self) -> str:
        """Create the path and plug in the first pty; returns the stable device path."""
        if self._link_path_arg is None:
            self._temp_dir = tempfile.mkdtemp(prefix="reach_emulator_")
            self.device_path = os.path.join(self._temp_dir, "ttyALPHA5")
        else:
            if os.path.lexists(self._link_path_arg) and not os.path.islink(self._link_path_arg):
                raise FileExistsError(f"{self._link_path_arg} exists and is not a symlink; refusing to replace it")
            self.device_path = self._link_path_arg
        self._open_pty()
        return self.device_path

    def close(self) -> None:
        """Close the pty and remove the symlink (and the temporary directory, if it is ours)."""
        with self._io_lock:
            self._close_pty_locked()
        self._remove_link()
        if self._temp_dir is not None:
            shutil.rmtree(self._temp_dir, ignore_errors=True)
            self._temp_dir = None

    def unplug(self) -> None:
        """Pull the cable: close the pty (the host's reads fail) and remove the symlink."""
        with self._io_lock:
            self._close_pty_locked()
            self._generation += 1
        self._remove_link()
        with self._counters_lock:
            self._counters.unplugs += 1

    def replug(self) -> str:
        """Plug back in: a new pty behind the same path."""
        if not self.plugged:
            self._open_pty()
        return self.device_path or ""

    @property
    def plugged(self) -> bool:
        with self._io_lock:
            return self._master_fd is not None

    @property
    def slave_name(self) -> str | None:
        """The current pty slave (``/dev/pts/N``), or ``None`` while unplugged."""
        with self._io_lock:
            return self._slave_name

    def counters(self) -> PortCounters:
        with self._counters_lock:
            return replace(self._counters)

    def _open_pty(self) -> None:
        master_fd, slave_fd = os.openpty()
        # Raw: no echo, no CR/LF translation, no signals; the bytes of a USB serial adapter. pyserial sets its own
        # termios on open, but anything else (cat, a test) must see the same bytes too.
        tty.setraw(slave_fd, termios.TCSANOW)
        attrs = termios.tcgetattr(slave_fd)
        speed = getattr(termios, f"B{self.baud}", None)
        if isinstance(speed, int):
            attrs[4] = attrs[5] = speed
            termios.tcsetattr(slave_fd, termios.TCSANOW, attrs)
        os.set_blocking(master_fd, False)
        slave_name = os.ttyname(slave_fd)
        with self._io_lock:
            self._master_fd = master_fd
            self._slave_fd = slave_fd
            self._slave_name = slave_name
            self._generation += 1
        self._point_link(slave_name)

    def _close_pty_locked(self) -> None:
        for fd in (self._master_fd, self._slave_fd):
            if fd is not None:
                with contextlib.suppress(OSError):
                    os.close(fd)
        self._master_fd = None
        self._slave_fd = None
        self._slave_name = None

    def _point_link(self, target: str) -> None:
        assert self.device_path is not None
        temp_link = f"{self.device_path}.{os.getpid()}.tmp"
        with contextlib.suppress(FileNotFoundError):
            os.unlink(temp_link)
        os.symlink(target, temp_link)
        os.replace(temp_link, self.device_path)  # atomic: the path never dangles while re-pointing

    def _remove_link(self) -> None:
        if self.device_path is not None and os.path.islink(self.device_path):
            with contextlib.suppress(FileNotFoundError):
                os.unlink(self.device_path)

    # --- receive ---------------------------------------------------------------------------------------------------

    def read(self) -> tuple[bytes, int]:
        """Wait briefly for bytes from the host; returns them (often none) and the cable generation they came on."""
        with self._io_lock:
            fd = self._master_fd
            generation = self._generation
        if fd is None:
            self._stopping.wait(_UNPLUGGED_POLL_S)
            return b"", generation
        try:
            ready, _, _ = select.select([fd], [], [], _READ_POLL_S)
        except (OSError, ValueError):  # closed under us by unplug(); the generation check below covers reuse
            return b"", generation
        if not ready:
            return b"", generation
        with self._io_lock:
            if generation != self._generation:
                return b"", generation
            try:
                data = os.read(fd, 4096)
            except BlockingIOError:
                return b"", generation
            except OSError:  # EIO: no process holds the slave (cannot happen while we hold it; be safe)
                data = b""
        if not data:
            self._stopping.wait(_EOF_BACKOFF_S)
        return data, generation

    def arrivals(self, data: bytes) -> Iterator[bytes]:
        """``data`` split after each 0x00 delimiter, each piece yielded once its last byte would be off the wire.

        The pty hands over a write at once; on the wire a frame's last byte comes len × 10 bits later, and a device
        can act on a frame only then.
        """
        arrival = time.monotonic()
        with self._counters_lock:
            self._counters.bytes_received += len(data)
        self._rx_wire_free_at = max(self._rx_wire_free_at, arrival)
        start = 0
        while start < len(data):
            end = data.find(0, start)
            segment = data[start:] if end < 0 else data[start : end + 1]
            start += len(segment)
            self._rx_wire_free_at += len(segment) * self.byte_time
            if end >= 0 and self._model_rx_wire_time:
                self._sleep_until(self._rx_wire_free_at)
            yield segment

    # --- transmit --------------------------------------------------------------------------------------------------

    def send_paced(self, frame: bytes, *, not_before: float) -> None:
        """Write ``frame`` so that no byte reaches the pty before its stop bit would have left the UART.

        The UART starts on the frame at ``not_before`` (a monotonic time) or when the previous byte is out,
        whichever is later; from there its bytes are back to back. The schedule is virtual, so a late wake-up does
        not slow the stream down; after a long stall (descheduled) it restarts from now instead of bursting.
        """
        self._tx_wire_free_at = max(self._tx_wire_free_at, not_before)
        if not frame:
            return
        chunk_size = self._tx_chunk_bytes
        for start in range(0, len(frame), chunk_size):
            chunk = frame[start : start + chunk_size]
            now = time.monotonic()
            if now - self._tx_wire_free_at > _MAX_TX_LATE_S:
                self._tx_wire_free_at = now
            self._tx_wire_free_at += len(chunk) * self.byte_time
            self._sleep_until(self._tx_wire_free_at)
            if self._stopping.is_set():
                return
            if start + chunk_size >= len(frame):
                with self._counters_lock:
                    self._counters.frames_sent += 1
            self._write(chunk)

    def _write(self, chunk: bytes) -> None:
        written = 0
        with self._io_lock:
            fd = self._master_fd
            if fd is not None:
                try:
                    written = os.write(fd, chunk)
                except OSError:  # EAGAIN: the pty buffer is full because nobody reads; bytes fall on the floor
                    written = 0
        with self._counters_lock:
            self._counters.bytes_sent += written
            self._counters.bytes_lost += len(chunk) - written

    def _sleep_until(self, deadline: float) -> None:
        remaining = deadline - time.monotonic()
        if remaining > 0:
            self._stopping.wait(remaining)
