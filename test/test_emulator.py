"""The device emulator, tested with real bytes over its pty: plain pyserial + the protocol codec (not the client).

Timing assertions are lower bounds only (the machine is shared); rates are checked within wide margins, against
the emulator's simulated time. Waits are deadline-waits on the condition itself (generous, 3 s), never fixed sleeps;
"nothing else arrived" is proven with a sentinel request whose reply comes after anything queued before it.
"""

from __future__ import annotations

import os
import struct
import time
from collections.abc import Callable, Iterator

import pytest
import serial

from reach_nnmpc.arm import ALPHA5_JOINTS
from reach_nnmpc.driver.decoder import StreamDecoder
from reach_nnmpc.driver.protocol import (
    Mode,
    Packet,
    PacketID,
    cobs_encode,
    crc8,
    encode_float_packet,
    encode_packet,
)
from reach_nnmpc.sim.emulator import ArmEmulator, Clock
from reach_nnmpc.sim.faults import FaultConfig, FaultInjector
from reach_nnmpc.sim.simple_plant import SimplePlant

from waits import wait_for

BYTE_TIME_115200 = 10 / 115200
SPEC = {joint.device_id: joint for joint in ALPHA5_JOINTS}


class Port:
    """pyserial on the emulator's path, with a decoder."""

    def __init__(self, path: str) -> None:
        self.serial = serial.Serial(path, 115200, timeout=0.02)
        self.decoder = StreamDecoder()

    def send(self, *frames: bytes) -> None:
        self.serial.write(b"".join(frames))

    def collect(self, count: int, timeout: float = 3.0) -> list[Packet]:
        """Packets until ``count`` arrived or ``timeout`` passed."""
        return self.collect_until(lambda packets: len(packets) >= count, timeout)

    def collect_until(self, done: Callable[[list[Packet]], bool], timeout: float = 3.0) -> list[Packet]:
        """Packets until ``done(packets)`` or ``timeout`` passed."""
        packets: list[Packet] = []
        deadline = time.monotonic() + timeout
        while not done(packets) and time.monotonic() < deadline:
            packets += self.decoder.feed(self.serial.read(max(1, self.serial.in_waiting)))
        return packets

    def collect_to_sentinel(self, device: int = 0x01, timeout: float = 3.0) -> list[Packet]:
        """Everything the emulator queued so far, up to the MODE reply of a fresh request to ``device`` (excluded).

        The emulator handles frames in order and sends in queue order, so once that reply is here nothing queued
        before it can still be on its way: an exact "these and nothing else" without a timed quiet period.
        """
        self.send(request(device, PacketID.MODE))
        packets = self.collect_until(lambda got: _is_sentinel(got[-1:], device), timeout)
        assert _is_sentinel(packets[-1:], device), f"no sentinel reply within {timeout} s: {packets}"
        return packets[:-1]

    def collect_for(self, seconds: float) -> list[Packet]:
        packets: list[Packet] = []
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            packets += self.decoder.feed(self.serial.read(512))
        return packets

    def close(self) -> None:
        self.serial.close()


@pytest.fixture
def plant() -> SimplePlant:
    return SimplePlant()


def running(plant: SimplePlant, clock: Clock) -> Iterator[tuple[ArmEmulator, Port]]:
    """An emulator of ``plant`` on ``clock`` and a port on its pty, for the length of a test."""
    with ArmEmulator(plant, clock=clock) as emulator:
        port = Port(emulator.start())
        yield emulator, port
        port.close()


@pytest.fixture
def lockstep(plant: SimplePlant) -> Iterator[tuple[ArmEmulator, Port]]:
    yield from running(plant, "lockstep")


@pytest.fixture
def realtime(plant: SimplePlant) -> Iterator[tuple[ArmEmulator, Port]]:
    yield from running(plant, "realtime")


def request(device: int, *ids: int) -> bytes:
    return encode_packet(device, PacketID.REQUEST, bytes(ids))


def f32(value: float) -> float:
    return float(struct.unpack("<f", struct.pack("<f", value))[0])


def _is_sentinel(last: list[Packet], device: int) -> bool:
    return bool(last) and last[0].device_id == device and last[0].packet_id == PacketID.MODE


def raw_frame(device: int, packet_id: int, data: bytes = b"") -> bytes:
    """Build a frame by hand (encode_packet refuses the destructive ids, as it should)."""
    raw = data + bytes((packet_id, device, len(data) + 4))
    return cobs_encode(raw + bytes((crc8(raw),))) + b"\x00"


# --- requests ------------------------------------------------------------------------------------------------------


def test_request_replies_decode_to_the_plant_values(lockstep: tuple[ArmEmulator, Port], plant: SimplePlant) -> None:
    emulator, port = lockstep
    plant.set_state(0x03, 1.234, 0.25)
    port.send(request(0x03, PacketID.MODE, PacketID.POSITION, PacketID.VELOCITY, PacketID.CURRENT))
    replies = port.collect(4)
    assert [(p.device_id, p.packet_id) for p in replies] == [
        (3, PacketID.MODE),
        (3, PacketID.POSITION),
        (3, PacketID.VELOCITY),
        (3, PacketID.CURRENT),
    ]
    reading = plant.read(0x03)
    assert replies[0].data == bytes((Mode.STANDBY,))
    assert replies[1].float() == f32(reading.position) == f32(1.234)
    assert replies[2].float() == f32(reading.velocity)
    assert replies[3].float() == f32(reading.current_ma)
    assert emulator.stats.frames_received == 1


def test_request_identity_health_and_limits(lockstep: tuple[ArmEmulator, Port]) -> None:
    _, port = lockstep
    ids = [
        PacketID.SERIAL_NUMBER,
        PacketID.MODEL_NUMBER,
        PacketID.SOFTWARE_VERSION,
        PacketID.INTERNAL_TEMPERATURE,
        PacketID.VOLTAGE,
        PacketID.CURRENT_LIMITS,
        PacketID.POSITION_LIMITS,
        PacketID.VELOCITY_LIMITS,
        PacketID.HARDWARE_STATUS,
        PacketID.HEARTBEAT_FREQUENCY,
    ]
    port.send(request(0x04, *ids))
    replies = {p.packet_id: p for p in port.collect(len(ids))}
    assert list(replies) == ids
    assert 1000 <= replies[PacketID.SERIAL_NUMBER].float() <= 9999
    assert 1000 <= replies[PacketID.MODEL_NUMBER].float() <= 9999
    assert len(replies[PacketID.SOFTWARE_VERSION].data) == 3
    assert 10 < replies[PacketID.INTERNAL_TEMPERATURE].float() < 60
    assert 18 < replies[PacketID.VOLTAGE].float() < 30
    spec = SPEC[0x04]
    # D1: limit packets carry [max, min].
    assert replies[PacketID.CURRENT_LIMITS].floats() == (f32(spec.current_limit_ma), f32(-spec.current_limit_ma))
    assert replies[PacketID.POSITION_LIMITS].floats() == (f32(spec.position_max), f32(spec.position_min))
    assert replies[PacketID.VELOCITY_LIMITS].floats() == (f32(spec.velocity_limit), f32(-spec.velocity_limit))
    assert replies[PacketID.HARDWARE_STATUS].data == bytes(4)
    assert replies[PacketID.HEARTBEAT_FREQUENCY].data == b"\x00"


def test_unknown_ids_are_silent_and_broadcast_request_answers_from_every_device(
    lockstep: tuple[ArmEmulator, Port],
) -> None:
    _, port = lockstep
    port.send(request(0x02, 0x28, PacketID.POSITION, 0x4F))  # 0x28 FACTORY_CLIMATE, 0x4F: not answered
    assert [p.packet_id for p in port.collect(1)] == [PacketID.POSITION]
    # Any extra reply to the first request would be queued before these and show up first in the list below.
    port.send(request(0xFF, PacketID.POSITION, PacketID.VELOCITY))
    replies = port.collect(10)
    assert [(p.device_id, p.packet_id) for p in replies] == [
        (device, pid) for device in (1, 2, 3, 4, 5) for pid in (PacketID.POSITION, PacketID.VELOCITY)
    ]


# --- control -------------------------------------------------------------------------------------------------------


def test_current_setpoint_reaches_the_plant_clamped(lockstep: tuple[ArmEmulator, Port], plant: SimplePlant) -> None:
    emulator, port = lockstep
    port.send(encode_packet(0x04, PacketID.MODE, [Mode.CURRENT]), encode_float_packet(0x04, PacketID.CURRENT, 120.0))
    port.send(encode_float_packet(0x03, PacketID.CURRENT, -5000.0))  # no MODE first: the packet switches the mode
    # The last packet's effect (received_log is written before a packet is applied); advance() then takes the plant
    # lock, so it runs after the setpoint is in.
    wait_for(lambda: plant.mode(0x03) == Mode.CURRENT)
    emulator.advance(0.01)
    assert plant.mode(0x04) == Mode.CURRENT and plant.mode(0x03) == Mode.CURRENT
    assert plant.read(0x04).current_ma == pytest.approx(120.0)
    assert plant.read(0x03).current_ma == pytest.approx(-SPEC[0x03].current_limit_ma)
    assert [p.float() for p in emulator.received(PacketID.CURRENT)] == [120.0, -5000.0]  # what the driver sent
    assert emulator.stats.setpoints_clamped == 1


def test_position_out_of_limits_is_ignored(lockstep: tuple[ArmEmulator, Port], plant: SimplePlant) -> None:
    emulator, port = lockstep
    start = plant.read(0x03).position
    port.send(encode_float_packet(0x03, PacketID.POSITION, SPEC[0x03].position_max + 0.5))
    wait_for(lambda: emulator.stats.setpoints_ignored == 1)  # the packet's only effect; frames_received comes first
    emulator.advance(0.5)
    assert plant.mode(0x03) == Mode.STANDBY
    assert plant.read(0x03).position == pytest.approx(start)
    assert emulator.stats.setpoints_ignored == 1
    port.send(encode_float_packet(0x03, PacketID.POSITION, start + 0.2))
    wait_for(lambda: plant.mode(0x03) == Mode.POSITION)
    emulator.advance(2.0)
    assert plant.mode(0x03) == Mode.POSITION
    assert plant.read(0x03).position == pytest.approx(start + 0.2, abs=0.01)


def test_control_packets_are_ignored_in_disable_and_passive(
    lockstep: tuple[ArmEmulator, Port], plant: SimplePlant
) -> None:
    emulator, port = lockstep
    port.send(encode_packet(0x02, PacketID.MODE, [Mode.DISABLE]), encode_float_packet(0x02, PacketID.CURRENT, 50.0))
    port.send(encode_packet(0x05, PacketID.MODE, [Mode.PASSIVE]), encode_float_packet(0x05, PacketID.VELOCITY, 0.1))
    assert port.collect_to_sentinel(0x05) == []  # handled in order: all four packets have been applied
    assert plant.mode(0x02) == Mode.DISABLE and plant.mode(0x05) == Mode.PASSIVE
    assert emulator.stats.setpoints_ignored == 2


# --- unsolicited traffic -------------------------------------------------------------------------------------------


def test_heartbeat_streams_at_roughly_the_set_rate(realtime: tuple[ArmEmulator, Port]) -> None:
    emulator, port = realtime
    padded = bytes([PacketID.POSITION, PacketID.VELOCITY]) + bytes(8)
    port.send(
        encode_packet(0x02, PacketID.HEARTBEAT_SET, padded), encode_packet(0x02, PacketID.HEARTBEAT_FREQUENCY, [50])
    )
    wait_for(lambda: emulator.heartbeat(0x02) == ((PacketID.POSITION, PacketID.VELOCITY), 50))
    port.collect_for(0.1)  # settle
    # Beats are due in simulated time (a stalled physics thread replays the missed ones, up to 1 s), so the rate is
    # counted against it: collect for one simulated second, however long that takes on a loaded machine.
    start = emulator.time
    packets = port.collect_until(lambda _: emulator.time - start >= 1.0, timeout=5.0)
    simulated = emulator.time - start
    assert simulated >= 1.0
    positions = [p for p in packets if p.device_id == 0x02 and p.packet_id == PacketID.POSITION]
    assert 0.7 * 50 * simulated <= len(positions) <= 1.3 * 50 * simulated, (len(positions), simulated)
    assert sum(p.packet_id == PacketID.VELOCITY for p in packets) == pytest.approx(len(positions), abs=2)


def test_hardware_status_reported_at_1hz_while_a_fault_is_set(lockstep: tuple[ArmEmulator, Port]) -> None:
    emulator, port = lockstep
    flags = bytes((0x20, 0x00, 0x00, 0x10))  # A: over-temperature, D: low supply voltage (§2.4)
    emulator.set_hardware_status(0x03, flags)  # reported at once ...
    for _ in range(3):
        emulator.advance(1.0)  # ... then once per simulated second
    emulator.advance(0.5)
    statuses = port.collect(4)
    assert [(p.device_id, p.packet_id, p.data) for p in statuses] == [(0x03, PacketID.HARDWARE_STATUS, flags)] * 4
    emulator.set_hardware_status(0x03, bytes(4))
    emulator.advance(2.0)
    assert port.collect_to_sentinel() == []  # nothing more: not a fifth report, and none after the clear
    assert emulator.stats.faults["hardware_status"] == 4


def test_hardware_status_in_realtime(plant: SimplePlant) -> None:
    faults = FaultConfig()
    status = bytes((0, 0x40, 0, 0))
    with ArmEmulator(plant, faults=faults) as emulator:
        # The port first: opening it flushes its input, which would eat a report sent at once.
        port = Port(emulator.start())
        start = emulator.time
        faults.hardware_status[0x01] = status  # the config is live: the physics thread picks it up by itself
        first = port.collect(1)
        at_first = emulator.time - start
        second = port.collect(1)
        at_second = emulator.time - start
        port.close()
    assert first == second == [Packet(0x01, PacketID.HARDWARE_STATUS, status)]
    # Simulated time read on arrival is no earlier than when a frame was sent: the first is reported at once (well
    # before the one-second mark), the second no sooner than one simulated second after the fault was set.
    assert at_first < 1.0 <= at_second, (at_first, at_second)


# --- wire timing ---------------------------------------------------------------------------------------------------


def test_wire_pacing_is_no_faster_than_115200_8n1(lockstep: tuple[ArmEmulator, Port]) -> None:
    emulator, port = lockstep
    ids = [PacketID.POSITION, PacketID.VELOCITY, PacketID.CURRENT, PacketID.MODE, PacketID.VOLTAGE]
    frame = request(0xFF, *ids)
    expected = 25
    t0 = time.monotonic()
    port.send(frame)
    replies = port.collect(expected)
    elapsed = time.monotonic() - t0
    assert len(replies) == expected
    # The emulator counts a write's bytes just after the write: the port may have read them first.
    wait_for(lambda: emulator.stats.bytes_sent >= port.decoder.stats.bytes_in)
    sent = emulator.stats.bytes_sent
    assert sent == port.decoder.stats.bytes_in
    assert sent == 20 * 10 + 5 * 7  # float replies are 10 bytes on the wire, MODE 7 (§3.4)
    # Lower bound only: the request's own wire time plus every reply byte at 86.8 µs.
    assert elapsed >= (len(frame) + sent) * BYTE_TIME_115200
    print(f"\n{sent} reply bytes in {elapsed * 1e3:.1f} ms: {elapsed / sent * 1e6:.1f} µs/byte (wire: 86.8)")


# --- faults --------------------------------------------------------------------------------------------------------


def _faulty(plant: SimplePlant, **config: float) -> ArmEmulator:
    return ArmEmulator(plant, clock="lockstep", faults=FaultConfig(**config), seed=7)  # type: ignore[arg-type]


@pytest.mark.parametrize("kind", ["drop", "corrupt", "truncate", "garbage"])
def test_frame_faults_are_injected_and_counted(plant: SimplePlant, kind: str) -> None:
    with _faulty(plant, **{f"{kind}_rate": 1.0}) as emulator:
        port = Port(emulator.start())
        port.send(request(0x03, *([PacketID.POSITION] * 10)))
        wait_for(lambda: emulator.stats.faults.get(kind, 0) == 10)  # the ten replies are queued, faults applied
        setattr(emulator.faults, f"{kind}_rate", 0.0)  # a clean sentinel: everything before it has arrived
        packets = port.collect_to_sentinel()
        port.close()
        stats = emulator.stats
    assert stats.faults[kind] == 10
    if kind == "garbage":  # stray bytes cost nothing: the decoder trims them (§1.3)
        assert [p.packet_id for p in packets] == [PacketID.POSITION] * 10
    else:
        assert packets == []
    if kind == "corrupt":
        assert port.decoder.stats.crc_errors == 10


def test_corrupt_fault_always_fails_the_crc_never_the_framing() -> None:
    injector = FaultInjector(FaultConfig(corrupt_rate=1.0), seed=1)
    frames = [encode_float_packet(d, PacketID.POSITION, v / 7) for d in (1, 2, 3) for v in range(100)]
    frames += [encode_packet(1, PacketID.MODE, [0]), encode_packet(5, PacketID.HARDWARE_STATUS, bytes(4))]
    for frame in frames:
        corrupted = injector.apply(frame)
        assert corrupted.index(0) == len(corrupted) - 1  # one delimiter, at the end
        decoder = StreamDecoder()
        assert decoder.feed(corrupted) == []
        assert decoder.stats.crc_errors == 1


def test_latency_delays_each_reply_batch(plant: SimplePlant) -> None:
    with _faulty(plant, latency_s=0.15, latency_jitter_s=0.05) as emulator:
        port = Port(emulator.start())
        t0 = time.monotonic()
        port.send(request(0x01, PacketID.POSITION))
        assert len(port.collect(1)) == 1
        assert time.monotonic() - t0 >= 0.15
        port.close()
        assert emulator.stats.faults["latency"] == 1


def test_stuck_encoder_freezes_the_reported_position(plant: SimplePlant) -> None:
    with ArmEmulator(plant, clock="lockstep", faults=FaultConfig(stuck_encoder={0x05})) as emulator:
        port = Port(emulator.start())
        port.send(encode_float_packet(0x05, PacketID.VELOCITY, 0.3), encode_float_packet(0x04, PacketID.VELOCITY, 0.3))
        wait_for(lambda: emulator.stats.frames_received == 2)
        reported = []
        for _ in range(3):
            port.send(request(0x05, PacketID.POSITION), request(0x04, PacketID.POSITION))
            reported.append([p.float() for p in port.collect(2)])
            emulator.advance(0.5)
        port.close()
        assert emulator.stats.faults["stuck_encoder"] == 3
    stuck, moving = zip(*reported, strict=True)
    assert len(set(stuck)) == 1  # frozen while the joint moves ...
    assert moving[2] > moving[1] > moving[0]  # ... unlike its neighbour
    assert plant.read(0x05).position > stuck[0] + 0.2


# --- link and clock ------------------------------------------------------------------------------------------------


def test_unplug_and_replug_keep_the_path_working(lockstep: tuple[ArmEmulator, Port]) -> None:
    emulator, port = lockstep
    path = emulator.device_path
    assert path is not None
    port.send(request(0x01, PacketID.POSITION))
    assert len(port.collect(1)) == 1
    emulator.unplug()
    assert not os.path.exists(path)
    with pytest.raises(serial.SerialException):
        for _ in range(50):
            port.serial.read(16)  # like a pulled USB cable: the read fails
    port.close()
    assert emulator.replug() == path
    port2 = Port(path)
    port2.send(request(0x01, PacketID.POSITION))
    assert [p.packet_id for p in port2.collect(1)] == [PacketID.POSITION]
    port2.close()
    assert emulator.stats.unplugs == 1


def test_lockstep_time_moves_only_on_advance(lockstep: tuple[ArmEmulator, Port], plant: SimplePlant) -> None:
    emulator, port = lockstep
    padded = bytes([PacketID.POSITION]) + bytes(9)
    port.send(
        encode_packet(0x01, PacketID.HEARTBEAT_SET, padded), encode_packet(0x01, PacketID.HEARTBEAT_FREQUENCY, [10])
    )
    wait_for(lambda: emulator.heartbeat(0x01) == ((PacketID.POSITION,), 10))  # applied, not only received
    assert port.collect_for(0.25) == []  # no heartbeat: no simulated time passed
    assert emulator.time == 0.0
    emulator.advance(0.5)
    assert emulator.time == pytest.approx(0.5)
    assert plant.time == pytest.approx(0.5)
    beats = port.collect_to_sentinel(0x02)
    assert [(p.device_id, p.packet_id) for p in beats] == [(0x01, PacketID.POSITION)] * 5  # 10 Hz × 0.5 s
    with pytest.raises(RuntimeError):
        ArmEmulator(SimplePlant()).advance(0.1)


def test_realtime_clock_follows_the_wall_clock(plant: SimplePlant) -> None:
    emulator = ArmEmulator(plant, clock="realtime")
    samples: list[tuple[float, float]] = []  # (simulated, wall) since start

    def caught_up() -> bool:
        simulated = emulator.time - t0
        samples.append((simulated, time.monotonic() - wall0))  # wall read after: an upper bound at that moment
        return samples[-1][1] >= 0.3 and simulated >= 0.5 * samples[-1][1]

    # The wall reference is taken before start(): the plant cannot get ahead of it, however the threads run.
    t0, wall0 = emulator.time, time.monotonic()
    emulator.start()
    try:
        # Time a stalled physics thread drops (beyond 0.25 s of lag) is lost for good, so wait until the simulated
        # clock has run at least half as far as the wall clock, which a clock that follows the wall soon does.
        wait_for(caught_up, timeout=5.0)
    finally:
        emulator.stop()
    assert all(simulated <= wall for simulated, wall in samples), samples  # never faster than real time


def test_destructive_packets_are_counted_not_acted_on(lockstep: tuple[ArmEmulator, Port]) -> None:
    emulator, port = lockstep
    port.send(raw_frame(0x05, PacketID.BOOTLOADER), raw_frame(0x02, PacketID.DEVICE_ID, b"\x07"))
    wait_for(lambda: emulator.stats.destructive_packets == 2)
    assert emulator.stats.last_destructive == Packet(0x02, PacketID.DEVICE_ID, b"\x07")
    port.send(request(0x02, PacketID.POSITION), request(0x05, PacketID.POSITION))
    assert [p.device_id for p in port.collect(2)] == [0x02, 0x05]  # still there, ids unchanged


def test_garbage_from_the_host_counts_as_decode_errors(lockstep: tuple[ArmEmulator, Port]) -> None:
    emulator, port = lockstep
    port.send(b"\x01\x02\x03\x00", request(0x03, PacketID.MODE))
    assert len(port.collect(1)) == 1
    assert emulator.stats.decode_errors == 1


# --- the simple plant ----------------------------------------------------------------------------------------------


def test_simple_plant_current_mode_and_hard_stops() -> None:
    plant = SimplePlant(initial_positions={0x04: 3.4})
    assert plant.read(0x03).position == pytest.approx(0.5 * SPEC[0x03].position_max)  # default: mid-range
    plant.set_setpoint(0x04, Mode.CURRENT, 200.0)
    plant.advance(2.0)
    reading = plant.read(0x04)
    assert reading.position == SPEC[0x04].position_max and reading.velocity == 0.0
    assert reading.current_ma == 200.0
    # Steady state of J·q̈ = τ − b·q̇ from rest: q̇ → τ/b.
    plant.set_setpoint(0x04, Mode.CURRENT, -50.0)
    plant.advance(3.0)
    torque = -0.05 * SPEC[0x04].torque_per_amp
    assert plant.read(0x04).velocity == pytest.approx(torque / 2.2, rel=0.02)


def test_simple_plant_velocity_mode_is_clamped_and_first_order() -> None:
    plant = SimplePlant()
    plant.set_setpoint(0x05, Mode.VELOCITY, 5.0)  # above the clamp
    plant.advance(0.05)
    assert 0.3 * SPEC[0x05].velocity_limit < plant.read(0x05).velocity < SPEC[0x05].velocity_limit
    plant.advance(0.5)
    assert plant.read(0x05).velocity == pytest.approx(SPEC[0x05].velocity_limit, rel=0.01)


