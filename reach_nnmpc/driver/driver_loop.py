"""The driver's per-cycle logic, kept free of ROS so it can be tested alone.

One cycle (called at ``rate_hz``): send the command that arrived since the last cycle, poll the arm for position,
velocity and current, then make sure the arm is doing something safe: the watchdog turns a missing command stream
into the configured safe action, once, until commands come back.

Why commands wait for the cycle (``submit_command``) by default, as a ros2_control read/update/write loop does: the
controller solves on the state of cycle k and its command then holds over exactly [t_(k+1), t_(k+2)], one period
late and always the same, which is how the model was trained (a command held over one period) and what the
controller can predict. Applied on arrival (``apply_command``) the delay is whatever the solve took (15-40 ms on a
loaded machine): shorter, but jittery and unmodelled.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

from reach_nnmpc.driver.client import ArmClient, ArmState
from reach_nnmpc.driver.joints import JointSpec


class SafeAction(enum.Enum):
    """What the driver does when commands stop (design.md: position hold by default)."""

    HOLD = "hold"  # VELOCITY 0 to every controlled joint: the arm's velocity loop holds the pose (client.py)
    DISABLE = "disable"  # motors off: the arm sinks or floats, use only on a bench
    ZERO_CURRENT = "zero_current"  # current mode, 0 mA: no active torque, friction holds what it can

    @classmethod
    def parse(cls, text: str) -> SafeAction:
        try:
            return cls(text)
        except ValueError:
            raise ValueError(f"safe_action must be one of {[a.value for a in cls]}, got {text!r}") from None


class CommandRejectedError(ValueError):
    """An effort command that is never sent; ``reason`` is a counter key."""

    def __init__(self, reason: str, message: str) -> None:
        super().__init__(message)
        self.reason = reason


@dataclass
class DriverCounters:
    cycles: int = 0
    states_published: int = 0
    missed_cycles: int = 0  # no reply at all within the cycle
    partial_cycles: int = 0  # some joints did not answer
    commands_applied: int = 0
    watchdog_trips: int = 0
    rejected: dict[str, int] = field(default_factory=dict)

    def reject(self, reason: str) -> None:
        self.rejected[reason] = self.rejected.get(reason, 0) + 1


@dataclass
class CycleResult:
    state: ArmState | None
    safe_action_taken: bool
    applied: list[float] | None = None  # torques [N·m] sent this cycle (after clamping), if a command was pending


class DriverLoop:
    """Validation, watchdog and safe action around an :class:`ArmClient`."""

    def __init__(
        self,
        client: ArmClient,
        controlled: Sequence[JointSpec],
        *,
        command_timeout: float,
        safe_action: SafeAction = SafeAction.HOLD,
        reply_timeout: float = 0.035,
    ) -> None:
        if not controlled:
            raise ValueError("at least one controlled joint is needed")
        if not (command_timeout > 0 and math.isfinite(command_timeout)):
            raise ValueError(f"command_timeout must be a positive number of seconds, got {command_timeout!r}")
        self.client = client
        self.controlled = tuple(controlled)
        self.names = tuple(j.name for j in controlled)
        self.command_timeout = command_timeout
        self.safe_action = safe_action
        self.reply_timeout = reply_timeout
        self.counters = DriverCounters()
        self._last_command_time: float | None = None
        self._pending: tuple[list[float], float] | None = None
        self._safe = True  # nothing commanded yet: the arm is in whatever mode it was left in

    def submit_command(self, torques: Sequence[float], now: float) -> None:
        """Validate an effort command [N·m] and keep it for the next cycle (a newer one replaces it)."""
        self._pending = (self._validate(torques), now)

    def apply_command(self, torques: Sequence[float], now: float) -> list[float]:
        """Validate and send one effort command [N·m] now; returns the torques actually applied (after clamping)."""
        return self._send(self._validate(torques), now)

    def _validate(self, torques: Sequence[float]) -> list[float]:
        values = [float(v) for v in torques]
        if len(values) != len(self.controlled):
            self.counters.reject("wrong_length")
            raise CommandRejectedError(
                "wrong_length", f"command has {len(values)} values, expected {len(self.controlled)} {self.names}"
            )
        if not all(math.isfinite(v) for v in values):
            self.counters.reject("not_finite")
            raise CommandRejectedError("not_finite", f"command contains NaN or inf: {values}")
        return values

    def _send(self, values: list[float], received: float) -> list[float]:
        sent_ma = self.client.send_torques(self.names, values)
        self._last_command_time = received
        self._safe = False
        self.counters.commands_applied += 1
        return [j.current_ma_to_torque(ma) for j, ma in zip(self.controlled, sent_ma, strict=True)]

    def cycle(self, now: float) -> CycleResult:
        """Send the pending command (if still fresh), poll the state once, enforce the command watchdog."""
        self.counters.cycles += 1
        applied = None
        if self._pending is not None:
            values, received = self._pending
            self._pending = None
            if now - received <= self.command_timeout:
                applied = self._send(values, received)
        state = self.client.poll_state(timeout=self.reply_timeout)
        if state is None:
            self.counters.missed_cycles += 1
        else:
            self.counters.states_published += 1
            if not all(state.fresh):
                self.counters.partial_cycles += 1
        took_action = False
        stale = self._last_command_time is None or now - self._last_command_time > self.command_timeout
        if stale and not self._safe and self._last_command_time is not None:
            self.take_safe_action()
            self.counters.watchdog_trips += 1
            took_action = True
        return CycleResult(state=state, safe_action_taken=took_action, applied=applied)

    def take_safe_action(self) -> None:
        if self.safe_action is SafeAction.HOLD:
            self.client.hold_position(self.names)
        elif self.safe_action is SafeAction.DISABLE:
            self.client.disable()
        else:
            self.client.send_torques(self.names, [0.0] * len(self.names))
        self._safe = True
