"""``reach-nnmpc collect`` in lockstep: a short run gives a readable rosbag2 bag, a summary and a plot."""

from __future__ import annotations

import json
import threading
from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from reach_nnmpc.arm import ALPHA5_JOINTS, CONTROLLED_JOINTS
from reach_nnmpc.cli import main
from reach_nnmpc.interfaces import APPLIED_EFFORT_TOPIC, EFFORT_COMMANDS_TOPIC, JOINT_STATES_TOPIC
from reach_nnmpc.loop.collect import EPOCH_NS, PLOT_FILE, SUMMARY_FILE

from waits import wait_for

DURATION = 20.0
RATE = 20.0


def _collect(out: Path, *extra: str) -> int:
    return main(["collect", "--duration", str(DURATION), "--out", str(out), "--no-progress", *extra])


def _messages(bag: Path) -> dict[str, list[tuple[int, object]]]:
    out: dict[str, list[tuple[int, object]]] = {}
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        for connection, stamp, raw in reader.messages():
            out.setdefault(connection.topic, []).append((stamp, reader.deserialize(raw, connection.msgtype)))
    return out


@pytest.fixture(scope="module")
def bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("collect") / "bag"
    assert _collect(out, "--payload", "wrench", "--seed", "4") == 0  # 0 = no limit violation
    return out


def test_bag_has_the_expected_topics_and_counts(bag: Path) -> None:
    periods = int(DURATION * RATE)
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        topics = {c.topic: (c.msgtype, c.msgcount) for c in reader.connections}
        assert reader.start_time == EPOCH_NS  # simulated time from the fixed epoch
    assert topics == {
        JOINT_STATES_TOPIC: ("sensor_msgs/msg/JointState", periods),
        EFFORT_COMMANDS_TOPIC: ("std_msgs/msg/Float64MultiArray", periods),
        APPLIED_EFFORT_TOPIC: ("std_msgs/msg/Float64MultiArray", periods),
    }


def test_messages_carry_all_joints_in_si_units(bag: Path) -> None:
    messages = _messages(bag)
    states = messages[JOINT_STATES_TOPIC]
    stamps = np.array([stamp for stamp, _ in states])
    np.testing.assert_array_equal(np.diff(stamps), np.full(len(stamps) - 1, int(1e9 / RATE)))
    first: object = states[0][1]
    assert list(first.name) == [j.name for j in ALPHA5_JOINTS]  # type: ignore[attr-defined]
    positions = np.array([msg.position for _, msg in states])  # type: ignore[attr-defined]
    for k, joint in enumerate(ALPHA5_JOINTS):
        scale = 1e-3 if joint.prismatic else 1.0  # jaws in m
        assert np.all(positions[:, k] >= joint.position_min * scale)
        assert np.all(positions[:, k] <= joint.position_max * scale)
    applied = np.array([msg.data for _, msg in messages[APPLIED_EFFORT_TOPIC]])  # type: ignore[attr-defined]
    requested = np.array([msg.data for _, msg in messages[EFFORT_COMMANDS_TOPIC]])  # type: ignore[attr-defined]
    assert applied.shape == requested.shape == (len(states), len(CONTROLLED_JOINTS))
    limits = np.array([j.torque_limit for j in ALPHA5_JOINTS[:4]])
    assert np.all(np.abs(applied) <= limits + 1e-6)
    np.testing.assert_allclose(applied, requested, atol=1e-4)  # within limits: only the float32 mA rounding
    assert np.ptp(positions[:, :4], axis=0).min() > 0.3  # every joint moved


def test_summary_and_plot(bag: Path) -> None:
    summary = json.loads((bag / SUMMARY_FILE).read_text())
    assert summary["limit_violations"] == 0
    assert summary["samples"] == int(DURATION * RATE)
    assert summary["speedup"] > 0  # reported, never judged here: wall-clock speed is bench/ material
    assert set(summary["joints"]) == set(CONTROLLED_JOINTS)
    assert all(0.0 < j["coverage"] <= 1.0 for j in summary["joints"].values())
    assert (bag / PLOT_FILE).stat().st_size > 10_000


def test_collect_is_deterministic_for_a_seed(tmp_path: Path) -> None:
    args = ("--seed", "9", "--no-plot", "--duration", "3")
    assert main(["collect", "--out", str(tmp_path / "a"), "--no-progress", *args]) == 0
    assert main(["collect", "--out", str(tmp_path / "b"), "--no-progress", *args]) == 0
    a, b = _messages(tmp_path / "a"), _messages(tmp_path / "b")
    assert a.keys() == b.keys()
    for topic in a:
        assert [s for s, _ in a[topic]] == [s for s, _ in b[topic]]
        assert [repr(m) for _, m in a[topic]] == [repr(m) for _, m in b[topic]]


def test_collect_refuses_a_bad_payload(tmp_path: Path) -> None:
    assert _collect(tmp_path / "x", "--payload", "anvil") == 2  # cli: a clear one-line error
    assert not (tmp_path / "x").exists()


def test_collect_over_a_port_holds_the_arm_when_replies_stop(tmp_path: Path) -> None:
    """On a real port the excitation must not keep a random torque running once the arm stops answering."""
    from reach_nnmpc.driver.protocol import PacketID
    from reach_nnmpc.sim.emulator import ArmEmulator
    from reach_nnmpc.sim.faults import FaultConfig
    from reach_nnmpc.sim.simple_plant import SimplePlant

    faults = FaultConfig()
    with ArmEmulator(SimplePlant(), faults=faults) as emulator:
        port = emulator.start()
        done = threading.Event()

        def silence_after_the_first_commands() -> None:
            # Replies stop 0.5 s after the excitation's first command, not at a wall-clock time: on a loaded
            # machine collect can take longer than that to start.
            while not emulator.received(PacketID.CURRENT) and not done.wait(0.01):
                pass
            if not done.wait(0.5):
                faults.drop_rate = 1.0

        silence = threading.Thread(target=silence_after_the_first_commands, daemon=True)
        silence.start()
        try:
            code = main(["collect", "--duration", "2.5", "--out", str(tmp_path / "port"), "--port", port,
                         "--no-progress", "--no-plot"])
        finally:
            done.set()
            silence.join()
        # The final hold is written just before the port closes; the emulator's reader thread may not have taken
        # it off the pty yet when collect returns, so wait for the bytes (a deadline, not a timing assertion).
        def holds() -> int:
            return len([p for p in emulator.received(PacketID.VELOCITY) if p.float() == 0.0])

        wait_for(lambda: holds() >= 2 * len(ALPHA5_JOINTS), timeout=2.0)
        currents = emulator.received(PacketID.CURRENT)
        held = holds()
    assert code in (0, 1)
    assert currents, "the excitation never commanded the arm"
    # Held (VELOCITY 0 to every joint) while the replies were missing, and again at the end of the run.
    assert held >= 2 * len(ALPHA5_JOINTS)
