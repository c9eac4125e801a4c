"""A rosbag2 (Jazzy, metadata version 9) bag writer over the ``mcap`` library: no ROS imports.

Layout, as ``ros2 bag record -s mcap`` writes it (docs/recording.md §1)::

    <directory>/metadata.yaml            rosbag2_bagfile_information, version 9
    <directory>/<name>_0.mcap            <name> = the directory's base name
    <directory>/<name>_1.mcap ...        after a split (split_bytes / split_seconds)

Each ``.mcap``: header profile ``ros2``; one ``ros2msg`` schema per type (text and RIHS01 hash from
:mod:`reach_nnmpc.recording.schemas`); one ``cdr`` channel per topic with metadata ``offered_qos_profiles``
(YAML) and ``topic_type_hash``; zstd (or lz4, or no) compressed chunks with message indexes; a ``rosbag2``
metadata record (``serialized_metadata``); summary, statistics and summary offsets written on close and on
every split.

Crash safety (docs/recording.md §2): a chunk is written out once it holds ``chunk_size`` bytes or its first
message is ``max_chunk_age_s`` old, whichever comes first, and then the file is synced (at most every
``fsync_period_s``) and ``metadata.yaml`` rewritten (atomically). A writer killed hard therefore loses at most the
chunk in progress; :mod:`reach_nnmpc.recording.recover` rewrites what it left into a finished bag. While a file is
open it holds an exclusive ``flock``, so recovery can tell a live writer's file from a dead one's.

Errors writing (unwritable directory, full disk) raise :class:`BagWriteError`, an ``OSError`` carrying the
path; the writer never drops messages silently.

This module decides when to flush, split and rewrite the metadata; what one ``.mcap`` file is made of (lock, header,
channels) is :mod:`reach_nnmpc.recording.bag_files`, the ``metadata.yaml`` mapping
:mod:`reach_nnmpc.recording.bag_metadata` (shared with the recovery).
"""

from __future__ import annotations

import errno
import os
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from types import TracebackType
from typing import Any

from reach_nnmpc.recording.bag_files import (
    COMPRESSION,
    BagWriteError,
    FileStats,
    OpenFile,
    TopicRecord,
    error,
    open_storage_file,
    register_topic,
)
from reach_nnmpc.recording.bag_metadata import (
    INFINITE_DURATION,
    METADATA_VERSION,
    bag_information,
    dump_yaml,
    parse_qos,
    qos_profiles_yaml,
    recorded_files,
    recorded_topics,
    topic_entry,
    write_metadata,
)
from reach_nnmpc.recording.schemas import get_schema

__all__ = [
    "DEFAULT_CHUNK_SIZE",
    "DEFAULT_MAX_CHUNK_AGE_S",
    "INFINITE_DURATION",
    "METADATA_VERSION",
    "BagWriteError",
    "BagWriter",
    "qos_profiles_yaml",
]

DEFAULT_CHUNK_SIZE = 256 * 1024  # modest: a chunk is the unit of compression and of loss on a hard kill
DEFAULT_MAX_CHUNK_AGE_S = 0.5  # what a hard kill may lose at most (plus the time the kill takes to land)
DEFAULT_FSYNC_PERIOD_S = 1.0  # how often flushed chunks are forced to the device (a power cut, not just a kill)
DEFAULT_METADATA_PERIOD_S = 2.0  # how often metadata.yaml is rewritten as the bag grows (recovery rebuilds it)


class BagWriter:
    """Write CDR messages into a rosbag2 bag directory (MCAP storage).

    ``with BagWriter(dir) as bag: bag.add_topic(...); bag.write(...)``. ``directory`` must not exist yet or
    be empty, unless ``resume`` is set: then an existing bag there is first recovered (if a writer died on it)
    and recording continues in its next file. ``split_bytes`` / ``split_seconds`` start a new
    ``<name>_<i>.mcap`` once the current file reaches that size (the pending chunk counted uncompressed) or spans
    that much log time. ``max_chunk_age_s`` (None: size only) bounds how long a message waits in memory.
    """

    def __init__(
        self,
        directory: str | os.PathLike[str],
        *,
        split_bytes: int | None = None,
        split_seconds: float | None = None,
        compression: str = "zstd",
        chunk_size: int = DEFAULT_CHUNK_SIZE,
        max_chunk_age_s: float | None = DEFAULT_MAX_CHUNK_AGE_S,
        fsync_period_s: float = DEFAULT_FSYNC_PERIOD_S,
        ros_distro: str = "jazzy",
        custom_data: Mapping[str, str] | None = None,
        resume: bool = False,
    ) -> None:
        if compression not in COMPRESSION:
            raise ValueError(f"compression must be one of zstd, lz4, none; got {compression!r}")
        if split_bytes is not None and split_bytes <= 0:
            raise ValueError("split_bytes must be positive (or None)")
        if split_seconds is not None and split_seconds <= 0:
            raise ValueError("split_seconds must be positive (or None)")
        if max_chunk_age_s is not None and not max_chunk_age_s > 0:
            raise ValueError("max_chunk_age_s must be positive (or None)")
        if not fsync_period_s >= 0:
            raise ValueError("fsync_period_s must be >= 0")
        self.path = Path(directory)
        self.name = self.path.name or "bag"
        self.split_bytes = split_bytes
        self.split_ns = None if split_seconds is None else int(split_seconds * 1e9)
        self.compression = "none" if compression == "" else compression
        self.chunk_size = int(chunk_size)
        self.max_chunk_age_s = max_chunk_age_s
        self.fsync_period_s = fsync_period_s
        self.ros_distro = ros_distro
        self.custom_data = dict(custom_data) if custom_data else None
        self._topics: dict[str, TopicRecord] = {}
        self._files: list[FileStats] = []
        self._file: OpenFile | None = None
        self._closed = False
        self.failed: BagWriteError | None = None
        self.flushed_messages = 0  # messages known to have reached the file (a hard kill keeps them)
        self._metadata_written_at = -float("inf")
        self.resumed_from: int = 0  # messages already in the bag when this writer resumed it
        try:
            if self.path.exists() and (not self.path.is_dir() or any(self.path.iterdir())):
                if not resume:
                    raise BagWriteError(errno.EEXIST, "bag output directory exists and is not empty", str(self.path))
                self._resume()
            self.path.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise error(exc, "create", self.path) from exc
        self._open_file()
        self._write_metadata_yaml()

    # ---- public API ---------------------------------------------------------------------------------------

    def add_topic(self, topic: str, msgtype: str, offered_qos_yaml: str = "", *, qos_yaml: str | None = None) -> None:
        """Declare ``topic`` of ``msgtype`` (``pkg/msg/Type``). ``offered_qos_yaml``: the publishers' offered
        QoS as rosbag2's YAML list (see :func:`qos_profiles_yaml`); ``qos_yaml`` is an alias.
        Re-adding a known topic with the same type is a no-op; a different type is an error."""
        self._check_open()
        text = qos_yaml if qos_yaml is not None else offered_qos_yaml
        schema = get_schema(msgtype)
        known = self._topics.get(topic)
        if known is not None:
            if known.schema.name != schema.name:
                raise ValueError(f"topic {topic} already recorded as {known.schema.name}, not {schema.name}")
            if known.name in self._file_channels():
                return
        else:
            qos = parse_qos(text, topic)
            known = self._topics[topic] = TopicRecord(topic, schema, text if text.strip() else "[]", qos)
        current = self._file
        assert current is not None
        info = known
        self._guard(lambda: register_topic(current, info), "write")

    def write(self, topic: str, cdr_bytes: bytes, log_time_ns: int, publish_time_ns: int | None = None) -> None:
        """Append one serialized (CDR) message. ``log_time_ns``: receive time; ``publish_time_ns``: send time
        (defaults to the log time)."""
        self._check_open()
        info = self._topics.get(topic)
        if info is None:
            raise KeyError(f"topic {topic} was not added (call add_topic first)")
        log_time_ns = int(log_time_ns)
        publish = log_time_ns if publish_time_ns is None else int(publish_time_ns)
        if self._should_split(log_time_ns):
            self._guard(self._split, "split")
        current = self._file
        assert current is not None
        if topic not in current.channels:  # a topic added before a resume, first seen again in this file
            self._guard(lambda: register_topic(current, info), "write")
        data = bytes(cdr_bytes)
        now = time.monotonic()

        def add() -> None:
            before = current.stream.tell()
            sequence = current.sequences[topic] = current.sequences[topic] + 1
            current.mcap.add_message(current.channels[topic], log_time_ns, data, publish, sequence)
            if current.stream.tell() != before:  # the chunk filled up and was written: hand it to the OS now
                current.stream.flush()
                current.pending = 0
                current.chunk_started = None
                self.flushed_messages = self.message_count + 1
            else:
                current.pending += len(data) + 40
                if current.chunk_started is None:
                    current.chunk_started = now

        self._guard(add, "write")
        stats = current.stats
        stats.messages += 1
        stats.start_ns = log_time_ns if stats.start_ns is None else min(stats.start_ns, log_time_ns)
        stats.end_ns = log_time_ns if stats.end_ns is None else max(stats.end_ns, log_time_ns)
        info.messages += 1
        info.bytes += len(data)
        self.flush_if_due(now)

    def flush_if_due(self, now: float | None = None) -> bool:
        """Flush if the oldest message in memory is ``max_chunk_age_s`` old (``now``: time.monotonic()). Call it
        periodically when messages may stop coming; returns True if it flushed."""
        current = self._file
        if self.max_chunk_age_s is None or current is None or current.chunk_started is None or self._closed:
            return False
        now = time.monotonic() if now is None else now
        if now - current.chunk_started < self.max_chunk_age_s:
            return False
        self.flush(now)
        return True

    def flush(self, now: float | None = None) -> None:
        """Write the chunk in progress to the file, sync the file now and then, and rewrite ``metadata.yaml``
        (costs compression ratio; the periodic safety flush)."""
        self._check_open()
        current = self._file
        assert current is not None
        now = time.monotonic() if now is None else now

        def flush() -> None:
            current.mcap.flush()  # finishes the chunk and flushes the Python buffer to the OS
            current.pending = 0
            current.chunk_started = None
            if now - current.synced_at >= self.fsync_period_s:
                current.sync_in_background()
                current.synced_at = now

        self._guard(flush, "write")
        self.flushed_messages = self.message_count
        if now - self._metadata_written_at >= DEFAULT_METADATA_PERIOD_S:
            self._write_metadata_yaml()
            self._metadata_written_at = now

    def close(self) -> None:
        """Finish the current file (chunk, indexes, summary, statistics, ``rosbag2`` record) and write
        ``metadata.yaml``. Idempotent. Raises :class:`BagWriteError` if that fails."""
        if self._closed:
            return
        self._closed = True
        first: BagWriteError | None = None
        try:
            self._finish_file()
        except BagWriteError as exc:
            first = exc
        try:
            self._write_metadata_yaml(sync=True)
        except BagWriteError as exc:
            first = first or exc
        if first is not None:
            raise first
        self.flushed_messages = self.message_count

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    # ---- counters -----------------------------------------------------------------------------------------

    @property
    def closed(self) -> bool:
        return self._closed

    @property
    def topics(self) -> dict[str, str]:
        """topic → message type."""
        return {name: t.schema.name for name, t in self._topics.items()}

    @property
    def message_count(self) -> int:
        return sum(t.messages for t in self._topics.values())

    @property
    def byte_count(self) -> int:
        """Payload (CDR) bytes written."""
        return sum(t.bytes for t in self._topics.values())

    @property
    def message_counts(self) -> dict[str, int]:
        return {name: t.messages for name, t in self._topics.items()}

    @property
    def byte_counts(self) -> dict[str, int]:
        return {name: t.bytes for name, t in self._topics.items()}

    @property
    def files(self) -> list[Path]:
        """The ``.mcap`` files written so far (including the open one)."""
        return [f.path for f in self._files]

    def metadata(self) -> dict[str, Any]:
        """The ``rosbag2_bagfile_information`` mapping as it stands."""
        topics = [topic_entry(t.name, t.schema.name, t.qos, t.schema.type_hash, t.messages)
                  for t in self._topics.values()]
        return bag_information(topics, self._files, message_count=self.message_count,
                               custom_data=self.custom_data, ros_distro=self.ros_distro)

    # ---- internals ----------------------------------------------------------------------------------------

    def _file_channels(self) -> dict[str, int]:
        return self._file.channels if self._file is not None else {}

    def _check_open(self) -> None:
        if self._closed:
            raise ValueError(f"bag {self.path} is closed")
        if self.failed is not None:
            raise self.failed

    def _guard(self, action: Callable[[], None], verb: str) -> None:
        path = self._file.stats.path if self._file is not None else self.path
        try:
            action()
        except OSError as exc:
            self.failed = error(exc, verb, path)
            raise self.failed from exc

    def _resume(self) -> None:
        """Continue an existing bag: recover it if a writer died on it, then take over its topics and files."""
        from reach_nnmpc.recording.recover import recover_bag

        if not self.path.is_dir() or not (
            (self.path / "metadata.yaml").is_file() or any(self.path.glob("*.mcap"))
        ):
            raise BagWriteError(errno.EEXIST, "bag output directory exists, is not empty and holds no bag",
                                str(self.path))
        report = recover_bag(self.path)
        info = report.metadata
        for topic in recorded_topics(info):
            self._topics[topic.name] = topic
        self._files.extend(recorded_files(self.path, info))
        self.custom_data = self.custom_data or info.get("custom_data")
        self.resumed_from = self.flushed_messages = self.message_count

    def _should_split(self, log_time_ns: int) -> bool:
        current = self._file
        if current is None or current.stats.messages == 0:
            return False
        start = current.stats.start_ns
        if self.split_ns is not None and start is not None and log_time_ns - start >= self.split_ns:
            return True
        if self.split_bytes is not None:
            return current.stream.tell() + current.pending >= self.split_bytes
        return False

    def _split(self) -> None:
        self._finish_file()
        self._open_file()
        self._write_metadata_yaml()
        self.flushed_messages = self.message_count

    def _next_file_path(self) -> Path:
        index = len(self._files)
        while (self.path / f"{self.name}_{index}.mcap").exists():  # a resumed bag may hold stray files
            index += 1
        return self.path / f"{self.name}_{index}.mcap"

    def _open_file(self) -> None:
        self._file = open_storage_file(self._next_file_path(), chunk_size=self.chunk_size,
                                       compression=self.compression)
        self._files.append(self._file.stats)
        for info in self._topics.values():
            register_topic(self._file, info)

    def _finish_file(self) -> None:
        current, self._file = self._file, None
        if current is None:
            return
        path = current.stats.path
        current.wait_for_sync()
        try:
            current.mcap.add_metadata(
                "rosbag2", {"serialized_metadata": dump_yaml(self.metadata()).strip()}
            )
            current.mcap.finish()
            current.stream.flush()
            os.fsync(current.stream.fileno())
        except OSError as exc:
            self.failed = error(exc, "finish", path)
            raise self.failed from exc
        finally:
            try:
                current.stream.close()
            except OSError as exc:
                if self.failed is None:
                    self.failed = error(exc, "close", path)
                    raise self.failed from exc

    def _write_metadata_yaml(self, sync: bool = False) -> None:
        try:
            write_metadata(self.path, self.metadata(), sync=sync)
        except OSError as exc:
            failure = error(exc, "write", self.path / "metadata.yaml")
            if self.failed is None:
                self.failed = failure
            raise failure from exc
