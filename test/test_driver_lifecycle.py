"""driver_node as a lifecycle node, driven through its lifecycle services, and the jaws on ~/gripper (real rclpy,
the emulator on a real pty)."""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import pytest

rclpy = pytest.importorskip("rclpy")

from lifecycle_msgs.msg import State, Transition  # noqa: E402
from lifecycle_msgs.srv import ChangeState, GetState  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64, Float64MultiArray  # noqa: E402

from reach_nnmpc.arm import joint_by_name  # noqa: E402
from reach_nnmpc.driver.protocol import PacketID  # noqa: E402
from reach_nnmpc.nodes.driver_node import DriverNode  # noqa: E402
from reach_nnmpc.sim.emulator import ArmEmulator  # noqa: E402
from reach_nnmpc.sim.simple_plant import SimplePlant  # noqa: E402

from ros_harness import RosHarness  # noqa: E402

pytestmark = pytest.mark.ros
DEVICES = tuple(joint_by_name(name).device_id for name in ("axis_e", "axis_d", "axis_c", "axis_b"))  # controlled
JAWS = joint_by_name("axis_a")


@dataclass
class Managed:
    ros: RosHarness
    emulator: ArmEmulator
    driver: DriverNode
    states: list[JointState] = field(default_factory=list)

    def __post_init__(self) -> None:
        probe = self.ros.node("lifecycle_probe")
        self.get_state = probe.create_client(GetState, "/driver_node/get_state")
        self.change_state = probe.create_client(ChangeState, "/driver_node/change_state")
        self.commands = probe.create_publisher(Float64MultiArray, "effort_controller/commands", 10)
        self.gripper = probe.create_publisher(Float64, "/driver_node/gripper", 10)
        probe.create_subscription(JointState, "/joint_states", self.states.append, 50)
        assert self.ros.spin_until(lambda: self.get_state.service_is_ready() and self.change_state.service_is_ready()
                                   and self.commands.get_subscription_count() > 0, 10.0)

    def call(self, client: Any, request: Any) -> Any:
        future = client.call_async(request)
        assert self.ros.spin_until(future.done, 10.0), "no answer from the lifecycle service"
        return future.result()

    def state(self) -> str:
        return str(self.call(self.get_state, GetState.Request()).current_state.label)

    def transition(self, transition_id: int) -> bool:
        return bool(self.call(self.change_state, ChangeState.Request(transition=Transition(id=transition_id))).success)

    def received(self, packet_id: int, device: int | None = None) -> list[Any]:
        return self.emulator.received(packet_id, device)

    def command(self) -> None:
        self.commands.publish(Float64MultiArray(data=[0.3, 0.3, 0.3, 0.05]))


@pytest.fixture
def emulator() -> Iterator[ArmEmulator]:
    with ArmEmulator(SimplePlant()) as emulator:
        yield emulator


def _driver(ros: RosHarness, emulator: ArmEmulator, **parameters: Any) -> DriverNode:
    overrides = [Parameter("port", value=emulator.start()), Parameter("command_timeout", value=1.0),
                 *(Parameter(k, value=v) for k, v in parameters.items())]
    return ros.add(DriverNode(context=ros.context, parameter_overrides=overrides))


def test_the_lifecycle_services_configure_activate_deactivate_and_clean_up(ros: RosHarness,
                                                                           emulator: ArmEmulator) -> None:
    m = Managed(ros, emulator, _driver(ros, emulator, autostart=False))
    assert m.state() == "unconfigured"
    assert emulator.received() == [] and not m.driver.link.connected  # the port is not even open

    # configure: the port opens, the arm's info is read, states flow; commands are refused
    assert m.transition(Transition.TRANSITION_CONFIGURE) and m.state() == "inactive"
    asked = {pid for p in m.received(PacketID.REQUEST) for pid in p.data}
    assert {PacketID.SERIAL_NUMBER, PacketID.SOFTWARE_VERSION} <= asked
    assert ros.spin_until(lambda: len(m.states) >= 3, 5.0)
    m.command()
    assert ros.spin_until(lambda: m.driver.loop.counters.rejected.get("inactive", 0) >= 1, 5.0)
    assert m.received(PacketID.CURRENT) == []

    # activate: the modes are commanded (hold; the jaws' current limit), then commands reach the arm as current
    assert m.transition(Transition.TRANSITION_ACTIVATE) and m.state() == "active"
    for device in DEVICES:
        assert ros.spin_until(lambda d=device: bool(m.received(PacketID.VELOCITY, d)), 5.0)
        assert m.received(PacketID.VELOCITY, device)[-1].float() == 0.0, device
    assert ros.spin_until(lambda: bool(m.received(PacketID.CURRENT_LIMITS, JAWS.device_id)), 5.0)
    assert m.received(PacketID.CURRENT_LIMITS, JAWS.device_id)[-1].floats()[:2] == pytest.approx(
        (JAWS.current_limit_ma, -JAWS.current_limit_ma))
    m.command()
    assert ros.spin_until(lambda: len(m.received(PacketID.CURRENT)) >= 4, 5.0)

    # deactivate: the safe action (hold) after the last current; commands refused again
    assert m.transition(Transition.TRANSITION_DEACTIVATE) and m.state() == "inactive"

    def holding(device: int) -> bool:  # the emulator reads the frames in a thread of its own: wait for them
        last = [p for p in emulator.received(None, device) if p.packet_id in (PacketID.CURRENT, PacketID.VELOCITY)]
        return bool(last) and last[-1].packet_id == PacketID.VELOCITY and last[-1].float() == 0.0

    for device in DEVICES:
        assert ros.spin_until(lambda d=device: holding(d), 5.0), device
    currents = len(m.received(PacketID.CURRENT))
    m.command()
    assert ros.spin_until(lambda: m.driver.loop.counters.rejected.get("inactive", 0) >= 2, 5.0)
    ros.spin_for(0.2)  # a few cycles: a command wrongly accepted would be on the wire by now
    assert len(m.received(PacketID.CURRENT)) == currents

    # cleanup: the port is closed, nothing more is written
    assert m.transition(Transition.TRANSITION_CLEANUP) and m.state() == "unconfigured"
    assert not m.driver.link.connected
    frames = len(emulator.received())
    ros.spin_for(0.3)
    assert len(emulator.received()) == frames
    assert m.transition(Transition.TRANSITION_CONFIGURE) and m.state() == "inactive"  # and configures again


def test_autostart_drives_without_a_manager(ros: RosHarness, emulator: ArmEmulator) -> None:
    m = Managed(ros, emulator, _driver(ros, emulator))  # autostart defaults to true
    assert m.state() == "active"
    m.command()
    assert ros.spin_until(lambda: len(m.received(PacketID.CURRENT)) >= 4, 5.0)


def test_the_jaws_open_to_the_commanded_opening_in_position_mode(ros: RosHarness, emulator: ArmEmulator) -> None:
    m = Managed(ros, emulator, _driver(ros, emulator))
    m.gripper.publish(Float64(data=0.010))
    assert ros.spin_until(lambda: bool(m.received(PacketID.POSITION, JAWS.device_id)), 5.0)
    assert m.received(PacketID.POSITION, JAWS.device_id)[-1].float() == pytest.approx(10.0)  # mm on the wire
    limits = m.received(PacketID.CURRENT_LIMITS, JAWS.device_id)  # set at activation, before the position
    assert limits and limits[-1].floats()[0] == pytest.approx(JAWS.current_limit_ma)

    def opening() -> float:
        state = m.states[-1] if m.states else None
        return math.nan if state is None else state.position[list(state.name).index("axis_a")]

    assert ros.spin_until(lambda: abs(opening() - 0.010) < 5e-4, 15.0), opening()
    for bad in (0.02, -0.001, math.nan):  # outside 0-0.015 m, or not a number: refused, nothing sent
        m.gripper.publish(Float64(data=bad))
    assert ros.spin_until(lambda: m.driver.loop.counters.rejected.get("gripper_out_of_range", 0) == 3, 5.0)
    assert len(m.received(PacketID.POSITION, JAWS.device_id)) == 1
    assert m.driver.loop.counters.gripper_commands == 1


def test_the_gripper_is_refused_while_inactive(ros: RosHarness, emulator: ArmEmulator) -> None:
    m = Managed(ros, emulator, _driver(ros, emulator, autostart=False))
    assert m.transition(Transition.TRANSITION_CONFIGURE)
    m.gripper.publish(Float64(data=0.005))
    assert ros.spin_until(lambda: m.driver.loop.counters.rejected.get("inactive", 0) >= 1, 5.0)
    assert m.received(PacketID.POSITION) == []
    assert State.PRIMARY_STATE_INACTIVE == 2  # lifecycle_msgs' numbering, as the services report it
