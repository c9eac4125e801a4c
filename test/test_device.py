"""The simulated arm's devices as a pure state machine (reach_nnmpc.sim.device): no pty, no threads, no wall clock.

Packets go in (built with the protocol codec, or decoded from bytes by the stream decoder), frames come out and are
decoded again; time passes only when the test advances the plant. What the arm does over a real pty, at the real
wire rate, is test_emulator.py's job.
"""

from __future__ import annotations

import struct

import pytest

from reach_nnmpc.arm import ALPHA5_JOINTS
from reach_nnmpc.driver.decoder import StreamDecoder
from reach_nnmpc.driver.protocol import (
    Mode,
    Packet,
    PacketID,
    decode_frame,
    encode_float_packet,
    encode_floats,
    encode_packet,
)
from reach_nnmpc.sim.device import (
    MAX_REQUEST_IDS,
    NOTHING,
    DeviceBus,
    SimulatedDeviceIdentity,
    Transmission,
    default_identity,
)
from reach_nnmpc.sim.faults import FaultConfig
from reach_nnmpc.sim.simple_plant import SimplePlant

SPEC = {joint.device_id: joint for joint in ALPHA5_JOINTS}


class RecordingPlant(SimplePlant):
    """The simple plant, keeping every mode and setpoint call the devices make, in order."""

    def __init__(self) -> None:
        super().__init__()
        self.calls: list[tuple[object, ...]] = []

    def set_mode(self, device_id: int, mode: Mode) -> None:
        self.calls.append(("mode", device_id, mode))
        super().set_mode(device_id, mode)

    def set_setpoint(self, device_id: int, mode: Mode, value: float) -> None:
        self.calls.append(("setpoint", device_id, mode, value))
        super().set_setpoint(device_id, mode, value)


def f32(value: float) -> float:
    return float(struct.unpack("<f", struct.pack("<f", value))[0])


def request(device: int, *ids: int) -> Packet:
    return Packet(device, PacketID.REQUEST, bytes(ids))


def control(device: int, packet_id: int, *values: float) -> Packet:
    return Packet(device, packet_id, encode_floats(values))


def decoded(transmission: Transmission) -> list[Packet]:
    """What a host's stream decoder makes of the frames, sent back to back."""
    return StreamDecoder().feed(b"".join(transmission.frames))


def ids_of(packets: list[Packet]) -> list[tuple[int, int]]:
    return [(p.device_id, p.packet_id) for p in packets]


# --- requests ------------------------------------------------------------------------------------------------------


def test_a_request_from_the_wire_is_answered_per_id_in_order_with_the_plant_values() -> None:
    plant = SimplePlant()
    plant.set_state(0x03, 1.234, 0.25)
    bus = DeviceBus(plant)
    wire = encode_packet(0x03, PacketID.REQUEST, [PacketID.MODE, PacketID.POSITION, 0x28, PacketID.VELOCITY, 0x4F])
    (packet,) = StreamDecoder().feed(wire)  # bytes in, as the emulator's reader hands them over
    out = bus.handle(packet)
    reading = plant.read(0x03)
    # 0x28 and 0x4F are not answered: the arm stays silent for ids it does not know.
    assert out.frames == (
        encode_packet(0x03, PacketID.MODE, [Mode.STANDBY]),
        encode_float_packet(0x03, PacketID.POSITION, reading.position),
        encode_float_packet(0x03, PacketID.VELOCITY, reading.velocity),
    )
    assert out.delay_s == 0.0
    assert decode_frame(out.frames[1][:-1]).float() == f32(1.234)
    assert bus.counters.ignored_packets == 0


def test_a_broadcast_request_is_answered_by_every_device_back_to_back() -> None:
    bus = DeviceBus(SimplePlant())
    out = bus.handle(request(0xFF, PacketID.POSITION, PacketID.CURRENT))
    assert ids_of(decoded(out)) == [
        (device, pid) for device in (1, 2, 3, 4, 5) for pid in (PacketID.POSITION, PacketID.CURRENT)
    ]


def test_a_request_answers_at_most_ten_ids() -> None:
    bus = DeviceBus(SimplePlant())
    out = bus.handle(request(0x02, *([PacketID.MODE] * 12)))
    assert len(out.frames) == MAX_REQUEST_IDS


def test_identity_limits_and_configuration_replies() -> None:
    identity = SimulatedDeviceIdentity(serial_number=1234.0, model_number=5678.0, software_version=(2, 0, 1))
    bus = DeviceBus(SimplePlant(), identities={0x02: identity})
    bus.handle(Packet(0x02, PacketID.HEARTBEAT_SET, bytes([PacketID.POSITION]) + bytes(9)))
    ids = (
        PacketID.SERIAL_NUMBER,
        PacketID.MODEL_NUMBER,
        PacketID.SOFTWARE_VERSION,
        PacketID.POSITION_LIMITS,
        PacketID.HEARTBEAT_SET,
        PacketID.HEARTBEAT_FREQUENCY,
        PacketID.HARDWARE_STATUS,
    )
    replies = {p.packet_id: p for p in decoded(bus.handle(request(0x02, *ids)))}
    assert list(replies) == list(ids)
    assert replies[PacketID.SERIAL_NUMBER].float() == 1234.0
    assert replies[PacketID.MODEL_NUMBER].float() == 5678.0
    assert replies[PacketID.SOFTWARE_VERSION].data == bytes((2, 0, 1))
    assert replies[PacketID.POSITION_LIMITS].floats() == (f32(SPEC[2].position_max), f32(SPEC[2].position_min))
    assert replies[PacketID.HEARTBEAT_SET].data == bytes([PacketID.POSITION]) + bytes(9)  # padded to 10 ids
    assert replies[PacketID.HEARTBEAT_FREQUENCY].data == b"\x00"
    assert replies[PacketID.HARDWARE_STATUS].data == bytes(4)
    # The other devices keep their default identity.
    (serial,) = decoded(bus.handle(request(0x04, PacketID.SERIAL_NUMBER)))
    assert serial.float() == default_identity(0x04).serial_number


# --- setpoints -----------------------------------------------------------------------------------------------------


def test_setpoints_reach_the_plant_clamped_ignored_or_switching_the_mode() -> None:
    plant = RecordingPlant()
    bus = DeviceBus(plant)
    position = plant.read(0x03).position
    packets = [
        Packet(0x04, PacketID.MODE, bytes([Mode.CURRENT])),
        control(0x04, PacketID.CURRENT, 120.0),
        control(0x03, PacketID.CURRENT, -5000.0),  # beyond the limit: clamped
        control(0x03, PacketID.POSITION, SPEC[0x03].position_max + 0.5),  # beyond the limit: ignored
        control(0x03, PacketID.POSITION, position + 0.25),
        control(0x05, PacketID.VELOCITY, float("nan")),  # ignored
        Packet(0x02, PacketID.MODE, bytes([Mode.DISABLE])),
        control(0x02, PacketID.CURRENT, 50.0),  # DISABLE ignores control packets
        Packet(0xFF, PacketID.MODE, bytes([Mode.STANDBY])),  # broadcast: every device
    ]
    for packet in packets:
        assert bus.handle(packet) == NOTHING  # only a REQUEST is answered
    assert plant.calls == [
        ("mode", 0x04, Mode.CURRENT),
        ("setpoint", 0x04, Mode.CURRENT, 120.0),
        ("setpoint", 0x03, Mode.CURRENT, -SPEC[0x03].current_limit_ma),
        ("setpoint", 0x03, Mode.POSITION, f32(position + 0.25)),
        ("mode", 0x02, Mode.DISABLE),
        *[("mode", device, Mode.STANDBY) for device in (1, 2, 3, 4, 5)],
    ]
    assert (bus.counters.setpoints_clamped, bus.counters.setpoints_ignored) == (1, 3)


def test_limit_packets_narrow_what_setpoints_may_reach_never_beyond_the_factory_limits() -> None:
    plant = RecordingPlant()
    bus = DeviceBus(plant)
    factory = SPEC[0x04].current_limit_ma
    bus.handle(control(0x04, PacketID.CURRENT_LIMITS, 100.0, -10 * factory))  # [max, min]
    assert bus.limits(0x04)["current"] == (100.0, -factory)
    velocity = SPEC[0x04].velocity_limit
    bus.handle(control(0x04, PacketID.VELOCITY_LIMITS, 10 * velocity, -0.5))
    assert bus.limits(0x04)["velocity"] == (velocity, -0.5)
    bus.handle(control(0x04, PacketID.CURRENT, 200.0))
    bus.handle(control(0x04, PacketID.CURRENT_LIMITS, -5.0, 5.0))  # min above max: refused, limits unchanged
    assert plant.calls == [("setpoint", 0x04, Mode.CURRENT, 100.0)]
    assert bus.counters.ignored_packets == 1
    (reply,) = decoded(bus.handle(request(0x04, PacketID.CURRENT_LIMITS)))
    assert reply.floats() == (100.0, f32(-factory))


def test_malformed_destructive_and_foreign_packets_change_nothing() -> None:
    plant = RecordingPlant()
    bus = DeviceBus(plant)
    ignored = [
        Packet(0x03, PacketID.MODE),  # empty MODE (bplsdk's bug)
        Packet(0x03, PacketID.MODE, b"\x7e"),  # a mode we do not model
        Packet(0x03, PacketID.CURRENT, b"\x00\x00"),  # too short for a float
        Packet(0x03, PacketID.HEARTBEAT_FREQUENCY),
        Packet(0x03, PacketID.RELATIVE_POSITION, encode_floats([0.1])),  # not emulated
        Packet(0x07, PacketID.MODE, bytes([Mode.CURRENT])),  # no such device
    ]
    destructive = [Packet(0x05, PacketID.BOOTLOADER), Packet(0x02, PacketID.DEVICE_ID, b"\x07")]
    for packet in ignored + destructive:
        assert bus.handle(packet) == NOTHING
    assert plant.calls == []
    assert bus.counters.ignored_packets == len(ignored)
    assert bus.counters.destructive_packets == 2
    assert bus.counters.last_destructive == destructive[-1]
    assert sorted(bus.devices) == [1, 2, 3, 4, 5]  # ids unchanged


def test_bad_arguments_fail_with_a_clear_error() -> None:
    bus = DeviceBus(SimplePlant())
    with pytest.raises(ValueError, match="4 bytes"):
        bus.set_hardware_status(0x03, b"\x01")
    with pytest.raises(KeyError, match="0x09"):
        bus.heartbeat(0x09)
    with pytest.raises(ValueError, match="no JointSpec"):
        DeviceBus(SimplePlant(), device_ids=(0x01, 0x09))


# --- time passing --------------------------------------------------------------------------------------------------


def test_heartbeats_are_due_at_the_set_rate_of_plant_time_each_once() -> None:
    plant = SimplePlant()
    bus = DeviceBus(plant)
    bus.handle(Packet(0x01, PacketID.HEARTBEAT_SET, bytes([PacketID.POSITION, PacketID.VELOCITY]) + bytes(8)))
    bus.handle(Packet(0x01, PacketID.HEARTBEAT_FREQUENCY, bytes([10])))
    assert bus.heartbeat(0x01) == ((PacketID.POSITION, PacketID.VELOCITY), 10)
    assert bus.frames_due() == NOTHING  # no time has passed
    assert bus.next_due() == pytest.approx(0.1)
    plant.advance(0.5)
    beats = decoded(bus.frames_due())
    assert ids_of(beats) == [(0x01, PacketID.POSITION), (0x01, PacketID.VELOCITY)] * 5  # 10 Hz × 0.5 s
    assert beats[-2].float() == f32(plant.read(0x01).position)  # read when due, not when configured
    assert bus.frames_due() == NOTHING
    plant.advance(10.0)  # a long stall: no more than a second of missed beats is replayed
    assert 10 <= len(decoded(bus.frames_due())) // 2 <= 11
    bus.handle(Packet(0x01, PacketID.HEARTBEAT_FREQUENCY, bytes([0])))
    plant.advance(1.0)
    assert bus.frames_due() == NOTHING and bus.next_due() is None


def test_hardware_status_is_due_at_once_then_at_1hz_until_cleared() -> None:
    plant = SimplePlant()
    faults = FaultConfig()
    bus = DeviceBus(plant, faults=faults)
    flags = bytes((0x20, 0x00, 0x00, 0x10))
    report = encode_packet(0x03, PacketID.HARDWARE_STATUS, flags)
    assert bus.set_hardware_status(0x03, flags).frames == (report,)
    plant.advance(0.5)
    assert bus.frames_due() == NOTHING
    plant.advance(0.5)
    assert bus.frames_due().frames == (report,)
    assert bus.set_hardware_status(0x03, bytes(4)) == NOTHING
    plant.advance(2.0)
    assert bus.frames_due() == NOTHING
    faults.hardware_status[0x01] = bytes((0, 0x40, 0, 0))  # the config is live: taken up on the next call
    assert ids_of(decoded(bus.frames_due())) == [(0x01, PacketID.HARDWARE_STATUS)]
    assert bus.injector.snapshot()["hardware_status"] == 3


# --- faults that act on replies ------------------------------------------------------------------------------------


def _ten_positions(faults: FaultConfig, seed: int = 7) -> tuple[Transmission, Transmission, DeviceBus]:
    """The same REQUEST answered by a faulty bus and a clean one."""
    faulty = DeviceBus(SimplePlant(), faults=faults, seed=seed)
    clean = DeviceBus(SimplePlant())
    packet = request(0x03, *([PacketID.POSITION] * 10))
    return faulty.handle(packet), clean.handle(packet), faulty


def test_corrupt_fails_the_crc_of_every_reply_and_nothing_else() -> None:
    out, clean, bus = _ten_positions(FaultConfig(corrupt_rate=1.0))
    assert [len(f) for f in out.frames] == [len(f) for f in clean.frames]  # still frames, same length
    for frame, original in zip(out.frames, clean.frames, strict=True):
        assert frame != original and frame.index(0) == len(frame) - 1
        decoder = StreamDecoder()
        assert decoder.feed(frame) == [] and decoder.stats.crc_errors == 1
    assert bus.injector.snapshot() == {"corrupt": 10}
    bus.faults.corrupt_rate = 0.0  # live: the next replies are clean again
    assert bus.handle(request(0x03, PacketID.POSITION)).frames == clean.frames[:1]


@pytest.mark.parametrize("kind", ["drop", "truncate", "garbage"])
def test_frame_faults_change_each_reply_as_their_kind_says(kind: str) -> None:
    out, clean, bus = _ten_positions(FaultConfig(**{f"{kind}_rate": 1.0}))  # type: ignore[arg-type]
    assert bus.injector.snapshot() == {kind: 10}
    assert len(out.frames) == 10  # a dropped frame keeps its place, as nothing
    if kind == "drop":
        assert out.frames == (b"",) * 10
    elif kind == "truncate":
        assert all(0 < len(f) < len(c) and 0 not in f for f, c in zip(out.frames, clean.frames, strict=True))
    else:  # stray bytes in front: the frame itself is intact at the end, and a host decoder recovers every packet
        assert all(f.endswith(c) and len(f) > len(c) for f, c in zip(out.frames, clean.frames, strict=True))
        assert decoded(out) == decoded(clean)


def test_frame_faults_act_on_unsolicited_frames_too() -> None:
    plant = SimplePlant()
    bus = DeviceBus(plant, faults=FaultConfig(corrupt_rate=1.0, hardware_status={0x02: bytes((0, 0, 0, 0x10))}))
    bus.handle(Packet(0x01, PacketID.HEARTBEAT_SET, bytes([PacketID.POSITION]) + bytes(9)))
    bus.handle(Packet(0x01, PacketID.HEARTBEAT_FREQUENCY, bytes([10])))
    plant.advance(0.3)
    due = bus.frames_due()
    assert len(due.frames) == 4  # three beats and the status report, every one failing its CRC
    decoder = StreamDecoder()
    assert decoder.feed(b"".join(due.frames)) == [] and decoder.stats.crc_errors == 4
    assert bus.injector.snapshot() == {"corrupt": 4, "hardware_status": 1}


def test_latency_holds_back_replies_not_unsolicited_frames() -> None:
    plant = SimplePlant()
    bus = DeviceBus(plant, faults=FaultConfig(latency_s=0.15, latency_jitter_s=0.05))
    assert 0.15 <= bus.handle(request(0x01, PacketID.POSITION)).delay_s <= 0.2
    assert bus.handle(control(0x01, PacketID.VELOCITY, 0.0)) == NOTHING  # nothing to hold back: no draw
    assert bus.set_hardware_status(0x01, bytes((0x20, 0, 0, 0))).delay_s == 0.0
    assert bus.injector.snapshot() == {"latency": 1, "hardware_status": 1}


def test_stuck_encoder_freezes_only_its_devices_position() -> None:
    plant = SimplePlant()
    faults = FaultConfig(stuck_encoder={0x05})
    bus = DeviceBus(plant, faults=faults)
    bus.handle(control(0x05, PacketID.VELOCITY, 0.3))
    bus.handle(control(0x04, PacketID.VELOCITY, 0.3))
    reported = []
    for _ in range(3):
        packets = decoded(bus.handle(request(0x05, PacketID.POSITION, PacketID.VELOCITY)))
        packets += decoded(bus.handle(request(0x04, PacketID.POSITION)))
        reported.append([p.float() for p in packets])
        plant.advance(0.5)
    stuck, velocity, moving = zip(*reported, strict=True)
    assert len(set(stuck)) == 1 and moving[2] > moving[1] > moving[0]
    assert velocity[2] > 0.0  # the joint moves; only its encoder reading is frozen
    assert bus.injector.snapshot() == {"stuck_encoder": 3}
    faults.stuck_encoder.clear()  # unstuck: the live position again
    (position,) = decoded(bus.handle(request(0x05, PacketID.POSITION)))
    assert position.float() == f32(plant.read(0x05).position) > stuck[0] + 0.2


def test_a_seeded_bus_replays_its_faults() -> None:
    config = {"corrupt_rate": 0.5, "garbage_rate": 0.5, "latency_s": 0.01, "latency_jitter_s": 0.02}
    first, _, _ = _ten_positions(FaultConfig(**config), seed=3)  # type: ignore[arg-type]
    again, _, _ = _ten_positions(FaultConfig(**config), seed=3)  # type: ignore[arg-type]
    other, _, _ = _ten_positions(FaultConfig(**config), seed=4)  # type: ignore[arg-type]
    assert first == again
    assert other != first
