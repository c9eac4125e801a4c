"""The simulated arm's pty transport on its own (reach_nnmpc.sim.pty_port): path, cable, pacing; no devices, no threads.

Timing assertions are lower bounds only (the machine is shared).
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import serial

from reach_nnmpc.driver.protocol import PacketID, encode_packet
from reach_nnmpc.sim.pty_port import PtyPort

BYTE_TIME_115200 = 10 / 115200


@pytest.fixture
def port() -> Iterator[PtyPort]:
    pty = PtyPort(baud=115200, stopping=threading.Event())
    pty.open()
    yield pty
    pty.close()


def read_until(port: PtyPort, size: int, timeout: float = 3.0) -> tuple[bytes, int]:
    """What the host wrote, as the emulator's reader gets it, until ``size`` bytes arrived."""
    data, generation = b"", -1
    deadline = time.monotonic() + timeout
    while len(data) < size and time.monotonic() < deadline:
        chunk, generation = port.read()
        data += chunk
    return data, generation


def test_the_path_is_a_symlink_to_the_slave_and_bytes_flow_both_ways(port: PtyPort) -> None:
    path = port.device_path
    assert path is not None and os.path.islink(path) and os.path.realpath(path) == port.slave_name
    frames = [encode_packet(0x01, PacketID.REQUEST, [PacketID.POSITION]) for _ in range(3)]
    with serial.Serial(path, 115200, timeout=0.05) as host:
        host.write(b"".join(frames))
        data, _ = read_until(port, 3 * len(frames[0]))
        t0 = time.monotonic()
        segments = list(port.arrivals(data))
        # Split after each delimiter, and the last frame handed on no sooner than the wire could have carried it.
        assert segments == frames
        assert time.monotonic() - t0 >= 0.9 * len(data) * BYTE_TIME_115200
        reply = encode_packet(0x01, PacketID.MODE, [0]) * 8
        t0 = time.monotonic()
        port.send_paced(reply, not_before=0.0)
        elapsed = time.monotonic() - t0
        assert host.read(len(reply)) == reply
    assert elapsed >= 0.9 * len(reply) * BYTE_TIME_115200  # the last chunk waits for its stop bit
    counters = port.counters()
    assert (counters.bytes_received, counters.bytes_sent, counters.frames_sent) == (len(data), len(reply), 1)


def test_unplug_removes_the_path_and_replug_brings_a_new_pty_behind_it(port: PtyPort) -> None:
    path = port.device_path
    assert path is not None
    host = serial.Serial(path, 115200, timeout=0.02)
    host.write(b"\x01\x02")
    _, first_generation = read_until(port, 2)
    port.unplug()
    assert not os.path.lexists(path) and not port.plugged and port.slave_name is None
    with pytest.raises(serial.SerialException):
        for _ in range(50):
            host.read(16)  # like a pulled USB cable: the host's read fails
    host.close()
    port.send_paced(b"\x05\x06\x00", not_before=0.0)  # written while unplugged: lost, and counted so
    assert port.counters().bytes_lost == 3
    assert port.replug() == path and port.plugged
    assert os.path.realpath(path) == port.slave_name
    with serial.Serial(path, 115200, timeout=0.02) as host:
        host.write(b"\x03\x04")
        data, generation = read_until(port, 2)
    assert data == b"\x03\x04" and generation != first_generation  # the reader can tell the cables apart
    assert port.counters().unplugs == 1


def test_a_given_link_path_is_used_and_removed_but_never_replaces_a_file(tmp_path: Path) -> None:
    link = tmp_path / "ttyALPHA5"
    pty = PtyPort(baud=115200, stopping=threading.Event(), link_path=link)
    assert pty.open() == str(link) and link.is_symlink()
    pty.close()
    assert not os.path.lexists(link)
    link.write_text("not a tty")
    with pytest.raises(FileExistsError, match="not a symlink"):
        PtyPort(baud=115200, stopping=threading.Event(), link_path=link).open()
    assert link.read_text() == "not a tty"


def test_a_temporary_path_is_cleaned_up_and_bad_settings_are_refused(port: PtyPort) -> None:
    path = port.device_path
    assert path is not None
    port.close()
    assert not os.path.exists(os.path.dirname(path))
    with pytest.raises(ValueError, match="positive"):
        PtyPort(baud=0, stopping=threading.Event())


def test_a_stop_ends_a_paced_write_early() -> None:
    stopping = threading.Event()
    pty = PtyPort(baud=115200, stopping=stopping)
    pty.open()
    try:
        stopping.set()
        pty.send_paced(bytes(range(1, 64)) + b"\x00", not_before=0.0)
        assert (pty.counters().bytes_sent, pty.counters().frames_sent) == (0, 0)  # not a byte after the stop
    finally:
        pty.close()
