"""The Reach (Blueprint Lab, "BPL") serial protocol: ids, CRC-8, COBS framing, packet encode/decode.

Wire format of one packet (docs/protocol.md §1.1):

    raw   = DATA | PACKET_ID | DEVICE_ID | LENGTH | CRC8      LENGTH = len(DATA) + 4
    frame = COBS(raw) + b"\\x00"

Values are uint8 or little-endian float32. Nothing in this module does I/O.
"""

from __future__ import annotations

import enum
import math
import struct
from collections.abc import Sequence
from dataclasses import dataclass

MAX_PACKET_LENGTH = 64
"""Largest raw packet (data + 4 footer bytes) the current protocol document allows (D1: 64 bytes)."""

FRAME_DELIMITER = 0x00


class PacketID(enum.IntEnum):
    """Packet ids used by the Alpha 5 (docs/protocol.md §2.1)."""

    MODE = 0x01
    VELOCITY = 0x02
    POSITION = 0x03
    CURRENT = 0x05
    RELATIVE_POSITION = 0x0E
    POSITION_LIMITS = 0x10
    VELOCITY_LIMITS = 0x11
    CURRENT_LIMITS = 0x12
    REQUEST = 0x60
    SERIAL_NUMBER = 0x61
    MODEL_NUMBER = 0x62
    DEVICE_ID = 0x64  # destructive: changes the device id. Never sent (see FORBIDDEN_PACKET_IDS).
    INTERNAL_TEMPERATURE = 0x66
    HARDWARE_STATUS = 0x68
    SOFTWARE_VERSION = 0x6C
    VOLTAGE = 0x90
    HEARTBEAT_SET = 0x91
    HEARTBEAT_FREQUENCY = 0x92
    BOOTLOADER = 0xFF  # destructive: enters the STM32 bootloader until a power cycle. Never sent.


FORBIDDEN_PACKET_IDS: frozenset[int] = frozenset({PacketID.BOOTLOADER, PacketID.DEVICE_ID})
"""Packet ids the encoder refuses to build, whatever the caller asks (docs/protocol.md §5.9)."""


class DeviceID(enum.IntEnum):
    """Alpha 5 device ids (docs/protocol.md §2.2). The axes are lettered from the jaws."""

    JAWS = 0x01  # axis A
    WRIST = 0x02  # axis B, wrist rotate
    ELBOW = 0x03  # axis C
    SHOULDER = 0x04  # axis D
    BASE = 0x05  # axis E, base rotate (also the Alpha base/compute device)
    BROADCAST = 0xFF  # every device; requests to it collide on RS-485, so the client never sends them


ALPHA5_DEVICE_IDS: tuple[int, ...] = (0x01, 0x02, 0x03, 0x04, 0x05)


class Mode(enum.IntEnum):
    """MODE (0x01) values (docs/protocol.md §2.3)."""

    STANDBY = 0x00
    DISABLE = 0x01
    POSITION = 0x02
    VELOCITY = 0x03
    CURRENT = 0x04
    ZERO_VELOCITY = 0x15
    POSITION_HOLD = 0x1D
    PASSIVE = 0x26


FLOAT_PACKETS: frozenset[int] = frozenset(
    {
        PacketID.VELOCITY,
        PacketID.POSITION,
        PacketID.CURRENT,
        PacketID.RELATIVE_POSITION,
        PacketID.POSITION_LIMITS,
        PacketID.VELOCITY_LIMITS,
        PacketID.CURRENT_LIMITS,
        PacketID.SERIAL_NUMBER,
        PacketID.MODEL_NUMBER,
        PacketID.INTERNAL_TEMPERATURE,
        PacketID.VOLTAGE,
    }
)
"""Packets whose data is a sequence of little-endian float32 values."""


class ProtocolError(ValueError):
    """A packet that cannot be encoded (bad ids, too long, forbidden)."""


class ForbiddenPacketError(ProtocolError):
    """Raised for the bootloader (0xFF) and device-id (0x64) packets: no code path may send them."""


@dataclass(frozen=True, slots=True)
class Packet:
    """One decoded or to-be-encoded BPL packet."""

    device_id: int
    packet_id: int
    data: bytes = b""

    def floats(self) -> tuple[float, ...]:
        """The data read as little-endian float32 values (trailing bytes that do not fill a float are ignored)."""
        count = len(self.data) // 4
        return struct.unpack(f"<{count}f", self.data[: count * 4])

    def float(self) -> float:
        """The first float32 value of the data."""
        if len(self.data) < 4:
            raise ProtocolError(f"packet 0x{self.packet_id:02X} carries {len(self.data)} bytes, not a float")
        return float(struct.unpack("<f", self.data[:4])[0])


# --- CRC-8 -------------------------------------------------------------------------------------------------------


def _crc8_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = (crc >> 1) ^ 0xB2 if crc & 1 else crc >> 1  # 0xB2 = 0x4D reflected
        table.append(crc)
    return tuple(table)


_CRC8_TABLE = _crc8_table()


def crc8(data: bytes | bytearray | memoryview) -> int:
    """CRC-8 of the BPL protocol: poly 0x4D reflected, register init 0x00, final xor 0xFF (check 0x7B).

    The documents' "initial value 0xFF" is crcmod's convention (init already xored with xorOut); a literal register
    init of 0xFF gives check value 0xD8, which the arm rejects (docs/protocol.md §1.2).
    """
    crc = 0x00
    for byte in data:
        crc = _CRC8_TABLE[crc ^ byte]
    return crc ^ 0xFF


# --- COBS --------------------------------------------------------------------------------------------------------


def cobs_encode(data: bytes) -> bytes:
    """Consistent-overhead byte stuffing (Cheshire & Baker); the result contains no 0x00 byte."""
    out = bytearray()
    block = bytearray()
    for byte in data:
        if byte == 0:
            out.append(len(block) + 1)
            out += block
            block.clear()
        else:
            block.append(byte)
            if len(block) == 254:
                out.append(255)
                out += block
                block.clear()
    out.append(len(block) + 1)
    out += block
    return bytes(out)


class FramingError(ValueError):
    """A frame that is not valid COBS."""


def cobs_decode(data: bytes) -> bytes:
    """Inverse of :func:`cobs_encode`; raises FramingError on a zero byte or a code that runs past the end."""
    out = bytearray()
    i = 0
    n = len(data)
    while i < n:
        code = data[i]
        if code == 0:
            raise FramingError("zero byte inside a COBS frame")
        end = i + code
        if end > n:
            raise FramingError("COBS code runs past the end of the frame")
        block = data[i + 1 : end]
        if 0 in block:
            raise FramingError("zero byte inside a COBS frame")
        out += block
        i = end
        if code != 255 and i < n:
            out.append(0)
    return bytes(out)


# --- packets -----------------------------------------------------------------------------------------------------


def encode_floats(values: Sequence[float]) -> bytes:
    """Little-endian float32 bytes, written explicitly as '<f' (never the host's native order)."""
    return struct.pack(f"<{len(values)}f", *values)


def encode_packet(device_id: int, packet_id: int, data: bytes | Sequence[int] = b"") -> bytes:
    """One complete wire frame: COBS(raw) + 0x00. Refuses the bootloader and device-id packets."""
    if packet_id in FORBIDDEN_PACKET_IDS:
        raise ForbiddenPacketError(
            f"packet 0x{packet_id:02X} ({PacketID(packet_id).name}) is destructive and is never sent"
        )
    if not 0 <= packet_id <= 0xFF or not 0 <= device_id <= 0xFF:
        raise ProtocolError(f"ids must be bytes: device 0x{device_id:X}, packet 0x{packet_id:X}")
    payload = bytes(data)
    length = len(payload) + 4
    if length > MAX_PACKET_LENGTH:
        raise ProtocolError(f"packet of {length} bytes exceeds the {MAX_PACKET_LENGTH}-byte limit")
    raw = payload + bytes((packet_id, device_id, length))
    return cobs_encode(raw + bytes((crc8(raw),))) + b"\x00"


def encode_float_packet(device_id: int, packet_id: int, *values: float) -> bytes:
    """A frame carrying float32 values; rejects NaN and inf so a bad number never reaches the arm."""
    for value in values:
        if not math.isfinite(value):
            raise ProtocolError(f"refusing to send non-finite value {value!r} in packet 0x{packet_id:02X}")
    return encode_packet(device_id, packet_id, encode_floats(values))


class DecodeError(ValueError):
    """Why one frame was rejected; ``kind`` is one of the decoder's error counters."""

    def __init__(self, kind: str, message: str) -> None:
        super().__init__(message)
        self.kind = kind


def decode_frame(frame: bytes) -> Packet:
    """Decode one frame (without its 0x00 terminator) or raise DecodeError(kind=framing|length|crc)."""
    try:
        raw = cobs_decode(frame)
    except FramingError as exc:
        raise DecodeError("framing", str(exc)) from exc
    if len(raw) < 4:
        raise DecodeError("length", f"frame of {len(raw)} bytes is shorter than the 4-byte footer")
    # Mask the MSB: the undocumented "protocol V2" sets it (docs/protocol.md §1.3); V1 lengths are < 128.
    length = raw[-2] & 0x7F
    if length != len(raw):
        raise DecodeError("length", f"length byte says {length}, frame holds {len(raw)}")
    if crc8(raw[:-1]) != raw[-1]:
        raise DecodeError("crc", f"CRC 0x{raw[-1]:02X} != computed 0x{crc8(raw[:-1]):02X}")
    return Packet(device_id=raw[-3], packet_id=raw[-4], data=bytes(raw[:-4]))
