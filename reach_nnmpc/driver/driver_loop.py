"""The driver's per-cycle logic, kept free of ROS so it can be tested alone.

One cycle (called at ``rate_hz``): send the command that arrived since the last cycle, poll the arm for position,
velocity and current, then make sure the arm is doing something safe:

- no command for ``command_timeout`` → the configured safe action, once, until commands come back;
- a controlled joint without a fresh reply for ``command_timeout`` (a dead joint, a pulled cable) → the safe action
  too, and commands are refused (``stale_state``) until every controlled joint answers again: torque computed from
  a position nobody measured is not sent. "Fresh" counts from when the reply's request was written, not from when
  the reply was read (client.py): replies that answer questions older than ``command_timeout`` are stale however
  steadily they arrive.

Why commands wait for the cycle (``submit_command``) by default, as a ros2_control read/update/write loop does: the
controller solves on the state of cycle k and its command then holds over exactly [t_(k+1), t_(k+2)], one period
late and always the same, which is how the model was trained (a command held over one period) and what the
controller can predict. Applied on arrival (``apply_command``) the delay is whatever the solve took (15-40 ms on a
loaded machine): shorter, but jittery and unmodelled.
"""

from __future__ import annotations

import enum
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

from reach_nnmpc.arm import JointSpec
from reach_nnmpc.driver.arm_state import ArmState
from reach_nnmpc.driver.client import ArmClient


class SafeAction(enum.Enum):
    """What the driver does when commands stop (docs/design.md §Safe actions: position hold by default)."""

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
    commands_clamped: int = 0  # applied, but at least one joint limited to its current limit
    stale_commands_dropped: int = 0  # pending for longer than command_timeout when the cycle came
    watchdog_trips: int = 0  # safe actions for a missing command stream
    stale_state_trips: int = 0  # safe actions for a joint that stopped answering
    gripper_commands: int = 0  # jaw position setpoints sent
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
        health_every: int = 20,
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
        if reply_timeout < 0 or health_every < 1:
            raise ValueError("reply_timeout must be >= 0 and health_every >= 1")
        self.reply_timeout = reply_timeout
        self.health_every = health_every  # cycles between temperature/voltage requests (one device each time)
        self.counters = DriverCounters()
        self._last_fresh: dict[str, float] = {}  # controlled joint -> time of its last complete reply
        self._state_stale = False
        self._last_command_time: float | None = None
        self._pending: tuple[list[float], float] | None = None
        self._safe = True  # nothing commanded yet: the arm is in whatever mode it was left in
        self.accepting = True  # False while driver_node is not active: every command is refused ("inactive")

    @property
    def state_stale(self) -> bool:
        """True while some controlled joint has not answered for ``command_timeout``: commands are refused."""
        return self._state_stale

    @property
    def in_safe_state(self) -> bool:
        """True when no effort command is in force (never commanded, or after the safe action)."""
        return self._safe

    def refuse_commands(self) -> None:
        """From now on every command is refused (and one waiting for the next cycle is dropped)."""
        self.accepting = False
        self._pending = None

    def submit_command(self, torques: Sequence[float], now: float) -> None:
        """Validate an effort command [N·m] and keep it for the next cycle (a newer one replaces it)."""
        self._pending = (self._validate(torques), now)

    def apply_command(self, torques: Sequence[float], now: float) -> list[float]:
        """Validate and send one effort command [N·m] now; returns the torques actually applied (after clamping)."""
        return self._send(self._validate(torques), now)

    def _validate(self, torques: Sequence[float]) -> list[float]:
        if not self.accepting:
            self.counters.reject("inactive")
            raise CommandRejectedError("inactive", "the driver is not active: commands are refused")
        if self._state_stale:
            self.counters.reject("stale_state")
            raise CommandRejectedError("stale_state", "a controlled joint is not answering: commands are refused")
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
        if any(abs(ma) >= j.current_limit_ma for j, ma in zip(self.controlled, sent_ma, strict=True)):
            self.counters.commands_clamped += 1
        self._last_command_time = received
        self._safe = False
        self.counters.commands_applied += 1
        return [j.current_ma_to_torque(ma) for j, ma in zip(self.controlled, sent_ma, strict=True)]

    def cycle(self, now: float, health: str | bool | None = True) -> CycleResult:
        """Send the pending command (if still fresh), poll the state once, enforce the command watchdog.

        ``health``: True follows the schedule (one device's temperature and voltage every ``health_every``
        cycles); a joint name or None overrides it for this cycle (replay of a recording).
        """
        self.counters.cycles += 1
        applied = None
        if self._pending is not None:
            values, received = self._pending
            self._pending = None
            if self._state_stale:
                self.counters.reject("stale_state")
            elif now - received <= self.command_timeout:
                applied = self._send(values, received)
            else:
                self.counters.stale_commands_dropped += 1
        if health is True:
            names = self.client.names
            index = self.counters.cycles - 1  # 0 on the first cycle: the first device is asked at once
            health = names[(index // self.health_every) % len(names)] if index % self.health_every == 0 else None
        state = self.client.poll_state(timeout=self.reply_timeout, health=health or None)
        if state is None:
            self.counters.missed_cycles += 1
        else:
            self.counters.states_published += 1
            if not all(state.fresh):
                self.counters.partial_cycles += 1
        took_action = False
        if self._update_state_staleness(state, now) and not self._safe:
            self.take_safe_action()
            self.counters.stale_state_trips += 1
            took_action = True
        stale = self._last_command_time is None or now - self._last_command_time > self.command_timeout
        if stale and not self._safe and self._last_command_time is not None:
            self.take_safe_action()
            self.counters.watchdog_trips += 1
            took_action = True
        return CycleResult(state=state, safe_action_taken=took_action, applied=applied)

    def state_age(self, state: ArmState, wall_now: float | None = None) -> float:
        """Seconds since the oldest request the controlled joints' values answer (NaN: one never answered)."""
        return (time.time() if wall_now is None else wall_now) - state.stamp_of(self.names)

    def _update_state_staleness(self, state: ArmState | None, now: float) -> bool:
        """Track when each controlled joint's freshest values were asked for; True when the state has just become
        stale."""
        if state is not None:
            wall = time.time()
            index = {name: i for i, name in enumerate(state.names)}
            for name in self.names:
                i = index.get(name)
                if i is None or not state.fresh[i]:
                    continue
                sent = state.sent_at[i] if state.sent_at else wall
                age = wall - sent if math.isfinite(sent) else 0.0
                self._last_fresh[name] = max(self._last_fresh.get(name, -math.inf), now - max(0.0, age))
        for name in self.names:
            self._last_fresh.setdefault(name, now)  # the grace period starts with the first cycle
        stale = any(now - t > self.command_timeout for t in self._last_fresh.values())
        became_stale = stale and not self._state_stale
        self._state_stale = stale
        return became_stale

    def command_gripper(self, opening_m: float, jaws: JointSpec) -> float:
        """Open the jaws to ``opening_m`` [m] in position mode (the jaws' own loop, within the current limit set by
        :meth:`limit_gripper_current`); returns the setpoint sent. Outside the jaws' range, NaN or while not
        accepting: CommandRejectedError, nothing sent."""
        if not self.accepting:
            self.counters.reject("inactive")
            raise CommandRejectedError("inactive", "the driver is not active: commands are refused")
        low, high = jaws.position_min / 1000.0, jaws.position_max / 1000.0  # the jaws' limits are in mm
        if not (math.isfinite(opening_m) and low <= opening_m <= high):
            self.counters.reject("gripper_out_of_range")
            raise CommandRejectedError("gripper_out_of_range",
                                       f"jaw opening {opening_m!r} m outside [{low:g}, {high:g}] m")
        self.client.set_position(jaws.name, opening_m)
        self.counters.gripper_commands += 1
        return opening_m

    def limit_gripper_current(self, jaws: JointSpec) -> None:
        """The jaws' current limits to ±their configured limit, so a grip squeezes no harder than that."""
        self.client.set_current_limits(jaws.name, jaws.current_limit_ma, -jaws.current_limit_ma)

    def take_safe_action(self) -> None:
        if self.safe_action is SafeAction.HOLD:
            self.client.hold_position(self.names)
        elif self.safe_action is SafeAction.DISABLE:
            self.client.disable()
        else:
            self.client.send_torques(self.names, [0.0] * len(self.names))
        self._safe = True
