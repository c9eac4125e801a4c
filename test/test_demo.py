"""The README's main job, end to end in several processes (emulator, driver_node, nnmpc_node, logger_node), and
the bag it leaves read back by two independent readers (rosbags with the Jazzy typestore, and the mcap library)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("rclpy")
rosbags_highlevel = pytest.importorskip("rosbags.highlevel")
rosbags_typesys = pytest.importorskip("rosbags.typesys")

pytestmark = [pytest.mark.ros, pytest.mark.slow]

DEMO_KEYS = {"settling_time_s", "overshoot_pct", "steady_state_error", "rmse", "solve_ms_p50", "solve_ms_p99",
             "fallbacks"}


@pytest.fixture(scope="module")
def demo_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict, Path]:
    out = tmp_path_factory.mktemp("demo")
    env = dict(os.environ, MPLBACKEND="Agg")  # the session's ROS_DOMAIN_ID and UDPv4 (test/conftest.py)
    result = subprocess.run(
        [sys.executable, "-m", "reach_nnmpc.cli", "demo", "--payload", "wrench", "--duration", "4",
         "--out", str(out), "--json"],
        capture_output=True, text=True, timeout=240, env=env,
    )
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-4000:]
    summary = json.loads(result.stdout.strip().splitlines()[-1])
    return summary, out


def test_demo_prints_the_summary_with_its_keys(demo_run: tuple[dict, Path]) -> None:
    summary, out = demo_run
    assert summary.keys() >= DEMO_KEYS
    for key in ("settling_time_s", "overshoot_pct", "steady_state_error", "rmse"):
        assert len(summary[key]) == 4, key
    assert summary["solves"] > 40  # ~20 Hz for 4 s
    assert (out / "step_response.png").stat().st_size > 10_000
    assert json.loads((out / "summary.json").read_text())["bag"] == summary["bag"]


def test_demo_bag_opens_with_rosbags_and_every_message_decodes(demo_run: tuple[dict, Path]) -> None:
    summary, _ = demo_run
    bag = Path(summary["bag"])
    typestore = rosbags_typesys.get_typestore(rosbags_typesys.Stores.ROS2_JAZZY)
    counts: dict[str, int] = {}
    last = 0
    with rosbags_highlevel.AnyReader([bag], default_typestore=typestore) as reader:
        for connection, log_time, raw in reader.messages():
            reader.deserialize(raw, connection.msgtype)
            counts[connection.topic] = counts.get(connection.topic, 0) + 1
            assert log_time >= last, "log times out of order"
            last = log_time
        by_topic = {c.topic: c.msgtype for c in reader.connections}
    assert by_topic["/joint_states"] == "sensor_msgs/msg/JointState"
    assert by_topic["/effort_controller/commands"] == "std_msgs/msg/Float64MultiArray"
    assert by_topic["/driver_node/serial/rx"] == "std_msgs/msg/UInt8MultiArray"
    assert by_topic["/diagnostics"] == "diagnostic_msgs/msg/DiagnosticArray"
    assert counts == {k: v for k, v in summary["message_counts"].items() if v}


def test_demo_bag_holds_the_markers_and_the_robot_description(demo_run: tuple[dict, Path]) -> None:
    """Decoded by rosbags: the controller's markers (the arm, its plan, the target in base_link) and the URDF."""
    import xml.etree.ElementTree as ET

    summary, _ = demo_run
    typestore = rosbags_typesys.get_typestore(rosbags_typesys.Stores.ROS2_JAZZY)
    markers, descriptions = [], []
    with rosbags_highlevel.AnyReader([Path(summary["bag"])], default_typestore=typestore) as reader:
        wanted = [c for c in reader.connections if c.topic in ("/nnmpc_node/markers", "/robot_description")]
        assert {c.msgtype for c in wanted} == {"visualization_msgs/msg/MarkerArray", "std_msgs/msg/String"}
        for connection, _, raw in reader.messages(connections=wanted):
            message = reader.deserialize(raw, connection.msgtype)
            (markers if connection.topic == "/nnmpc_node/markers" else descriptions).append(message)
    assert len(markers) > 10  # every markers_period (0.1 s) of the 4 s run
    namespaces = {m.ns for array in markers for m in array.markers}
    assert {"arm", "joints", "plan", "target"} <= namespaces
    assert {m.header.frame_id for array in markers for m in array.markers} == {"base_link"}
    [description] = descriptions  # latched: published once, recorded once
    joints = {j.get("name") for j in ET.fromstring(description.data).iter("joint")}
    assert {"axis_e", "axis_d", "axis_c", "axis_b", "axis_a"} <= joints


def _layout_topics(layout: dict) -> set[str]:
    topics: set[str] = set()
    for config in layout["configById"].values():
        topics |= {path["value"].split(".")[0] for path in config.get("paths", [])}
        topics |= set(config.get("topics", {}))
        if "topicToRender" in config:
            topics.add(config["topicToRender"])
    return topics


def _layout_panels(tree: object) -> set[str]:
    if isinstance(tree, str):
        return {tree}
    assert isinstance(tree, dict)
    return _layout_panels(tree["first"]) | _layout_panels(tree["second"])


def test_every_topic_of_the_foxglove_layout_is_in_the_demo_bag(demo_run: tuple[dict, Path]) -> None:
    """config/foxglove/reach_nnmpc.json opens the demo's bag: each panel it places is configured, and each topic a
    panel shows was recorded."""
    summary, _ = demo_run
    layout = json.loads((Path(__file__).resolve().parents[1] / "config" / "foxglove" / "reach_nnmpc.json")
                        .read_text())
    assert _layout_panels(layout["layout"]) == set(layout["configById"])
    recorded = {topic for topic, count in summary["message_counts"].items() if count}
    topics = _layout_topics(layout)
    assert {"/nnmpc_node/markers", "/robot_description", "/joint_states", "/diagnostics"} <= topics
    assert topics <= recorded, topics - recorded


def test_demo_bag_counts_match_what_was_published(demo_run: tuple[dict, Path]) -> None:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    summary, _ = demo_run
    bag = Path(summary["bag"])
    (mcap_file,) = bag.glob("*.mcap")
    diagnostics: list[tuple[int, dict[str, int]]] = []  # (publish time, driver counters)
    state_times: list[int] = []
    applied_times: list[int] = []
    with mcap_file.open("rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        statistics = reader.get_summary().statistics
        for _schema, channel, message, decoded in reader.iter_decoded_messages():
            if channel.topic == "/joint_states":
                state_times.append(message.publish_time)
            elif channel.topic == "/driver_node/applied_effort":
                applied_times.append(message.publish_time)
            elif channel.topic == "/diagnostics":
                for status in decoded.status:
                    if status.name == "reach_nnmpc/driver":
                        counters = {kv.key: int(kv.value) for kv in status.values if kv.value.isdigit()}
                        diagnostics.append((message.publish_time, counters))
    assert statistics.message_count == sum(summary["message_counts"].values())
    # What the driver says it published between two of its /diagnostics is what the bag holds between them (the
    # logger may have found a topic late, so the comparison starts at the first diagnostics, not at 0). The window is
    # taken by publish time (the DDS source timestamp, stamped in the driver as it sends), not by log time: the
    # driver's single-threaded executor counts and sends a state or command before or after a diagnostics message,
    # never during, while the logger may receive them in either order after a stall. One message either way of slack.
    assert len(diagnostics) >= 2
    (t_first, first), (t_last, last) = diagnostics[0], diagnostics[-1]
    for times, key in ((state_times, "states_published"), (applied_times, "commands_applied")):
        logged = sum(t_first < t <= t_last for t in times)
        assert abs(logged - (last[key] - first[key])) <= 1, (key, logged, last[key] - first[key])


def test_the_demo_bag_replays_exactly_on_the_machine_that_recorded_it(demo_run: tuple[dict, Path]) -> None:
    """Recorded and replayed in the same run (same machine, same software): the solver re-run on every recorded
    problem gives the recorded command to 1e-6 N·m; the portable check passes too."""
    from reach_nnmpc.replay.controller import replay_controller

    summary, _ = demo_run
    exact = replay_controller(summary["bag"], mode="exact")
    assert exact.ok, exact.format()
    # a solve the wall clock cut (SQP under load) cannot be re-run exactly: skipped, but never most of them
    assert exact.solves_compared >= 0.8 * exact.solves_recorded >= 40, exact.format()
    checked = replay_controller(summary["bag"])
    assert checked.ok and checked.solves_compared == checked.solves_recorded, checked.format()


def test_demo_bag_replays_through_the_driver_exactly(demo_run: tuple[dict, Path]) -> None:
    """The driver replay (tier 4) of a fresh recording, whenever the logger began: when its capture overlaps
    driver_node's start-up (configure's info request, activate's hold and the jaws' current limits), the replayed
    driver makes those writes too."""
    from reach_nnmpc.replay.driver import replay_driver

    summary, _ = demo_run
    report = replay_driver(summary["bag"])
    assert report.ok, report.format()
    assert report.states_compared > 40 and report.port_mismatches == 0
