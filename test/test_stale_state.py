"""Late replies make old states, and old states are not acted on (real rclpy, real pty, the emulator's latency).

With 0.3 s of reply latency every reply answers a request of six cycles earlier. The driver stamps each state with
the time of the request it answers, shows the age in /diagnostics (ERROR beyond command_timeout), refuses effort
commands and keeps the arm in its safe state; nnmpc_node (here its PID mode: same state handling, no model)
refuses the old states and sends nothing.
"""

from __future__ import annotations

import time
from typing import Any

import pytest

rclpy = pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402

from reach_nnmpc.driver.protocol import PacketID  # noqa: E402
from reach_nnmpc.nodes.driver_node import DriverNode  # noqa: E402
from reach_nnmpc.nodes.nnmpc_node import NNMPCNode  # noqa: E402
from reach_nnmpc.sim.emulator import ArmEmulator  # noqa: E402
from reach_nnmpc.sim.faults import FaultConfig  # noqa: E402
from reach_nnmpc.sim.simple_plant import SimplePlant  # noqa: E402

from ros_harness import RosHarness  # noqa: E402

pytestmark = pytest.mark.ros
LATENCY_S = 0.3


def test_late_replies_are_old_states_and_nothing_acts_on_them(ros: RosHarness) -> None:
    emulator = ArmEmulator(SimplePlant(), faults=FaultConfig(latency_s=LATENCY_S))
    port = emulator.start()
    try:
        driver = ros.add(DriverNode(context=ros.context, parameter_overrides=[
            Parameter("port", value=port), Parameter("command_timeout", value=0.25),
            Parameter("diagnostics_period", value=0.3)]))
        controller = ros.add(NNMPCNode(context=ros.context, parameter_overrides=[
            Parameter("controller", value="pid"), Parameter("state_timeout", value=0.25),
            Parameter("diagnostics_period", value=0.3)]))
        probe = ros.node("stale_probe")
        states: list[tuple[float, float]] = []  # (received time.time(), stamp)
        statuses: list[Any] = []
        commands: list[Any] = []

        def on_state(msg: JointState) -> None:
            states.append((time.time(), msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9))

        probe.create_subscription(JointState, "/joint_states", on_state, 50)
        probe.create_subscription(DiagnosticArray, "/diagnostics", lambda m: statuses.extend(m.status), 50)
        probe.create_subscription(Float64MultiArray, "effort_controller/commands", commands.append, 50)

        def driver_error() -> bool:
            return any(s.name == "reach_nnmpc/driver" and s.level in (2, b"\x02") and "old" in s.message
                       for s in statuses)

        # (a link this slow makes the client drain and resynchronise over and over: states come rarer, each with
        # its true age)
        assert ros.spin_until(lambda: len(states) >= 5 and driver_error(), 20.0), (
            len(states), [s.message for s in statuses])
        # every state answers a request the emulator held back 0.3 s: its stamp is at least that much before it
        # reached the probe (a causal bound, not a timing guess)
        ages = [received - stamp for received, stamp in states]
        assert min(ages) >= LATENCY_S, ages
        reported = [float(kv.value) for s in statuses if s.name == "reach_nnmpc/driver" for kv in s.values
                    if kv.key == "state_age_s" and kv.value != "none published"]
        assert reported and min(reported) >= LATENCY_S
        # nothing acted on the old states: no command, no CURRENT on the wire, the controller says why
        assert ros.spin_until(lambda: any(
            s.name == "nnmpc_node: controller" and "too old" in s.message for s in statuses), 5.0)
        assert commands == [] and controller._stale_skipped >= 5
        assert emulator.received(PacketID.CURRENT) == []
        assert driver.loop.state_stale
    finally:
        ros.close()
        emulator.stop()
