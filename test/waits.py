"""Deadline waits for the tests: poll a condition until it holds, or fail once a generous deadline has passed.

On the shared, noisy CI machine a fixed sleep is either too short (a flake) or needlessly long; a deadline-wait is
neither. A wait is never a timing assertion: its deadline only bounds how long a failing test hangs.
"""

from __future__ import annotations

import time
from collections.abc import Callable


def wait_for(condition: Callable[[], bool], timeout: float = 3.0, interval: float = 0.005) -> None:
    """Return as soon as ``condition()`` is true; AssertionError if it is still false after ``timeout`` seconds."""
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"condition not met within {timeout} s")
        time.sleep(interval)
