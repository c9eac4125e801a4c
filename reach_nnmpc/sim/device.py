"""A Reach Alpha 5 on a pseudo-terminal: the BPL protocol device side, in front of any :class:`Plant`.

The driver opens the returned path with pyserial exactly as it opens a USB serial adapter, and gets real bytes at
the real wire rate. What the emulator does (bpl-protocol.md sections in brackets):

- devices 0x01..0x05; 0xFF broadcast packets apply to every device, and a broadcast REQUEST makes every device
  answer, back to back (on RS-485 those would collide, §3.1, §5.2; a pty cannot collide, so they are serialised);
- REQUEST (0x60): one reply per requested id, in order; ids it does not know get no reply (§3.1);
- MODE / CURRENT / VELOCITY / POSITION go to the plant; a control packet switches the mode by itself, control
  packets are ignored in DISABLE and PASSIVE; CURRENT and VELOCITY are clamped to the limits and out-of-limit
  POSITION setpoints are silently ignored (§2.1, §2.3, §5.8);
- HEARTBEAT_SET / HEARTBEAT_FREQUENCY stream the listed ids per device (§3.2);
- HARDWARE_STATUS is sent unsolicited at 1 Hz by a device while any of its flags is set (§2.4, §5.7);
- the destructive BOOTLOADER (0xFF) and DEVICE_ID (0x64) packets are recorded, never acted on (§5.9);
- every byte sent leaves no earlier than 8N1 at ``baud`` allows (10 bits a byte, §3.3, §3.4), and a received
  frame is handled only once its last byte would have arrived on the wire.

Threads: a reader (pty -> decoder -> handlers), a writer (paced send queue) and, with ``clock="realtime"``, a
physics thread that advances the plant against the wall clock. Plant access is under one lock. With
``clock="lockstep"`` the plant and the device timers (heartbeats, status) move only in :meth:`ArmEmulator.advance`.
"""

from __future__ import annotations

import contextlib
import math
import os
import queue
import select
import shutil
import struct
import tempfile
import termios
import threading
import time
import tty
from collections import deque
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, replace
from types import TracebackType
from typing import Literal

from reach_nnmpc.arm import ALPHA5_JOINTS, JointSpec
from reach_nnmpc.driver.decoder import StreamDecoder
from reach_nnmpc.driver.protocol import (
    ALPHA5_DEVICE_IDS,
    FORBIDDEN_PACKET_IDS,
    DeviceID,
    Mode,
    Packet,
    PacketID,
    encode_packet,
)
from reach_nnmpc.sim.faults import FaultConfig, FaultInjector
from reach_nnmpc.sim.plant import Plant

Clock = Literal["realtime", "lockstep"]

BITS_PER_BYTE = 10  # 8N1: start bit, 8 data bits, stop bit
MAX_REQUEST_IDS = 10  # D1 §5.1: a REQUEST carries 1-10 packet ids
HARDWARE_STATUS_PERIOD_S = 1.0  # §2.4: unsolicited at 1 Hz while any flag is set
_MAX_CATCH_UP_S = 0.25  # realtime physics: beyond this lag, drop time rather than race to catch up
_MAX_TX_LATE_S = 0.005  # writer woke this late: restart the wire schedule rather than burst to catch up
_MAX_TX_BACKLOG_S = 0.5  # a device cannot queue more than this much wire time; heartbeats beyond it are lost

_CONTROL_MODES: dict[int, Mode] = {
    PacketID.CURRENT: Mode.CURRENT,
    PacketID.VELOCITY: Mode.VELOCITY,
    PacketID.POSITION: Mode.POSITION,
}
_LIMIT_PACKETS = (PacketID.POSITION_LIMITS, PacketID.VELOCITY_LIMITS, PacketID.CURRENT_LIMITS)
_MODES_IGNORING_CONTROL = frozenset({Mode.DISABLE, Mode.PASSIVE})  # D1: control packets ignored


@dataclass(frozen=True, slots=True)
class DeviceInfo:
    """Identity a device reports. Arbitrary but plausible: 4-digit serial/model numbers (D3), a V1.12-era firmware."""

    serial_number: float
    model_number: float
    software_version: tuple[int, int, int] = (1, 12, 4)


def default_device_info(device_id: int) -> DeviceInfo:
    return DeviceInfo(serial_number=float(2400 + device_id), model_number=float(1500 + device_id))


@dataclass
class EmulatorStats:
    """Counters; ``ArmEmulator.stats`` returns a snapshot."""

    frames_received: int = 0
    bytes_received: int = 0
    decode_errors: int = 0  # on the emulator's own input: the driver sent bytes that do not decode
    replies_sent: int = 0  # frames put on the wire (requests answered, heartbeats, status), after faults
    bytes_sent: int = 0
    bytes_lost: int = 0  # transmitted while unplugged, or the pty buffer was full (nobody reading)
    tx_overruns: int = 0  # frames a device could not queue because the wire was saturated (§3.2 "bandwidth")
    ignored_packets: int = 0  # not for any emulated device, malformed, or a mode/packet the device ignores
    setpoints_clamped: int = 0
    setpoints_ignored: int = 0  # out-of-limit POSITION, non-finite, or in DISABLE/PASSIVE
    destructive_packets: int = 0
    last_destructive: Packet | None = None
    handler_errors: int = 0  # the plant raised while handling a packet or stepping; see last_error
    last_error: str | None = None
    physics_lag_resets: int = 0  # realtime physics fell more than _MAX_CATCH_UP_S behind and dropped time
    unplugs: int = 0
    faults: dict[str, int] = field(default_factory=dict)


@dataclass
class _Device:
    device_id: int
    spec: JointSpec
    info: DeviceInfo
    position_limits: tuple[float, float]  # [max, min] as D1 documents the limit packets
    velocity_limits: tuple[float, float]
    current_limits: tuple[float, float]
    heartbeat_ids: tuple[int, ...] = ()
    heartbeat_hz: int = 0
    heartbeat_next: float = 0.0
    hardware_status: bytes = bytes(4)
    hardware_status_next: float = 0.0
    frozen_position: float | None = None

    @property
    def factory_limits(self) -> dict[int, tuple[float, float]]:
        spec = self.spec
        return {
            PacketID.POSITION_LIMITS: (spec.position_max, spec.position_min),
            PacketID.VELOCITY_LIMITS: (spec.velocity_limit, -spec.velocity_limit),
            PacketID.CURRENT_LIMITS: (spec.current_limit_ma, -spec.current_limit_ma),
        }


class ArmEmulator:
    """The Alpha 5's serial side on a pty. ``start()`` returns a stable path (a symlink) for pyserial."""

    def __init__(
        self,
        plant: Plant,
        *,
        baud: int = 115200,
        faults: FaultConfig | None = None,
        clock: Clock = "realtime",
        physics_dt: float = 0.002,
        seed: int = 0,
        device_ids: Sequence[int] = ALPHA5_DEVICE_IDS,
        joints: Sequence[JointSpec] = ALPHA5_JOINTS,
        link_path: str | os.PathLike[str] | None = None,
        device_info: dict[int, DeviceInfo] | None = None,
        tx_chunk_bytes: int = 8,
        model_rx_wire_time: bool = True,
        log_size: int = 10_000,
    ) -> None:
        if clock not in ("realtime", "lockstep"):
            raise ValueError(f"clock must be 'realtime' or 'lockstep', got {clock!r}")
        if baud <= 0 or physics_dt <= 0 or tx_chunk_bytes <= 0:
            raise ValueError("baud, physics_dt and tx_chunk_bytes must be positive")
        specs = {spec.device_id: spec for spec in joints}
        missing = [d for d in device_ids if d not in specs]
        if missing:
            raise ValueError(f"no JointSpec for device ids {missing}")
        self.plant = plant
        self.baud = baud
        self.byte_time = BITS_PER_BYTE / baud
        self.clock: Clock = clock
        self.physics_dt = physics_dt
        self.faults = faults if faults is not None else FaultConfig()
        self._injector = FaultInjector(self.faults, seed=seed)
        self._tx_chunk_bytes = tx_chunk_bytes
        self._model_rx_wire_time = model_rx_wire_time
        info = device_info or {}
        self._devices: dict[int, _Device] = {}
        for device_id in device_ids:
            spec = specs[device_id]
            device = _Device(
                device_id=device_id,
                spec=spec,
                info=info.get(device_id, default_device_info(device_id)),
                position_limits=(spec.position_max, spec.position_min),
                velocity_limits=(spec.velocity_limit, -spec.velocity_limit),
                current_limits=(spec.current_limit_ma, -spec.current_limit_ma),
            )
            self._devices[device_id] = device

        self._plant_lock = threading.RLock()  # plant + device state
        self._io_lock = threading.Lock()  # pty fds + generation
        self._stats_lock = threading.Lock()
        self._stats = EmulatorStats()
        self.received_log: deque[tuple[float, Packet]] = deque(maxlen=log_size)

        self._link_path_arg = os.fspath(link_path) if link_path is not None else None
        self._temp_dir: str | None = None
        self.device_path: str | None = None
        self._master_fd: int | None = None
        self._slave_fd: int | None = None  # kept open so the tty's raw settings persist and reads never EIO
        self.slave_name: str | None = None
        self._generation = 0

        self._decoder = StreamDecoder()
        self._decoder_generation = 0
        self._rx_wire_free_at = 0.0

        self._tx_queue: queue.Queue[tuple[float, list[bytes]] | None] = queue.Queue()
        self._tx_backlog_bytes = 0
        self._tx_wire_free_at = 0.0

        self._stopping = threading.Event()
        self._threads: list[threading.Thread] = []
        self._wall_origin = 0.0
        self._plant_origin = 0.0
        self._started = False

    # --- lifecycle -------------------------------------------------------------------------------------------------

    def start(self) -> str:
        """Open the pty, start the threads, and return the stable device path (a symlink to the pty slave).

        Idempotent: inside ``with ArmEmulator(...) as emulator`` (which starts it), ``start()`` returns the path.
        """
        if self._started:
            if self._stopping.is_set():
                raise RuntimeError("a stopped emulator cannot be restarted")
            assert self.device_path is not None
            return self.device_path
        self._started = True
        if self._link_path_arg is None:
            self._temp_dir = tempfile.mkdtemp(prefix="reach_emulator_")
            self.device_path = os.path.join(self._temp_dir, "ttyALPHA5")
        else:
            if os.path.lexists(self._link_path_arg) and not os.path.islink(self._link_path_arg):
                raise FileExistsError(f"{self._link_path_arg} exists and is not a symlink; refusing to replace it")
            self.device_path = self._link_path_arg
        self._open_pty()
        now = time.monotonic()
        with self._plant_lock:
            self._wall_origin = now
            self._plant_origin = self.plant.time
            for device in self._devices.values():
                self._sync_status_locked(device)
        self._threads = [
            threading.Thread(target=self._reader_loop, name="emulator-reader", daemon=True),
            threading.Thread(target=self._writer_loop, name="emulator-writer", daemon=True),
        ]
        if self.clock == "realtime":
            self._threads.append(threading.Thread(target=self._physics_loop, name="emulator-physics", daemon=True))
        for thread in self._threads:
            thread.start()
        return self.device_path

    def stop(self) -> None:
        """End the threads and close everything (idempotent)."""
        if not self._started or self._stopping.is_set():
            return
        self._stopping.set()
        self._tx_queue.put(None)
        for thread in self._threads:
            thread.join(timeout=2.0)
        with self._io_lock:
            self._close_pty_locked()
        self._remove_link()
        if self._temp_dir is not None:
            shutil.rmtree(self._temp_dir, ignore_errors=True)
            self._temp_dir = None

    def __enter__(self) -> ArmEmulator:
        if not self._started:
            self.start()
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.stop()

    def unplug(self) -> None:
        """Pull the USB cable: close the pty (the driver's reads fail) and remove the symlink. The arm keeps running."""
        with self._io_lock:
            self._close_pty_locked()
            self._generation += 1
        self._remove_link()
        with self._stats_lock:
            self._stats.unplugs += 1

    def replug(self) -> str:
        """Plug back in: a new pty behind the same path. Device state (modes, heartbeats) is kept."""
        if self.plugged:
            return self.device_path or ""
        self._open_pty()
        return self.device_path or ""

    @property
    def plugged(self) -> bool:
        with self._io_lock:
            return self._master_fd is not None

    # --- time -----------------------------------------------------------------------------------------------------

    @property
    def time(self) -> float:
        """The plant's simulated time [s]."""
        with self._plant_lock:
            return self.plant.time

    def advance(self, dt: float) -> None:
        """Lockstep only: advance the physics and the device timers by ``dt`` simulated seconds."""
        if self.clock != "lockstep":
            raise RuntimeError("advance() is for clock='lockstep'; the realtime clock advances by itself")
        if dt < 0:
            raise ValueError("dt must be >= 0")
        with self._plant_lock:
            steps = int(dt / self.physics_dt + 1e-9)
            for _ in range(steps):
                self.plant.advance(self.physics_dt)
            remainder = dt - steps * self.physics_dt
            if remainder > 1e-12:
                self.plant.advance(remainder)
            frames = self._service_timers_locked()
        if frames:
            self._enqueue(frames, delay=0.0, unsolicited=True)

    # --- test-facing state ----------------------------------------------------------------------------------------

    @property
    def stats(self) -> EmulatorStats:
        with self._stats_lock:
            snapshot = replace(self._stats)
        snapshot.decode_errors = self._decoder.stats.errors
        snapshot.faults = self._injector.snapshot()
        return snapshot

    def received(self, packet_id: int | None = None, device_id: int | None = None) -> list[Packet]:
        """Packets the emulator has received (newest last), optionally filtered."""
        return [
            packet
            for _, packet in list(self.received_log)
            if (packet_id is None or packet.packet_id == packet_id)
            and (device_id is None or packet.device_id == device_id)
        ]

    def set_hardware_status(self, device_id: int, status: bytes) -> None:
        """Set a device's 4 HARDWARE_STATUS bytes [A, B, C, D]; any non-zero flag starts the 1 Hz report (§2.4).

        Same as writing ``faults.hardware_status[device_id]`` (all zeros clears it), but takes effect at once.
        """
        if len(status) != 4:
            raise ValueError(f"hardware status is 4 bytes [A, B, C, D], got {status!r}")
        with self._plant_lock:
            device = self._device(device_id)
            if any(status):
                self.faults.hardware_status[device_id] = bytes(status)
            else:
                self.faults.hardware_status.pop(device_id, None)
            self._sync_status_locked(device)
            frames = self._service_timers_locked()
        if frames:
            self._enqueue(frames, delay=0.0, unsolicited=True)

    def heartbeat(self, device_id: int) -> tuple[tuple[int, ...], int]:
        """A device's heartbeat (ids, Hz) as the driver configured it."""
        with self._plant_lock:
            device = self._device(device_id)
            return device.heartbeat_ids, device.heartbeat_hz

    def limits(self, device_id: int) -> dict[str, tuple[float, float]]:
        """The limits a device currently applies, each [max, min]."""
        with self._plant_lock:
            device = self._device(device_id)
            return {
                "position": device.position_limits,
                "velocity": device.velocity_limits,
                "current": device.current_limits,
            }

    # --- pty ------------------------------------------------------------------------------------------------------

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
            self.slave_name = slave_name
            self._generation += 1
        self._point_link(slave_name)

    def _close_pty_locked(self) -> None:
        for fd in (self._master_fd, self._slave_fd):
            if fd is not None:
                with contextlib.suppress(OSError):
                    os.close(fd)
        self._master_fd = None
        self._slave_fd = None
        self.slave_name = None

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

    # --- receive --------------------------------------------------------------------------------------------------

    def _reader_loop(self) -> None:
        while not self._stopping.is_set():
            with self._io_lock:
                fd = self._master_fd
                generation = self._generation
            if fd is None:
                self._stopping.wait(0.02)
                continue
            try:
                ready, _, _ = select.select([fd], [], [], 0.05)
            except (OSError, ValueError):  # closed under us by unplug(); the generation check below covers reuse
                continue
            if not ready:
                continue
            with self._io_lock:
                if generation != self._generation:
                    continue
                try:
                    data = os.read(fd, 4096)
                except BlockingIOError:
                    continue
                except OSError:  # EIO: no process holds the slave (cannot happen while we hold it; be safe)
                    data = b""
            if not data:
                self._stopping.wait(0.01)
                continue
            if generation != self._decoder_generation:  # a new cable: the old partial frame is gone
                self._decoder.reset()
                self._decoder_generation = generation
            self._receive(data)

    def _receive(self, data: bytes) -> None:
        arrival = time.monotonic()
        with self._stats_lock:
            self._stats.bytes_received += len(data)
        # The pty hands over a write at once; on the wire the frame's last byte comes len × 10 bits later, and the
        # device can act on a frame only then. Split at the delimiters and wait for each frame's wire time.
        self._rx_wire_free_at = max(self._rx_wire_free_at, arrival)
        start = 0
        while start < len(data):
            end = data.find(0, start)
            segment = data[start:] if end < 0 else data[start : end + 1]
            start += len(segment)
            self._rx_wire_free_at += len(segment) * self.byte_time
            if end >= 0 and self._model_rx_wire_time:
                self._sleep_until(self._rx_wire_free_at)
            for packet in self._decoder.feed(segment):
                try:
                    self._handle(packet)
                except Exception as exc:  # a plant bug must not kill the reader: the arm would go silent
                    self._record_error(exc)

    def _handle(self, packet: Packet) -> None:
        self.received_log.append((time.monotonic(), packet))
        with self._stats_lock:
            self._stats.frames_received += 1
            if packet.packet_id in FORBIDDEN_PACKET_IDS:
                # Recorded so tests can prove the driver never sends them; not acted on (§5.9).
                self._stats.destructive_packets += 1
                self._stats.last_destructive = packet
                return
        if packet.device_id == DeviceID.BROADCAST:
            targets = list(self._devices)
        elif packet.device_id in self._devices:
            targets = [packet.device_id]
        else:
            self._count("ignored_packets")
            return
        replies: list[bytes] = []
        with self._plant_lock:
            if self.clock == "realtime":
                self._catch_up_locked()
            for device_id in targets:
                replies += self._apply_locked(self._devices[device_id], packet)
        if replies:
            self._enqueue(replies, delay=self._injector.reply_delay(), unsolicited=False)

    def _apply_locked(self, device: _Device, packet: Packet) -> list[bytes]:
        """Act on one packet for one device; returns the reply frames (only a REQUEST has any)."""
        packet_id = packet.packet_id
        if packet_id == PacketID.REQUEST:
            replies = []
            for requested in packet.data[:MAX_REQUEST_IDS]:
                frame = self._reply_locked(device, requested)
                if frame is not None:
                    replies.append(frame)
            return replies
        if packet_id == PacketID.MODE:
            self._set_mode_locked(device, packet)
        elif packet_id in _CONTROL_MODES:
            self._setpoint_locked(device, packet)
        elif packet_id == PacketID.HEARTBEAT_SET:
            device.heartbeat_ids = tuple(i for i in packet.data[:MAX_REQUEST_IDS] if i != 0)
        elif packet_id == PacketID.HEARTBEAT_FREQUENCY:
            if not packet.data:
                self._count("ignored_packets")
            else:
                device.heartbeat_hz = packet.data[0]
                if device.heartbeat_hz:
                    device.heartbeat_next = self.plant.time + 1.0 / device.heartbeat_hz
        elif packet_id in _LIMIT_PACKETS:
            self._set_limits_locked(device, packet)
        else:
            self._count("ignored_packets")
        return []

    def _set_mode_locked(self, device: _Device, packet: Packet) -> None:
        try:
            mode = Mode(packet.data[0])
        except (IndexError, ValueError):  # an empty MODE packet (bplsdk's bug, §5.5) or a mode we do not model
            self._count("ignored_packets")
            return
        self.plant.set_mode(device.device_id, mode)

    def _setpoint_locked(self, device: _Device, packet: Packet) -> None:
        mode = _CONTROL_MODES[packet.packet_id]
        if len(packet.data) < 4:
            self._count("ignored_packets")
            return
        value = packet.float()
        if not math.isfinite(value) or self.plant.mode(device.device_id) in _MODES_IGNORING_CONTROL:
            self._count("setpoints_ignored")
            return
        if mode == Mode.POSITION:
            high, low = device.position_limits
            if not low <= value <= high:  # D1: out-of-limit position setpoints are silently ignored
                self._count("setpoints_ignored")
                return
        else:
            high, low = device.current_limits if mode == Mode.CURRENT else device.velocity_limits
            clamped = min(max(value, low), high)  # D1: velocity and current setpoints are clamped
            if clamped != value:
                self._count("setpoints_clamped")
            value = clamped
        self.plant.set_setpoint(device.device_id, mode, value)

    def _set_limits_locked(self, device: _Device, packet: Packet) -> None:
        values = packet.floats()
        if len(values) < 2 or not all(math.isfinite(v) for v in values[:2]):
            self._count("ignored_packets")
            return
        # [max, min] (D1); cannot exceed the factory limits (§2.1).
        factory_max, factory_min = device.factory_limits[packet.packet_id]
        high = min(values[0], factory_max)
        low = max(values[1], factory_min)
        if low > high:
            self._count("ignored_packets")
            return
        if packet.packet_id == PacketID.POSITION_LIMITS:
            device.position_limits = (high, low)
        elif packet.packet_id == PacketID.VELOCITY_LIMITS:
            device.velocity_limits = (high, low)
        else:
            device.current_limits = (high, low)

    def _reply_locked(self, device: _Device, packet_id: int) -> bytes | None:
        data = self._reply_data_locked(device, packet_id)
        return None if data is None else self._frame(device.device_id, packet_id, data)

    def _reply_data_locked(self, device: _Device, packet_id: int) -> bytes | None:
        device_id = device.device_id
        now = self.plant.time
        if packet_id == PacketID.MODE:
            return bytes((int(self.plant.mode(device_id)) & 0xFF,))
        if packet_id in (PacketID.POSITION, PacketID.VELOCITY, PacketID.CURRENT):
            reading = self.plant.read(device_id)
            if packet_id == PacketID.VELOCITY:
                return _floats(reading.velocity)
            if packet_id == PacketID.CURRENT:
                return _floats(reading.current_ma)
            position = reading.position
            if device_id in self.faults.stuck_encoder:
                if device.frozen_position is None:
                    device.frozen_position = position
                position = device.frozen_position
                self._injector.count("stuck_encoder")
            else:
                device.frozen_position = None
            return _floats(position)
        if packet_id == PacketID.SERIAL_NUMBER:
            return _floats(device.info.serial_number)
        if packet_id == PacketID.MODEL_NUMBER:
            return _floats(device.info.model_number)
        if packet_id == PacketID.SOFTWARE_VERSION:
            return bytes(device.info.software_version)
        if packet_id == PacketID.INTERNAL_TEMPERATURE:
            # Warms from 22 °C towards ~27 °C over tens of minutes, with a slow ripple; per-device offset.
            warm = 5.0 * (1.0 - math.exp(-now / 900.0))
            return _floats(22.0 + 0.4 * device_id + warm + 0.2 * math.sin(2 * math.pi * now / 300.0 + device_id))
        if packet_id == PacketID.VOLTAGE:
            return _floats(24.0 - 0.1 * math.sin(2 * math.pi * now / 600.0) - 0.02 * device_id)
        if packet_id == PacketID.POSITION_LIMITS:
            return _floats(*device.position_limits)
        if packet_id == PacketID.VELOCITY_LIMITS:
            return _floats(*device.velocity_limits)
        if packet_id == PacketID.CURRENT_LIMITS:
            return _floats(*device.current_limits)
        if packet_id == PacketID.HARDWARE_STATUS:
            self._sync_status_locked(device)
            return device.hardware_status
        if packet_id == PacketID.HEARTBEAT_FREQUENCY:
            return bytes((device.heartbeat_hz,))
        if packet_id == PacketID.HEARTBEAT_SET:
            return bytes(device.heartbeat_ids) + bytes(MAX_REQUEST_IDS - len(device.heartbeat_ids))
        return None  # the real arm stays silent for ids it does not answer

    # --- device timers and physics --------------------------------------------------------------------------------

    def _service_timers_locked(self) -> list[bytes]:
        """Heartbeat and HARDWARE_STATUS frames due at the plant's current time."""
        now = self.plant.time
        frames: list[bytes] = []
        for device in self._devices.values():
            if device.heartbeat_hz and device.heartbeat_ids:
                period = 1.0 / device.heartbeat_hz
                if device.heartbeat_next < now - 1.0:  # long stall: do not replay more than a second of beats
                    device.heartbeat_next = now - 1.0
                while device.heartbeat_next <= now + 1e-9:
                    for packet_id in device.heartbeat_ids:
                        frame = self._reply_locked(device, packet_id)
                        if frame is not None:
                            frames.append(frame)
                    device.heartbeat_next += period
            self._sync_status_locked(device)
            if any(device.hardware_status) and device.hardware_status_next <= now + 1e-9:
                frames.append(self._frame(device.device_id, PacketID.HARDWARE_STATUS, device.hardware_status))
                self._injector.count("hardware_status")
                device.hardware_status_next = max(device.hardware_status_next + HARDWARE_STATUS_PERIOD_S, now)
        return frames

    def _sync_status_locked(self, device: _Device) -> None:
        """``faults.hardware_status`` is the source of truth (a test may edit it while running)."""
        status = bytes(self.faults.hardware_status.get(device.device_id, bytes(4)))
        if status != device.hardware_status:
            if any(status) and not any(device.hardware_status):
                device.hardware_status_next = self.plant.time  # a new fault is reported at once, then at 1 Hz
            device.hardware_status = status

    def _next_timer_due_locked(self) -> float | None:
        due = [d.heartbeat_next for d in self._devices.values() if d.heartbeat_hz and d.heartbeat_ids]
        due += [d.hardware_status_next for d in self._devices.values() if any(d.hardware_status)]
        return min(due) if due else None

    def _catch_up_locked(self) -> None:
        """Realtime: advance the plant in physics_dt steps up to the wall clock, never beyond it."""
        target = self._plant_origin + (time.monotonic() - self._wall_origin)
        steps = int((target - self.plant.time) / self.physics_dt + 1e-9)
        max_steps = max(1, int(_MAX_CATCH_UP_S / self.physics_dt))
        if steps > max_steps:  # descheduled for a while: lose the time rather than run faster than real time
            self._plant_origin -= (steps - max_steps) * self.physics_dt
            steps = max_steps
            self._count("physics_lag_resets")
        for _ in range(steps):
            self.plant.advance(self.physics_dt)

    def _physics_loop(self) -> None:
        tick = max(self.physics_dt, 0.005)  # replies catch up on demand, so the thread itself can sleep longer
        while not self._stopping.is_set():
            try:
                with self._plant_lock:
                    self._catch_up_locked()
                    frames = self._service_timers_locked()
                    next_due = self._next_timer_due_locked()
                    now = self.plant.time
            except Exception as exc:  # keep the device alive; the error is counted and kept for the test
                self._record_error(exc)
                self._stopping.wait(tick)
                continue
            if frames:
                self._enqueue(frames, delay=0.0, unsolicited=True)
            sleep = tick if next_due is None else min(tick, max(next_due - now, 0.0005))
            self._stopping.wait(sleep)

    # --- transmit -------------------------------------------------------------------------------------------------

    def _frame(self, device_id: int, packet_id: int, data: bytes) -> bytes:
        return encode_packet(device_id, packet_id, data)

    def _enqueue(self, frames: Iterable[bytes], *, delay: float, unsolicited: bool) -> None:
        wire_frames = [self._injector.apply(frame) for frame in frames]
        size = sum(len(f) for f in wire_frames)
        backlog_limit = int(_MAX_TX_BACKLOG_S / self.byte_time)
        with self._stats_lock:
            if self._tx_backlog_bytes + size > backlog_limit:
                self._stats.tx_overruns += len(wire_frames)
                return
            self._tx_backlog_bytes += size
        self._tx_queue.put((time.monotonic() + delay, wire_frames))

    def _writer_loop(self) -> None:
        while True:
            item = self._tx_queue.get()
            if item is None or self._stopping.is_set():
                return
            release_at, frames = item
            self._sleep_until(release_at)
            # The UART starts on this batch when it is released or when the previous byte is out, whichever is
            # later; from there its bytes are back to back.
            self._tx_wire_free_at = max(self._tx_wire_free_at, release_at)
            for frame in frames:
                self._send_paced(frame)
                with self._stats_lock:
                    self._tx_backlog_bytes -= len(frame)

    def _send_paced(self, frame: bytes) -> None:
        """Write ``frame`` so that no byte reaches the pty before its stop bit would have left the UART.

        The schedule is virtual (``_tx_wire_free_at``), so a late wake-up does not slow the stream down; after a
        long stall (descheduled) the schedule restarts from now instead of bursting to catch up.
        """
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
                self._count("replies_sent")
            self._write_master(chunk)

    def _write_master(self, chunk: bytes) -> None:
        written = 0
        with self._io_lock:
            fd = self._master_fd
            if fd is not None:
                try:
                    written = os.write(fd, chunk)
                except OSError:  # EAGAIN: the pty buffer is full because nobody reads; bytes fall on the floor
                    written = 0
        with self._stats_lock:
            self._stats.bytes_sent += written
            self._stats.bytes_lost += len(chunk) - written

    # --- helpers --------------------------------------------------------------------------------------------------

    def _sleep_until(self, deadline: float) -> None:
        remaining = deadline - time.monotonic()
        if remaining > 0:
            self._stopping.wait(remaining)

    def _record_error(self, exc: Exception) -> None:
        with self._stats_lock:
            self._stats.handler_errors += 1
            self._stats.last_error = f"{type(exc).__name__}: {exc}"

    def _count(self, name: str) -> None:
        with self._stats_lock:
            setattr(self._stats, name, getattr(self._stats, name) + 1)

    def _device(self, device_id: int) -> _Device:
        try:
            return self._devices[device_id]
        except KeyError:
            raise KeyError(f"no emulated device 0x{device_id:02X}") from None


def _floats(*values: float) -> bytes:
    return struct.pack(f"<{len(values)}f", *values)
