"""Read rosbag2 MCAP bags (a bag directory or a single ``.mcap``) without ROS.

``BagReader(path)`` validates each file (MCAP magic, header profile ``ros2``, a schema for every channel,
the summary section), merges split files in log-time order, and decodes CDR payloads from the schema text
with ``mcap_ros2`` (mcap-ros2-support; no rclpy). A file without a summary (a writer killed hard) is
recovered by scanning its records: complete chunks are read, a truncated tail is dropped, and
:attr:`BagReader.recovered` / :attr:`BagReader.warnings` say so.
"""

from __future__ import annotations

import errno
import heapq
import os
import struct
from collections import Counter
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import IO, Any, NamedTuple

from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader
from mcap_ros2.decoder import DecoderFactory

from reach_nnmpc.recording.bag_metadata import BagMetadataError, read_metadata

__all__ = ["BagMessage", "BagReadError", "BagReader"]

# what a damaged or truncated MCAP file raises from the mcap library (zstd errors are plain Exceptions)
_CORRUPT = (McapError, EOFError, ValueError, KeyError, IndexError, OSError, struct.error, RuntimeError)


class BagReadError(ValueError):
    """The bag (or one of its files) is not a readable rosbag2 MCAP bag. ``path`` is the file concerned."""

    def __init__(self, path: str | os.PathLike[str], reason: str) -> None:
        super().__init__(f"{path}: {reason}")
        self.path = Path(path)
        self.reason = reason


class BagMessage(NamedTuple):
    topic: str
    msgtype: str
    log_time_ns: int
    publish_time_ns: int
    data: bytes


@dataclass
class _File:
    path: Path
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    counts: Counter[int] = field(default_factory=Counter)
    indexed: bool = True
    recovered: list[tuple[int, int, Message]] = field(default_factory=list)  # (log_time, order, message)


def _missing(path: Path, what: str) -> FileNotFoundError:
    return FileNotFoundError(errno.ENOENT, f"{what} not found", str(path))


class BagReader:
    """A rosbag2 MCAP bag: ``.topics``, ``.message_counts``, ``.messages()``, ``.decode()``."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        self.metadata: dict[str, Any] | None = None  # rosbag2_bagfile_information, if metadata.yaml exists
        self.warnings: list[str] = []
        self._files: list[_File] = []
        self._decoders = DecoderFactory()
        self._schema_by_type: dict[str, Schema] = {}
        self._topics: dict[str, str] = {}
        self._qos: dict[str, str] = {}
        self._hashes: dict[str, str] = {}
        for file_path in self._file_paths():
            self._files.append(self._open(file_path))
        for info in self._files:
            for channel in info.channels.values():
                schema = info.schemas[channel.schema_id]
                known = self._topics.get(channel.topic)
                if known is not None and known != schema.name:
                    raise BagReadError(info.path, f"topic {channel.topic} is {schema.name} here, {known} before")
                self._topics[channel.topic] = schema.name
                self._schema_by_type.setdefault(schema.name, schema)
                self._qos.setdefault(channel.topic, channel.metadata.get("offered_qos_profiles", ""))
                self._hashes.setdefault(channel.topic, channel.metadata.get("topic_type_hash", ""))

    # ---- opening ------------------------------------------------------------------------------------------

    def _file_paths(self) -> list[Path]:
        if not self.path.exists():
            raise _missing(self.path, "bag")
        if self.path.is_file():
            return [self.path]
        meta_path = self.path / "metadata.yaml"
        if meta_path.is_file():
            try:  # validated there: a file listed outside the bag folder is refused, never opened
                info = read_metadata(self.path)
            except BagMetadataError as exc:
                raise BagReadError(meta_path, str(exc).removeprefix(f"{meta_path}: ")) from exc
            names = [str(p) for p in info["relative_file_paths"]]
            self.metadata = info
            paths = [self.path / name for name in names]
            for p in paths:
                if not p.is_file():
                    raise _missing(p, "bag file listed in metadata.yaml")
            return paths
        paths = sorted(self.path.glob("*.mcap"), key=_split_index)
        if not paths:
            raise _missing(self.path / "metadata.yaml", "bag metadata.yaml and .mcap files")
        self.warnings.append(f"{self.path}: no metadata.yaml; reading {len(paths)} .mcap file(s)")
        return paths

    def _open(self, path: Path) -> _File:
        info = _File(path)
        try:
            with path.open("rb") as stream:
                reader = make_reader(stream)
                header = reader.get_header()
                if header.profile != "ros2":
                    raise BagReadError(path, f"MCAP profile is {header.profile!r}, not 'ros2'")
                try:
                    summary = reader.get_summary()
                except _CORRUPT:
                    summary = None
                if summary is None or summary.statistics is None:
                    self._recover(stream, info)
                else:
                    info.schemas = dict(summary.schemas)
                    info.channels = dict(summary.channels)
                    info.counts = Counter(summary.statistics.channel_message_counts)
        except BagReadError:
            raise
        except FileNotFoundError as exc:
            raise _missing(path, "bag file") from exc
        except _CORRUPT as exc:
            raise BagReadError(path, f"not a readable MCAP file ({type(exc).__name__}: {exc})") from exc
        for channel in info.channels.values():
            if channel.message_encoding != "cdr":
                raise BagReadError(path, f"channel {channel.topic} encoding {channel.message_encoding!r} is not cdr")
            schema = info.schemas.get(channel.schema_id)
            if schema is None:
                raise BagReadError(path, f"channel {channel.topic} has no schema")
            if schema.encoding != "ros2msg":
                raise BagReadError(path, f"schema {schema.name} encoding {schema.encoding!r} is not ros2msg")
        return info

    def _recover(self, stream: IO[bytes], info: _File) -> None:
        """Scan the records of a file without summary; keep every complete chunk's messages."""
        info.indexed = False
        stream.seek(0)
        order = 0
        truncated = ""
        try:
            for record in StreamReader(stream, skip_magic=False).records:
                if isinstance(record, Schema):
                    info.schemas[record.id] = record
                elif isinstance(record, Channel):
                    info.channels[record.id] = record
                elif isinstance(record, Message):
                    info.recovered.append((record.log_time, order, record))
                    info.counts[record.channel_id] += 1
                    order += 1
        except Exception as exc:  # any failure while scanning = the damaged tail starts here
            truncated = f" (stopped at a truncated record: {type(exc).__name__})"
        info.recovered.sort(key=lambda item: (item[0], item[1]))
        self.warnings.append(
            f"{info.path}: no summary (writer did not finish); recovered {order} messages by scanning{truncated}"
        )

    # ---- public API ---------------------------------------------------------------------------------------

    @property
    def recovered(self) -> bool:
        """True if any file lacked its summary and was read by scanning."""
        return any(not f.indexed for f in self._files)

    @property
    def files(self) -> list[Path]:
        return [f.path for f in self._files]

    @property
    def topics(self) -> dict[str, str]:
        """topic → message type (``pkg/msg/Type``)."""
        return dict(self._topics)

    @property
    def message_counts(self) -> dict[str, int]:
        """topic → number of messages (from the statistics, or counted while recovering)."""
        counts: Counter[str] = Counter({topic: 0 for topic in self._topics})
        for info in self._files:
            for channel_id, n in info.counts.items():
                channel = info.channels.get(channel_id)
                if channel is not None:
                    counts[channel.topic] += n
        return dict(counts)

    @property
    def message_count(self) -> int:
        return sum(self.message_counts.values())

    @property
    def qos_profiles(self) -> dict[str, str]:
        """topic → the ``offered_qos_profiles`` YAML recorded in the channel metadata."""
        return dict(self._qos)

    @property
    def type_hashes(self) -> dict[str, str]:
        """topic → ``topic_type_hash`` (RIHS01) recorded in the channel metadata."""
        return dict(self._hashes)

    def schema_text(self, msgtype: str) -> str:
        return self._schema_by_type[msgtype].data.decode()

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[BagMessage]:
        """Every message (of ``topics``, if given) in log-time order across all files."""
        wanted = None if topics is None else set(topics)
        streams = [self._iter_file(i, info, wanted) for i, info in enumerate(self._files)]
        for _, _, _, message in heapq.merge(*streams, key=lambda item: (item[0], item[1], item[2])):
            yield message

    def decode(self, msg: BagMessage) -> Any:
        """The message as an object with the ROS field names (``msg.position``, ``msg.header.stamp.sec``)."""
        schema = self._schema_by_type.get(msg.msgtype)
        if schema is None:
            raise KeyError(f"no schema for {msg.msgtype} in {self.path}")
        decoder = self._decoders.decoder_for("cdr", schema)
        if decoder is None:
            raise BagReadError(self.path, f"no decoder for {msg.msgtype} ({schema.encoding})")
        try:
            return decoder(msg.data)
        except Exception as exc:  # a corrupt payload: report which message
            raise BagReadError(
                self.path, f"cannot decode {msg.topic} at {msg.log_time_ns} as {msg.msgtype}: {exc}"
            ) from exc

    def __enter__(self) -> BagReader:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        return None

    # ---- internals ----------------------------------------------------------------------------------------

    def _bag_message(self, info: _File, message: Message) -> BagMessage | None:
        channel = info.channels.get(message.channel_id)
        if channel is None:
            return None
        return BagMessage(
            topic=channel.topic,
            msgtype=info.schemas[channel.schema_id].name,
            log_time_ns=message.log_time,
            publish_time_ns=message.publish_time,
            data=bytes(message.data),
        )

    def _iter_file(
        self, index: int, info: _File, wanted: set[str] | None
    ) -> Iterator[tuple[int, int, int, BagMessage]]:
        if not info.indexed:
            for order, (log_time, _, message) in enumerate(info.recovered):
                item = self._bag_message(info, message)
                if item is not None and (wanted is None or item.topic in wanted):
                    yield log_time, index, order, item
            return
        try:
            with info.path.open("rb") as stream:
                reader = make_reader(stream)
                iterator = reader.iter_messages(
                    topics=None if wanted is None else sorted(wanted), log_time_order=True
                )
                for order, (_, _, message) in enumerate(iterator):
                    item = self._bag_message(info, message)
                    if item is not None:
                        yield message.log_time, index, order, item
        except _CORRUPT as exc:
            raise BagReadError(info.path, f"corrupt data ({type(exc).__name__}: {exc})") from exc


def _split_index(path: Path) -> tuple[int, str]:
    stem = path.stem
    tail = stem.rsplit("_", 1)[-1]
    return (int(tail) if tail.isdigit() else -1, stem)
