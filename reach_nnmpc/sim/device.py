"""The Alpha 5's devices as a pure state machine: packets in, reply frames out (docs/protocol.md sections in brackets).

No threads, no I/O and no clock of its own: the bus's time is the plant's simulated time, moved by whoever
advances the plant, so a test drives it like a parser — hand it a :class:`Packet`, get back the frames the arm
would put on the wire. What the devices do:

- devices 0x01..0x05; 0xFF broadcast packets apply to every device, and a broadcast REQUEST makes every device
  answer, back to back (on RS-485 those would collide, §3.1, §5.2; one output stream cannot, so they are serialised);
- REQUEST (0x60): one reply per requested id, in order; ids a device does not know get no reply (§3.1);
- MODE / CURRENT / VELOCITY / POSITION go to the plant; a control packet switches the mode by itself, control
  packets are ignored in DISABLE and PASSIVE; CURRENT and VELOCITY are clamped to the limits and out-of-limit
  POSITION setpoints are silently ignored (§2.1, §2.3, §5.8);
- HEARTBEAT_SET / HEARTBEAT_FREQUENCY stream the listed ids per device (§3.2);
- HARDWARE_STATUS is sent unsolicited at 1 Hz by a device while any of its flags is set (§2.4, §5.7);
- the destructive BOOTLOADER (0xFF) and DEVICE_ID (0x64) packets are recorded, never acted on (§5.9);
- the faults of a :class:`FaultConfig` that act on replies: a stuck encoder, hardware status flags, and the frame
  faults (drop, corrupt, truncate, garbage, latency) on every frame the bus emits.

Not thread-safe: the caller serialises every call and every plant access (``ArmEmulator`` holds one lock).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Sequence
from dataclasses import dataclass

from reach_nnmpc.arm import ALPHA5_JOINTS, JointSpec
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

MAX_REQUEST_IDS = 10  # a REQUEST carries 1-10 packet ids (§3.1)
HARDWARE_STATUS_PERIOD_S = 1.0  # unsolicited at 1 Hz while any flag is set (§2.4)
_HEARTBEAT_REPLAY_LIMIT_S = 1.0  # after a long stall, do not replay more than this much of missed beats

_CONTROL_MODES: dict[int, Mode] = {
    PacketID.CURRENT: Mode.CURRENT,
    PacketID.VELOCITY: Mode.VELOCITY,
    PacketID.POSITION: Mode.POSITION,
}
_LIMIT_PACKETS = (PacketID.POSITION_LIMITS, PacketID.VELOCITY_LIMITS, PacketID.CURRENT_LIMITS)
_MODES_IGNORING_CONTROL = frozenset({Mode.DISABLE, Mode.PASSIVE})  # §2.3: control packets ignored


@dataclass(frozen=True, slots=True)
class SimulatedDeviceIdentity:
    """Who a simulated device says it is (SERIAL_NUMBER, MODEL_NUMBER, SOFTWARE_VERSION replies).

    Arbitrary but plausible: 4-digit serial and model numbers, a V1.12-era firmware. The driver's view of what a
    device reported is ``reach_nnmpc.driver.device_info.DeviceInfo``; this is the simulator's side of it.
    """

    serial_number: float
    model_number: float
    software_version: tuple[int, int, int] = (1, 12, 4)


def default_identity(device_id: int) -> SimulatedDeviceIdentity:
    return SimulatedDeviceIdentity(serial_number=float(2400 + device_id), model_number=float(1500 + device_id))


@dataclass(frozen=True, slots=True)
class Transmission:
    """Frames for the wire, in order, with the fault injector's frame faults already applied.

    A dropped frame stays in ``frames`` as ``b""`` (it was due, and counts against the transmit budget, but puts
    no byte on the wire). ``delay_s`` is injected latency: hold the batch back this long (0 for unsolicited traffic).
    """

    frames: tuple[bytes, ...] = ()
    delay_s: float = 0.0


NOTHING = Transmission()


@dataclass
class DeviceCounters:
    """What the devices did with the packets they were given; the emulator folds these into its stats."""

    ignored_packets: int = 0  # not for any emulated device, malformed, or a mode/packet the device ignores
    setpoints_clamped: int = 0
    setpoints_ignored: int = 0  # out-of-limit POSITION, non-finite, or in DISABLE/PASSIVE
    destructive_packets: int = 0
    last_destructive: Packet | None = None


@dataclass
class DeviceState:
    """One device's own state; everything physical (mode, setpoints, readings) lives in the plant."""

    device_id: int
    spec: JointSpec
    identity: SimulatedDeviceIdentity
    position_limits: tuple[float, float]  # [max, min], the order the limit packets carry (§2.1, D1)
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


class DeviceBus:
    """The arm's devices behind one serial line: :meth:`handle` a packet, collect :meth:`frames_due` as time passes.

    ``faults`` is live (a test may edit it between calls); ``seed`` seeds the fault injector, so a run replays.
    """

    def __init__(
        self,
        plant: Plant,
        *,
        faults: FaultConfig | None = None,
        seed: int = 0,
        device_ids: Sequence[int] = ALPHA5_DEVICE_IDS,
        joints: Sequence[JointSpec] = ALPHA5_JOINTS,
        identities: dict[int, SimulatedDeviceIdentity] | None = None,
    ) -> None:
        specs = {spec.device_id: spec for spec in joints}
        missing = [d for d in device_ids if d not in specs]
        if missing:
            raise ValueError(f"no JointSpec for device ids {missing}")
        self.plant = plant
        self.faults = faults if faults is not None else FaultConfig()
        self.injector = FaultInjector(self.faults, seed=seed)
        self.counters = DeviceCounters()
        identities = identities or {}
        self.devices: dict[int, DeviceState] = {}
        for device_id in device_ids:
            spec = specs[device_id]
            self.devices[device_id] = DeviceState(
                device_id=device_id,
                spec=spec,
                identity=identities.get(device_id, default_identity(device_id)),
                position_limits=(spec.position_max, spec.position_min),
                velocity_limits=(spec.velocity_limit, -spec.velocity_limit),
                current_limits=(spec.current_limit_ma, -spec.current_limit_ma),
            )

    # --- packets in ------------------------------------------------------------------------------------------------

    def handle(self, packet: Packet) -> Transmission:
        """Act on one packet at the plant's current time; the replies (only a REQUEST has any), faults applied."""
        if packet.packet_id in FORBIDDEN_PACKET_IDS:
            # Recorded so tests can prove the driver never sends them; not acted on (§5.9).
            self.counters.destructive_packets += 1
            self.counters.last_destructive = packet
            return NOTHING
        if packet.device_id == DeviceID.BROADCAST:
            targets = list(self.devices)
        elif packet.device_id in self.devices:
            targets = [packet.device_id]
        else:
            self.counters.ignored_packets += 1
            return NOTHING
        replies: list[bytes] = []
        for device_id in targets:
            replies += self._apply(self.devices[device_id], packet)
        if not replies:
            return NOTHING
        # The latency draw comes before the frame faults' draws: the order a seeded run has always used.
        delay = self.injector.reply_delay()
        return Transmission(self._on_the_wire(replies), delay)

    def _apply(self, device: DeviceState, packet: Packet) -> list[bytes]:
        """Act on one packet for one device; returns the clean reply frames."""
        packet_id = packet.packet_id
        if packet_id == PacketID.REQUEST:
            replies = []
            for requested in packet.data[:MAX_REQUEST_IDS]:
                frame = self._reply(device, requested)
                if frame is not None:
                    replies.append(frame)
            return replies
        if packet_id == PacketID.MODE:
            self._set_mode(device, packet)
        elif packet_id in _CONTROL_MODES:
            self._setpoint(device, packet)
        elif packet_id == PacketID.HEARTBEAT_SET:
            device.heartbeat_ids = tuple(i for i in packet.data[:MAX_REQUEST_IDS] if i != 0)
        elif packet_id == PacketID.HEARTBEAT_FREQUENCY:
            if not packet.data:
                self.counters.ignored_packets += 1
            else:
                device.heartbeat_hz = packet.data[0]
                if device.heartbeat_hz:
                    device.heartbeat_next = self.plant.time + 1.0 / device.heartbeat_hz
        elif packet_id in _LIMIT_PACKETS:
            self._set_limits(device, packet)
        else:
            self.counters.ignored_packets += 1
        return []

    def _set_mode(self, device: DeviceState, packet: Packet) -> None:
        try:
            mode = Mode(packet.data[0])
        except (IndexError, ValueError):  # an empty MODE packet (bplsdk's bug, §5.5) or a mode we do not model
            self.counters.ignored_packets += 1
            return
        self.plant.set_mode(device.device_id, mode)

    def _setpoint(self, device: DeviceState, packet: Packet) -> None:
        mode = _CONTROL_MODES[packet.packet_id]
        if len(packet.data) < 4:
            self.counters.ignored_packets += 1
            return
        value = packet.float()
        if not math.isfinite(value) or self.plant.mode(device.device_id) in _MODES_IGNORING_CONTROL:
            self.counters.setpoints_ignored += 1
            return
        if mode == Mode.POSITION:
            high, low = device.position_limits
            if not low <= value <= high:  # out-of-limit position setpoints are silently ignored (§5.8)
                self.counters.setpoints_ignored += 1
                return
        else:
            high, low = device.current_limits if mode == Mode.CURRENT else device.velocity_limits
            clamped = min(max(value, low), high)  # velocity and current setpoints are clamped (§2.1)
            if clamped != value:
                self.counters.setpoints_clamped += 1
            value = clamped
        self.plant.set_setpoint(device.device_id, mode, value)

    def _set_limits(self, device: DeviceState, packet: Packet) -> None:
        values = packet.floats()
        if len(values) < 2 or not all(math.isfinite(v) for v in values[:2]):
            self.counters.ignored_packets += 1
            return
        # [max, min]; a device cannot be set beyond its factory limits.
        factory_max, factory_min = device.factory_limits[packet.packet_id]
        high = min(values[0], factory_max)
        low = max(values[1], factory_min)
        if low > high:
            self.counters.ignored_packets += 1
            return
        if packet.packet_id == PacketID.POSITION_LIMITS:
            device.position_limits = (high, low)
        elif packet.packet_id == PacketID.VELOCITY_LIMITS:
            device.velocity_limits = (high, low)
        else:
            device.current_limits = (high, low)

    # --- replies ---------------------------------------------------------------------------------------------------

    def _reply(self, device: DeviceState, packet_id: int) -> bytes | None:
        data = self._reply_data(device, packet_id)
        return None if data is None else encode_packet(device.device_id, packet_id, data)

    def _reply_data(self, device: DeviceState, packet_id: int) -> bytes | None:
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
                self.injector.count("stuck_encoder")
            else:
                device.frozen_position = None
            return _floats(position)
        if packet_id == PacketID.SERIAL_NUMBER:
            return _floats(device.identity.serial_number)
        if packet_id == PacketID.MODEL_NUMBER:
            return _floats(device.identity.model_number)
        if packet_id == PacketID.SOFTWARE_VERSION:
            return bytes(device.identity.software_version)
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
            self._sync_status(device)
            return device.hardware_status
        if packet_id == PacketID.HEARTBEAT_FREQUENCY:
            return bytes((device.heartbeat_hz,))
        if packet_id == PacketID.HEARTBEAT_SET:
            return bytes(device.heartbeat_ids) + bytes(MAX_REQUEST_IDS - len(device.heartbeat_ids))
        return None  # the real arm stays silent for ids it does not answer

    def _on_the_wire(self, frames: list[bytes]) -> tuple[bytes, ...]:
        return tuple(self.injector.apply(frame) for frame in frames)

    # --- time passing ----------------------------------------------------------------------------------------------

    def frames_due(self) -> Transmission:
        """Heartbeat and HARDWARE_STATUS frames due at the plant's current time (each is due once)."""
        now = self.plant.time
        frames: list[bytes] = []
        for device in self.devices.values():
            if device.heartbeat_hz and device.heartbeat_ids:
                period = 1.0 / device.heartbeat_hz
                if device.heartbeat_next < now - _HEARTBEAT_REPLAY_LIMIT_S:
                    device.heartbeat_next = now - _HEARTBEAT_REPLAY_LIMIT_S
                while device.heartbeat_next <= now + 1e-9:
                    for packet_id in device.heartbeat_ids:
                        frame = self._reply(device, packet_id)
                        if frame is not None:
                            frames.append(frame)
                    device.heartbeat_next += period
            self._sync_status(device)
            if any(device.hardware_status) and device.hardware_status_next <= now + 1e-9:
                frames.append(encode_packet(device.device_id, PacketID.HARDWARE_STATUS, device.hardware_status))
                self.injector.count("hardware_status")
                device.hardware_status_next = max(device.hardware_status_next + HARDWARE_STATUS_PERIOD_S, now)
        return Transmission(self._on_the_wire(frames)) if frames else NOTHING

    def next_due(self) -> float | None:
        """The plant time at which :meth:`frames_due` next has something, if any timer runs."""
        due = [d.heartbeat_next for d in self.devices.values() if d.heartbeat_hz and d.heartbeat_ids]
        due += [d.hardware_status_next for d in self.devices.values() if any(d.hardware_status)]
        return min(due) if due else None

    # --- hardware status -------------------------------------------------------------------------------------------

    def set_hardware_status(self, device_id: int, status: bytes) -> Transmission:
        """Set a device's 4 HARDWARE_STATUS bytes (all zeros clears them); returns what is due because of it."""
        if len(status) != 4:
            raise ValueError(f"hardware status is 4 bytes [A, B, C, D], got {status!r}")
        device = self.device(device_id)
        if any(status):
            self.faults.hardware_status[device_id] = bytes(status)
        else:
            self.faults.hardware_status.pop(device_id, None)
        self._sync_status(device)
        return self.frames_due()

    def sync_hardware_status(self) -> None:
        """Take up ``faults.hardware_status`` now (a flag already set is then reported at the plant's current time)."""
        for device in self.devices.values():
            self._sync_status(device)

    def _sync_status(self, device: DeviceState) -> None:
        """``faults.hardware_status`` is the source of truth (a test may edit it while running)."""
        status = bytes(self.faults.hardware_status.get(device.device_id, bytes(4)))
        if status != device.hardware_status:
            if any(status) and not any(device.hardware_status):
                device.hardware_status_next = self.plant.time  # a new fault is reported at once, then at 1 Hz
            device.hardware_status = status

    # --- inspection ------------------------------------------------------------------------------------------------

    def device(self, device_id: int) -> DeviceState:
        try:
            return self.devices[device_id]
        except KeyError:
            raise KeyError(f"no emulated device 0x{device_id:02X}") from None

    def heartbeat(self, device_id: int) -> tuple[tuple[int, ...], int]:
        """A device's heartbeat (ids, Hz) as the driver configured it."""
        device = self.device(device_id)
        return device.heartbeat_ids, device.heartbeat_hz

    def limits(self, device_id: int) -> dict[str, tuple[float, float]]:
        """The limits a device currently applies, each [max, min]."""
        device = self.device(device_id)
        return {
            "position": device.position_limits,
            "velocity": device.velocity_limits,
            "current": device.current_limits,
        }


def _floats(*values: float) -> bytes:
    return struct.pack(f"<{len(values)}f", *values)
