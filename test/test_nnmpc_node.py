"""Tier 3: nnmpc_node with the real rclpy, in one process (a single executor spins the node and a test peer)."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402
from trajectory_msgs.msg import JointTrajectory  # noqa: E402

from reach_nnmpc.model.modelfile import save_model  # noqa: E402
from reach_nnmpc.mpc.config import SAME_CYCLE_DELAY_FRACTION  # noqa: E402
from reach_nnmpc.nodes import nnmpc_node  # noqa: E402
from reach_nnmpc.nodes.nnmpc_node import NNMPCNode  # noqa: E402
from reach_nnmpc.nodes.params import ParameterError  # noqa: E402

from ros_harness import RosHarness  # noqa: E402

pytestmark = pytest.mark.ros

NAMES = ["axis_e", "axis_d", "axis_c", "axis_b", "axis_a"]


@pytest.fixture(scope="module")
def model_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from test_mpc import make_model

    return save_model(tmp_path_factory.mktemp("model") / "m.npz", make_model())


def make_node(context: object, model_file: Path, **params: object) -> NNMPCNode:
    # the paper's problem (horizon 7, blocks [1, 2, 4]): the trajectory lengths below are its
    values = {"model_path": str(model_file), "solver": "slsqp", "reference": [1.7, 1.8, 1.6, 1.6], "horizon": 7,
              "blocks": [1, 2, 4], **params}
    return NNMPCNode(context=context, parameter_overrides=[Parameter(k, value=v) for k, v in values.items()])


class Peer:
    def __init__(self, context: object) -> None:
        self.node = rclpy.create_node("nnmpc_test_peer", context=context)
        self.commands: list[list[float]] = []
        self.status: list[DiagnosticStatus] = []
        self.predicted: list[JointTrajectory] = []
        self.diagnostics: list[DiagnosticArray] = []
        self.node.create_subscription(Float64MultiArray, "effort_controller/commands",
                                      lambda m: self.commands.append(list(m.data)), 10)
        self.node.create_subscription(DiagnosticStatus, "/nnmpc_node/status", self.status.append, 10)
        self.node.create_subscription(JointTrajectory, "/nnmpc_node/predicted", self.predicted.append, 10)
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self.diagnostics.append, 10)
        self.states = self.node.create_publisher(JointState, "/joint_states", 10)

    def publish_state(self, age_s: float = 0.0, position: list[float] | None = None) -> None:
        msg = JointState(name=NAMES, position=position or [1.2, 1.3, 1.1, 1.1, 0.007],
                         velocity=[0.0] * 5, effort=[0.0] * 5)
        now = self.node.get_clock().now().nanoseconds - int(age_s * 1e9)
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(now, 1_000_000_000)
        self.states.publish(msg)


def wait_for_connection(ros: RosHarness, peer: Peer, node: NNMPCNode) -> None:
    assert ros.spin_until(lambda: peer.states.get_subscription_count() > 0
                          and node.cmd_pub.get_subscription_count() > 0, 5.0), "discovery did not complete"


@contextlib.contextmanager
def node_and_peer(ros: RosHarness, model_file: Path, **params: object) -> Iterator[tuple[NNMPCNode, Peer]]:
    """The node under test and a peer, spun by ``ros``; both destroyed afterwards."""
    node = ros.add(make_node(ros.context, model_file, **params))
    peer = Peer(ros.context)
    ros.add(peer.node)
    try:
        yield node, peer
    finally:
        ros.remove(node)
        ros.remove(peer.node)


def test_node_commands_on_a_state(ros: RosHarness, model_file: Path) -> None:
    # the cycle mode's configuration: the trajectory starts at the measured state and carries the committed command
    with node_and_peer(ros, model_file, delay_steps=1, delay_fraction=0.0) as (node, peer):
        wait_for_connection(ros, peer, node)
        peer.publish_state()
        assert ros.spin_until(lambda: bool(peer.commands) and bool(peer.status) and bool(peer.predicted), 5.0)
        command = peer.commands[0]
        assert len(command) == 4 and all(np.isfinite(command))
        assert all(lo <= u <= hi for u, lo, hi in zip(command, node.config.u_min, node.config.u_max, strict=True))
        keys = {kv.key for kv in peer.status[0].values}
        assert {"solve_ms", "nfev", "cost", "max_violation", "fallbacks", "solver", "now", "evals", "integral",
                "torque_offset", "bias"} <= keys
        values = {kv.key: kv.value for kv in peer.status[0].values}
        assert len(values["torque_offset"].split(",")) == 4 and float(values["now"]) > 0
        traj = peer.predicted[0]
        # from the measured state: 1 delay step (the committed command) + the plan's 7 steps + its start
        assert node.config.delay_steps == 1
        assert traj.joint_names == NAMES[:4] and len(traj.points) == 9
        np.testing.assert_allclose(traj.points[0].positions, [1.2, 1.3, 1.1, 1.1])
        times = [p.time_from_start.sec + p.time_from_start.nanosec * 1e-9 for p in traj.points]
        np.testing.assert_allclose(times, 0.05 * np.arange(9), atol=1e-9)
        np.testing.assert_allclose(traj.points[0].effort, [0.0] * 4)  # nothing committed before the first solve
        np.testing.assert_allclose(traj.points[1].effort, command)  # the plan's u_0 takes effect one period later
        assert ros.spin_until(lambda: bool(peer.diagnostics), 3.0)


def test_status_records_what_reproduces_each_solve(ros: RosHarness, model_file: Path) -> None:
    """Each solve's status carries the controller memory it started from, its plan, cost and command at full
    precision: a fresh controller that restores that memory and solves the same inputs plans the same (this process,
    this machine: exact)."""
    import json

    from reach_nnmpc.model.modelfile import load_model
    from reach_nnmpc.mpc.controller import NNMPC
    from reach_nnmpc.mpc.memory import ControllerMemory

    with node_and_peer(ros, model_file, max_solve_ms=1000.0) as (node, peer):
        wait_for_connection(ros, peer, node)
        positions = [[1.2, 1.3, 1.1, 1.1, 0.007], [1.21, 1.31, 1.1, 1.12, 0.007], [1.23, 1.33, 1.11, 1.14, 0.007]]
        for k, position in enumerate(positions):
            peer.publish_state(position=position)
            assert ros.spin_until(lambda k=k: len(peer.status) > k, 5.0)
        values = {kv.key: kv.value for kv in peer.status[-1].values}
        memory = ControllerMemory.from_dict(json.loads(values["memory"]))
        assert memory.last_state is not None and len(memory.sent) == 2  # two solves before this one
        replica = NNMPC(load_model(model_file).fast, node.config)
        replica.restore(memory)
        inputs = json.loads(values["inputs"])
        assert inputs["q"] == positions[-1][:4]
        # the reference it was given: the shaped move's rows towards the reference (reference_shaping), which
        # started from the first measured position
        assert node.config.reference_shaping and np.shape(inputs["r_q"]) == (node.config.reference_rows, 4)
        start, target = np.asarray(positions[0][:4]), np.array([1.7, 1.8, 1.6, 1.6])
        progress = (np.asarray(inputs["r_q"]) - start) / (target - start)
        assert np.all(progress[0] > 0) and np.all(progress[-1] < 1) and np.all(np.diff(progress, axis=0) > 0)
        result = replica.solve(inputs["q"], inputs["dq"], inputs["r_q"], inputs["r_dq"], now=float(values["now"]),
                               reference_changed=inputs["reference_changed"])
        np.testing.assert_array_equal(result.plan, np.asarray(json.loads(values["plan"])))
        assert result.cost == float(values["cost_exact"])
        np.testing.assert_array_equal(result.u, json.loads(values["command"]))
        np.testing.assert_array_equal(result.u, peer.commands[-1])


def test_the_default_delay_is_the_same_cycle_one(ros: RosHarness, model_file: Path) -> None:
    # the default: the same-cycle command of the driver's command_sync: immediate
    with node_and_peer(ros, model_file) as (node, peer):
        assert (node.config.delay_steps, node.config.delay_fraction) == (0, SAME_CYCLE_DELAY_FRACTION)
        wait_for_connection(ros, peer, node)
        peer.publish_state()
        assert ros.spin_until(lambda: bool(peer.predicted), 5.0)
        assert len(peer.predicted[0].points) == 8  # no delay steps: the plan, from the state α of a period ahead


def test_stale_state_stops_commands(ros: RosHarness, model_file: Path) -> None:
    with node_and_peer(ros, model_file, state_timeout=0.2, diagnostics_period=0.2) as (node, peer):
        wait_for_connection(ros, peer, node)
        peer.publish_state(age_s=1.0)  # a state from a second ago: stale, not commanded on
        assert ros.spin_until(lambda: node._stale_skipped == 1, 5.0)
        assert peer.commands == []
        peer.publish_state()
        assert ros.spin_until(lambda: len(peer.commands) == 1, 5.0)
        assert node._stale_skipped == 1  # the fresh state was not counted stale
        peer.diagnostics.clear()

        def latest() -> DiagnosticStatus | None:
            mine = [s for d in peer.diagnostics for s in d.status if s.name == "nnmpc_node: controller"]
            return mine[-1] if mine else None

        def not_commanding() -> bool:
            status = latest()
            return status is not None and {kv.key: kv.value for kv in status.values}["commanding"] == "false"

        # no new states: no new commands, diagnostics say so
        assert ros.spin_until(not_commanding, 5.0), latest()
        last = latest()
        assert last is not None and last.level == DiagnosticStatus.WARN
        assert len(peer.commands) == 1
        peer.publish_state(position=[float("nan"), 1.3, 1.1, 1.1, 0.0])  # a NaN state is rejected
        assert ros.spin_until(lambda: node._rejected == 1, 5.0)
        assert len(peer.commands) == 1


def test_pid_baseline_mode_commands_without_a_model(ros: RosHarness, model_file: Path) -> None:
    pid = {"controller": "pid", "model_path": "/nonexistent/not-needed.npz"}
    with node_and_peer(ros, model_file, **pid) as (node, peer):
        wait_for_connection(ros, peer, node)
        peer.publish_state()
        assert ros.spin_until(lambda: bool(peer.commands) and bool(peer.status), 5.0)
        assert len(peer.commands[0]) == 4 and peer.commands[0][1] > 0  # pushes D up towards its target
        assert {kv.key: kv.value for kv in peer.status[0].values}["solver"] == "pid"


@pytest.mark.parametrize(("params", "match"), [
    ({"controller": "lqr"}, "controller"),
    ({"q1": [1.0, 2.0]}, "q1 has 2 values"),
    ({"solver": "ipopt"}, "unknown solver"),
    ({"horizon": 0}, "horizon"),
    ({"reference": [1.0, 2.0]}, "reference"),
    ({"state_timeout": -1.0}, "state_timeout"),
    ({"max_evals": "many"}, "max_evals"),
    ({"model_path": "/nonexistent/model.npz"}, "does not exist"),
    ({"dt": 0.1}, "dt"),
    ({"delay_steps": -1}, "delay_steps"),
    ({"mount": "sideways"}, "mount"),
])
def test_bad_parameter_is_a_clear_error(ros: RosHarness, model_file: Path, params: dict[str, object],
                                        match: str) -> None:
    with pytest.raises(ParameterError, match=match):
        make_node(ros.context, model_file, **params)


def test_main_exits_non_zero_on_a_bad_parameter(model_file: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code = nnmpc_node.main(["--ros-args", "-p", f"model_path:={model_file}", "-p", "q1:=[1.0]"])
    assert code == 2
    assert "bad parameter" in capsys.readouterr().err


def test_the_effective_configuration_is_latched_with_the_model_checksum(ros: RosHarness, model_file: Path) -> None:
    """A subscriber that comes late (a logger) still gets ~/config: every MPCConfig field as the node runs it (its
    parameters over the tuned defaults) and the model file's sha256 — what a replay of the bag must use."""
    import dataclasses
    import hashlib
    import json

    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String

    from reach_nnmpc.mpc.config import MPCConfig

    node = ros.add(make_node(ros.context, model_file, q2=[1.0, 2.0, 3.0, 4.0]))
    got: list[str] = []
    late = ros.add(rclpy.create_node("late_subscriber", context=ros.context))
    try:
        late.create_subscription(String, "/nnmpc_node/config", lambda m: got.append(m.data), QoSProfile(
            depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL))
        assert ros.spin_until(lambda: bool(got), 5.0), "no latched ~/config"
        recorded = json.loads(got[0])
        assert set(recorded["config"]) == {f.name for f in dataclasses.fields(MPCConfig)}
        assert recorded["config"]["q2"] == [1.0, 2.0, 3.0, 4.0] and recorded["config"]["solver"] == "slsqp"
        assert recorded["model_sha256"] == hashlib.sha256(model_file.read_bytes()).hexdigest()
        assert recorded["controller"] == "nnmpc" and recorded["adaptation"] is None
    finally:
        ros.remove(late)
        ros.remove(node)
