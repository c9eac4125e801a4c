"""The Reach Alpha 5 as the whole stack sees it: joint specs (device ids, limits, Kt, Gr, η, current limits) and the
ONE torque <-> current conversion.

Defaults and their public sources: docs/physics.md (§2.3 for Kt, Gr, η and the current clamps, §1.4 for the
position limits). Every value can be overridden from parameters (config/*.yaml).

Torque → current "exactly as the driver does" is :meth:`JointSpec.command_current_ma`: mA = τ / (Kt·Gr·η) · 1000,
clamped to the current limit, then rounded to float32 because that is what the CURRENT packet carries
(:func:`wire_float32`). The torque the arm then applies is :meth:`JointSpec.current_ma_to_torque` of that current
(:meth:`JointSpec.applied_torque` does both). The driver, ``collect`` and the ROS-free closed loop all go through
these, so a simulated run and a run through the serial driver send the same currents.

This module sits below every package (it imports nothing of reach_nnmpc): the driver, the simulator, the model and
the controller all read the arm from here.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Sequence
from dataclasses import dataclass, replace


def wire_float32(value: float) -> float:
    """``value`` as the wire carries it: rounded to IEEE float32 (the protocol's little-endian '<f' encoding)."""
    return float(struct.unpack("<f", struct.pack("<f", value))[0])


@dataclass(frozen=True, slots=True)
class JointSpec:
    """One actuator. Rotary joints are in rad, rad/s and N·m; the jaws in the arm's native mm and mm/s."""

    name: str
    device_id: int
    kt: float  # motor torque constant [N·m/A]
    gear_ratio: float
    efficiency: float  # gearbox efficiency applied to the torque<->current map (1.0 = ideal, E2's convention)
    current_limit_ma: float  # |I| sent to the arm is clamped to this
    position_min: float
    position_max: float
    velocity_limit: float
    prismatic: bool = False  # the jaws: reported in mm, published in m

    @property
    def torque_per_amp(self) -> float:
        """Output torque per ampere of quadrature current [N·m/A]."""
        return self.kt * self.gear_ratio * self.efficiency

    @property
    def torque_limit(self) -> float:
        """The output torque that the current limit allows [N·m]."""
        return self.current_limit_ma / 1000.0 * self.torque_per_amp

    def torque_to_current_ma(self, torque_nm: float) -> float:
        """mA = τ / (Kt·Gr·η) · 1000, clamped to ±current_limit_ma. Raises on NaN/inf."""
        if not math.isfinite(torque_nm):
            raise ValueError(f"{self.name}: non-finite torque {torque_nm!r}")
        current = torque_nm / self.torque_per_amp * 1000.0
        return max(-self.current_limit_ma, min(self.current_limit_ma, current))

    def current_ma_to_torque(self, current_ma: float) -> float:
        """The torque a current corresponds to, by the same linear map (friction not included): the inverse of the
        conversion, for a measured current and for the current sent (the applied torque)."""
        return current_ma / 1000.0 * self.torque_per_amp

    def command_current_ma(self, torque_nm: float) -> float:
        """The CURRENT setpoint the driver sends for ``torque_nm``: :meth:`torque_to_current_ma` (clamped; raises on
        NaN/inf) rounded to float32 as it is encoded on the wire."""
        return wire_float32(self.torque_to_current_ma(torque_nm))

    def applied_torque(self, torque_nm: float) -> float:
        """The torque the arm applies when ``torque_nm`` is commanded: clamped, through the float32 wire current."""
        return self.current_ma_to_torque(self.command_current_ma(torque_nm))


# Kt / Gr / eta: the datasheet's actuator table (E, D, C share one actuator type; B and the jaws another).
# Current limits (user safety clamps, docs/physics.md §2.3): E/D/C 450 mA = 9.07 N·m at 20.2 N·m/A, the public
# URDFs' 9 N·m effort; B 200 mA = 1.42 N·m at 7.10 N·m/A, the lowest clamp the paper's lab used on a real wrist.
# Position limits (docs/physics.md §1.4): E, D, C from the lab driver's joint_limits.yaml with D's lower limit at 0;
# B 0-5.70 rad, inside the maker's 0-6.2 rad (the lab driver's 3.22 rad repeats C's row).
ALPHA5_JOINTS: tuple[JointSpec, ...] = (
    JointSpec("axis_e", 0x05, 0.0134, 1754.4, 0.86, 450.0, 0.0, 6.10, 0.5236),
    JointSpec("axis_d", 0x04, 0.0134, 1754.4, 0.86, 450.0, 0.0, 3.49, 0.5236),
    JointSpec("axis_c", 0x03, 0.0134, 1754.4, 0.86, 450.0, 0.0, 3.22, 0.5236),
    JointSpec("axis_b", 0x02, 0.0271, 340.4, 0.77, 200.0, 0.0, 5.70, 0.8727),
    JointSpec("axis_a", 0x01, 0.0271, 348.7, 0.77, 100.0, 0.0, 15.0, 3.0, prismatic=True),
)

MAX_CURRENT_LIMIT_MA = 2000.0
"""No configured current limit may exceed this: the factory limits are unpublished (docs/physics.md §7), and
2 A is above every clamp used with the Alpha (200-600 mA) — a typo like 45000 must not switch the clamp off."""

CONTROLLED_JOINTS: tuple[str, ...] = ("axis_e", "axis_d", "axis_c", "axis_b")
"""The seed paper's joints 1-4 (base, shoulder, elbow, wrist rotate); the jaws are not controlled."""


def joint_by_name(name: str, joints: Sequence[JointSpec] = ALPHA5_JOINTS) -> JointSpec:
    for joint in joints:
        if joint.name == name:
            return joint
    raise KeyError(f"unknown joint {name!r}; known: {[j.name for j in joints]}")


def with_overrides(joint: JointSpec, **changes: float) -> JointSpec:
    """A copy of ``joint`` with some constants replaced (from parameters), validated."""
    updated = replace(joint, **changes)  # type: ignore[arg-type]
    for key in ("kt", "gear_ratio", "efficiency", "current_limit_ma"):
        value = getattr(updated, key)
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"{joint.name}.{key} must be a positive number, got {value!r}")
    if updated.current_limit_ma > MAX_CURRENT_LIMIT_MA:
        raise ValueError(
            f"{joint.name}.current_limit_ma {updated.current_limit_ma} exceeds the {MAX_CURRENT_LIMIT_MA} mA ceiling"
        )
    if updated.efficiency > 1.0:
        raise ValueError(f"{joint.name}.efficiency must be <= 1, got {updated.efficiency}")
    return updated
