"""A Reach Alpha 5 on a pseudo-terminal: the device state machine, the pty and any :class:`Plant`, joined by threads.

The driver opens the returned path with pyserial exactly as it opens a USB serial adapter, and gets real bytes at
the real wire rate. The parts:

- :class:`~reach_nnmpc.sim.device.DeviceBus` — what the arm answers (pure: packets in, reply frames out);
- :class:`~reach_nnmpc.sim.pty_port.PtyPort` — the pty, its stable symlink, unplug/replug, baud-rate pacing;
- this module — the threads and the clock: a reader (pty -> decoder -> devices), a writer (paced send queue) and,
  with ``clock="realtime"``, a physics thread that advances the plant against the wall clock. The plant and the
  devices are under one lock. With ``clock="lockstep"`` the plant and the device timers (heartbeats, status) move
  only in :meth:`ArmEmulator.advance`.
"""

from __future__ import annotations

import os
import queue
import threading
import time
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from types import TracebackType
from typing import Literal

from reach_nnmpc.arm import ALPHA5_JOINTS, JointSpec
from reach_nnmpc.driver.decoder import StreamDecoder
from reach_nnmpc.driver.protocol import ALPHA5_DEVICE_IDS, Packet
from reach_nnmpc.sim.device import DeviceBus, SimulatedDeviceIdentity, Transmission
from reach_nnmpc.sim.faults import FaultConfig
from reach_nnmpc.sim.plant import Plant
from reach_nnmpc.sim.pty_port import PtyPort

Clock = Literal["realtime", "lockstep"]

_MAX_CATCH_UP_S = 0.25  # realtime physics: beyond this lag, drop time rather than race to catch up
_MAX_TX_BACKLOG_S = 0.5  # a device cannot queue more than this much wire time; heartbeats beyond it are lost


@dataclass
class EmulatorStats:
    """Counters; ``ArmEmulator.stats`` returns a snapshot. Fields are flat (what tests read), gathered from the
    pty's :class:`~reach_nnmpc.sim.pty_port.PortCounters`, the devices'
    :class:`~reach_nnmpc.sim.device.DeviceCounters` and the threads' own counts."""

    frames_received: int = 0
    bytes_received: int = 0  # pty
    decode_errors: int = 0  # on the emulator's own input: the driver sent bytes that do not decode
    replies_sent: int = 0  # pty: frames put on the wire (requests answered, heartbeats, status), after faults
    bytes_sent: int = 0  # pty
    bytes_lost: int = 0  # pty
    tx_overruns: int = 0  # frames a device could not queue because the wire was saturated (docs/protocol.md §3.4)
    ignored_packets: int = 0  # devices
    setpoints_clamped: int = 0  # devices
    setpoints_ignored: int = 0  # devices
    destructive_packets: int = 0  # devices
    last_destructive: Packet | None = None  # devices
    handler_errors: int = 0  # the plant raised while handling a packet or stepping; see last_error
    last_error: str | None = None
    physics_lag_resets: int = 0  # realtime physics fell more than _MAX_CATCH_UP_S behind and dropped time
    unplugs: int = 0  # pty
    faults: dict[str, int] = field(default_factory=dict)  # the fault injector's counts, by kind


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
        identities: dict[int, SimulatedDeviceIdentity] | None = None,
        tx_chunk_bytes: int = 8,
        model_rx_wire_time: bool = True,
        log_size: int = 10_000,
    ) -> None:
        if clock not in ("realtime", "lockstep"):
            raise ValueError(f"clock must be 'realtime' or 'lockstep', got {clock!r}")
        if baud <= 0 or physics_dt <= 0 or tx_chunk_bytes <= 0:
            raise ValueError("baud, physics_dt and tx_chunk_bytes must be positive")
        self.bus = DeviceBus(
            plant, faults=faults, seed=seed, device_ids=device_ids, joints=joints, identities=identities
        )
        self.plant = plant
        self.faults = self.bus.faults
        self.clock: Clock = clock
        self.physics_dt = physics_dt

        self._stopping = threading.Event()
        self.port = PtyPort(
            baud=baud,
            stopping=self._stopping,
            link_path=link_path,
            tx_chunk_bytes=tx_chunk_bytes,
            model_rx_wire_time=model_rx_wire_time,
        )
        self.baud = baud
        self.byte_time = self.port.byte_time

        self._plant_lock = threading.RLock()  # the plant and the device bus
        self._stats_lock = threading.Lock()
        self._stats = EmulatorStats()
        self.received_log: deque[tuple[float, Packet]] = deque(maxlen=log_size)

        self._decoder = StreamDecoder()
        self._decoder_generation = 0

        self._tx_queue: queue.Queue[tuple[float, tuple[bytes, ...]] | None] = queue.Queue()
        self._tx_backlog_bytes = 0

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
        path = self.port.open()
        now = time.monotonic()
        with self._plant_lock:
            self._wall_origin = now
            self._plant_origin = self.plant.time
            self.bus.sync_hardware_status()
        self._threads = [
            threading.Thread(target=self._reader_loop, name="emulator-reader", daemon=True),
            threading.Thread(target=self._writer_loop, name="emulator-writer", daemon=True),
        ]
        if self.clock == "realtime":
            self._threads.append(threading.Thread(target=self._physics_loop, name="emulator-physics", daemon=True))
        for thread in self._threads:
            thread.start()
        return path

    def stop(self) -> None:
        """End the threads and close everything (idempotent)."""
        if not self._started or self._stopping.is_set():
            return
        self._stopping.set()
        self._tx_queue.put(None)
        for thread in self._threads:
            thread.join(timeout=2.0)
        self.port.close()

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
        self.port.unplug()

    def replug(self) -> str:
        """Plug back in: a new pty behind the same path. Device state (modes, heartbeats) is kept."""
        return self.port.replug()

    @property
    def plugged(self) -> bool:
        return self.port.plugged

    @property
    def device_path(self) -> str | None:
        """The stable path pyserial opens (``None`` before :meth:`start`)."""
        return self.port.device_path

    @property
    def slave_name(self) -> str | None:
        return self.port.slave_name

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
            due = self.bus.frames_due()
        self._enqueue(due)

    # --- test-facing state ----------------------------------------------------------------------------------------

    @property
    def stats(self) -> EmulatorStats:
        with self._stats_lock:
            snapshot = replace(self._stats)
        with self._plant_lock:
            devices = replace(self.bus.counters)
        port = self.port.counters()
        snapshot.bytes_received = port.bytes_received
        snapshot.replies_sent = port.frames_sent
        snapshot.bytes_sent = port.bytes_sent
        snapshot.bytes_lost = port.bytes_lost
        snapshot.unplugs = port.unplugs
        snapshot.ignored_packets = devices.ignored_packets
        snapshot.setpoints_clamped = devices.setpoints_clamped
        snapshot.setpoints_ignored = devices.setpoints_ignored
        snapshot.destructive_packets = devices.destructive_packets
        snapshot.last_destructive = devices.last_destructive
        snapshot.decode_errors = self._decoder.stats.errors
        snapshot.faults = self.bus.injector.snapshot()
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
        """Set a device's 4 HARDWARE_STATUS bytes [A, B, C, D]; any non-zero flag starts the 1 Hz report.

        Same as writing ``faults.hardware_status[device_id]`` (all zeros clears it), but takes effect at once. The
        flags are listed in docs/protocol.md §2.4.
        """
        if len(status) != 4:
            raise ValueError(f"hardware status is 4 bytes [A, B, C, D], got {status!r}")
        with self._plant_lock:
            due = self.bus.set_hardware_status(device_id, status)
        self._enqueue(due)

    def heartbeat(self, device_id: int) -> tuple[tuple[int, ...], int]:
        """A device's heartbeat (ids, Hz) as the driver configured it."""
        with self._plant_lock:
            return self.bus.heartbeat(device_id)

    def limits(self, device_id: int) -> dict[str, tuple[float, float]]:
        """The limits a device currently applies, each [max, min]."""
        with self._plant_lock:
            return self.bus.limits(device_id)

    # --- receive --------------------------------------------------------------------------------------------------

    def _reader_loop(self) -> None:
        while not self._stopping.is_set():
            data, generation = self.port.read()
            if not data:
                continue
            if generation != self._decoder_generation:  # a new cable: the old partial frame is gone
                self._decoder.reset()
                self._decoder_generation = generation
            for segment in self.port.arrivals(data):
                for packet in self._decoder.feed(segment):
                    try:
                        self._handle(packet)
                    except Exception as exc:  # a plant bug must not kill the reader: the arm would go silent
                        self._record_error(exc)

    def _handle(self, packet: Packet) -> None:
        self.received_log.append((time.monotonic(), packet))
        with self._stats_lock:
            self._stats.frames_received += 1
        with self._plant_lock:
            if self.clock == "realtime":
                self._catch_up_locked()  # the devices answer with the plant as it is now, not as of the last tick
            replies = self.bus.handle(packet)
        self._enqueue(replies)

    # --- physics --------------------------------------------------------------------------------------------------

    def _catch_up_locked(self) -> None:
        """Realtime: advance the plant in physics_dt steps up to the wall clock, never beyond it."""
        target = self._plant_origin + (time.monotonic() - self._wall_origin)
        steps = int((target - self.plant.time) / self.physics_dt + 1e-9)
        max_steps = max(1, int(_MAX_CATCH_UP_S / self.physics_dt))
        if steps > max_steps:  # descheduled for a while: lose the time rather than run faster than real time
            self._plant_origin -= (steps - max_steps) * self.physics_dt
            steps = max_steps
            with self._stats_lock:
                self._stats.physics_lag_resets += 1
        for _ in range(steps):
            self.plant.advance(self.physics_dt)

    def _physics_loop(self) -> None:
        tick = max(self.physics_dt, 0.005)  # replies catch up on demand, so the thread itself can sleep longer
        while not self._stopping.is_set():
            try:
                with self._plant_lock:
                    self._catch_up_locked()
                    due = self.bus.frames_due()
                    next_due = self.bus.next_due()
                    now = self.plant.time
            except Exception as exc:  # keep the device alive; the error is counted and kept for the test
                self._record_error(exc)
                self._stopping.wait(tick)
                continue
            self._enqueue(due)
            sleep = tick if next_due is None else min(tick, max(next_due - now, 0.0005))
            self._stopping.wait(sleep)

    # --- transmit -------------------------------------------------------------------------------------------------

    def _enqueue(self, transmission: Transmission) -> None:
        frames = transmission.frames
        if not frames:
            return
        size = sum(len(f) for f in frames)
        backlog_limit = int(_MAX_TX_BACKLOG_S / self.byte_time)
        with self._stats_lock:
            if self._tx_backlog_bytes + size > backlog_limit:
                self._stats.tx_overruns += len(frames)
                return
            self._tx_backlog_bytes += size
        self._tx_queue.put((time.monotonic() + transmission.delay_s, frames))

    def _writer_loop(self) -> None:
        while True:
            item = self._tx_queue.get()
            if item is None or self._stopping.is_set():
                return
            release_at, frames = item
            remaining = release_at - time.monotonic()  # injected latency holds the whole batch back
            if remaining > 0:
                self._stopping.wait(remaining)
            for frame in frames:
                self.port.send_paced(frame, not_before=release_at)
                with self._stats_lock:
                    self._tx_backlog_bytes -= len(frame)

    def _record_error(self, exc: Exception) -> None:
        with self._stats_lock:
            self._stats.handler_errors += 1
            self._stats.last_error = f"{type(exc).__name__}: {exc}"
