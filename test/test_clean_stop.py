"""SIGINT and SIGTERM stop driver_node cleanly: exit 0, no traceback, the safe action sent (real rclpy, real pty).

rclpy's own signal handler shut the context down under a running timer, which then raised "context is invalid"
(a traceback and exit 1 in about half of the tries). Each try here stops a driver that is being commanded (so the
safe action is due) at a random moment, the test process publishing effort commands the whole time.
"""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import time

import pytest

rclpy = pytest.importorskip("rclpy")

from std_msgs.msg import Float64MultiArray  # noqa: E402

from reach_nnmpc.arm import joint_by_name  # noqa: E402
from reach_nnmpc.driver.protocol import PacketID  # noqa: E402
from reach_nnmpc.sim.emulator import ArmEmulator  # noqa: E402
from reach_nnmpc.sim.simple_plant import SimplePlant  # noqa: E402

from ros_harness import RosHarness, kill_if_running  # noqa: E402

pytestmark = pytest.mark.ros
TRIES_PER_SIGNAL = int(os.environ.get("REACH_STOP_TRIES", "4"))  # 20 for the measurement in the report
CONTROLLED = ("axis_e", "axis_d", "axis_c", "axis_b")


class Commander:
    """Publishes a small effort command every 50 ms while spun (on the shared harness)."""

    def __init__(self, ros: RosHarness) -> None:
        self.ros = ros
        node = ros.node("stop_commander")
        pub = node.create_publisher(Float64MultiArray, "effort_controller/commands", 10)
        node.create_timer(0.05, lambda: pub.publish(Float64MultiArray(data=[0.2, 0.2, 0.2, 0.05])))

    def spin_for(self, seconds: float) -> None:
        self.ros.spin_for(seconds)


@pytest.fixture
def commander(ros: RosHarness) -> Commander:
    return Commander(ros)


def _stop_once(emulator: ArmEmulator, port: str, commander: Commander, sig: int, rng: random.Random) -> None:
    proc = subprocess.Popen(
        [sys.executable, "-m", "reach_nnmpc.nodes.driver_node", "--ros-args", "-p", f"port:={port}",
         "-p", "command_timeout:=2.0"],
        env=dict(os.environ), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    try:
        seen = len(emulator.received(PacketID.CURRENT))
        deadline = time.monotonic() + 60.0
        while len(emulator.received(PacketID.CURRENT)) < seen + 8:  # commanded for a few cycles: holding is due
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "the driver never applied a command"
            commander.spin_for(0.02)
        commander.spin_for(rng.uniform(0.0, 0.5))
        mark = len(emulator.received_log)
        proc.send_signal(sig)
        deadline = time.monotonic() + 20.0
        while proc.poll() is None and time.monotonic() < deadline:
            commander.spin_for(0.02)  # commands keep coming while it stops
        _, err = proc.communicate(timeout=10)
    finally:
        kill_if_running(proc)
    name = signal.Signals(sig).name
    assert proc.returncode == 0, f"{name}: exit {proc.returncode}\n{err}"
    assert "Traceback" not in err and "Error" not in err, f"{name}:\n{err}"
    after = [packet for _, packet in list(emulator.received_log)[mark:]]
    for joint in CONTROLLED:
        device = joint_by_name(joint).device_id
        last = [p for p in after if p.device_id == device and p.packet_id in (PacketID.CURRENT, PacketID.VELOCITY)]
        assert last and last[-1].packet_id == PacketID.VELOCITY and last[-1].float() == 0.0, (
            f"{name}: {joint} was not left holding: {last[-3:]}")


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_signals_stop_the_driver_cleanly_with_the_safe_action(commander: Commander, sig: int) -> None:
    rng = random.Random(int(sig))
    with ArmEmulator(SimplePlant()) as emulator:
        port = emulator.start()
        for _ in range(TRIES_PER_SIGNAL):
            _stop_once(emulator, port, commander, sig, rng)
