"""Session set-up and fixtures shared by the tests.

DDS: every ROS test of a session uses one domain, ROS_DOMAIN_ID when set (tools/run-tests.sh and each developer
set their own), else one picked from the process id (ros_harness.domain_id); it is exported before any test runs,
so the node processes the tests start join it. Fast DDS's shared-memory transport loses messages between processes
on these machines, so UDPv4 unless the caller chose otherwise.
"""

from __future__ import annotations

import os
from collections.abc import Iterator

import pytest

from ros_harness import RosHarness, domain_id, ros_session


def pytest_configure(config: pytest.Config) -> None:
    os.environ["ROS_DOMAIN_ID"] = str(domain_id())
    os.environ.setdefault("FASTDDS_BUILTIN_TRANSPORTS", "UDPv4")


@pytest.fixture
def ros() -> Iterator[RosHarness]:
    """An rclpy context on the session's domain with one executor (see ros_harness.RosHarness)."""
    pytest.importorskip("rclpy")
    with ros_session() as harness:
        yield harness


@pytest.fixture(scope="session")
def packaged_model() -> object:
    """The shipped default model (reach_nnmpc/data/default_model.npz) as a FastMLP."""
    from pathlib import Path

    from reach_nnmpc.model.modelfile import load_model

    path = Path(__file__).resolve().parent.parent / "reach_nnmpc" / "data" / "default_model.npz"
    if not path.exists():
        pytest.skip(f"no shipped default model at {path}")
    return load_model(path).fast
