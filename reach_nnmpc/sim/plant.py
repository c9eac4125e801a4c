"""The interface between the device emulator and whatever physics stands behind it.

The emulator speaks bytes; a plant speaks device ids and the arm's native units: rad, rad/s and mA for rotary
joints, mm and mm/s for the jaws. Plants keep their own simulated clock; the emulator advances it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

from reach_nnmpc.driver.protocol import Mode


@dataclass(frozen=True, slots=True)
class DeviceReading:
    """What one device reports: position (rad, jaws mm), velocity (rad/s, jaws mm/s), current (mA)."""

    position: float
    velocity: float
    current_ma: float


class Plant(Protocol):
    """Physics behind the emulator. All methods are called from the emulator's thread only."""

    @property
    def time(self) -> float:
        """Simulated time [s]."""
        ...

    def set_mode(self, device_id: int, mode: Mode) -> None: ...

    def set_setpoint(self, device_id: int, mode: Mode, value: float) -> None:
        """A CURRENT (mA), VELOCITY or POSITION setpoint; the packet switches the device's mode by itself."""
        ...

    def mode(self, device_id: int) -> Mode: ...

    def advance(self, dt: float) -> None:
        """Integrate the physics by ``dt`` seconds of simulated time."""
        ...

    def read(self, device_id: int) -> DeviceReading: ...
