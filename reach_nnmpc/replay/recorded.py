"""A bag's messages as the replays read them: decoded, per topic, in the publisher's own order.

The order is by ``publish_time`` (the DDS source timestamp: for the driver's topics, the driver's one executor
thread), not by the logger's receive time (``log_time``), which can reorder rx and tx under load.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

from reach_nnmpc.recording.reader import BagMessage, BagReader


@dataclass(frozen=True)
class RecordedMessage:
    topic: str
    t: int  # publish_time_ns (the publisher's source timestamp), falling back to log_time_ns
    order: int  # position in the bag's log-time order (ties)
    value: Any  # the decoded message


def read_messages(reader: BagReader, topics: Iterable[str]) -> dict[str, list[RecordedMessage]]:
    """Every message of ``topics`` (a topic the bag lacks maps to []), each list sorted by publish time."""
    topics = list(topics)
    wanted = [t for t in topics if t in reader.topics]
    out: dict[str, list[RecordedMessage]] = {t: [] for t in topics}
    for order, msg in enumerate(reader.messages(wanted)):
        out[msg.topic].append(RecordedMessage(msg.topic, publish_ns(msg), order, reader.decode(msg)))
    for msgs in out.values():
        msgs.sort(key=lambda m: (m.t, m.order))
    return out


def publish_ns(msg: BagMessage) -> int:
    return msg.publish_time_ns if msg.publish_time_ns > 0 else msg.log_time_ns


def array_bytes(value: Any) -> bytes:
    """The bytes of a decoded ``std_msgs/UInt8MultiArray``."""
    data = value.data
    if isinstance(data, bytes | bytearray | memoryview):
        return bytes(data)
    return bytes(bytearray(int(b) & 0xFF for b in data))


def floats(values: Any) -> list[float]:
    return [float(v) for v in values]


def key_values(values: Any) -> dict[str, str]:
    """A ``diagnostic_msgs/KeyValue`` list as a dict."""
    return {str(kv.key): str(kv.value) for kv in values}
