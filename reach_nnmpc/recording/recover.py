"""Recovery of bags a writer did not finish (killed hard, power cut, full disk). No ROS imports.

A writer that dies leaves its last ``.mcap`` without summary and footer (``rosbags`` then refuses the file: "File end
magic is invalid") and a ``metadata.yaml`` that lags behind. :func:`recover_bag` rewrites each such file from the
records it holds: every complete chunk's schemas, channels and messages, in order, into a new finished file (summary,
statistics, indexes, the ``rosbag2`` metadata record), renamed over the old one; a torn record at the tail is
dropped. Then ``metadata.yaml`` is rebuilt from all files. Files still locked by a live writer are refused
(docs/recording.md §2).
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
import struct
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, IndexType, Writer

from reach_nnmpc.recording.bag_files import FileStats
from reach_nnmpc.recording.bag_metadata import (
    BagMetadataError,
    BagPathError,
    bag_information,
    dump_yaml,
    parse_qos,
    read_metadata,
    topic_entry,
    write_metadata,
)

__all__ = ["BagLockedError", "BagRecovery", "FileRecovery", "file_is_finished", "recover_bag", "unfinished_bags"]

_CORRUPT = (McapError, EOFError, ValueError, KeyError, IndexError, OSError, struct.error, RuntimeError)
_TMP_SUFFIX = ".recovering"


class BagLockedError(OSError):
    """A file of the bag is held by a writer that is still running: it is not recovered."""


@dataclass
class FileRecovery:
    """What one ``.mcap`` held; ``rewritten`` False: it was finished and left untouched."""

    path: Path
    rewritten: bool
    messages: int
    torn_tail: bool = False  # a partial record at the end was dropped
    counts: Counter[str] = field(default_factory=Counter)  # topic -> messages
    start_ns: int | None = None
    end_ns: int | None = None
    types: dict[str, str] = field(default_factory=dict)  # topic -> pkg/msg/Type
    qos: dict[str, str] = field(default_factory=dict)  # topic -> offered_qos_profiles YAML
    hashes: dict[str, str] = field(default_factory=dict)  # topic -> RIHS01 hash

    def note_message(self, topic: str, log_time: int) -> None:
        self.messages += 1
        self.counts[topic] += 1
        self.start_ns = log_time if self.start_ns is None else min(self.start_ns, log_time)
        self.end_ns = log_time if self.end_ns is None else max(self.end_ns, log_time)

    def note_channel(self, channel: Channel, schema: Schema | None) -> None:
        if schema is not None:
            self.types.setdefault(channel.topic, schema.name)
        self.qos.setdefault(channel.topic, channel.metadata.get("offered_qos_profiles", ""))
        self.hashes.setdefault(channel.topic, channel.metadata.get("topic_type_hash", ""))


@dataclass
class BagRecovery:
    path: Path
    files: list[FileRecovery]
    metadata: dict[str, Any]

    @property
    def rewritten(self) -> list[FileRecovery]:
        return [f for f in self.files if f.rewritten]

    @property
    def message_count(self) -> int:
        return sum(f.messages for f in self.files)


def file_is_finished(path: Path) -> bool:
    """True if ``path`` is an MCAP file with its summary and statistics (a writer closed it)."""
    try:
        with path.open("rb") as stream:
            summary = make_reader(stream).get_summary()
    except _CORRUPT:
        return False
    return summary is not None and summary.statistics is not None


@contextlib.contextmanager
def _exclusive(path: Path) -> Iterator[IO[bytes]]:
    """``path`` open for reading under an exclusive lock; BagLockedError if a live writer holds it."""
    with path.open("rb") as stream:
        try:
            fcntl.flock(stream.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise BagLockedError(errno.EBUSY, "being written by a running logger; not recovered", str(path)) from None
        yield stream


def _finished_stats(path: Path, stream: IO[bytes]) -> FileRecovery:
    summary = make_reader(stream).get_summary()
    assert summary is not None and summary.statistics is not None
    info = FileRecovery(path, rewritten=False, messages=summary.statistics.message_count)
    if info.messages:
        info.start_ns, info.end_ns = summary.statistics.message_start_time, summary.statistics.message_end_time
    for channel_id, count in summary.statistics.channel_message_counts.items():
        channel = summary.channels.get(channel_id)
        if channel is not None:
            info.counts[channel.topic] += count
    for channel in summary.channels.values():
        info.note_channel(channel, summary.schemas.get(channel.schema_id))
    return info


def _rewrite(path: Path, stream: IO[bytes], before: list[FileRecovery], old: dict[str, Any] | None) -> FileRecovery:
    """Copy every complete record of an unfinished file into a finished one and rename it over ``path``.

    ``before``: the bag's earlier files, for the ``rosbag2`` record (the bag as of this file, as the writer does).
    """
    info = FileRecovery(path, rewritten=True, messages=0)
    tmp = path.with_name(path.name + _TMP_SUFFIX)
    with tmp.open("wb") as out:
        writer = Writer(out, compression=CompressionType.ZSTD, index_types=IndexType.ALL)
        started = False
        schemas: dict[int, tuple[int, Schema]] = {}  # old id -> new id, record
        channels: dict[int, tuple[int, Channel]] = {}
        extra_metadata: list[Metadata] = []
        stream.seek(0)
        try:
            for record in StreamReader(stream, skip_magic=False).records:
                if isinstance(record, Header):
                    writer.start(profile=record.profile, library=record.library)
                    started = True
                elif isinstance(record, Schema) and record.id not in schemas:
                    schemas[record.id] = (writer.register_schema(record.name, record.encoding, record.data), record)
                elif isinstance(record, Channel) and record.id not in channels:
                    new_schema = schemas.get(record.schema_id)
                    new_id = writer.register_channel(record.topic, record.message_encoding,
                                                     new_schema[0] if new_schema else 0, record.metadata)
                    channels[record.id] = (new_id, record)
                    info.note_channel(record, new_schema[1] if new_schema else None)
                elif isinstance(record, Message) and record.channel_id in channels:
                    new_id, channel = channels[record.channel_id]
                    writer.add_message(new_id, record.log_time, record.data, record.publish_time, record.sequence)
                    info.note_message(channel.topic, record.log_time)
                elif isinstance(record, Metadata) and record.name != "rosbag2":
                    extra_metadata.append(record)
        except Exception:  # whatever the torn tail raises (zstd, struct, EOF), the data ends here
            info.torn_tail = True
        if not started:  # not even the header survived: an empty, valid ros2 file
            writer.start(profile="ros2", library="reach_nnmpc (recovered)")
        for metadata in extra_metadata:
            writer.add_metadata(metadata.name, metadata.metadata)
        bag_info = _metadata([*before, info], old)
        writer.add_metadata("rosbag2", {"serialized_metadata": dump_yaml(bag_info).strip()})
        writer.finish()
        out.flush()
        os.fsync(out.fileno())
    tmp.replace(path)
    return info


def _split_index(path: Path) -> tuple[int, str]:
    tail = path.stem.rsplit("_", 1)[-1]
    return (int(tail) if tail.isdigit() else -1, path.stem)


def _bag_files(directory: Path) -> tuple[list[Path], dict[str, Any] | None]:
    try:
        old = read_metadata(directory)
    except FileNotFoundError:
        old = None
    except BagPathError:
        raise
    except BagMetadataError:
        if not any(directory.glob("*.mcap")):
            raise
        old = None  # a metadata.yaml torn by the crash: rebuilt from the files
    listed = [directory / str(name) for name in old["relative_file_paths"]] if old else []
    present = sorted((p for p in directory.glob("*.mcap") if p not in listed), key=_split_index)
    return [p for p in listed if p.is_file()] + present, old


def _metadata(files: list[FileRecovery], old: dict[str, Any] | None) -> dict[str, Any]:
    counts: Counter[str] = Counter()
    types: dict[str, str] = {}
    qos: dict[str, str] = {}
    hashes: dict[str, str] = {}
    for f in files:
        counts.update(f.counts)
        for topic, name in f.types.items():
            types.setdefault(topic, name)
            qos.setdefault(topic, f.qos.get(topic, ""))
            hashes.setdefault(topic, f.hashes.get(topic, ""))
    old = old or {}
    topics = [topic_entry(topic, msgtype, _qos_list(qos[topic], topic), hashes[topic], counts.get(topic, 0))
              for topic, msgtype in types.items()]
    stats = [FileStats(f.path, f.start_ns, f.end_ns, f.messages) for f in files]
    return bag_information(topics, stats, message_count=sum(counts.values()), custom_data=old.get("custom_data"),
                           ros_distro=old.get("ros_distro", "jazzy"))


def _qos_list(text: str, topic: str) -> list[Any]:
    try:
        return parse_qos(text, topic)
    except ValueError:
        return []


def recover_bag(directory: str | os.PathLike[str]) -> BagRecovery:
    """Finish every unfinished ``.mcap`` of the bag at ``directory`` and rewrite its ``metadata.yaml``.

    Finished files are left as they are. Raises FileNotFoundError (no such bag), BagMetadataError (a metadata.yaml
    pointing outside the folder), BagLockedError (a file a running writer holds). Idempotent.
    """
    path = Path(directory)
    if not path.is_dir():
        raise FileNotFoundError(errno.ENOENT, "bag directory not found", str(path))
    for stale in [path / "metadata.yaml.tmp", *path.glob(f"*.mcap{_TMP_SUFFIX}")]:
        stale.unlink(missing_ok=True)  # half-written by a writer or a recovery that died
    paths, old = _bag_files(path)
    if not paths:
        raise FileNotFoundError(errno.ENOENT, "no .mcap files in the bag", str(path))
    files: list[FileRecovery] = []
    for file_path in paths:
        with _exclusive(file_path) as stream:
            if file_is_finished(file_path):
                files.append(_finished_stats(file_path, stream))
                continue
            files.append(_rewrite(file_path, stream, files, old))
    info = _metadata(files, old)
    write_metadata(path, info, sync=True)
    return BagRecovery(path, files, info)


def unfinished_bags(parent: Path) -> list[Path]:
    """Bag directories directly under ``parent`` with an unfinished ``.mcap`` that no live writer holds."""
    found: list[Path] = []
    if not parent.is_dir():
        return found
    for candidate in sorted(p for p in parent.iterdir() if p.is_dir() and (p / "metadata.yaml").is_file()):
        for mcap_file in candidate.glob("*.mcap"):
            if not file_is_finished(mcap_file) and not _locked(mcap_file):
                found.append(candidate)
                break
    return found


def _locked(path: Path) -> bool:
    try:
        with _exclusive(path):
            return False
    except BagLockedError:
        return True
    except OSError:
        return False
