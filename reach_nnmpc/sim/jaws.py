"""The jaws (axis A, device 0x01) of the simulated arm: kinematic, in the arm's native mm, mm/s and mA.

The opening follows VELOCITY / POSITION / CURRENT commands at up to the jaw velocity limit (3 mm/s, docs/physics.md
§1.5) within 0–15 mm (§1.3) and does not change the dynamics: the jaws' mass is part of link B (§2.1).
"""

from __future__ import annotations

from reach_nnmpc.driver.protocol import Mode
from reach_nnmpc.sim.params import ArmParams

JAW_POSITION_GAIN = 2.0  # 1/s, jaw position loop (assumed)
JAW_MOVING_CURRENT_MA = 30.0  # mA drawn at full speed outside CURRENT mode (assumed)


class KinematicJaws:
    """Opening [mm], speed [mm/s] and the command of the current mode; starts half open."""

    def __init__(self, params: ArmParams) -> None:
        self._p = params
        self.position = params.jaw_min_mm + 0.5 * (params.jaw_max_mm - params.jaw_min_mm)
        self.velocity = 0.0
        self.reference = self.position
        self.command = 0.0  # velocity (mm/s) or current (mA), by mode
        self.mode = Mode.STANDBY

    def enter_mode(self, mode: Mode) -> None:
        self.mode = mode
        self.reference = self.position
        self.command = 0.0

    def setpoint(self, mode: Mode, value: float) -> None:
        p = self._p
        if mode == Mode.CURRENT:
            self.command = min(p.jaw_current_limit_ma, max(-p.jaw_current_limit_ma, value))
        elif mode == Mode.VELOCITY:
            self.command = min(p.jaw_velocity_limit, max(-p.jaw_velocity_limit, value))
        elif mode == Mode.POSITION:
            self.reference = min(p.jaw_max_mm, max(p.jaw_min_mm, value))

    def advance(self, dt: float) -> None:
        p = self._p
        vmax = p.jaw_velocity_limit
        if self.mode == Mode.VELOCITY:
            v = self.command
        elif self.mode == Mode.CURRENT:  # crude: speed proportional to current, full speed at the current limit
            v = vmax * self.command / p.jaw_current_limit_ma
        elif self.mode == Mode.POSITION:
            v = min(vmax, max(-vmax, JAW_POSITION_GAIN * (self.reference - self.position)))
        else:
            v = 0.0
        new = min(p.jaw_max_mm, max(p.jaw_min_mm, self.position + v * dt))
        self.velocity = (new - self.position) / dt
        self.position = new

    def current_ma(self) -> float:
        if self.mode == Mode.CURRENT:
            return self.command
        return JAW_MOVING_CURRENT_MA * self.velocity / self._p.jaw_velocity_limit
