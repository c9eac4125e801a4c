"""``metadata.yaml`` of a rosbag2 bag directory: build, write atomically, read back and validate. No ROS imports.

The file is ``rosbag2_bagfile_information`` (version 9, Jazzy): per-topic metadata with message counts, the
relative paths of the storage files and their time ranges (docs/recording.md §1). The writer, the reader and the
recovery of unfinished bags all go through this module, so a path that leaves the bag folder is refused in one place.
"""

from __future__ import annotations

import contextlib
import errno
import os
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import yaml

from reach_nnmpc.recording.bag_files import SERIALIZATION_FORMAT, FileStats, TopicRecord
from reach_nnmpc.recording.schemas import get_schema

__all__ = [
    "INFINITE_DURATION",
    "METADATA_VERSION",
    "BagMetadataError",
    "BagPathError",
    "bag_information",
    "dump_yaml",
    "parse_qos",
    "qos_profiles_yaml",
    "read_metadata",
    "recorded_files",
    "recorded_topics",
    "topic_entry",
    "write_metadata",
]

METADATA_VERSION = 9
INFINITE_DURATION = {"sec": 9223372036, "nsec": 854775807}  # how rosbag2 writes an infinite QoS duration
METADATA_NAME = "metadata.yaml"
TMP_NAME = "metadata.yaml.tmp"


class BagMetadataError(ValueError):
    """``metadata.yaml`` is not a usable rosbag2 metadata file; the message names the file and the reason."""


class BagPathError(BagMetadataError):
    """``metadata.yaml`` lists a file outside the bag folder (never opened, never rewritten)."""


# libyaml's emitter when PyYAML was built with it: the same text, ~10x faster (metadata.yaml is rewritten as a bag
# grows, from the logger's only thread)
_DUMPER: Any = getattr(yaml, "CSafeDumper", yaml.SafeDumper)


def dump_yaml(data: Any) -> str:
    return yaml.dump(data, Dumper=_DUMPER, default_flow_style=False, sort_keys=False, allow_unicode=False)


def qos_profiles_yaml(profiles: Iterable[Mapping[str, Any]]) -> str:
    """The ``offered_qos_profiles`` YAML text (a list of profiles) from plain dicts.

    Keys as rosbag2 Jazzy writes them: ``history`` (``keep_last``/``keep_all``), ``depth``, ``reliability``
    (``reliable``/``best_effort``), ``durability`` (``volatile``/``transient_local``), ``deadline``,
    ``lifespan``, ``liveliness_lease_duration`` (``{sec, nsec}``), ``liveliness`` (``automatic``...),
    ``avoid_ros_namespace_conventions``. Missing keys get rosbag2's defaults.
    """
    out = []
    for profile in profiles:
        full: dict[str, Any] = {
            "history": "keep_last",
            "depth": 10,
            "reliability": "reliable",
            "durability": "volatile",
            "deadline": dict(INFINITE_DURATION),
            "lifespan": dict(INFINITE_DURATION),
            "liveliness": "automatic",
            "liveliness_lease_duration": dict(INFINITE_DURATION),
            "avoid_ros_namespace_conventions": False,
        }
        full.update(profile)
        out.append(full)
    return dump_yaml(out) if out else "[]"


def parse_qos(text: str, topic: str) -> list[Any]:
    """The ``offered_qos_profiles`` YAML text of a channel as a list (empty text: no profiles)."""
    if not text.strip():
        return []
    try:
        value = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ValueError(f"offered QoS for {topic} is not valid YAML: {exc}") from exc
    if value is None:
        return []
    if not isinstance(value, list):
        raise ValueError(f"offered QoS for {topic} must be a YAML list of profiles, got {type(value).__name__}")
    return value


def topic_entry(name: str, msgtype: str, qos: list[Any], type_hash: str, messages: int) -> dict[str, Any]:
    """One entry of ``topics_with_message_count``."""
    return {
        "topic_metadata": {
            "name": name,
            "type": msgtype,
            "serialization_format": SERIALIZATION_FORMAT,
            "offered_qos_profiles": qos,
            "type_description_hash": type_hash,
        },
        "message_count": messages,
    }


def bag_information(topics: list[dict[str, Any]], files: Sequence[FileStats], *, message_count: int,
                    custom_data: Mapping[str, str] | None, ros_distro: str) -> dict[str, Any]:
    """The ``rosbag2_bagfile_information`` mapping of a bag: ``topics`` from :func:`topic_entry`, its files in order.

    The writer builds it as the bag grows, the recovery from the files a dead writer left."""
    starts = [f.start_ns for f in files if f.start_ns is not None]
    ends = [f.end_ns for f in files if f.end_ns is not None]
    start = min(starts) if starts else 0
    end = max(ends) if ends else start
    return {
        "version": METADATA_VERSION,
        "storage_identifier": "mcap",
        "duration": {"nanoseconds": max(0, end - start)},
        "starting_time": {"nanoseconds_since_epoch": start},
        "message_count": message_count,
        "topics_with_message_count": topics,
        "compression_format": "",  # chunk compression is storage-internal (MCAP), as in rosbag2
        "compression_mode": "",
        "relative_file_paths": [f.path.name for f in files],
        "files": [f.as_metadata() for f in files],
        "custom_data": custom_data,
        "ros_distro": ros_distro,
    }


def recorded_topics(info: Mapping[str, Any]) -> list[TopicRecord]:
    """The topics a bag's metadata lists, with their message counts (to continue recording them)."""
    topics = []
    for entry in info.get("topics_with_message_count", []):
        meta = entry["topic_metadata"]
        qos = meta.get("offered_qos_profiles") or []
        topic = TopicRecord(meta["name"], get_schema(meta["type"]), dump_yaml(qos) if qos else "[]", list(qos))
        topic.messages = int(entry.get("message_count", 0))
        topics.append(topic)
    return topics


def recorded_files(directory: Path, info: Mapping[str, Any]) -> list[FileStats]:
    """The storage files a bag's metadata lists, with their time ranges and message counts."""
    files = []
    for entry in info.get("files", []):
        start = int(entry["starting_time"]["nanoseconds_since_epoch"])
        files.append(FileStats(directory / entry["path"], start, start + int(entry["duration"]["nanoseconds"]),
                               int(entry["message_count"])))
    return files


def write_metadata(directory: Path, info: Mapping[str, Any], *, sync: bool = False) -> None:
    """Write ``metadata.yaml`` atomically (a temporary file renamed over it; ``sync``: forced to the device first).
    On failure nothing half-written is left behind: the temporary file is removed and the OSError propagates."""
    target = directory / METADATA_NAME
    tmp = directory / TMP_NAME
    try:
        with tmp.open("w", encoding="utf-8") as stream:
            stream.write(dump_yaml({"rosbag2_bagfile_information": dict(info)}))
            if sync:
                stream.flush()
                os.fsync(stream.fileno())
        tmp.replace(target)
    except OSError:
        with contextlib.suppress(OSError):  # the disk is failing; the first error is the one worth reporting
            tmp.unlink(missing_ok=True)
        raise


def read_metadata(directory: Path) -> dict[str, Any]:
    """The ``rosbag2_bagfile_information`` mapping of ``directory/metadata.yaml``, validated.

    Raises FileNotFoundError if there is none, :class:`BagMetadataError` if it is malformed, names a storage other
    than mcap, or lists a file outside the bag folder (an absolute path or one that climbs out with ``..``).
    """
    path = directory / METADATA_NAME
    if not path.is_file():
        raise FileNotFoundError(errno.ENOENT, "bag metadata.yaml not found", str(path))
    try:
        loaded = yaml.safe_load(path.read_text(encoding="utf-8"))
        info = loaded["rosbag2_bagfile_information"]
        names = [str(p) for p in info["relative_file_paths"]]
    except (yaml.YAMLError, KeyError, TypeError, UnicodeDecodeError) as exc:
        raise BagMetadataError(f"{path}: not a rosbag2 metadata.yaml ({type(exc).__name__}: {exc})") from exc
    if not isinstance(info, dict):
        raise BagMetadataError(f"{path}: rosbag2_bagfile_information is not a mapping")
    storage = info.get("storage_identifier", "mcap")
    if storage != "mcap":
        raise BagMetadataError(f"{path}: storage {storage!r} is not mcap")
    for name in names:
        inside_file_path(directory, name, path)
    return info


def inside_file_path(directory: Path, name: str, source: Path | None = None) -> Path:
    """``directory / name`` if it stays inside ``directory``; a path escaping it is a :class:`BagMetadataError`."""
    candidate = Path(name)
    resolved_dir = directory.resolve()
    resolved = (directory / candidate).resolve()
    if candidate.is_absolute() or resolved.parent != resolved_dir:
        where = source if source is not None else directory / METADATA_NAME
        raise BagPathError(f"{where}: file {name!r} is outside the bag folder; refusing to open it")
    return directory / candidate
