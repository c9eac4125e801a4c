"""driver_node with the real rclpy against the emulator on a real pty (docs/design.md, testing tier 3)."""

from __future__ import annotations

import contextlib
import itertools
import math
import statistics
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

import pytest

rclpy = pytest.importorskip("rclpy")

from rclpy.node import Node  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402

from reach_nnmpc.arm import joint_by_name  # noqa: E402
from reach_nnmpc.driver.protocol import Mode, PacketID  # noqa: E402
from reach_nnmpc.nodes.driver_node import DriverNode  # noqa: E402
from reach_nnmpc.nodes.params import ParameterError  # noqa: E402
from reach_nnmpc.sim.emulator import ArmEmulator  # noqa: E402
from reach_nnmpc.sim.simple_plant import SimplePlant  # noqa: E402

from ros_harness import RosHarness, ros_session  # noqa: E402

pytestmark = pytest.mark.ros
CONTROLLED = ("axis_e", "axis_d", "axis_c", "axis_b")


@dataclass
class Harness:
    """driver_node on an emulator's pty and a probe node, spun together by one RosHarness."""

    ros: RosHarness
    emulator: ArmEmulator
    driver: DriverNode
    probe: Node
    states: list[tuple[float, JointState]] = field(default_factory=list)
    applied: list[list[float]] = field(default_factory=list)

    @property
    def executor(self) -> Any:
        return self.ros.executor

    def spin_for(self, seconds: float) -> None:
        self.ros.spin_for(seconds)

    def spin_until(self, condition: Callable[[], bool], timeout: float) -> bool:
        return self.ros.spin_until(condition, timeout)


def _start(context: Any, port: str, **parameters: Any) -> DriverNode:
    from rclpy.parameter import Parameter

    overrides = [Parameter("port", value=port), *(Parameter(k, value=v) for k, v in parameters.items())]
    return DriverNode(context=context, parameter_overrides=overrides)


@contextlib.contextmanager
def running_driver(emulator: ArmEmulator, **parameters: Any) -> Iterator[Harness]:
    """driver_node on ``emulator``'s pty and a probe node, in one executor; everything torn down after."""
    with ros_session() as ros:
        port = emulator.start()
        try:
            h = Harness(ros, emulator, ros.add(_start(ros.context, port, **parameters)), ros.node("driver_probe"))
            h.probe.create_subscription(JointState, "/joint_states", lambda m: h.states.append((time.monotonic(), m)),
                                        50)
            h.probe.create_subscription(
                Float64MultiArray, "/driver_node/applied_effort", lambda m: h.applied.append(list(m.data)), 50
            )
            yield h
        finally:
            ros.close()  # the driver first: its safe action on shutdown still reaches the emulator
            emulator.stop()


@pytest.fixture
def harness() -> Iterator[Harness]:
    with running_driver(ArmEmulator(SimplePlant()), command_timeout=0.3) as h:
        yield h


def test_joint_states_arrive_at_20_hz(harness: Harness) -> None:
    assert harness.spin_until(lambda: len(harness.states) >= 2, 5.0)  # discovery and the first cycles
    harness.states.clear()
    window = 4.0
    harness.spin_for(window)
    stamps = [t for t, _ in harness.states]
    expected = window * 20.0
    # rclpy timers skip the periods a stalled process missed, so stalls on a busy machine lower the count but not
    # the spacing of the states that do go out: the period is the median gap, the count only a lower bound.
    assert 0.7 * expected <= len(stamps) <= 1.1 * expected, f"{len(stamps)} states in {window} s"
    period = statistics.median(b - a for a, b in itertools.pairwise(stamps))
    assert period == pytest.approx(0.05, rel=0.10), f"{len(stamps)} states, median period {period * 1000:.1f} ms"
    names = list(harness.states[-1][1].name)
    assert names == [*CONTROLLED, "axis_a"]
    assert all(math.isfinite(v) for v in harness.states[-1][1].position)


def test_effort_command_becomes_clamped_current_packets(harness: Harness) -> None:
    pub = harness.probe.create_publisher(Float64MultiArray, "effort_controller/commands", 10)
    harness.spin_until(lambda: pub.get_subscription_count() > 0, 5.0)
    torques = [1.0, 2.0, -50.0, 0.3]  # axis_c far beyond its limit: must be clamped
    pub.publish(Float64MultiArray(data=torques))
    assert harness.spin_until(lambda: len(harness.applied) > 0, 3.0)
    assert harness.spin_until(lambda: len(harness.emulator.received(PacketID.CURRENT)) >= 4, 1.0)
    for name, torque in zip(CONTROLLED, torques, strict=True):
        spec = joint_by_name(name)
        packets = harness.emulator.received(PacketID.CURRENT, spec.device_id)
        assert packets, f"no CURRENT packet reached {name}"
        expected = torque / (spec.kt * spec.gear_ratio * spec.efficiency) * 1000.0
        expected = max(-spec.current_limit_ma, min(spec.current_limit_ma, expected))
        assert packets[-1].float() == pytest.approx(expected, rel=1e-5), name
        modes = harness.emulator.received(PacketID.MODE, spec.device_id)
        assert modes and modes[-1].data == bytes([Mode.CURRENT])
    clamped = joint_by_name("axis_c")
    assert harness.applied[0][2] == pytest.approx(-clamped.torque_limit, rel=1e-5)


def test_a_burst_of_commands_writes_at_most_one_per_cycle(harness: Harness) -> None:
    """command_sync: immediate (the default) sends a command on arrival, but a burst faster than the cycle does not
    reach the wire as a burst: within a cycle the first goes out, the newest of the rest at the next cycle's start."""
    assert harness.driver.command_sync == "immediate"
    pub = harness.probe.create_publisher(Float64MultiArray, "effort_controller/commands", 50)
    harness.spin_until(lambda: pub.get_subscription_count() > 0, 5.0)
    harness.spin_until(lambda: len(harness.states) >= 2, 5.0)
    e = joint_by_name("axis_e")
    before = len(harness.emulator.received(PacketID.CURRENT, e.device_id))
    burst = [[0.01 * k, 0.0, 0.0, 0.0] for k in range(1, 21)]
    for torques in burst:
        pub.publish(Float64MultiArray(data=torques))
    newest = e.torque_to_current_ma(burst[-1][0])
    assert harness.spin_until(
        lambda: any(p.float() == pytest.approx(newest, rel=1e-5)
                    for p in harness.emulator.received(PacketID.CURRENT, e.device_id)[before:]), 2.0)
    harness.spin_for(0.1)
    sent = harness.emulator.received(PacketID.CURRENT, e.device_id)[before:]
    # the burst spans at most a few cycles on a busy machine: far fewer writes than its 20 commands
    assert 1 <= len(sent) <= 6, [p.float() for p in sent]


@pytest.mark.parametrize("bad", [[1.0, float("nan"), 0.0, 0.0], [1.0, 2.0, 3.0], [float("inf")] * 4])
def test_nan_inf_and_wrong_length_commands_are_rejected(harness: Harness, bad: list[float]) -> None:
    pub = harness.probe.create_publisher(Float64MultiArray, "effort_controller/commands", 10)
    harness.spin_until(lambda: pub.get_subscription_count() > 0, 5.0)
    pub.publish(Float64MultiArray(data=bad))
    assert harness.spin_until(lambda: sum(harness.driver.loop.counters.rejected.values()) == 1, 3.0)
    harness.spin_for(0.2)  # a cycle or more: a wrongly accepted command would be sent by now
    assert harness.emulator.received(PacketID.CURRENT) == []
    assert harness.applied == []
    assert sum(harness.driver.loop.counters.rejected.values()) == 1


def test_stale_command_trips_the_watchdog_into_hold(harness: Harness) -> None:
    pub = harness.probe.create_publisher(Float64MultiArray, "effort_controller/commands", 10)
    harness.spin_until(lambda: pub.get_subscription_count() > 0, 5.0)
    pub.publish(Float64MultiArray(data=[0.5, 0.5, 0.5, 0.1]))
    assert harness.spin_until(lambda: len(harness.applied) == 1, 3.0)
    assert harness.driver.loop.counters.watchdog_trips == 0
    # No further command: after command_timeout (0.3 s) the driver holds every controlled joint (VELOCITY 0).
    assert harness.spin_until(lambda: harness.driver.loop.counters.watchdog_trips == 1, 2.0)
    for name in CONTROLLED:
        spec = joint_by_name(name)
        assert harness.spin_until(lambda d=spec.device_id: bool(harness.emulator.received(PacketID.VELOCITY, d)), 1.0)
        assert harness.emulator.received(PacketID.VELOCITY, spec.device_id)[-1].float() == 0.0, name
    harness.spin_for(0.5)
    assert harness.driver.loop.counters.watchdog_trips == 1  # once per lapse, not every cycle


def test_malformed_parameters_are_clear_errors(ros: RosHarness) -> None:
    with pytest.raises(ParameterError, match="rate_hz"):
        _start(ros.context, "/dev/null", rate_hz="fast")
    with pytest.raises(ParameterError, match="current_limit_ma"):
        _start(ros.context, "/dev/null", current_limit_ma=[100.0, 100.0])
    with pytest.raises(ParameterError, match="safe_action"):
        _start(ros.context, "/dev/null", safe_action="panic")
    with pytest.raises(ParameterError, match="unknown joint"):
        _start(ros.context, "/dev/null", joints=["axis_e", "elbow"])
    with pytest.raises(ParameterError, match="command_timeout"):
        _start(ros.context, "/dev/null", command_timeout=0.0)
    with pytest.raises(ParameterError, match="baud"):
        _start(ros.context, "/dev/null", baud=0)
    with pytest.raises(ParameterError, match="unique"):
        _start(ros.context, "/dev/null", joints=["axis_e", "axis_e"])
    with pytest.raises(ParameterError, match="ceiling"):
        _start(ros.context, "/dev/null", current_limit_ma=[450.0, 450.0, 45000.0, 85.0])
    with pytest.raises(ParameterError, match="command_sync"):
        _start(ros.context, "/dev/null", command_sync="later")


def _diagnostics(harness: Harness) -> list[Any]:
    from diagnostic_msgs.msg import DiagnosticArray

    received: list[Any] = []
    harness.probe.create_subscription(DiagnosticArray, "/diagnostics", lambda m: received.extend(m.status), 10)
    return received


def test_shutdown_leaves_the_arm_holding_not_in_current_mode(harness: Harness) -> None:
    pub = harness.probe.create_publisher(Float64MultiArray, "effort_controller/commands", 10)
    harness.spin_until(lambda: pub.get_subscription_count() > 0, 5.0)
    pub.publish(Float64MultiArray(data=[0.5, 0.5, 0.5, 0.1]))
    assert harness.spin_until(lambda: len(harness.applied) == 1, 3.0)
    before = len(harness.emulator.received(PacketID.VELOCITY))
    harness.executor.remove_node(harness.driver)
    harness.driver.destroy_node()  # what SIGINT / ros2 launch shutdown does
    harness.spin_until(lambda: len(harness.emulator.received(PacketID.VELOCITY)) >= before + 4, 2.0)
    for name in CONTROLLED:
        velocity = harness.emulator.received(PacketID.VELOCITY, joint_by_name(name).device_id)
        assert velocity and velocity[-1].float() == 0.0, name


def test_a_joint_that_stops_answering_refuses_commands_and_reports_error() -> None:
    dead_shoulder = ArmEmulator(SimplePlant(), device_ids=(0x01, 0x02, 0x03, 0x05))  # 0x04 never answers
    with running_driver(dead_shoulder, command_timeout=0.3, diagnostics_period=0.5) as h:
        statuses = _diagnostics(h)
        pub = h.probe.create_publisher(Float64MultiArray, "effort_controller/commands", 10)
        assert h.spin_until(lambda: h.driver.loop.state_stale, 3.0)
        pub.publish(Float64MultiArray(data=[0.5, 0.5, 0.5, 0.1]))
        assert h.spin_until(lambda: h.driver.loop.counters.rejected.get("stale_state", 0) >= 1, 3.0)
        h.spin_until(lambda: any(s.level in (2, b"\x02") for s in statuses), 3.0)
        assert dead_shoulder.received(PacketID.CURRENT) == []
        assert h.states == []  # never NaN on /joint_states: nothing is published for a joint never read
        errors = [s for s in statuses if s.name == "reach_nnmpc/driver" and s.level in (2, b"\x02")]
        assert errors and "not answering" in errors[-1].message


def test_hardware_fault_flags_reach_diagnostics(harness: Harness) -> None:
    statuses = _diagnostics(harness)
    harness.emulator.set_hardware_status(0x04, bytes([0x20, 0x00, 0x00, 0x00]))  # A: over-temperature

    def fault_reported() -> bool:
        return any(s.level in (2, b"\x02") and "axis_d" in s.message for s in statuses)

    assert harness.spin_until(fault_reported, 4.0), [s.message for s in statuses]
    values = {kv.key: kv.value for kv in statuses[-1].values}
    assert "temperature" in values["axis_d_status"]
    assert values["axis_e_temperature_c"] != "unknown"  # one device a second is asked for temperature/voltage


def test_unplugged_cable_is_survived_and_states_resume(harness: Harness) -> None:
    harness.spin_until(lambda: len(harness.states) > 5, 3.0)
    harness.emulator.unplug()
    assert harness.spin_until(lambda: not harness.driver.link.connected, 3.0)
    count = len(harness.states)
    harness.emulator.replug()
    assert harness.spin_until(lambda: len(harness.states) > count + 10, 5.0)
    assert harness.driver.link.connected
