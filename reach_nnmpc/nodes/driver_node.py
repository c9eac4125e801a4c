"""driver_node: the Reach Alpha 5 on a serial port, as ROS topics.

Parameters (defaults: reach_nnmpc.interfaces.DRIVER_PARAMETERS = config/driver.yaml)
  port, baud            the serial device (or a pyserial URL such as replay://BAG) and its baud rate
  rate_hz               state requests per second; one cycle = send the pending command, poll every joint
  joints, publish_jaws  the controlled joints in effort-command order; whether the jaws (axis_a) are reported
  command_timeout       s without an effort command → safe_action; also the oldest a state may be (beyond it:
                        safe action, commands refused)
  max_state_age         s; /diagnostics WARN when a state is older (ERROR beyond command_timeout)
  command_sync          immediate (default: send on arrival, in the same cycle; a second command within one
                        cycle waits for the next) | cycle (send at the next cycle: a fixed one-period delay)
  safe_action           hold | disable | zero_current
  reply_timeout         s to wait for the replies of one cycle
  capture_serial        publish the raw bytes (for replay)
  diagnostics_period    s between /diagnostics
  autostart             configure and activate at start (see Lifecycle)
  kt, gear_ratio, efficiency, current_limit_ma   per-joint lists in `joints` order (empty = datasheet values)

Topics (names: reach_nnmpc.interfaces)
  pub  /joint_states                 sensor_msgs/JointState (reliable, 10)
  pub  ~/applied_effort              std_msgs/Float64MultiArray (N·m sent)
  pub  /diagnostics                  diagnostic_msgs/DiagnosticArray (every diagnostics_period)
  pub  ~/serial/rx, ~/serial/tx      std_msgs/UInt8MultiArray (capture_serial)
  sub  effort_controller/commands    std_msgs/Float64MultiArray (N·m, reliable)
  sub  ~/gripper                     std_msgs/Float64: jaw opening [m], 0–0.015 → axis_a in position mode, its
                                     current limited to current_limit_ma of axis_a (with publish_jaws)

Lifecycle (a managed node: ~/change_state, ~/get_state)
  configure   opens the port (a reason logged and in /diagnostics when it cannot) and reads the arm's info
              (serial numbers, firmware: /diagnostics); states are polled and published from here on
  activate    commands the modes: the controlled joints hold (VELOCITY 0) until the first effort command, the
              jaws get their current limit; effort and gripper commands are accepted
  deactivate  the safe action; commands refused
  cleanup     closes the port; shutdown: the safe action if due, then the port closed
  autostart   true (default): configure and activate at start, and retry configure every second while the port
              cannot be opened, so `ros2 run` drives as before; false: wait for a lifecycle manager

Everything that computes lives in reach_nnmpc.driver (no ROS); this file only wires it to topics.
"""

from __future__ import annotations

import contextlib
import math
import sys
import time
from collections.abc import Sequence
from typing import Any

import serial
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Float64MultiArray, UInt8MultiArray

from reach_nnmpc.arm import JointSpec, joint_by_name, with_overrides
from reach_nnmpc.driver.arm_state import ArmState
from reach_nnmpc.driver.client import ArmClient
from reach_nnmpc.driver.driver_loop import CommandRejectedError, DriverLoop, SafeAction
from reach_nnmpc.driver.link import SerialLink
from reach_nnmpc.interfaces import (
    APPLIED_EFFORT,
    DIAGNOSTICS,
    DRIVER_NODE,
    DRIVER_PARAMETERS,
    EFFORT_COMMANDS,
    GRIPPER,
    JOINT_STATES,
    SERIAL_RX,
    SERIAL_TX,
)
from reach_nnmpc.nodes.driver_status import driver_status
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


class DriverNode(LifecycleNode):
    def __init__(self, **node_options: Any) -> None:
        super().__init__(DRIVER_NODE, **node_options)
        p = declare_and_get(self, DRIVER_PARAMETERS)
        if not p["rate_hz"] > 0:
            raise ParameterError(f"rate_hz must be positive, got {p['rate_hz']}")
        if not 0 < p["max_state_age"] <= p["command_timeout"]:
            raise ParameterError(f"max_state_age must be in (0, command_timeout = {p['command_timeout']}], got "
                                 f"{p['max_state_age']}")
        if not p["diagnostics_period"] > 0:
            raise ParameterError(f"diagnostics_period must be positive, got {p['diagnostics_period']}")
        self.controlled = controlled_joint_specs(p["joints"], {k: p[k] for k in JOINT_CONSTANTS})
        reported: list[JointSpec] = list(self.controlled)
        self.jaws: JointSpec | None = joint_by_name("axis_a") if p["publish_jaws"] else None
        if self.jaws is not None:
            reported.append(self.jaws)
        try:
            safe_action = SafeAction.parse(p["safe_action"])
        except ValueError as exc:
            raise ParameterError(str(exc)) from None
        if p["command_sync"] not in ("cycle", "immediate"):
            raise ParameterError(f"command_sync must be 'cycle' or 'immediate', got {p['command_sync']!r}")
        self.command_sync = p["command_sync"]
        # immediate mode writes at most one effort command per cycle: a later one in the same cycle waits for the
        # next cycle's start (the newest wins), so a publisher faster than rate_hz cannot flood the serial line
        self._sent_in_cycle = False
        try:  # a URL scheme pyserial does not know is the parameter's fault: retrying would never help
            serial.serial_for_url(p["port"], do_not_open=True)
        except ValueError as exc:
            raise ParameterError(f"port {p['port']!r}: {exc}") from None

        self.state_pub = self.create_publisher(JointState, JOINT_STATES, 10)
        self.applied_pub = self.create_publisher(Float64MultiArray, APPLIED_EFFORT, 10)
        self.diag_pub = self.create_publisher(DiagnosticArray, DIAGNOSTICS, 10)
        self.rx_pub = self.tx_pub = None
        if p["capture_serial"]:
            self.rx_pub = self.create_publisher(UInt8MultiArray, SERIAL_RX, 100)
            self.tx_pub = self.create_publisher(UInt8MultiArray, SERIAL_TX, 100)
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
        self.loop.refuse_commands()  # until activated
        self.port = p["port"]
        self.rate_hz = p["rate_hz"]
        self.max_state_age = p["max_state_age"]
        self.lifecycle = "unconfigured"
        self.device_info: dict[str, str] = {}  # what configure read from the arm, for /diagnostics
        self.ages: list[float] = []  # ages of the states published since the last diagnostics
        self.rate_window: list[float] = []
        self.partial_at_last_diagnostics = 0
        self._reported_open_error: str | None = None
        self._cycle_timer: Any = None

        self.create_subscription(Float64MultiArray, EFFORT_COMMANDS, self._on_command, 10)
        if self.jaws is not None:
            self.create_subscription(Float64, GRIPPER, self._on_gripper, 10)
        self.create_timer(p["diagnostics_period"], self._publish_diagnostics)
        self.get_logger().info(
            f"driving {[j.name for j in self.controlled]} on {p['port']} at {p['rate_hz']} Hz, "
            f"safe action '{safe_action.value}' after {p['command_timeout']} s without commands"
        )
        self._autostart_timer: Any = None
        if p["autostart"]:
            self._autostart_step()
            if self.lifecycle != "active":  # the port is not there yet: keep trying, as the link does later
                self._autostart_timer = self.create_timer(self.link.reconnect_interval, self._autostart_step)

    # --- lifecycle ---------------------------------------------------------------------------------------------

    def _autostart_step(self) -> None:
        if self.lifecycle == "unconfigured":
            self.trigger_configure()
        if self.lifecycle == "inactive":
            self.trigger_activate()
        if self.lifecycle != "unconfigured" and self._autostart_timer is not None:
            self._autostart_timer.cancel()
            self.destroy_timer(self._autostart_timer)
            self._autostart_timer = None

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        if not self.link.open_or_retry():
            self._report_open_error()
            return TransitionCallbackReturn.FAILURE
        self._report_open_error()
        try:
            info = self.client.info(timeout=0.5)
        except OSError as exc:
            self.get_logger().error(f"configure: the arm's info could not be read: {exc}")
            self.link.close()
            return TransitionCallbackReturn.FAILURE
        answered = [d for d in info.devices if d.serial_number is not None or d.software_version is not None]
        self.device_info = {}
        for device in info.devices:
            version = "no reply" if device.software_version is None else ".".join(map(str, device.software_version))
            self.device_info[f"{device.name}_serial_number"] = str(device.serial_number or "no reply")
            self.device_info[f"{device.name}_firmware"] = version
        self.get_logger().info(f"configured on {self.port}: {len(answered)} of {len(info.devices)} devices "
                               f"answered the info request")
        self._cycle_timer = self.create_timer(1.0 / self.rate_hz, self._on_cycle)
        self.lifecycle = "inactive"
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        try:  # the modes: hold (VELOCITY 0) until the first effort command switches a joint to current
            self.client.hold_position(self.loop.names)
            if self.jaws is not None:
                self.loop.limit_gripper_current(self.jaws)
        except OSError as exc:
            self.get_logger().error(f"activate: the modes could not be commanded: {exc}")
            return TransitionCallbackReturn.FAILURE
        self.loop.accepting = True
        self.lifecycle = "active"
        self.get_logger().info("active: effort and gripper commands accepted")
        return super().on_activate(state)

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.loop.refuse_commands()
        self._safe_action("deactivated")
        self.lifecycle = "inactive"
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._stop_cycling()
        self.link.close()
        self.lifecycle = "unconfigured"
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.loop.refuse_commands()
        if not self.loop.in_safe_state:
            self._safe_action("shutting down")
        self._stop_cycling()
        self.link.close()
        self.lifecycle = "finalized"
        return TransitionCallbackReturn.SUCCESS

    def _stop_cycling(self) -> None:
        if self._cycle_timer is not None:
            self._cycle_timer.cancel()
            self.destroy_timer(self._cycle_timer)
            self._cycle_timer = None

    def _safe_action(self, why: str) -> None:
        try:
            self.loop.take_safe_action()
            self.get_logger().info(f"{why}: safe action '{self.loop.safe_action.value}' sent")
        except OSError as exc:
            self.get_logger().error(f"{why}: safe action not sent: {exc}")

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
        self._sent_in_cycle = False
        try:
            result = self.loop.cycle(time.monotonic())
        except OSError as exc:  # link down while sending: the command is lost, the watchdog takes over
            self.get_logger().error(f"effort command not sent: {exc}", throttle_duration_sec=1.0)
            return
        if result.applied is not None:
            self._sent_in_cycle = True
            self._publish_applied(result.applied)
        if result.safe_action_taken:
            self.get_logger().warning(
                f"no effort command for {self.loop.command_timeout} s: safe action '{self.loop.safe_action.value}'"
            )
        if result.state is not None:
            if not all(math.isfinite(v) for v in result.state.position):
                return  # a joint that never answered: publish nothing rather than NaN (diagnostics say which)
            self.rate_window.append(time.monotonic())
            # Stamped with the request the oldest controlled value answers: a late reply is an old state
            stamp = result.state.stamp_of(self.loop.names)
            self.ages.append(time.time() - stamp)
            self.state_pub.publish(self._joint_state_msg(result.state, stamp))

    def _on_command(self, msg: Float64MultiArray) -> None:
        try:
            if self.command_sync == "cycle" or self._sent_in_cycle:
                self.loop.submit_command(list(msg.data), time.monotonic())
                return
            applied = self.loop.apply_command(list(msg.data), time.monotonic())
            self._sent_in_cycle = True
        except CommandRejectedError as exc:
            self.get_logger().warning(f"effort command rejected ({exc.reason}): {exc}", throttle_duration_sec=1.0)
            return
        except OSError as exc:  # link down: the command is lost, the watchdog takes over once the link is back
            self.get_logger().error(f"effort command not sent: {exc}", throttle_duration_sec=1.0)
            return
        self._publish_applied(applied)

    def _on_gripper(self, msg: Float64) -> None:
        assert self.jaws is not None
        try:
            self.loop.command_gripper(float(msg.data), self.jaws)
        except CommandRejectedError as exc:
            self.get_logger().warning(f"gripper command rejected ({exc.reason}): {exc}", throttle_duration_sec=1.0)
        except OSError as exc:
            self.get_logger().error(f"gripper command not sent: {exc}", throttle_duration_sec=1.0)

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
        array = DiagnosticArray(status=[driver_status(self, self.lifecycle)])
        array.header.stamp = self.get_clock().now().to_msg()
        self.diag_pub.publish(array)

    def destroy_node(self) -> None:
        # Stopping the driver must not leave the arm in current mode at the last setpoint: the arm has no command
        # timeout of its own (docs/protocol.md), so a shut-down driver leaves it holding instead.
        self.loop.refuse_commands()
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
