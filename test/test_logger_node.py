"""logger_node with the real rclpy: a logger process recording publishers of this process over DDS (UDPv4)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest

rclpy = pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue  # noqa: E402
from mcap.reader import make_reader  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from rosbags.highlevel import AnyReader  # noqa: E402
from rosbags.typesys import Stores, get_typestore  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402

from reach_nnmpc.interfaces import LOGGER_STATUS_NAME  # noqa: E402
from reach_nnmpc.nodes.logger_node import wanted  # noqa: E402
from reach_nnmpc.recording.reader import BagReader  # noqa: E402

from ros_harness import RosHarness, kill_if_running  # noqa: E402

pytestmark = pytest.mark.ros


class LoggerWatch:
    """The test's probe node (on the shared rclpy harness) following the logger process's /diagnostics."""

    def __init__(self, ros: RosHarness) -> None:
        self.ros = ros
        self.node = ros.node("logger_test")
        self.logger_status: dict[str, str] = {}
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics, 50)

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            if status.name == LOGGER_STATUS_NAME:
                self.logger_status = {kv.key: kv.value for kv in status.values}

    def spin(self, seconds: float) -> None:
        self.ros.spin_for(seconds)

    def wait_for(self, condition: Callable[[], bool], timeout: float, what: str) -> None:
        if not self.ros.spin_until(condition, timeout):
            raise AssertionError(f"timed out waiting for {what}; logger status {self.logger_status}")

    def recorded(self, topic: str) -> int:
        return int(self.logger_status.get(f"messages:{topic}", "-1"))


@pytest.fixture
def watch(ros: RosHarness) -> LoggerWatch:
    return LoggerWatch(ros)


def start_logger(*params: str) -> subprocess.Popen[str]:
    args = [sys.executable, "-m", "reach_nnmpc.nodes.logger_node", "--ros-args"]
    for p in params:
        args += ["-p", p]
    return subprocess.Popen(args, env=dict(os.environ), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def joint_state(i: int) -> JointState:
    msg = JointState(name=["axis_e", "axis_d", "axis_c", "axis_b", "axis_a"])
    msg.position = [0.01 * i] * 5
    msg.velocity = [0.0] * 5
    msg.effort = [0.1] * 5
    return msg


def test_records_counts_new_topics_and_survives_sigterm(watch: LoggerWatch, tmp_path: Path) -> None:
    bag = tmp_path / "run"
    proc = start_logger(
        f"output_dir:={bag}", "discovery_period_s:=0.3", "diagnostics_period_s:=0.3",
        "exclude_topics:=[/rosout, /parameter_events]",
    )
    try:
        reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        js = watch.node.create_publisher(JointState, "/joint_states", reliable)
        cmd = watch.node.create_publisher(Float64MultiArray, "/effort_controller/commands", reliable)
        diag = watch.node.create_publisher(DiagnosticArray, "/diagnostics", 10)
        sensor = watch.node.create_publisher(JointState, "/sensor_states", QoSProfile(
            depth=5, reliability=ReliabilityPolicy.BEST_EFFORT))  # a reliable subscription would never match
        watch.wait_for(lambda: watch.logger_status != {}, 30.0, "the logger's /diagnostics")
        # /diagnostics: this test's own subscription and the logger's
        watch.wait_for(lambda: js.get_subscription_count() >= 1 and cmd.get_subscription_count() >= 1
                       and sensor.get_subscription_count() >= 1 and diag.get_subscription_count() >= 2
                       and watch.recorded("/joint_states") == 0 and watch.recorded("/effort_controller/commands") == 0,
                       15.0, "the logger to subscribe")
        assert watch.logger_status["output_path"] == str(bag)

        n, n_diag = 40, 10
        for i in range(n):  # twice the stack's rate
            js.publish(joint_state(i))
            cmd.publish(Float64MultiArray(data=[0.1 * i, 0.0, 0.0, 0.0]))
            sensor.publish(joint_state(i))
            if i % 4 == 0:
                diag.publish(DiagnosticArray(status=[DiagnosticStatus(name="test: phase1", values=[
                    KeyValue(key="i", value=str(i))])]))
            watch.spin(0.025)
        watch.wait_for(lambda: watch.recorded("/joint_states") == n
                       and watch.recorded("/effort_controller/commands") == n, 15.0,
                       f"{n} states and commands recorded")

        # a topic that appears while recording is picked up
        late = watch.node.create_publisher(DiagnosticStatus, "/nnmpc_node/status", reliable)
        watch.wait_for(lambda: late.get_subscription_count() >= 1, 15.0, "the logger to discover /nnmpc_node/status")
        for i in range(5):
            late.publish(DiagnosticStatus(name="nnmpc", message=str(i)))
            watch.spin(0.02)
        watch.wait_for(lambda: watch.recorded("/nnmpc_node/status") == 5, 15.0, "the late topic recorded")

        # SIGTERM in the middle of a burst
        end = time.monotonic() + 0.8
        sent = n
        while time.monotonic() < end:
            js.publish(joint_state(sent))
            sent += 1
            if sent == n + 20:
                proc.send_signal(signal.SIGTERM)
            watch.spin(0.005)
        out, err = proc.communicate(timeout=20)
    finally:
        kill_if_running(proc)
    assert proc.returncode == 0, err
    assert f"bag {bag}" in out

    reader = BagReader(bag)
    assert not reader.recovered
    counts = reader.message_counts
    assert counts["/effort_controller/commands"] == n
    assert counts["/nnmpc_node/status"] == 5
    assert n + 1 <= counts["/joint_states"] <= sent
    assert "/rosout" not in counts and "/parameter_events" not in counts
    statuses = [s for m in reader.messages(["/diagnostics"]) for s in reader.decode(m).status]
    assert sum(s.name == "test: phase1" for s in statuses) == n_diag
    assert any(s.name == LOGGER_STATUS_NAME for s in statuses)
    assert "reliability: reliable" in reader.qos_profiles["/joint_states"]
    assert "reliability: best_effort" in reader.qos_profiles["/sensor_states"]
    assert counts["/sensor_states"] > 0  # best effort: loss is allowed, no delivery at all is not
    times = [m.log_time_ns for m in reader.messages()]
    assert times == sorted(times)
    commands = [reader.decode(m) for m in reader.messages(["/effort_controller/commands"])]
    assert [round(c.data[0], 6) for c in commands] == [round(0.1 * i, 6) for i in range(n)]

    # independent readers: summary and statistics are there, every message decodes
    [mcap_file] = sorted(bag.glob("*.mcap"))
    with mcap_file.open("rb") as stream:
        summary = make_reader(stream).get_summary()
    assert summary is not None and summary.statistics is not None
    assert summary.statistics.message_count == sum(counts.values())
    typestore = get_typestore(Stores.ROS2_JAZZY)
    with AnyReader([bag], default_typestore=typestore) as any_reader:
        decoded: dict[str, int] = {}
        for connection, _, raw in any_reader.messages():
            any_reader.deserialize(raw, connection.msgtype)
            decoded[connection.topic] = decoded.get(connection.topic, 0) + 1
    assert {t: c for t, c in counts.items() if c} == decoded


def test_unwritable_output_is_an_error_and_nonzero_exit(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("")
    proc = start_logger(f"output_dir:={blocker / 'bag'}")
    _, err = proc.communicate(timeout=30)
    assert proc.returncode != 0
    assert "cannot record" in err and str(blocker / "bag") in err


def test_bad_parameter_is_an_error(tmp_path: Path) -> None:
    proc = start_logger(f"output_dir:={tmp_path / 'bag'}", "compression:=gzip")
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 2 and "compression" in err
    proc = start_logger(f"output_dir:={tmp_path / 'bag2'}", "split_bytes:=-5")
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 2 and "bad parameter" in err and "Traceback" not in err, err


def test_topic_selection() -> None:
    assert wanted("/joint_states", [], [])
    assert not wanted("/driver_node/_hidden", [], [])
    assert not wanted("/driver_node/serial/rx", [], ["/driver_node/serial/*"])
    assert wanted("/a", ["/a"], []) and not wanted("/b", ["/a"], [])
    assert not wanted("/a", ["/a"], ["/a"])


def test_sigkill_loses_only_what_was_not_on_disk_and_bag_recover_finishes_the_bag(
    watch: LoggerWatch, tmp_path: Path
) -> None:
    """A logger killed hard (SIGKILL: no handler runs) leaves an unfinished file. Everything it reported on disk
    (``messages_on_disk``: chunks are written out by age, ``flush_period_s``) survives; ``reach-nnmpc bag recover``
    makes the bag one rosbags opens; a logger started again on the same ``output_dir`` records on after it."""
    bag = tmp_path / "killed"
    proc = start_logger(f"output_dir:={bag}", "discovery_period_s:=0.2", "diagnostics_period_s:=0.2",
                        "flush_period_s:=0.3", "exclude_topics:=[/rosout, /parameter_events, /diagnostics]")
    try:
        js = watch.node.create_publisher(JointState, "/joint_states", QoSProfile(
            depth=10, reliability=ReliabilityPolicy.RELIABLE))
        watch.wait_for(lambda: js.get_subscription_count() >= 1 and watch.recorded("/joint_states") == 0, 30.0,
                       "the logger to subscribe")
        sent = 0
        while int(watch.logger_status.get("messages_on_disk", "0")) < 40:
            js.publish(joint_state(sent))
            sent += 1
            watch.spin(0.01)
            assert sent < 5000, f"the logger wrote nothing to disk: {watch.logger_status}"
        on_disk = int(watch.logger_status["messages_on_disk"])
        proc.kill()
        proc.communicate(timeout=20)
    finally:
        kill_if_running(proc)
    with pytest.raises(Exception, match="magic"):  # unfinished: rosbags refuses it as it stands
        AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)).open()
    result = subprocess.run([sys.executable, "-m", "reach_nnmpc.cli", "bag", "recover", str(bag)],
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as any_reader:
        positions = [any_reader.deserialize(raw, c.msgtype).position[0] for c, _, raw in any_reader.messages()]
    assert on_disk <= len(positions) <= sent
    assert positions == [pytest.approx(0.01 * i) for i in range(len(positions))]  # a prefix: nothing lost inside

    # the next logger on the same output_dir records on into the same bag
    again = start_logger(f"output_dir:={bag}", "discovery_period_s:=0.2", "diagnostics_period_s:=0.2",
                         "exclude_topics:=[/rosout, /parameter_events, /diagnostics]")
    try:
        watch.logger_status = {}
        watch.wait_for(lambda: watch.recorded("/joint_states") == len(positions), 30.0, "the second logger")
        js.publish(joint_state(sent))
        watch.wait_for(lambda: watch.recorded("/joint_states") == len(positions) + 1, 15.0, "one more state")
        again.send_signal(signal.SIGTERM)
        _, err = again.communicate(timeout=20)
    finally:
        kill_if_running(again)
    assert again.returncode == 0, err
    assert BagReader(bag).message_counts["/joint_states"] == len(positions) + 1
