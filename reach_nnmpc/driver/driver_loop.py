"""The driver's per-cycle logic, kept free of ROS so it can be tested alone.

One cycle (called at ``rate_hz``): poll the arm for position, velocity and current; then make sure the arm is doing
something safe. Commands are applied as they arrive (lowest latency), after validation; the watchdog in the cycle
turns a missing command stream into the configured safe action, once, until commands come back.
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
        self._safe = True  # nothing commanded yet: the arm is in whatever mode it was left in

    def apply_command(self, torques: Sequence[float], now: float) -> list[float]:
        """Validate and send one effort command [N·m]; returns the torques actually applied (after clamping)."""
        values = list(torques)
        if len(values) != len(self.controlled):
            self.counters.reject("wrong_length")
            raise CommandRejectedError(
                "wrong_length", f"command has {len(values)} values, expected {len(self.controlled)} {self.names}"
            )
        if not all(math.isfinite(v) for v in values):
            self.counters.reject("not_finite")
            raise CommandRejectedError("not_finite", f"command contains NaN or inf: {values}")
        sent_ma = self.client.send_torques(self.names, values)
        self._last_command_time = now
        self._safe = False
        self.counters.commands_applied += 1
        return [j.current_ma_to_torque(ma) for j, ma in zip(self.controlled, sent_ma, strict=True)]

    def cycle(self, now: float) -> CycleResult:
        """Poll the state once and enforce the command watchdog."""
        self.counters.cycles += 1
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
        return CycleResult(state=state, safe_action_taken=took_action)

    def take_safe_action(self) -> None:
        if self.safe_action is SafeAction.HOLD:
            self.client.hold_position(self.names)
        elif self.safe_action is SafeAction.DISABLE:
            self.client.disable()
        else:
            self.client.send_torques(self.names, [0.0] * len(self.names))
        self._safe = True
