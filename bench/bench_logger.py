"""Logger throughput: BagWriter alone, and logger_node end to end against the stack's load.

    .venv/bin/python bench/bench_logger.py [--seconds 10] [--burst-seconds 4]

Stack load: 20 Hz /joint_states, 20 Hz commands, 1 Hz /diagnostics, ~40 Hz serial capture (UInt8MultiArray)
= 81 messages/s. Reported: BagWriter messages/s and MB/s (zstd), logger_node loss at the stack's load, the
logger's sustained rate under a publishing burst, and the headroom factor (sustained rate / stack rate).
Results go to bench/results/logger.json.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, UInt8MultiArray

from reach_nnmpc.recording.reader import BagReader
from reach_nnmpc.recording.writer import BagWriter

ROOT = Path(__file__).resolve().parents[1]
STACK_RATE = 20 + 20 + 1 + 40  # messages/s
DOMAIN = int(os.environ.get("ROS_DOMAIN_ID") or 150 + os.getpid() % 80)  # the caller's domain when set


def joint_state(i: int) -> JointState:
    msg = JointState(name=["axis_e", "axis_d", "axis_c", "axis_b", "axis_a"])
    msg.position = [0.001 * i] * 5
    msg.velocity = [0.01] * 5
    msg.effort = [0.1] * 5
    return msg


def diagnostics(i: int) -> DiagnosticArray:
    values = [KeyValue(key=f"key_{k}", value=str(i * k)) for k in range(12)]
    return DiagnosticArray(status=[DiagnosticStatus(name="driver_node: link", message="ok", values=values)])


def serial_rx(i: int) -> UInt8MultiArray:
    return UInt8MultiArray(data=bytes((i + k) % 256 for k in range(30)))


def bench_writer(seconds: float) -> dict[str, Any]:
    payloads = [
        ("/joint_states", "sensor_msgs/msg/JointState", serialize_message(joint_state(1))),
        ("/effort_controller/commands", "std_msgs/msg/Float64MultiArray",
         serialize_message(Float64MultiArray(data=[0.1, 0.2, 0.3, 0.4]))),
        ("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", serialize_message(diagnostics(1))),
        ("/driver_node/serial/rx", "std_msgs/msg/UInt8MultiArray", serialize_message(serial_rx(1))),
    ]
    with tempfile.TemporaryDirectory() as tmp:
        bag = BagWriter(Path(tmp) / "bench")
        for topic, msgtype, _ in payloads:
            bag.add_topic(topic, msgtype)
        n = 0
        start = time.perf_counter()
        t_ns = time.time_ns()
        while time.perf_counter() - start < seconds:
            for _ in range(1000):
                topic, _, data = payloads[n % 4]
                bag.write(topic, data, t_ns + n * 1000)
                n += 1
        bag.close()
        elapsed = time.perf_counter() - start
        size = sum(p.stat().st_size for p in bag.files)
    return {
        "messages": n,
        "seconds": round(elapsed, 3),
        "messages_per_s": round(n / elapsed),
        "payload_mb_per_s": round(bag.byte_count / elapsed / 1e6, 2),
        "file_mb_per_s": round(size / elapsed / 1e6, 2),
        "compression_ratio": round(bag.byte_count / size, 2),
        "headroom_vs_stack": round(n / elapsed / STACK_RATE),
    }


class Publishers:
    def __init__(self) -> None:
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=DOMAIN)
        self.node = rclpy.create_node("logger_bench", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self.js = self.node.create_publisher(JointState, "/joint_states", reliable)
        self.cmd = self.node.create_publisher(Float64MultiArray, "/effort_controller/commands", reliable)
        self.diag = self.node.create_publisher(DiagnosticArray, "/bench/diagnostics", 10)
        self.rx = self.node.create_publisher(UInt8MultiArray, "/driver_node/serial/rx", QoSProfile(depth=100))
        self.burst = self.node.create_publisher(JointState, "/bench/burst", QoSProfile(depth=100))

    def wait_matched(self, timeout: float = 30.0) -> None:
        end = time.monotonic() + timeout
        pubs = (self.js, self.cmd, self.diag, self.rx, self.burst)
        while not all(p.get_subscription_count() > 0 for p in pubs):
            if time.monotonic() > end:
                raise RuntimeError("logger_node did not subscribe")
            self.executor.spin_once(timeout_sec=0.05)
        time.sleep(0.5)

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


def stack_load(pubs: Publishers, seconds: float) -> dict[str, int]:
    sent = {"/joint_states": 0, "/effort_controller/commands": 0, "/bench/diagnostics": 0, "/driver_node/serial/rx": 0}
    tick = 1.0 / 40
    start = time.monotonic()
    for k in range(int(seconds * 40)):
        pubs.rx.publish(serial_rx(k))
        sent["/driver_node/serial/rx"] += 1
        if k % 2 == 0:
            pubs.js.publish(joint_state(k))
            pubs.cmd.publish(Float64MultiArray(data=[0.1, 0.2, 0.3, 0.4]))
            sent["/joint_states"] += 1
            sent["/effort_controller/commands"] += 1
        if k % 40 == 0:
            pubs.diag.publish(diagnostics(k))
            sent["/bench/diagnostics"] += 1
        while time.monotonic() < start + (k + 1) * tick:
            pubs.executor.spin_once(timeout_sec=0.002)
    return sent


def burst(pubs: Publishers, seconds: float) -> tuple[int, float]:
    """Publish as fast as this Python publisher can; returns (sent, seconds)."""
    msg = joint_state(0)
    sent = 0
    start = time.monotonic()
    while time.monotonic() - start < seconds:
        pubs.burst.publish(msg)
        sent += 1
        if sent % 50 == 0:
            pubs.executor.spin_once(timeout_sec=0)
    return sent, time.monotonic() - start


def bench_node(seconds: float, burst_seconds: float) -> dict[str, Any]:
    env = {**os.environ, "FASTDDS_BUILTIN_TRANSPORTS": "UDPv4", "ROS_DOMAIN_ID": str(DOMAIN)}
    os.environ.update({"FASTDDS_BUILTIN_TRANSPORTS": "UDPv4", "ROS_DOMAIN_ID": str(DOMAIN)})
    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(tmp) / "bench"
        proc = subprocess.Popen(
            [sys.executable, "-m", "reach_nnmpc.nodes.logger_node", "--ros-args", "-p", f"output_dir:={bag}",
             "-p", "discovery_period_s:=0.5", "-p", "exclude_topics:=[/rosout, /parameter_events, /diagnostics]"],
            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )
        pubs = Publishers()
        try:
            pubs.wait_matched()
            sent = stack_load(pubs, seconds)
            pubs.executor.spin_once(timeout_sec=1.0)
            time.sleep(1.0)
            burst_sent, burst_s = burst(pubs, burst_seconds)
            time.sleep(2.0)
            proc.send_signal(signal.SIGTERM)
            proc.communicate(timeout=30)
        finally:
            if proc.poll() is None:
                proc.kill()
            pubs.close()
        reader = BagReader(bag)
        counts = reader.message_counts
        burst_times = [m.log_time_ns for m in reader.messages(["/bench/burst"])]
        stack_bytes = sum(len(m.data) for m in reader.messages(list(sent)))
    received = {t: counts.get(t, 0) for t in sent}
    burst_received = len(burst_times)
    span = (burst_times[-1] - burst_times[0]) / 1e9 if burst_received > 1 else burst_s
    sustained = burst_received / max(span, burst_s)
    return {
        "stack_load_seconds": seconds,
        "stack_sent": sent,
        "stack_recorded": received,
        "stack_lost": sum(sent.values()) - sum(received.values()),
        "stack_payload_kb_per_s": round(stack_bytes / seconds / 1e3, 2),
        "burst_sent": burst_sent,
        "burst_publish_rate": round(burst_sent / burst_s),
        "burst_recorded": burst_received,
        "burst_lost": burst_sent - burst_received,
        "sustained_messages_per_s": round(sustained),
        "sustained_mb_per_s": round(sustained * len(serialize_message(joint_state(0))) / 1e6, 3),
        "headroom_vs_stack": round(sustained / STACK_RATE, 1),
        "note": "the burst is limited by whichever is slower: this Python publisher or the logger; "
                "burst_lost > 0 means the logger (keep_last 100) fell behind",
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seconds", type=float, default=10.0, help="stack-load duration")
    parser.add_argument("--burst-seconds", type=float, default=4.0)
    parser.add_argument("--writer-seconds", type=float, default=2.0)
    parser.add_argument("--output", type=Path, default=ROOT / "bench" / "results" / "logger.json")
    args = parser.parse_args()
    results = {
        "machine": {"python": platform.python_version(), "cpus": os.cpu_count(), "platform": platform.platform()},
        "stack_rate_messages_per_s": STACK_RATE,
        "bag_writer": bench_writer(args.writer_seconds),
    }
    print("BagWriter:", json.dumps(results["bag_writer"]))
    results["logger_node"] = bench_node(args.seconds, args.burst_seconds)
    print("logger_node:", json.dumps(results["logger_node"]))
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(json.dumps(results, indent=2) + "\n")
    print(f"written {args.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
