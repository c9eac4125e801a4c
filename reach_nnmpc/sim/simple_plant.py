"""A simple, gravity-free, decoupled plant for protocol and driver tests.

Each device is one inertia with viscous friction, driven by the torque its quadrature current makes:

    τ = I[mA] · Kt · Gr · η / 1000            (docs/protocol.md §4; constants from arm.ALPHA5_JOINTS)
    J · q̈ = τ − b · q̇                          (J: armature, b: viscous Fv, docs/physics.md §5.1)

The arm's inner loops are not published, so velocity and position modes are approximations built on the same
current-driven dynamics: velocity mode is a first-order velocity loop (feed-forward b·v plus a proportional term,
time constant ``velocity_time_constant``) under the velocity clamp; position mode and POSITION_HOLD are a
proportional position loop feeding that velocity loop (a PD with velocity saturation). The loop's current is
clamped to the current limit and is what the device reports as its measured current. In current mode the measured
current is the commanded current.

The jaws (device 0x01) run in the arm's native mm: their "torque" and friction are in the same units per mm, with
made-up but plausible constants (about 2 mm/s at 100 mA), since only their protocol behaviour matters here.

Joint limits are hard stops: q is clamped and the velocity into the stop zeroed. Not thread-safe: the emulator
calls it under its lock.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from reach_nnmpc.arm import ALPHA5_JOINTS, CONTROLLED_JOINTS, JointSpec
from reach_nnmpc.driver.protocol import Mode
from reach_nnmpc.sim.plant import DeviceReading

# docs/physics.md §5.1 (armature, Fv) by device id; the jaws get B's values in mm units (see module doc).
DEFAULT_INERTIA: dict[int, float] = {0x05: 0.15, 0x04: 0.15, 0x03: 0.15, 0x02: 0.005, 0x01: 0.005}
DEFAULT_VISCOUS: dict[int, float] = {0x05: 2.4, 0x04: 2.2, 0x03: 0.8, 0x02: 0.36, 0x01: 0.36}

ENCODER_RESOLUTION_RAD = math.radians(0.1)

# Modes in which the motor is not driven: the joint coasts under friction and reports zero current.
_UNDRIVEN_MODES: frozenset[Mode] = frozenset({Mode.STANDBY, Mode.DISABLE, Mode.PASSIVE})


@dataclass(slots=True)
class _DeviceState:
    spec: JointSpec
    inertia: float
    viscous: float
    position: float
    velocity: float = 0.0
    mode: Mode = Mode.STANDBY
    current_setpoint_ma: float = 0.0
    velocity_setpoint: float = 0.0
    position_setpoint: float = 0.0
    current_ma: float = 0.0  # the current the motor carried during the last step (what is "measured")


class SimplePlant:
    """Decoupled per-device plant implementing :class:`reach_nnmpc.sim.plant.Plant`."""

    def __init__(
        self,
        joints: Sequence[JointSpec] = ALPHA5_JOINTS,
        *,
        initial_positions: Mapping[int, float] | None = None,
        inertia: Mapping[int, float] | None = None,
        viscous: Mapping[int, float] | None = None,
        velocity_time_constant: float = 0.05,
        position_gain: float = 5.0,
        quantise_encoder: bool = False,
        max_substep: float = 0.001,
    ) -> None:
        """``initial_positions`` by device id (default mid-range); ``position_gain`` [1/s] maps position error to
        a velocity command; ``quantise_encoder`` rounds rotary positions to 0.1° as an absolute encoder would."""
        inertia = {**DEFAULT_INERTIA, **(inertia or {})}
        viscous = {**DEFAULT_VISCOUS, **(viscous or {})}
        initial_positions = initial_positions or {}
        self._devices: dict[int, _DeviceState] = {}
        for spec in joints:
            start = initial_positions.get(spec.device_id, 0.5 * (spec.position_min + spec.position_max))
            start = min(max(start, spec.position_min), spec.position_max)
            self._devices[spec.device_id] = _DeviceState(
                spec=spec,
                inertia=inertia.get(spec.device_id, 0.15),
                viscous=viscous.get(spec.device_id, 1.0),
                position=start,
                position_setpoint=start,
            )
        self._time = 0.0
        self._velocity_time_constant = velocity_time_constant
        self._position_gain = position_gain
        self._quantise_encoder = quantise_encoder
        self._max_substep = max_substep

    # --- Plant protocol ------------------------------------------------------------------------------------------

    @property
    def time(self) -> float:
        return self._time

    @property
    def device_ids(self) -> tuple[int, ...]:
        return tuple(self._devices)

    def mode(self, device_id: int) -> Mode:
        return self._device(device_id).mode

    def set_mode(self, device_id: int, mode: Mode) -> None:
        device = self._device(device_id)
        if mode in (Mode.POSITION, Mode.POSITION_HOLD) and device.mode != mode:
            device.position_setpoint = device.position  # entering a position mode holds where the joint is
        if mode == Mode.ZERO_VELOCITY:
            device.velocity_setpoint = 0.0
        if mode == Mode.CURRENT and device.mode != Mode.CURRENT:
            device.current_setpoint_ma = 0.0  # a bare mode switch must not replay an old current
        device.mode = mode

    def set_setpoint(self, device_id: int, mode: Mode, value: float) -> None:
        """Setpoints are clamped here too (the emulator clamps/ignores per D1 first); the mode follows the packet."""
        device = self._device(device_id)
        spec = device.spec
        if not math.isfinite(value):
            return
        if mode == Mode.CURRENT:
            device.current_setpoint_ma = _clamp(value, spec.current_limit_ma)
        elif mode == Mode.VELOCITY:
            device.velocity_setpoint = _clamp(value, spec.velocity_limit)
        elif mode == Mode.POSITION:
            device.position_setpoint = min(max(value, spec.position_min), spec.position_max)
        else:
            raise ValueError(f"no setpoint for mode {mode!r}")
        device.mode = mode

    def advance(self, dt: float) -> None:
        if dt <= 0:
            return
        steps = max(1, math.ceil(dt / self._max_substep - 1e-9))
        h = dt / steps
        for _ in range(steps):
            for device in self._devices.values():
                self._step(device, h)
        self._time += dt

    def read(self, device_id: int) -> DeviceReading:
        device = self._device(device_id)
        position = device.position
        if self._quantise_encoder and not device.spec.prismatic:
            position = round(position / ENCODER_RESOLUTION_RAD) * ENCODER_RESOLUTION_RAD
        return DeviceReading(position=position, velocity=device.velocity, current_ma=device.current_ma)

    # --- test helpers -------------------------------------------------------------------------------------------

    def set_state(self, device_id: int, position: float, velocity: float = 0.0) -> None:
        """Teleport one joint (tests); the position is clamped to the joint's limits."""
        device = self._device(device_id)
        device.position = min(max(position, device.spec.position_min), device.spec.position_max)
        device.velocity = velocity
        device.position_setpoint = device.position

    def set_joint_positions(self, positions: Sequence[float], names: Sequence[str] = CONTROLLED_JOINTS) -> None:
        """Put joints at rest at ``positions`` [rad; jaws mm], by joint name (default axis_e, d, c, b)."""
        if len(positions) != len(names):
            raise ValueError(f"{len(positions)} positions for {len(names)} joints {list(names)}")
        by_name = {device.spec.name: device_id for device_id, device in self._devices.items()}
        for name, position in zip(names, positions, strict=True):
            self.set_state(by_name[name], position)

    # --- internals ----------------------------------------------------------------------------------------------

    def _device(self, device_id: int) -> _DeviceState:
        try:
            return self._devices[device_id]
        except KeyError:
            raise KeyError(f"no device 0x{device_id:02X} in this plant") from None

    def _commanded_current_ma(self, device: _DeviceState) -> float:
        spec = device.spec
        mode = device.mode
        if mode in _UNDRIVEN_MODES:
            return 0.0
        if mode == Mode.CURRENT:
            return device.current_setpoint_ma
        if mode in (Mode.VELOCITY, Mode.ZERO_VELOCITY):
            velocity_target = device.velocity_setpoint if mode == Mode.VELOCITY else 0.0
        else:  # POSITION, POSITION_HOLD and anything else: hold the position setpoint
            velocity_target = _clamp(
                self._position_gain * (device.position_setpoint - device.position), spec.velocity_limit
            )
        # Velocity loop: feed-forward the friction, plus a proportional term that alone would give the requested
        # time constant on the bare inertia.
        torque = device.viscous * velocity_target + device.inertia / self._velocity_time_constant * (
            velocity_target - device.velocity
        )
        return _clamp(torque / spec.torque_per_amp * 1000.0, spec.current_limit_ma)

    def _step(self, device: _DeviceState, h: float) -> None:
        spec = device.spec
        current = self._commanded_current_ma(device)
        device.current_ma = current
        torque = current / 1000.0 * spec.torque_per_amp
        # Semi-implicit in the friction term: stable for any h even where b/J is large (B, jaws).
        velocity = (device.inertia * device.velocity + h * torque) / (device.inertia + h * device.viscous)
        position = device.position + h * velocity
        if position <= spec.position_min:
            position = spec.position_min
            velocity = max(velocity, 0.0)
        elif position >= spec.position_max:
            position = spec.position_max
            velocity = min(velocity, 0.0)
        device.position = position
        device.velocity = velocity


def _clamp(value: float, limit: float) -> float:
    return max(-limit, min(limit, value))
