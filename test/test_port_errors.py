"""A port that cannot be opened says why (no such device, not a tty, permission denied), in the link, in
driver_node's log and /diagnostics, while retries go on; a URL scheme nobody knows is one line and exit 2."""

from __future__ import annotations

import errno
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
import serial

from reach_nnmpc.driver.link import SerialLink, open_failure_reason

from ros_harness import RosHarness


@pytest.mark.parametrize(("make", "reason"), [
    (lambda d: d / "ttyUSB9", "no such device"),
    (lambda d: d, "not a tty (a directory)"),
    (lambda d: (d / "plain.txt").write_text("x") and d / "plain.txt", "not a tty (a regular file)"),
])
def test_the_link_says_why_the_port_does_not_open(tmp_path: Path, make: object, reason: str) -> None:
    path = make(tmp_path)  # type: ignore[operator]
    link = SerialLink(str(path), reconnect_interval=0.0)
    assert link.open_or_retry() is False
    assert link.open_error == reason
    assert link.stats.open_failures == 1
    assert link.ensure_open() is False and link.open_error == reason  # retries go on, same reason


def test_permission_denied_is_named() -> None:
    # root opens anything, so the errno path is what can be checked everywhere; as a user a chmod 000 pty does it
    exc = serial.SerialException(errno.EACCES, "could not open port /dev/ttyUSB0: [Errno 13] Permission denied")
    assert open_failure_reason("rfc2217://host:1", exc) == "permission denied"
    if os.geteuid() != 0:
        master, slave = os.openpty()
        try:
            name = os.ttyname(slave)
            os.chmod(name, 0)
            link = SerialLink(name)
            assert link.open_or_retry() is False and link.open_error == "permission denied"
        finally:
            os.close(master)
            os.close(slave)


def test_an_unknown_url_scheme_is_one_line_and_exit_2() -> None:
    result = subprocess.run([sys.executable, "-m", "reach_nnmpc.nodes.driver_node", "--ros-args", "-p",
                             "port:=bogus://x"], capture_output=True, text=True, timeout=60)
    assert result.returncode == 2, result.stderr
    assert "Traceback" not in result.stderr
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and "bogus" in lines[0] and "port" in lines[0], result.stderr


def test_driver_node_shows_the_reason_in_diagnostics_while_it_retries(ros: RosHarness, tmp_path: Path) -> None:
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.parameter import Parameter

    from reach_nnmpc.nodes.driver_node import DriverNode

    ros.add(DriverNode(context=ros.context, parameter_overrides=[
        Parameter("port", value=str(tmp_path / "ttyUSB9")), Parameter("diagnostics_period", value=0.2)]))
    statuses: list[Any] = []
    ros.node("port_probe").create_subscription(DiagnosticArray, "/diagnostics", lambda m: statuses.extend(m.status),
                                               10)
    assert ros.spin_until(lambda: bool(statuses), 10.0)
    status = statuses[-1]
    assert "serial link down" in status.message and "no such device" in status.message
    values = {kv.key: kv.value for kv in status.values}
    assert values["link_error"] == "no such device"
