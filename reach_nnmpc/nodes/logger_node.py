"""logger_node: record topics into a rosbag2 MCAP bag (``ros2 bag play``, rosbags, Foxglove, PlotJuggler open it).

Parameters (defaults: reach_nnmpc.interfaces.LOGGER_PARAMETERS; config/logger.yaml)
  output_dir           the bag directory ("" = ./bags/reach_nnmpc_<time>)
  topics               topics to record (empty = every topic, new ones picked up as they appear)
  exclude_topics       fnmatch patterns never recorded
  split_bytes, split_seconds   start a new .mcap at this size / after this much log time (0 = never; by default
                       every 60 s, so a crash touches only the last file)
  flush_period_s       the longest a message waits in memory (0.5 s): what a hard kill or power cut can lose
  compression          zstd | lz4 | none
  discovery_period_s, diagnostics_period_s, queue_depth (history depth of each subscription)

Topics
  sub  every topic (or `topics`)  serialized (raw=True), QoS matched to the publishers' offered QoS
  pub  /diagnostics               diagnostic_msgs/DiagnosticArray: messages, bytes, topics, dropped, errors, path

log_time = receive time (node clock), publish_time = the publisher's source timestamp. SIGINT, SIGTERM and
exceptions close the bag (summary, statistics, metadata.yaml); an unwritable output path or a full disk is an
error message and a non-zero exit. A hard kill or a power cut loses at most ``flush_period_s`` of messages: on its
next start in the same place (the same ``output_dir``, or beside the default ones) the logger recovers what an
earlier logger left unfinished, as ``reach-nnmpc bag recover`` does, and records on into the same ``output_dir``.
The writing lives in reach_nnmpc.recording (no ROS); this file wires it.
"""

from __future__ import annotations

import errno
import fnmatch
import importlib
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.subscription import Subscription
from rclpy.topic_endpoint_info import TopicEndpointInfo

from reach_nnmpc.interfaces import DIAGNOSTICS, LOGGER_NODE, LOGGER_PARAMETERS, LOGGER_STATUS_NAME
from reach_nnmpc.nodes.params import ParameterError, declare_and_get
from reach_nnmpc.nodes.runner import init_without_signal_handlers, spin_until, stop_on_signals
from reach_nnmpc.recording.bag_metadata import INFINITE_DURATION, BagMetadataError, qos_profiles_yaml
from reach_nnmpc.recording.recover import recover_bag, unfinished_bags
from reach_nnmpc.recording.schemas import SchemaNotFoundError
from reach_nnmpc.recording.writer import BagWriteError, BagWriter

_INFINITE_NS = 2147483647 * 10**9  # rmw durations at or beyond this are "infinite"


DEFAULT_PARENT = "./bags"


def default_output_dir() -> str:
    return f"{DEFAULT_PARENT}/reach_nnmpc_{time.strftime('%Y%m%d-%H%M%S')}"


def message_class(msgtype: str) -> Any:
    """``pkg/msg/Type`` → the generated class, by importlib (``rosidl_runtime_py`` is not in the wheel set)."""
    pkg, kind, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{pkg}.{kind}"), name)


def _duration(ns: int) -> dict[str, int]:
    return dict(INFINITE_DURATION) if ns >= _INFINITE_NS or ns < 0 else {"sec": ns // 10**9, "nsec": ns % 10**9}


def offered_qos(publishers: Sequence[TopicEndpointInfo]) -> list[dict[str, Any]]:
    """The publishers' QoS as rosbag2's offered_qos_profiles entries."""
    out = []
    for info in publishers:
        q = info.qos_profile
        out.append({
            "history": q.history.name.lower(),
            "depth": int(q.depth),
            "reliability": q.reliability.name.lower(),
            "durability": q.durability.name.lower(),
            "deadline": _duration(q.deadline.nanoseconds),
            "lifespan": _duration(q.lifespan.nanoseconds),
            "liveliness": q.liveliness.name.lower(),
            "liveliness_lease_duration": _duration(q.liveliness_lease_duration.nanoseconds),
            "avoid_ros_namespace_conventions": bool(q.avoid_ros_namespace_conventions),
        })
    return out


def subscription_qos(publishers: Sequence[TopicEndpointInfo], depth: int) -> QoSProfile:
    """Compatible with every publisher: reliable / transient_local only when all of them offer it."""
    reliable = all(p.qos_profile.reliability == ReliabilityPolicy.RELIABLE for p in publishers)
    latched = all(p.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in publishers)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


def wanted(topic: str, include: Sequence[str], exclude: Sequence[str]) -> bool:
    """Include list (empty = all visible topics), then fnmatch exclusions; hidden topics (``/_x``) only by name."""
    if any(fnmatch.fnmatchcase(topic, pattern) for pattern in exclude):
        return False
    if include:
        return topic in include
    return not any(part.startswith("_") for part in topic.split("/"))


class LoggerNode(Node):
    def __init__(self, **node_options: Any) -> None:
        super().__init__(LOGGER_NODE, **node_options)
        p = declare_and_get(self, LOGGER_PARAMETERS)
        if p["compression"] not in ("zstd", "lz4", "none"):
            raise ParameterError(f"parameter 'compression' must be zstd, lz4 or none, got {p['compression']!r}")
        for key in ("discovery_period_s", "diagnostics_period_s", "flush_period_s"):
            if p[key] <= 0:
                raise ParameterError(f"parameter {key!r} must be > 0, got {p[key]}")
        self.include: list[str] = [t for t in p["topics"] if t]
        self.exclude: list[str] = [t for t in p["exclude_topics"] if t]
        self.depth: int = max(1, p["queue_depth"])
        self.output = Path(p["output_dir"] or default_output_dir())
        if not p["output_dir"]:  # the default place: finish what earlier loggers there left unfinished
            for earlier in unfinished_bags(Path(DEFAULT_PARENT)):
                self._recover(earlier)
        try:
            self.bag = BagWriter(
                self.output,
                split_bytes=p["split_bytes"] or None,
                split_seconds=p["split_seconds"] or None,
                compression=p["compression"],
                max_chunk_age_s=p["flush_period_s"],
                resume=True,
            )
        except (BagMetadataError, SchemaNotFoundError) as exc:  # an existing output_dir that is no bag of ours
            raise BagWriteError(errno.EEXIST, f"cannot record on into it: {exc}", str(self.output)) from None
        except ValueError as exc:  # a negative split size or duration: the parameters' fault, said as such
            raise ParameterError(str(exc)) from None
        if self.bag.resumed_from:
            self.get_logger().info(f"{self.output} held {self.bag.resumed_from} messages: recording on after them")
        self.subs: dict[str, tuple[Subscription, ReliabilityPolicy]] = {}
        self.skipped: dict[str, str] = {}  # topic -> why it is not recorded
        self.dropped = 0  # messages received but not written
        self.errors = 0
        self.failure: BagWriteError | None = None
        self._t0 = time.monotonic()
        self.diag_pub = self.create_publisher(DiagnosticArray, DIAGNOSTICS, 10)
        self.create_timer(p["discovery_period_s"], self.discover)
        self.create_timer(p["diagnostics_period_s"], self.publish_diagnostics)
        # Messages also arrive in bursts and then stop: the age bound must hold when nothing comes to trigger it.
        self.create_timer(p["flush_period_s"] / 2, self._flush_if_due)
        self.get_logger().info(f"recording to {self.output}")
        self.discover()

    def discover(self) -> None:
        """Subscribe to every wanted topic that has publishers (and re-match QoS when publishers change)."""
        for topic, types in self.get_topic_names_and_types():
            if topic in self.skipped or not wanted(topic, self.include, self.exclude):
                continue
            publishers = self.get_publishers_info_by_topic(topic)
            if not publishers:
                continue
            qos = subscription_qos(publishers, self.depth)
            known = self.subs.get(topic)
            if known is not None:
                if known[1] != qos.reliability:  # a best-effort publisher joined: a reliable sub would miss it
                    self.destroy_subscription(known[0])
                    self.subs[topic] = (self._subscribe(topic, self.bag.topics[topic], qos), qos.reliability)
                continue
            if len(types) != 1:
                self._skip(topic, f"several types {types}")
                continue
            try:
                cls = message_class(types[0])
                self.bag.add_topic(topic, types[0], qos_profiles_yaml(offered_qos(publishers)))
            except (ImportError, AttributeError, ValueError, SchemaNotFoundError) as exc:
                self._skip(topic, f"{types[0]} cannot be recorded: {exc}")
                continue
            self.subs[topic] = (self._subscribe(topic, cls, qos), qos.reliability)
            self.get_logger().info(f"recording {topic} [{types[0]}] ({qos.reliability.name.lower()})")

    def _subscribe(self, topic: str, cls: Any, qos: QoSProfile) -> Subscription:
        if isinstance(cls, str):
            cls = message_class(cls)

        def on_message(data: bytes, info: dict[str, int]) -> None:  # raw=True: CDR bytes + MessageInfo
            self.record(topic, data, info.get("source_timestamp"))

        callback: Any = on_message
        return self.create_subscription(cls, topic, callback, qos, raw=True)

    def _recover(self, bag: Path) -> None:
        try:
            report = recover_bag(bag)
        except (OSError, ValueError) as exc:  # not ours to fix: say so and record anyway
            self.get_logger().warning(f"could not recover the unfinished bag {bag}: {exc}")
            return
        self.get_logger().warning(
            f"recovered the unfinished bag {bag}: {report.message_count} messages in {len(report.files)} file(s)")

    def _flush_if_due(self) -> None:
        try:
            self.bag.flush_if_due()
        except BagWriteError as exc:
            self.failure = exc
            raise

    def record(self, topic: str, data: bytes, publish_time_ns: int | None) -> None:
        try:
            self.bag.write(topic, data, self.get_clock().now().nanoseconds, publish_time_ns or None)
        except BagWriteError as exc:
            self.dropped += 1
            self.failure = exc
            raise

    def _skip(self, topic: str, reason: str) -> None:
        self.skipped[topic] = reason
        self.errors += 1
        self.get_logger().warning(f"not recording {topic}: {reason}")

    def publish_diagnostics(self) -> None:
        elapsed = max(1e-9, time.monotonic() - self._t0)
        level = DiagnosticStatus.OK
        if self.failure or self.errors:
            level = DiagnosticStatus.ERROR if self.failure else DiagnosticStatus.WARN
        values = {
            "messages": self.bag.message_count,
            "messages_on_disk": self.bag.flushed_messages,
            "bytes": self.bag.byte_count,
            "topics": len(self.subs),
            "dropped": self.dropped,
            "errors": self.errors,
            "messages_per_s": round(self.bag.message_count / elapsed, 2),
            "mb_per_s": round(self.bag.byte_count / elapsed / 1e6, 4),
            "files": len(self.bag.files),
            "output_path": str(self.output),
        }
        values.update({f"messages:{t}": n for t, n in self.bag.message_counts.items()})
        status = DiagnosticStatus(
            level=level,
            name=LOGGER_STATUS_NAME,
            message=str(self.failure) if self.failure else f"{len(self.subs)} topics to {self.output}",
            hardware_id=str(self.output),
            values=[KeyValue(key=k, value=str(v)) for k, v in values.items()],
        )
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.get_clock().now().to_msg()
        self.diag_pub.publish(msg)

    def close(self) -> None:
        """Close the bag (summary, statistics, metadata.yaml). Raises BagWriteError if that fails."""
        if not self.bag.closed:
            self.bag.close()
            counts = ", ".join(f"{t}: {n}" for t, n in self.bag.message_counts.items()) or "no topics"
            print(f"logger_node: bag {self.output} ({self.bag.message_count} messages; {counts})", flush=True)


def main(argv: Sequence[str] | None = None) -> int:
    # SIGINT and SIGTERM only set a flag (nodes/runner.py says why): the bag is closed after the loop, never from
    # a signal handler in the middle of a write.
    node: LoggerNode | None = None
    code = 0
    with stop_on_signals() as stop:
        init_without_signal_handlers(argv)
        try:
            node = LoggerNode()
            spin_until(node, stop)
        except ParameterError as exc:
            print(f"logger_node: bad parameter: {exc}", file=sys.stderr)
            code = 2
        except BagWriteError as exc:
            print(f"logger_node: cannot record: {exc}", file=sys.stderr)
            code = 1
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        finally:
            if node is not None:
                try:
                    node.close()
                except BagWriteError as exc:
                    print(f"logger_node: cannot finish the bag: {exc}", file=sys.stderr)
                    code = code or 1
                node.destroy_node()
            if rclpy.ok():
                rclpy.shutdown()
    return code


if __name__ == "__main__":
    sys.exit(main())
