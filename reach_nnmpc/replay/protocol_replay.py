"""``replay://BAG``: a pyserial port that plays back the serial traffic captured in a bag (no ROS).

The driver publishes what it reads and writes on ``~/serial/rx`` and ``~/serial/tx`` (``std_msgs/UInt8MultiArray``,
one message per ``read()`` / ``write()`` call). This port feeds the recorded rx bytes back to whoever opens it, at
their recorded times, and compares every write with the recorded tx message of the same index::

    import reach_nnmpc  # names reach_nnmpc.replay in serial.protocol_handler_packages (any reach_nnmpc import does)
    port = serial.serial_for_url("replay://test/data/unloaded?speed=1.0", timeout=0.01)

URL: ``replay://<bag directory or .mcap>`` (``replay:///abs/path`` for an absolute path), options:

- ``topic`` (``/driver_node/serial/rx``), ``tx_topic`` (``/driver_node/serial/tx``; missing → no checking);
- ``pace``: ``time`` (default): recorded rx message *i* becomes readable ``(t_i - t_first) / speed`` s after the
  port opens, ``t_first`` = the first recorded rx or tx message; ``tx``: it becomes readable as soon as the
  driver has made as many writes as had been recorded on tx before it (lockstep with the driver, no waiting:
  deterministic replays in CI);
- ``speed`` (``1.0``; ``0`` = no waiting) for ``pace=time``.

Registration follows pyserial's own mechanism: ``serial.protocol_handler_packages`` lists packages searched
for ``<package>.protocol_<scheme>`` modules with a ``Serial`` class (as ``serial/urlhandler/protocol_loop.py``).
``reach_nnmpc/__init__.py`` appends ``reach_nnmpc.replay`` to the list, so ``replay://`` finds this module,
``reach_nnmpc.replay.protocol_replay``; pyserial imports it on the first ``serial_for_url("replay://...")``.
"""

from __future__ import annotations

import bisect
import threading
import time
import urllib.parse
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from serial.serialutil import PortNotOpenError, SerialBase, SerialException

from reach_nnmpc.interfaces import SERIAL_RX_TOPIC, SERIAL_TX_TOPIC
from reach_nnmpc.recording.reader import BagReader
from reach_nnmpc.replay.recorded import array_bytes

__all__ = [
    "Mismatch",
    "ReplayMismatchError",
    "Serial",
    "SerialCapture",
    "load_serial_capture",
]

SCHEME = "replay"
_UINT8_ARRAY = "std_msgs/msg/UInt8MultiArray"


@dataclass(frozen=True)
class Mismatch:
    """The ``write_index``-th write() differs from the ``write_index``-th recorded tx message."""

    write_index: int
    expected: bytes  # b"" when the recording had no more writes
    actual: bytes

    def __str__(self) -> str:
        expected = self.expected.hex(" ") if self.expected else "(no more writes recorded)"
        return f"write #{self.write_index}: expected {expected}, got {self.actual.hex(' ')}"


class ReplayMismatchError(AssertionError):
    """What the driver wrote differs from the recorded tx bytes (``mismatches`` lists each difference)."""

    def __init__(self, mismatches: Sequence[Mismatch], unsent: int) -> None:
        lines = [str(m) for m in mismatches[:10]]
        if len(mismatches) > 10:
            lines.append(f"... and {len(mismatches) - 10} more")
        if unsent:
            lines.append(f"{unsent} recorded writes were never made")
        super().__init__("replay differs from the recording:\n  " + "\n  ".join(lines))
        self.mismatches = list(mismatches)
        self.unsent = unsent


@dataclass(frozen=True)
class SerialCapture:
    """Recorded serial traffic: (publish_time_ns, bytes) per read() (rx) and per write() (tx).

    Publish time is the driver's own clock, so rx and tx keep their true order; the logger's receive time can
    reorder them under load.
    """

    rx: list[tuple[int, bytes]]
    tx: list[tuple[int, bytes]]


def load_serial_capture(
    bag: str | Path, rx_topic: str = SERIAL_RX_TOPIC, tx_topic: str = SERIAL_TX_TOPIC
) -> SerialCapture:
    """The rx / tx traffic of a bag (``tx`` empty if ``tx_topic`` was not recorded)."""
    reader = BagReader(bag)
    topics = reader.topics
    if rx_topic not in topics:
        raise SerialException(f"replay: {bag} has no topic {rx_topic} (topics: {', '.join(sorted(topics)) or 'none'})")
    for topic in (rx_topic, tx_topic):
        if topic in topics and topics[topic] != _UINT8_ARRAY:
            raise SerialException(f"replay: {topic} in {bag} is {topics[topic]}, not {_UINT8_ARRAY}")
    rx: list[tuple[int, bytes]] = []
    tx: list[tuple[int, bytes]] = []
    wanted = [t for t in (rx_topic, tx_topic) if t in topics]
    for msg in reader.messages(wanted):
        (rx if msg.topic == rx_topic else tx).append((msg.publish_time_ns, array_bytes(reader.decode(msg))))
    return SerialCapture(rx, tx)


def _bag_path(parts: urllib.parse.SplitResult) -> Path:
    path = urllib.parse.unquote(parts.netloc + parts.path)
    if not path:
        raise SerialException("replay:// needs a bag path: replay://<bag>[?topic=...&tx_topic=...&speed=1.0]")
    return Path(path)


class Serial(SerialBase):
    """The replay port (the subset of the pyserial API a driver uses, plus ``mismatches`` / ``check()``)."""

    BAUDRATES = SerialBase.BAUDRATES

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        self._cond = threading.Condition()
        self._rx: list[bytes] = []
        self._release_s: list[float] = []  # pace=time: seconds after open
        self._release_tx: list[int] = []  # pace=tx: writes made before release
        self._expected_tx: list[bytes] = []
        self._checking = False
        self._next = 0  # next rx message not yet moved to the buffer
        self._buffer = bytearray()
        self._opened_at = 0.0
        self._written: list[bytes] = []
        self.pace = "time"
        self.speed = 1.0
        self.rx_topic = SERIAL_RX_TOPIC
        self.tx_topic = SERIAL_TX_TOPIC
        self.mismatches: list[Mismatch] = []
        self.bag: Path | None = None
        self.is_open: bool = False
        super().__init__(*args, **kwargs)

    # ---- pyserial plumbing --------------------------------------------------------------------------------

    def open(self) -> None:
        if self.is_open:
            raise SerialException("Port is already open.")
        if self._port is None:
            raise SerialException("Port must be configured before it can be used.")
        self._from_url(str(self.port))
        self._reconfigure_port()
        with self._cond:
            self._opened_at = time.monotonic()
            self.is_open = True

    def close(self) -> None:
        with self._cond:
            self.is_open = False
            self._cond.notify_all()

    def _reconfigure_port(self) -> None:
        """All settings are ignored (there is no wire)."""

    def _from_url(self, url: str) -> None:
        parts = urllib.parse.urlsplit(url)
        if parts.scheme != SCHEME:
            raise SerialException(f"expected replay://<bag>[?options], got {url!r}")
        options = urllib.parse.parse_qs(parts.query, keep_blank_values=True)
        unknown = set(options) - {"topic", "tx_topic", "speed", "pace"}
        if unknown:
            raise SerialException(f"replay://: unknown option(s) {', '.join(sorted(unknown))}")
        self.rx_topic = options.get("topic", [SERIAL_RX_TOPIC])[-1]
        self.tx_topic = options.get("tx_topic", [SERIAL_TX_TOPIC])[-1]
        self.pace = options.get("pace", ["time"])[-1]
        if self.pace not in ("time", "tx"):
            raise SerialException(f"replay://: pace must be time or tx, got {self.pace!r}")
        try:
            self.speed = float(options.get("speed", ["1.0"])[-1])
        except ValueError as exc:
            raise SerialException(f"replay://: speed must be a number: {exc}") from exc
        if self.speed < 0:
            raise SerialException("replay://: speed must be >= 0")
        self.bag = _bag_path(parts)
        try:
            capture = load_serial_capture(self.bag, self.rx_topic, self.tx_topic)
        except (OSError, ValueError) as exc:  # missing / corrupt bag
            raise SerialException(f"replay: cannot open {self.bag}: {exc}") from exc
        self.load(capture)

    def load(self, capture: SerialCapture) -> None:
        """Replace the traffic to replay (``_from_url`` calls this with the bag's)."""
        times = [t for t, _ in capture.rx] + [t for t, _ in capture.tx]
        first = min(times) if times else 0
        tx_times = [t for t, _ in capture.tx]
        with self._cond:
            self._rx = [data for _, data in capture.rx]
            self._release_s = [(t - first) / 1e9 for t, _ in capture.rx]
            # writes recorded before each rx message (a write logged at the same instant counts as before)
            self._release_tx = [bisect.bisect_right(tx_times, t) for t, _ in capture.rx]
            self._expected_tx = [data for _, data in capture.tx]
            self._checking = bool(capture.tx)
            self._next = 0
            self._buffer.clear()
            self._written = []
            self.mismatches = []

    # ---- replay -------------------------------------------------------------------------------------------

    def _release(self) -> float | None:
        """Move due rx messages to the buffer; return seconds until the next one is due (None: not by time)."""
        now = time.monotonic() - self._opened_at
        while self._next < len(self._rx):
            if self.pace == "tx":
                if len(self._written) < self._release_tx[self._next]:
                    return None
            elif self.speed > 0:
                due = self._release_s[self._next] / self.speed
                if due > now:
                    return due - now
            self._buffer += self._rx[self._next]
            self._next += 1
        return None

    @property
    def in_waiting(self) -> int:
        if not self.is_open:
            raise PortNotOpenError()
        with self._cond:
            self._release()
            return len(self._buffer)

    def read(self, size: int = 1) -> bytes:
        if not self.is_open:
            raise PortNotOpenError()
        deadline = None if self._timeout is None else time.monotonic() + self._timeout
        with self._cond:
            while True:
                wait = self._release()
                if len(self._buffer) >= size or not self.is_open:
                    break
                remaining = None if deadline is None else deadline - time.monotonic()
                if remaining is not None and remaining <= 0:
                    break
                if wait is None and remaining is None and self._next >= len(self._rx):
                    wait = 0.05  # nothing more will arrive and no timeout: block (as a real port), but stay closable
                waits = [x for x in (wait, remaining) if x is not None]
                timeout = min(waits) if waits else None
                self._cond.wait(timeout)
            data = bytes(self._buffer[:size])
            del self._buffer[:size]
            return data

    def write(self, data: bytes | bytearray | memoryview) -> int:
        if not self.is_open:
            raise PortNotOpenError()
        chunk = bytes(data)
        with self._cond:
            index = len(self._written)
            if self._checking:
                expected = self._expected_tx[index] if index < len(self._expected_tx) else b""
                if expected != chunk:
                    self.mismatches.append(Mismatch(index, expected, chunk))
            self._written.append(chunk)
            self._cond.notify_all()  # pace=tx: replies may now be due
        return len(chunk)

    def reset_input_buffer(self) -> None:
        if not self.is_open:
            raise PortNotOpenError()
        with self._cond:
            self._release()
            self._buffer.clear()

    def reset_output_buffer(self) -> None:
        if not self.is_open:
            raise PortNotOpenError()

    @property
    def out_waiting(self) -> int:
        return 0

    def flush(self) -> None:
        """Writes complete immediately."""

    def _update_break_state(self) -> None:
        pass

    def _update_rts_state(self) -> None:
        pass

    def _update_dtr_state(self) -> None:
        pass

    @property
    def cts(self) -> bool:
        return True

    @property
    def dsr(self) -> bool:
        return True

    @property
    def ri(self) -> bool:
        return False

    @property
    def cd(self) -> bool:
        return True

    # ---- results ------------------------------------------------------------------------------------------

    @property
    def written(self) -> list[bytes]:
        """The bytes of every write() so far."""
        with self._cond:
            return list(self._written)

    @property
    def finished(self) -> bool:
        """All recorded rx bytes have been made readable."""
        with self._cond:
            self._release()
            return self._next >= len(self._rx)

    @property
    def unsent(self) -> int:
        """Recorded writes not (yet) made."""
        return max(0, len(self._expected_tx) - len(self._written))

    def check(self, complete: bool = False) -> None:
        """Raise :class:`ReplayMismatchError` if a write differed (``complete``: or recorded tx was never sent)."""
        unsent = self.unsent if complete else 0
        if self.mismatches or unsent:
            raise ReplayMismatchError(self.mismatches, unsent)

