"""What the arm's devices say about themselves: serial and model numbers, firmware, health, limits, status."""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["ArmInfo", "DeviceInfo"]


@dataclass(frozen=True, slots=True)
class DeviceInfo:
    """What one device reported to an info() request; None where no reply came.

    ``current_limits_ma`` is the two floats in the order received: D1/D2 document [max, min], D3 and libreach
    [min, max] (docs/protocol.md §2.1), so no order is assumed here.
    """

    device_id: int
    name: str
    serial_number: int | None
    model_number: int | None
    software_version: tuple[int, int, int] | None
    temperature_c: float | None
    voltage_v: float | None
    current_limits_ma: tuple[float, float] | None
    status_flags: tuple[str, ...] | None  # None: no HARDWARE_STATUS seen (devices send it only while a fault is set)
    status_bytes: bytes | None


@dataclass(frozen=True, slots=True)
class ArmInfo:
    stamp: float
    devices: tuple[DeviceInfo, ...]

    def by_name(self, name: str) -> DeviceInfo:
        for device in self.devices:
            if device.name == name:
                return device
        raise KeyError(name)
