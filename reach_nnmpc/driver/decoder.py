"""A stream decoder that turns arbitrary serial bytes into packets and never loses sync for long.

Frames end at 0x00 (COBS guarantees no other zero byte). Garbage, truncated frames and bit flips only ever cost the
frames they touch: the decoder splits on the delimiter, keeps the unfinished tail for the next read, and, when a
chunk fails, retries on its last ``L + 1`` bytes, where ``L`` is the length byte two places before the delimiter —
the trick the vendor library uses to trim stray prefix bytes (docs/protocol.md §1.3).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import asdict, dataclass, field

from reach_nnmpc.driver.protocol import MAX_PACKET_LENGTH, DecodeError, Packet, decode_frame

_MAX_FRAME_BYTES = MAX_PACKET_LENGTH + 2  # COBS overhead byte + raw packet, without the terminator


@dataclass(slots=True)
class DecoderStats:
    """What the decoder has seen; every rejected byte run is counted under exactly one kind."""

    packets: int = 0
    bytes_in: int = 0
    framing_errors: int = 0  # invalid COBS
    length_errors: int = 0  # length byte disagrees with the frame, or frame too short / too long
    crc_errors: int = 0
    resyncs: int = 0  # frames recovered by trimming a garbage prefix
    overflow_bytes: int = 0  # bytes dropped because no delimiter came within a maximal frame

    @property
    def errors(self) -> int:
        return self.framing_errors + self.length_errors + self.crc_errors

    def as_dict(self) -> dict[str, int]:
        return asdict(self)


@dataclass
class StreamDecoder:
    """Feed bytes in any chunking; get back whole, CRC-checked packets. Never raises on input."""

    stats: DecoderStats = field(default_factory=DecoderStats)
    _buffer: bytearray = field(default_factory=bytearray)

    def feed(self, data: bytes) -> list[Packet]:
        """Consume ``data`` and return the packets completed by it, in order."""
        return list(self.iter_feed(data))

    def iter_feed(self, data: bytes) -> Iterator[Packet]:
        self.stats.bytes_in += len(data)
        self._buffer += data
        while True:
            end = self._buffer.find(0)
            if end < 0:
                break
            chunk = bytes(self._buffer[:end])
            del self._buffer[: end + 1]
            if chunk:  # back-to-back delimiters are idle line, not errors
                packet = self._decode_chunk(chunk)
                if packet is not None:
                    yield packet
        # A run longer than any legal frame with no delimiter is garbage; keep only a maximal frame's worth so a
        # real frame whose start is in the tail can still complete.
        excess = len(self._buffer) - _MAX_FRAME_BYTES
        if excess > 0:
            self.stats.overflow_bytes += excess
            del self._buffer[:excess]

    def reset(self) -> None:
        """Forget a partial frame (after a reconnect the stream starts mid-frame anyway)."""
        self._buffer.clear()

    def _decode_chunk(self, chunk: bytes) -> Packet | None:
        packet: Packet | None
        try:
            packet = decode_frame(chunk)
        except DecodeError as first_error:
            packet = self._trim_and_retry(chunk)
            if packet is None:
                self._count(first_error.kind)
                return None
            self.stats.resyncs += 1
        self.stats.packets += 1
        return packet

    @staticmethod
    def _trim_and_retry(chunk: bytes) -> Packet | None:
        # The byte two before the delimiter is always the raw length L for frames of < 254 bytes: COBS leaves
        # non-zero bytes alone, and a zero CRC becomes a trailing 0x01 code byte, which still leaves L two places
        # from the end. So a valid frame preceded by garbage is the last L + 1 bytes of the chunk.
        if len(chunk) < 2:
            return None
        size = (chunk[-2] & 0x7F) + 1
        if not 5 <= size < len(chunk):
            return None
        try:
            return decode_frame(chunk[-size:])
        except DecodeError:
            return None

    def _count(self, kind: str) -> None:
        if kind == "crc":
            self.stats.crc_errors += 1
        elif kind == "length":
            self.stats.length_errors += 1
        else:
            self.stats.framing_errors += 1
