"""Fault injection for the device emulator: what a noisy serial link and a sick arm do to the bytes.

Every fault is applied to whole reply frames (``COBS(raw) + 0x00``) as the emulator queues them, with a seeded RNG
so a failing test replays. Each kind is counted, so a test can check that the driver counted the same.

- garbage:   1-8 random bytes (0x00 allowed) before the frame: stray bytes the vendor library trims
             (docs/protocol.md §1.3, §5.4).
- drop:      the frame is not sent at all.
- corrupt:   one bit flipped in a data, id or CRC byte of the *raw* packet, then re-stuffed, so the frame still
             frames and has the right length but its CRC fails (the length byte is left alone so the error is a
             CRC error, not a length error, and no 0x00 can appear mid-frame).
- truncate:  the frame's tail (at least its last byte and the terminator) is lost; the next frame's bytes follow.
- latency:   ``latency_s`` + uniform(0, ``latency_jitter_s``) before each reply batch.
- stuck_encoder, hardware_status: device-level faults the emulator applies (frozen POSITION, unsolicited
             HARDWARE_STATUS at 1 Hz, docs/protocol.md §2.4, §5.7).
"""

from __future__ import annotations

import math
import random
import threading
from collections import Counter
from dataclasses import dataclass, field

from reach_nnmpc.driver.protocol import DecodeError, cobs_decode, cobs_encode, decode_frame

FAULT_KINDS: tuple[str, ...] = ("garbage", "drop", "corrupt", "truncate", "latency", "stuck_encoder", "hardware_status")


@dataclass
class FaultConfig:
    """Fault rates are probabilities per reply frame. Mutable: a test may change them while the emulator runs."""

    garbage_rate: float = 0.0
    drop_rate: float = 0.0
    corrupt_rate: float = 0.0
    truncate_rate: float = 0.0
    latency_s: float = 0.0
    latency_jitter_s: float = 0.0
    stuck_encoder: set[int] = field(default_factory=set)
    hardware_status: dict[int, bytes] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for name in ("garbage_rate", "drop_rate", "corrupt_rate", "truncate_rate"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"{name} must be a probability in [0, 1], got {value!r}")
        for name in ("latency_s", "latency_jitter_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):  # NaN compares false with everything: say so
                raise ValueError(f"{name} must be a finite number of seconds >= 0, got {value!r}")
        for device, status in self.hardware_status.items():
            if len(status) != 4:
                raise ValueError(f"hardware_status[{device}] must be 4 bytes [A, B, C, D], got {status!r}")


class FaultInjector:
    """Applies a :class:`FaultConfig` to frames; ``counts`` holds what was injected, by kind."""

    def __init__(self, config: FaultConfig | None = None, seed: int = 0) -> None:
        self.config = config if config is not None else FaultConfig()
        self.counts: Counter[str] = Counter()
        self._rng = random.Random(seed)
        self._lock = threading.Lock()  # called from the emulator's reader and physics threads

    def count(self, kind: str, n: int = 1) -> None:
        """Record a fault the emulator applied itself (stuck encoder, hardware status)."""
        with self._lock:
            self.counts[kind] += n

    def snapshot(self) -> dict[str, int]:
        with self._lock:
            return dict(self.counts)

    def reply_delay(self) -> float:
        """Seconds to hold back the next reply batch."""
        config = self.config
        if config.latency_s <= 0 and config.latency_jitter_s <= 0:
            return 0.0
        with self._lock:
            self.counts["latency"] += 1
            return config.latency_s + self._rng.uniform(0.0, config.latency_jitter_s)

    def apply(self, frame: bytes) -> bytes:
        """The bytes to put on the wire for ``frame`` (possibly none)."""
        with self._lock:
            return self._apply_locked(frame)

    def _apply_locked(self, frame: bytes) -> bytes:
        config = self.config
        rng = self._rng
        if config.drop_rate > 0 and rng.random() < config.drop_rate:
            self.counts["drop"] += 1
            return b""
        out = frame
        if config.corrupt_rate > 0 and rng.random() < config.corrupt_rate:
            out = self._corrupt(out)
            self.counts["corrupt"] += 1
        if config.truncate_rate > 0 and rng.random() < config.truncate_rate and len(out) >= 3:
            out = out[: rng.randint(1, len(out) - 2)]  # never keeps the terminator
            self.counts["truncate"] += 1
        if config.garbage_rate > 0 and rng.random() < config.garbage_rate:
            out = rng.randbytes(rng.randint(1, 8)) + out
            self.counts["garbage"] += 1
        return out

    def _corrupt(self, frame: bytes) -> bytes:
        raw = bytearray(cobs_decode(frame[:-1]))
        # Raw layout: DATA | PACKET_ID | DEVICE_ID | LENGTH | CRC (§1.1). Any byte but LENGTH.
        candidates = [i for i in range(len(raw)) if i != len(raw) - 2]
        while True:
            index = self._rng.choice(candidates)
            flipped = bytearray(raw)
            flipped[index] ^= 1 << self._rng.randrange(8)
            corrupted = cobs_encode(bytes(flipped)) + b"\x00"
            # A single-bit error always changes a CRC-8 with more than one polynomial term; checked anyway.
            try:
                decode_frame(corrupted[:-1])
            except DecodeError as exc:
                if exc.kind == "crc":
                    return corrupted
