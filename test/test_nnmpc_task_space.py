"""Tier 3, real rclpy in one process: nnmpc_node's task-space topics (~/markers, ~/goal_point, ~/joint_trajectory,
~/active_reference, ~/solve_ms) and description_node's latched /robot_description."""

from __future__ import annotations

import contextlib
import time
import xml.etree.ElementTree as ET
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from ros_harness import RosHarness

rclpy = pytest.importorskip("rclpy")
from builtin_interfaces.msg import Duration  # noqa: E402
from geometry_msgs.msg import PointStamped  # noqa: E402
from rcl_interfaces.msg import Log  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64, String  # noqa: E402
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint  # noqa: E402
from visualization_msgs.msg import MarkerArray  # noqa: E402

from reach_nnmpc import kinematics  # noqa: E402
from reach_nnmpc.nodes.description_node import DescriptionNode  # noqa: E402
from reach_nnmpc.nodes.nnmpc_node import NNMPCNode  # noqa: E402
from reach_nnmpc.nodes.params import ParameterError  # noqa: E402

pytestmark = pytest.mark.ros

NAMES = ["axis_e", "axis_d", "axis_c", "axis_b", "axis_a"]
START = [1.2, 1.3, 1.1, 1.1]


class Peer:
    def __init__(self, ros: RosHarness) -> None:
        self.node = ros.node("task_space_test_peer")
        self.markers: list[MarkerArray] = []
        self.references: list[JointState] = []
        self.solve_ms: list[float] = []
        self.log: list[str] = []
        self.node.create_subscription(MarkerArray, "/nnmpc_node/markers", self.markers.append, 10)
        self.node.create_subscription(JointState, "/nnmpc_node/active_reference", self.references.append, 10)
        self.node.create_subscription(Float64, "/nnmpc_node/solve_ms", lambda m: self.solve_ms.append(m.data), 10)
        self.node.create_subscription(Log, "/rosout", lambda m: self.log.append(m.msg), 100)
        self.states = self.node.create_publisher(JointState, "/joint_states", 10)
        self.goals = self.node.create_publisher(PointStamped, "/nnmpc_node/goal_point", 10)
        self.trajectories = self.node.create_publisher(JointTrajectory, "/nnmpc_node/joint_trajectory", 10)

    def publish_state(self, position: list[float] = START) -> None:
        msg = JointState(name=NAMES, position=[*position, 0.007], velocity=[0.0] * 5, effort=[0.0] * 5)
        msg.header.stamp = self.node.get_clock().now().to_msg()
        self.states.publish(msg)


@contextlib.contextmanager
def running(ros: RosHarness, **params: Any) -> Iterator[tuple[NNMPCNode, Peer, RosHarness]]:
    """nnmpc_node (the packaged model, the compiled SLSQP solve) and a peer, connected and with one state solved."""
    values = {"solver": "slsqp", "reference": START, "markers_period": 0.0001, **params}
    node = ros.add(NNMPCNode(context=ros.context,
                             parameter_overrides=[Parameter(k, value=v) for k, v in values.items()]))
    peer = Peer(ros)

    def connected() -> bool:
        publishers = (peer.states, peer.goals, peer.trajectories, node.task.markers_pub, node.task.solve_ms_pub,
                      node.task.active_reference_pub)
        return all(p.get_subscription_count() > 0 for p in publishers)

    assert ros.spin_until(connected, 5.0), "discovery did not complete"
    peer.publish_state()
    assert ros.spin_until(lambda: bool(peer.markers and peer.references and peer.solve_ms), 5.0)
    yield node, peer, ros


def _points(marker: Any) -> np.ndarray:
    return np.array([[p.x, p.y, p.z] for p in marker.points])


def test_markers_show_the_arm_its_plan_and_the_target(ros: RosHarness) -> None:
    with running(ros) as (_, peer, _):
        array = peer.markers[-1]
        by_ns = {m.ns: m for m in array.markers}
        assert {"arm", "joints", "plan", "target"} <= set(by_ns)
        assert all(m.header.frame_id == "base_link" for m in array.markers)
        np.testing.assert_allclose(_points(by_ns["arm"]), kinematics.arm_points(START), atol=1e-9)
        plan = _points(by_ns["plan"])
        assert len(plan) == 1 + 1 + 7  # the TCP now, the delay step, the 7 planned steps
        np.testing.assert_allclose(plan[0], kinematics.tool_position(START), atol=1e-9)
        np.testing.assert_allclose(_points(by_ns["target"])[0], kinematics.tool_position(START), atol=1e-9)
        assert peer.solve_ms and all(v > 0 for v in peer.solve_ms)


def test_a_goal_point_becomes_the_joint_reference(ros: RosHarness) -> None:
    target_pose = np.array([1.5, 1.6, 1.3, 1.1])
    goal = kinematics.tool_position(target_pose)
    with running(ros) as (node, peer, _):
        msg = PointStamped()
        msg.header.frame_id = "base_link"
        msg.point.x, msg.point.y, msg.point.z = (float(v) for v in goal)
        peer.goals.publish(msg)
        assert ros.spin_until(lambda: not np.allclose(node.reference, START), 5.0)
        np.testing.assert_allclose(kinematics.tool_position(node.reference), goal, atol=1e-9)
        np.testing.assert_allclose(node.reference, target_pose, atol=1e-6)  # the branch nearest the arm's pose
        peer.publish_state()  # the next solve tracks it and says so
        assert ros.spin_until(lambda: np.allclose(peer.references[-1].position, target_pose, atol=1e-6), 5.0)


@pytest.mark.parametrize(("frame", "point", "words"), [
    ("base_link", (0.8, 0.0, 0.2), "out of the arm's reach"),
    ("camera", (0.1, 0.0, 0.2), "give it in 'base_link'"),
])
def test_a_goal_point_it_cannot_reach_is_a_warning_and_nothing_moves(ros: RosHarness, frame: str,
                                                                     point: tuple[float, float, float],
                                                                     words: str) -> None:
    with running(ros) as (node, peer, _):
        msg = PointStamped()
        msg.header.frame_id = frame
        msg.point.x, msg.point.y, msg.point.z = point
        peer.goals.publish(msg)
        assert ros.spin_until(lambda: any(words in line for line in peer.log), 5.0), peer.log
        assert any("goal point rejected" in line for line in peer.log)
        np.testing.assert_allclose(node.reference, START)


def _trajectory(names: list[str], points: list[tuple[float, list[float], list[float]]]) -> JointTrajectory:
    msg = JointTrajectory(joint_names=names)  # header stamp zero: starts when it arrives
    for t, q, dq in points:
        sec = int(t)
        msg.points.append(JointTrajectoryPoint(positions=q, velocities=dq,
                                               time_from_start=Duration(sec=sec, nanosec=round((t - sec) * 1e9))))
    return msg


def test_a_joint_trajectory_is_followed_over_time(ros: RosHarness) -> None:
    """Names in another order than the node's; the reference a solve uses is the trajectory at that moment."""
    end = [1.6, 1.5, 1.3, 1.4]
    order = [3, 1, 0, 2]  # axis_b, axis_d, axis_e, axis_c
    with running(ros) as (node, peer, _):
        msg = _trajectory([NAMES[i] for i in order],
                          [(0.0, [START[i] for i in order], [0.0] * 4), (2.0, [end[i] for i in order], [0.0] * 4)])
        peer.trajectories.publish(msg)
        assert ros.spin_until(lambda: node.task.trajectory is not None, 5.0)
        trajectory = node.task.trajectory
        assert trajectory is not None
        seen: list[float] = []
        for _ in range(3):
            time.sleep(0.2)
            count = len(peer.references)
            peer.publish_state()
            assert ros.spin_until(lambda c=count: len(peer.references) > c, 5.0)
            position = np.asarray(peer.references[-1].position)
            # between start and end, moving towards the end
            assert np.all(np.minimum(START, end) - 1e-9 <= position)
            assert np.all(position <= np.maximum(START, end) + 1e-9)
            seen.append(float(position[0]))
        assert seen == sorted(seen) and seen[-1] > seen[0]
        # the solve got the trajectory over its horizon: the plan's references move along it, step by step
        rows = node.controller.problem.r_q
        assert rows.shape == (7, 4) and np.all(np.diff(rows[:, 0]) > 0)
        q, _ = trajectory.sample(trajectory.end + 1.0)
        np.testing.assert_allclose(q, end)


def test_a_bad_joint_trajectory_is_a_warning_and_nothing_moves(ros: RosHarness) -> None:
    with running(ros) as (node, peer, _):
        peer.trajectories.publish(_trajectory(["axis_e", "axis_d"], [(1.0, [1.0, 1.0], [0.0, 0.0])]))
        assert ros.spin_until(lambda: any("trajectory rejected" in line for line in peer.log), 5.0)
        assert any("lacks joints" in line for line in peer.log)
        assert node.task.trajectory is None
        np.testing.assert_allclose(node.reference, START)


@pytest.mark.parametrize("params", [{"markers_period": -1.0}, {"base_frame": ""}])
def test_bad_task_space_parameters_are_a_clear_error(ros: RosHarness, params: dict[str, object]) -> None:
    with pytest.raises(ParameterError, match=next(iter(params))):
        NNMPCNode(context=ros.context, parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])


# --- description_node ------------------------------------------------------------------------------------------------
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)


def test_robot_description_is_latched_for_a_late_subscriber(ros: RosHarness) -> None:
    ros.add(DescriptionNode(context=ros.context, parameter_overrides=[Parameter("mount", value="inverted"),
                                                                      Parameter("prefix", value="alpha_")]))
    late = ros.node("late_viewer")
    received: list[str] = []
    ros.spin_for(0.2)  # the description was published before this subscriber existed
    late.create_subscription(String, "/robot_description", lambda m: received.append(m.data), LATCHED)
    assert ros.spin_until(lambda: bool(received), 5.0)
    root = ET.fromstring(received[0])
    assert {j.get("name") for j in root.iter("joint")} >= {f"alpha_{n}" for n in NAMES}
    [mount] = [j for j in root.iter("joint") if j.get("name") == "alpha_mount"]
    assert mount.find("origin").get("rpy", "").startswith("3.14159")  # type: ignore[union-attr]


def test_description_node_refuses_a_bad_mount(ros: RosHarness) -> None:
    with pytest.raises(ParameterError, match="mount"):
        DescriptionNode(context=ros.context, parameter_overrides=[Parameter("mount", value="sideways")])


def test_description_node_refuses_a_missing_xacro_file(ros: RosHarness, tmp_path: Path) -> None:
    with pytest.raises(ParameterError, match="does not exist"):
        DescriptionNode(context=ros.context, parameter_overrides=[Parameter("xacro_file", value=str(tmp_path / "x"))])
