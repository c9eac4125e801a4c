"""The writer's bookkeeping: one recorded topic, one storage file's statistics, the file being written (with its
background sync), and the error a failed write raises. No ROS imports."""

from __future__ import annotations

import contextlib
import errno
import os
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from mcap.writer import Writer

from reach_nnmpc.recording.schemas import MessageSchema

__all__ = ["BagWriteError", "FileStats", "OpenFile", "TopicRecord", "error", "mcap_library"]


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
