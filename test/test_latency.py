"""The loop-latency reader (replay/latency.py): exact on a synthetic capture, plausible on a recorded demo, clear
errors on bags it cannot read."""

from __future__ import annotations

from pathlib import Path

import pytest
from test_recording import T0, joint_state, serial_bytes, write_stack_bag

from reach_nnmpc.driver.protocol import PacketID, encode_float_packet, encode_packet
from reach_nnmpc.interfaces import JOINT_STATES_TOPIC, SERIAL_TX_TOPIC
from reach_nnmpc.recording.writer import BagWriter
from reach_nnmpc.replay.latency import command_latency

DATA = Path(__file__).resolve().parent / "data"
MS = 1_000_000
REQUEST = b"".join(encode_packet(d, PacketID.REQUEST, (PacketID.POSITION, PacketID.VELOCITY, PacketID.CURRENT))
                   for d in (5, 4, 3, 2, 1))
CURRENTS = b"".join(encode_float_packet(d, PacketID.CURRENT, 100.0) for d in (5, 4, 3, 2))


def _capture(path: Path, cycles: list[tuple[int, int | None]]) -> None:
    """Per 50 ms cycle: the request at its start, the state 15 ms later, then the currents ``ms`` after the state
    (None: no command for this state)."""
    with BagWriter(path) as bag:
        bag.add_topic(SERIAL_TX_TOPIC, "std_msgs/msg/UInt8MultiArray")
        bag.add_topic(JOINT_STATES_TOPIC, "sensor_msgs/msg/JointState")
        for k, (_, after_state) in enumerate(cycles):
            t = T0 + k * 50 * MS
            bag.write(SERIAL_TX_TOPIC, serial_bytes(REQUEST), t, t)
            bag.write(JOINT_STATES_TOPIC, joint_state(k), t + 15 * MS, t + 15 * MS)
            if after_state is not None:
                at = t + 15 * MS + after_state * MS
                bag.write(SERIAL_TX_TOPIC, serial_bytes(CURRENTS), at, at)


def test_latencies_of_a_synthetic_capture_are_exact(tmp_path: Path) -> None:
    _capture(tmp_path / "bag", [(0, 10), (1, 12), (2, None), (3, 10), (4, 40)])
    latency = command_latency(tmp_path / "bag")
    assert latency.state_to_current_ms.tolist() == pytest.approx([10, 12, 10, 40])
    wire_ms = len(CURRENTS) * 10 / 115200 * 1000  # 8N1: 10 bits per byte
    assert latency.request_to_current_ms.tolist() == pytest.approx([25 + wire_ms, 27 + wire_ms, 25 + wire_ms,
                                                                    55 + wire_ms])
    assert latency.skipped_states == 1
    summary = latency.summary()
    assert summary["commands"] == 4 and summary["dead_time_periods_p50"] == pytest.approx((26 + wire_ms) / 50)


def test_a_recorded_cycle_mode_demo_has_one_period_of_dead_time() -> None:
    """command_sync: cycle sends at the next cycle's start: ~1 period from the request, less from the state (the
    replies take ~14 ms of wire time). Bounds with margin: a recorded bag, no live timing."""
    summary = command_latency(DATA / "wrench").summary()
    assert summary["commands"] >= 50
    assert 0.8 < summary["dead_time_periods_p50"] < 1.2
    assert 15.0 < summary["state_to_current_ms_p50"] < 50.0


def test_bags_it_cannot_read_are_clear_errors(tmp_path: Path) -> None:
    write_stack_bag(tmp_path / "no_capture", seconds=0.2)
    with pytest.raises(ValueError, match=r"no /driver_node/serial/tx .*capture_serial"):
        command_latency(tmp_path / "no_capture")
    _capture(tmp_path / "no_commands", [(0, None), (1, None)])
    with pytest.raises(ValueError, match="no CURRENT setpoint"):
        command_latency(tmp_path / "no_commands")
