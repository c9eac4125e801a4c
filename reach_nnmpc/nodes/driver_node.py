"""driver_node: the Reach Alpha 5 on a serial port, as ROS topics.

Parameters (defaults: reach_nnmpc.interfaces.DRIVER_PARAMETERS = config/driver.yaml)
  port, baud            the serial device (or a pyserial URL such as replay://BAG) and its baud rate
  rate_hz               state requests per second; one cycle = send the pending command, poll every joint
  joints, publish_jaws  the controlled joints in effort-command order; whether the jaws (axis_a) are reported
  command_timeout       s without an effort command → safe_action; also the oldest a state may be (beyond it:
                        safe action, commands refused)
  max_state_age         s; /diagnostics WARN when a state is older (ERROR beyond command_timeout)
  command_sync          cycle (send at the next cycle: a fixed one-period delay) | immediate (send on arrival)
  safe_action           hold | disable | zero_current
  reply_timeout         s to wait for the replies of one cycle
  capture_serial        publish the raw bytes (for replay)
  diagnostics_period    s between /diagnostics
  kt, gear_ratio, efficiency, current_limit_ma   per-joint lists in `joints` order (empty = datasheet values)

Topics (names: reach_nnmpc.interfaces)
  pub  /joint_states                 sensor_msgs/JointState (reliable, 10)
  pub  ~/applied_effort              std_msgs/Float64MultiArray (N·m sent)
  pub  /diagnostics                  diagnostic_msgs/DiagnosticArray (every diagnostics_period)
  pub  ~/serial/rx, ~/serial/tx      std_msgs/UInt8MultiArray (capture_serial)
  sub  effort_controller/commands    std_msgs/Float64MultiArray (N·m, reliable)

Everything that computes lives in reach_nnmpc.driver (no ROS); this file only wires it to topics.
"""

from __future__ import annotations

import contextlib
import math
import sys
import time
from collections.abc import Sequence
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, UInt8MultiArray

from reach_nnmpc.arm import JointSpec, joint_by_name, with_overrides
from reach_nnmpc.driver.client import ArmClient, ArmState
from reach_nnmpc.driver.driver_loop import CommandRejectedError, DriverLoop, SafeAction
from reach_nnmpc.driver.link import SerialLink
from reach_nnmpc.interfaces import (
    APPLIED_EFFORT,
    DIAGNOSTICS,
    DRIVER_NODE,
    DRIVER_PARAMETERS,
    DRIVER_STATUS_NAME,
    EFFORT_COMMANDS,
    JOINT_STATES,
    SERIAL_RX,
    SERIAL_TX,
)
from reach_nnmpc.nodes.params import ParameterError, declare_and_get
from reach_nnmpc.nodes.runner import run_node

JOINT_CONSTANTS = ("kt", "gear_ratio", "efficiency", "current_limit_ma")  # per-joint overrides of arm.JointSpec


def controlled_joint_specs(names: Sequence[str], overrides: dict[str, Sequence[float]]) -> list[JointSpec]:
    """The controlled joints with per-joint constants from parameters (an empty list keeps the defaults)."""
    specs = []
    for index, name in enumerate(names):
        try:
            spec = joint_by_name(name)
        except KeyError as exc:
            raise ParameterError(str(exc)) from None
        if spec.prismatic:
            raise ParameterError(f"joint {name!r} is the jaws; only rotary joints take effort commands")
        changes: dict[str, float] = {}
        for key, values in overrides.items():
            if len(values) == 0:
                continue
            if len(values) != len(names):
                raise ParameterError(f"parameter {key!r} has {len(values)} values for {len(names)} joints")
            changes[key] = float(values[index])
        try:
            specs.append(with_overrides(spec, **changes))
        except ValueError as exc:
            raise ParameterError(str(exc)) from None
    return specs


class DriverNode(Node):
    def __init__(self, **node_options: Any) -> None:
        super().__init__(DRIVER_NODE, **node_options)
        p = declare_and_get(self, DRIVER_PARAMETERS)
        if not p["rate_hz"] > 0:
            raise ParameterError(f"rate_hz must be positive, got {p['rate_hz']}")
        if not 0 < p["max_state_age"] <= p["command_timeout"]:
            raise ParameterError(f"max_state_age must be in (0, command_timeout = {p['command_timeout']}], got "
                                 f"{p['max_state_age']}")
        self.controlled = controlled_joint_specs(p["joints"], {k: p[k] for k in JOINT_CONSTANTS})
        reported: list[JointSpec] = list(self.controlled)
        if p["publish_jaws"]:
            reported.append(joint_by_name("axis_a"))
        try:
            safe_action = SafeAction.parse(p["safe_action"])
        except ValueError as exc:
            raise ParameterError(str(exc)) from None
        if p["command_sync"] not in ("cycle", "immediate"):
            raise ParameterError(f"command_sync must be 'cycle' or 'immediate', got {p['command_sync']!r}")
        self.command_sync = p["command_sync"]

        self.state_pub = self.create_publisher(JointState, JOINT_STATES, 10)
        self.applied_pub = self.create_publisher(Float64MultiArray, APPLIED_EFFORT, 10)
        self.diag_pub = self.create_publisher(DiagnosticArray, DIAGNOSTICS, 10)
        self.rx_pub = self.tx_pub = None
        if p["capture_serial"]:
            self.rx_pub = self.create_publisher(UInt8MultiArray, SERIAL_RX, 100)
            self.tx_pub = self.create_publisher(UInt8MultiArray, SERIAL_TX, 100)

        if not p["diagnostics_period"] > 0:
            raise ParameterError(f"diagnostics_period must be positive, got {p['diagnostics_period']}")
        try:
            self.link = SerialLink(p["port"], baud=p["baud"], on_rx=self._capture_rx, on_tx=self._capture_tx)
            # replies to requests older than this are given up (a dead joint): twice the oldest usable state
            self.client = ArmClient(self.link, joints=reported, max_state_age=p["max_state_age"],
                                    max_reply_age=max(1.0, 2 * p["command_timeout"]))
            self.loop = DriverLoop(
                self.client,
                self.controlled,
                command_timeout=p["command_timeout"],
                safe_action=safe_action,
                reply_timeout=min(p["reply_timeout"], 0.9 / p["rate_hz"]),
                health_every=max(1, round(p["rate_hz"])),  # one device's temperature and voltage per second
            )
        except ValueError as exc:  # baud, timeouts, repeated joints: the parameters' fault, said as such
            raise ParameterError(str(exc)) from None
        self.port = p["port"]
        self.rate_hz = p["rate_hz"]
        self.max_state_age = p["max_state_age"]
        self._ages: list[float] = []  # ages of the states published since the last diagnostics
        self._reported_open_error: str | None = None
        self._last_state: ArmState | None = None
        self._partial_at_last_diagnostics = 0
        self._rate_window: list[float] = []
        try:
            self.link.open_or_retry()
        except ValueError as exc:  # a URL scheme pyserial does not know: the parameter is wrong, retrying is useless
            raise ParameterError(f"port {p['port']!r}: {exc}") from None
        self._report_open_error()

        self.create_subscription(Float64MultiArray, EFFORT_COMMANDS, self._on_command, 10)
        self.create_timer(1.0 / p["rate_hz"], self._on_cycle)
        self.create_timer(p["diagnostics_period"], self._publish_diagnostics)
        self.get_logger().info(
            f"driving {[j.name for j in self.controlled]} on {p['port']} at {p['rate_hz']} Hz, "
            f"safe action '{safe_action.value}' after {p['command_timeout']} s without commands"
        )

    # --- topics ------------------------------------------------------------------------------------------------

    def _report_open_error(self) -> None:
        """Log why the port cannot be opened once per reason (retries go on every reconnect interval)."""
        reason = self.link.open_error
        if reason != self._reported_open_error:
            self._reported_open_error = reason
            if reason is not None:
                self.get_logger().error(f"cannot open {self.port}: {reason}; retrying every "
                                        f"{self.link.reconnect_interval} s")

    def _on_cycle(self) -> None:
        self._report_open_error()
        try:
            result = self.loop.cycle(time.monotonic())
        except OSError as exc:  # link down while sending: the command is lost, the watchdog takes over
            self.get_logger().error(f"effort command not sent: {exc}", throttle_duration_sec=1.0)
            return
        if result.applied is not None:
            self._publish_applied(result.applied)
        if result.safe_action_taken:
            self.get_logger().warning(
                f"no effort command for {self.loop.command_timeout} s: safe action '{self.loop.safe_action.value}'"
            )
        if result.state is not None:
            if not all(math.isfinite(v) for v in result.state.position):
                return  # a joint that never answered: publish nothing rather than NaN (diagnostics say which)
            self._last_state = result.state
            self._rate_window.append(time.monotonic())
            # Stamped with the request the oldest controlled value answers: a late reply is an old state
            stamp = result.state.stamp_of(self.loop.names)
            self._ages.append(time.time() - stamp)
            self.state_pub.publish(self._joint_state_msg(result.state, stamp))

    def _on_command(self, msg: Float64MultiArray) -> None:
        try:
            if self.command_sync == "cycle":
                self.loop.submit_command(list(msg.data), time.monotonic())
                return
            applied = self.loop.apply_command(list(msg.data), time.monotonic())
        except CommandRejectedError as exc:
            self.get_logger().warning(f"effort command rejected ({exc.reason}): {exc}", throttle_duration_sec=1.0)
            return
        except OSError as exc:  # link down: the command is lost, the watchdog takes over once the link is back
            self.get_logger().error(f"effort command not sent: {exc}", throttle_duration_sec=1.0)
            return
        self._publish_applied(applied)

    def _publish_applied(self, applied: list[float]) -> None:
        if self.loop.counters.commands_applied == 1:
            self.get_logger().info(f"first effort command applied: {applied} N·m")
        self.applied_pub.publish(Float64MultiArray(data=applied))

    def _joint_state_msg(self, state: ArmState, stamp: float) -> JointState:
        msg = JointState()
        sec = int(stamp)
        msg.header.stamp.sec = sec
        msg.header.stamp.nanosec = min(int((stamp - sec) * 1e9), 999_999_999)
        msg.name = list(state.names)
        msg.position = [float(v) for v in state.position]
        msg.velocity = [float(v) for v in state.velocity]
        msg.effort = [float(v) for v in state.effort]
        return msg

    def _capture_rx(self, data: bytes) -> None:
        if self.rx_pub is not None:
            self.rx_pub.publish(UInt8MultiArray(data=list(data)))

    def _capture_tx(self, data: bytes) -> None:
        if self.tx_pub is not None:
            self.tx_pub.publish(UInt8MultiArray(data=list(data)))

    def _publish_diagnostics(self) -> None:
        now = time.monotonic()
        self._rate_window = [t for t in self._rate_window if now - t <= 5.0]
        rate = len(self._rate_window) / 5.0
        counters = self.loop.counters
        partial = counters.partial_cycles - self._partial_at_last_diagnostics
        self._partial_at_last_diagnostics = counters.partial_cycles
        joints: dict[str, str] = {}
        faults = []
        for name in self.client.names:
            flags = self.client.status_flags(name)
            temperature, voltage = self.client.health(name)
            joints[f"{name}_status"] = "none reported" if not flags else ",".join(flags)
            joints[f"{name}_temperature_c"] = "unknown" if temperature is None else f"{temperature:.1f}"
            joints[f"{name}_voltage_v"] = "unknown" if voltage is None else f"{voltage:.2f}"
            if flags:
                faults.append(f"{name}: {','.join(flags)}")
        ages, self._ages = self._ages, []
        age = max(ages) if ages else math.nan
        level, message = DiagnosticStatus.OK, "ok"
        if not self.link.connected:
            reason = self.link.open_error
            level, message = DiagnosticStatus.ERROR, f"serial link down ({self.port})" + (f": {reason}" if reason
                                                                                            else "")
        elif age > self.loop.command_timeout:
            level, message = DiagnosticStatus.ERROR, (
                f"states {age:.3f} s old (beyond command_timeout {self.loop.command_timeout} s): commands refused")
        elif self.loop.state_stale:
            level, message = DiagnosticStatus.ERROR, "a controlled joint is not answering: commands refused"
        elif faults:
            level, message = DiagnosticStatus.ERROR, "hardware fault: " + "; ".join(faults)
        elif age > self.max_state_age:
            level, message = DiagnosticStatus.WARN, f"states {age:.3f} s old (max_state_age {self.max_state_age} s)"
        elif rate < 0.8 * self.rate_hz:
            level, message = DiagnosticStatus.WARN, f"state rate {rate:.1f} Hz below {self.rate_hz} Hz"
        elif partial:
            level, message = DiagnosticStatus.WARN, f"{partial} cycles with missing replies"
        values = {
            "port": self.port,
            "command_timeout": str(self.loop.command_timeout),
            "command_sync": self.command_sync,
            "safe_action": self.loop.safe_action.value,
            "reply_timeout": str(self.loop.reply_timeout),
            **{f"{j.name}_torque_per_amp": f"{j.torque_per_amp:.6g}" for j in self.controlled},
            **{f"{j.name}_current_limit_ma": f"{j.current_limit_ma:.6g}" for j in self.controlled},
            "link_up": str(self.link.connected),
            "link_error": self.link.open_error or "",
            "state_rate_hz": f"{rate:.2f}",
            "state_age_s": "none published" if not ages else f"{age:.4f}",  # the oldest since the last report
            "state_age_median_s": "none published" if not ages else f"{sorted(ages)[len(ages) // 2]:.4f}",
            "max_state_age": str(self.max_state_age),
            "cycles": str(counters.cycles),
            "states_published": str(counters.states_published),
            "missed_cycles": str(counters.missed_cycles),
            "partial_cycles": str(counters.partial_cycles),
            "commands_applied": str(counters.commands_applied),
            "commands_clamped": str(counters.commands_clamped),
            "stale_commands_dropped": str(counters.stale_commands_dropped),
            "watchdog_trips": str(counters.watchdog_trips),
            "stale_state_trips": str(counters.stale_state_trips),
            **{f"rejected_{k}": str(v) for k, v in counters.rejected.items()},
            **{k: str(v) for k, v in self.client.stats.items()},
            **joints,
        }
        status = DiagnosticStatus(
            level=level,
            name=DRIVER_STATUS_NAME,
            message=message,
            hardware_id=self.port,
            values=[KeyValue(key=k, value=v) for k, v in values.items()],
        )
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.get_clock().now().to_msg()
        self.diag_pub.publish(array)

    def destroy_node(self) -> None:
        # Stopping the driver must not leave the arm in current mode at the last setpoint: the arm has no command
        # timeout of its own (bpl-protocol.md), so a shut-down driver leaves it holding instead.
        if not self.loop.in_safe_state:
            with contextlib.suppress(OSError):
                self.loop.take_safe_action()
                self.get_logger().info(f"shutting down: safe action '{self.loop.safe_action.value}' sent")
        self.link.close()
        super().destroy_node()


def main(argv: Sequence[str] | None = None) -> int:
    return run_node(DRIVER_NODE, DriverNode, argv)


if __name__ == "__main__":
    sys.exit(main())
