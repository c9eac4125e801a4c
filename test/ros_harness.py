"""The one rclpy harness of the node tests: a context on this test session's DDS domain and one executor that spins
the nodes under test and the test's own probe nodes together (the real rclpy, real DDS over UDPv4).

Use the ``ros`` fixture (test/conftest.py), or ``ros_session()`` where a test needs the session inside a context
manager of its own. A deadline wait (``spin_until``) is never a timing assertion: its deadline only bounds how long
a failing test hangs. A node a test starts as a process of its own is stopped in its ``finally`` by
``kill_if_running``.
"""

from __future__ import annotations

import contextlib
import os
import subprocess
import time
from collections.abc import Callable, Iterator
from typing import TYPE_CHECKING, Any, TypeVar

if TYPE_CHECKING:
    from rclpy.node import Node

N = TypeVar("N", bound="Node")

FALLBACK_DOMAIN_BASE = 150
"""Without ROS_DOMAIN_ID, a domain 150–229 from the process id: apart from a default-domain (0) stack."""


def kill_if_running(proc: subprocess.Popen[Any]) -> None:
    """Kill ``proc`` if it is still running and reap it (the ``finally`` of a test that started a node)."""
    if proc.poll() is None:
        proc.kill()
        proc.communicate()


def domain_id() -> int:
    """This session's DDS domain: ROS_DOMAIN_ID when set (each CI job and helper sets its own), else one from the
    process id. conftest.py exports it, so node processes a test starts join the same domain."""
    value = os.environ.get("ROS_DOMAIN_ID", "").strip()
    return int(value) if value.isdigit() else FALLBACK_DOMAIN_BASE + os.getpid() % 80


class RosHarness:
    """An initialised rclpy context and a single-threaded executor; nodes added to it are destroyed by ``close``."""

    def __init__(self) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain_id())
        self.executor = SingleThreadedExecutor(context=self.context)
        self._nodes: list[Any] = []
        self._closed = False

    def add(self, node: N) -> N:
        """Spin ``node`` with the others from now on (and destroy it on close)."""
        self.executor.add_node(node)
        self._nodes.append(node)
        return node

    def node(self, name: str) -> Any:
        """A new probe node of the test in this context, spun with the others."""
        import rclpy

        return self.add(rclpy.create_node(name, context=self.context))

    def remove(self, node: Any) -> None:
        """Stop spinning ``node`` and destroy it now."""
        self.executor.remove_node(node)
        self._nodes.remove(node)
        node.destroy_node()

    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.01)

    def spin_until(self, condition: Callable[[], bool], timeout: float) -> bool:
        """Spin until ``condition()`` holds; False if it still does not after ``timeout`` s."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if condition():
                return True
            self.executor.spin_once(timeout_sec=0.01)
        return condition()

    def close(self) -> None:
        """Destroy the nodes (in the order added) and shut the context down; a second call does nothing."""
        if self._closed:
            return
        self._closed = True
        self.executor.shutdown()
        for node in self._nodes:
            node.destroy_node()
        self._nodes.clear()
        self.context.try_shutdown()


@contextlib.contextmanager
def ros_session() -> Iterator[RosHarness]:
    ros = RosHarness()
    try:
        yield ros
    finally:
        ros.close()
