"""The writer's storage files: one recorded topic, one file's statistics, the file being written (opened with its
lock and MCAP header, its channels registered, its background sync), and the error a failed write raises.

Separate from :mod:`reach_nnmpc.recording.writer`, which decides when to flush, split and rewrite the metadata, so
that what one ``.mcap`` file is made of reads on its own. No ROS imports."""

from __future__ import annotations

import contextlib
import errno
import fcntl
import io
import os
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from mcap.writer import CompressionType, IndexType, Writer

from reach_nnmpc.recording.schemas import MessageSchema

__all__ = [
    "COMPRESSION",
    "SERIALIZATION_FORMAT",
    "BagWriteError",
    "FileStats",
    "OpenFile",
    "TopicRecord",
    "error",
    "mcap_library",
    "open_storage_file",
    "register_topic",
]

SERIALIZATION_FORMAT = "cdr"
COMPRESSION = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE,
               "": CompressionType.NONE}
_LIBRARY = "reach_nnmpc"


class BagWriteError(OSError):
    """Writing the bag failed (unwritable path, full disk...). ``filename`` is the path concerned."""


@dataclass
class TopicRecord:
    name: str
    schema: MessageSchema
    qos_yaml: str
    qos: list[Any]
    messages: int = 0
    bytes: int = 0


@dataclass
class FileStats:
    path: Path
    start_ns: int | None = None
    end_ns: int | None = None
    messages: int = 0

    def as_metadata(self) -> dict[str, Any]:
        start = self.start_ns or 0
        return {
            "path": self.path.name,
            "starting_time": {"nanoseconds_since_epoch": start},
            "duration": {"nanoseconds": max(0, (self.end_ns or start) - start)},
            "message_count": self.messages,
        }


@dataclass
class OpenFile:
    stats: FileStats
    stream: IO[bytes]
    mcap: Writer
    channels: dict[str, int] = field(default_factory=dict)
    sequences: dict[str, int] = field(default_factory=dict)
    pending: int = 0  # bytes added since the last chunk reached the stream
    chunk_started: float | None = None  # monotonic time of the oldest message not yet written out
    synced_at: float = field(default_factory=time.monotonic)
    syncing: threading.Thread | None = None  # the fsync in flight (a slow disk must not stall the writer)

    def sync_in_background(self) -> None:
        if self.syncing is not None and self.syncing.is_alive():
            return
        fd = self.stream.fileno()
        self.syncing = threading.Thread(target=_fsync_quietly, args=(fd,), name="bag-fsync", daemon=True)
        self.syncing.start()

    def wait_for_sync(self) -> None:
        if self.syncing is not None:
            self.syncing.join()
            self.syncing = None


def _fsync_quietly(fd: int) -> None:
    # The data is already with the OS (a kill cannot lose it); this only shortens what a power cut could. An error
    # here shows again, and is raised, at the next write or at close.
    with contextlib.suppress(OSError):
        os.fsync(fd)


def error(exc: OSError, action: str, path: Path) -> BagWriteError:
    if isinstance(exc, BagWriteError):
        return exc
    code = exc.errno if exc.errno is not None else errno.EIO
    reason = exc.strerror or str(exc)
    return BagWriteError(code, f"cannot {action} bag file: {reason}", str(path))


def mcap_library() -> str:
    """``mcap-python/<version>`` for the header's library field."""
    try:
        from importlib.metadata import version

        return f"mcap-python/{version('mcap')}"
    except Exception:  # metadata unavailable: keep the header valid anyway
        return "mcap-python"


def open_storage_file(path: Path, *, chunk_size: int, compression: str) -> OpenFile:
    """Create ``path`` (it must not exist), lock it and write the MCAP header (profile ``ros2``); no channels yet."""
    try:
        stream = open(path, "xb", buffering=io.DEFAULT_BUFFER_SIZE)  # noqa: SIM115 (closed in BagWriter._finish_file)
    except OSError as exc:
        raise error(exc, "create", path) from exc
    try:
        # Held until the file is finished (the OS drops it when the process dies, however it dies): recovery
        # leaves a locked file alone, since its writer is alive.
        fcntl.flock(stream.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        mcap = Writer(
            stream,
            chunk_size=chunk_size,
            compression=COMPRESSION[compression],
            index_types=IndexType.ALL,
            repeat_channels=True,
            repeat_schemas=True,
            use_chunking=True,
            use_statistics=True,
            use_summary_offsets=True,
        )
        mcap.start(profile="ros2", library=f"{_LIBRARY} ({mcap_library()})")
        stream.flush()  # the header reaches the file at once: a writer killed now leaves a recoverable file
    except OSError as exc:
        stream.close()
        raise error(exc, "write", path) from exc
    return OpenFile(FileStats(path), stream, mcap)


def register_topic(current: OpenFile, info: TopicRecord) -> None:
    """The topic's schema and channel in ``current`` (metadata ``offered_qos_profiles`` and ``topic_type_hash``)."""
    schema_id = current.mcap.register_schema(info.schema.name, info.schema.encoding, info.schema.data)
    current.channels[info.name] = current.mcap.register_channel(
        info.name,
        SERIALIZATION_FORMAT,
        schema_id,
        metadata={"offered_qos_profiles": info.qos_yaml, "topic_type_hash": info.schema.type_hash},
    )
    current.sequences[info.name] = 0
