"""replay://: recorded serial traffic fed back through pyserial, writes compared with the recording."""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
import pytest
import serial
from rosbags.typesys import Stores, get_typestore

from reach_nnmpc.driver.decoder import StreamDecoder
from reach_nnmpc.driver.protocol import DeviceID, PacketID, encode_float_packet, encode_packet
from reach_nnmpc.interfaces import SERIAL_RX_TOPIC, SERIAL_TX_TOPIC
from reach_nnmpc.recording.writer import BagWriter
from reach_nnmpc.replay import protocol_replay as replay

TS = get_typestore(Stores.ROS2_JAZZY)
T0 = 1_700_000_000_000_000_000
RX, TX = SERIAL_RX_TOPIC, SERIAL_TX_TOPIC
DEVICES = (DeviceID(1), DeviceID(2), DeviceID(3))


def uint8_array(data: bytes) -> bytes:
    layout = TS.types["std_msgs/msg/MultiArrayLayout"]([], 0)
    msg = TS.types["std_msgs/msg/UInt8MultiArray"](layout, np.frombuffer(data, np.uint8))
    return bytes(TS.serialize_cdr(msg, "std_msgs/msg/UInt8MultiArray"))


def request(device: DeviceID) -> bytes:
    return encode_packet(device, PacketID.REQUEST, bytes([PacketID.POSITION]))


def reply(device: DeviceID, cycle: int) -> bytes:
    return encode_float_packet(device, PacketID.POSITION, 0.01 * cycle + int(device))


@pytest.fixture
def bag(tmp_path: Path) -> Path:
    """A capture as the driver publishes it: one tx message per write(), one rx per read(), 20 Hz cycles.
    The replies of a cycle arrive split over two reads, one of them across a frame boundary."""
    path = tmp_path / "capture"
    with BagWriter(path) as writer:
        writer.add_topic(RX, "std_msgs/msg/UInt8MultiArray")
        writer.add_topic(TX, "std_msgs/msg/UInt8MultiArray")
        for cycle in range(10):
            t = T0 + cycle * 50_000_000
            for k, device in enumerate(DEVICES):
                writer.write(TX, uint8_array(request(device)), t + k * 100_000)
            replies = b"".join(reply(device, cycle) for device in DEVICES)
            cut = len(replies) // 2 + 1
            writer.write(RX, uint8_array(replies[:cut]), t + 5_000_000)
            writer.write(RX, uint8_array(replies[cut:]), t + 8_000_000)
    return path


def drive(port: serial.SerialBase, cycles: int = 10, change: int | None = None) -> list[tuple[int, float]]:
    """What a driver does each cycle: write the requests, read the replies, decode them."""
    decoder = StreamDecoder()
    got: list[tuple[int, float]] = []
    for cycle in range(cycles):
        for device in DEVICES:
            frame = request(device)
            if cycle == change and device == DEVICES[1]:
                frame = encode_packet(device, PacketID.REQUEST, bytes([PacketID.VELOCITY]))
            port.write(frame)
        deadline = time.monotonic() + 5.0
        wanted = len(got) + len(DEVICES)
        while len(got) < wanted and time.monotonic() < deadline:
            for packet in decoder.feed(port.read(max(1, port.in_waiting))):
                got.append((int(packet.device_id), packet.float()))
    return got


def expected(cycles: int = 10) -> list[tuple[int, float]]:
    return [(int(d), pytest.approx(0.01 * c + int(d), abs=1e-6)) for c in range(cycles) for d in DEVICES]


def test_replay_feeds_recorded_bytes_in_lockstep(bag: Path) -> None:
    port = serial.serial_for_url(f"replay://{bag}?pace=tx", timeout=0.05)
    assert isinstance(port, replay.Serial) and port.is_open
    assert port.in_waiting == 0  # nothing is due before the first request is written
    assert drive(port) == expected()
    assert port.finished and port.mismatches == [] and port.unsent == 0
    port.check(complete=True)
    port.close()
    assert not port.is_open


def test_replay_paces_by_recorded_time(bag: Path) -> None:
    # 10 cycles of 50 ms at speed 5: about 0.1 s
    port = serial.serial_for_url(f"replay://{bag}?speed=5", timeout=0.05)
    assert drive(port) == expected()
    port.check(complete=True)
    # at speed 0.001 the first reply is due 5 s after opening: nothing to read yet, whatever the load
    slow = serial.serial_for_url(f"replay://{bag}?speed=0.001", timeout=0)
    slow.write(request(DEVICES[0]))
    assert slow.in_waiting == 0 and slow.read(10) == b""
    slow.reset_input_buffer()


def test_a_changed_write_is_a_mismatch(bag: Path) -> None:
    port = serial.serial_for_url(f"replay://{bag}?pace=tx", timeout=0.05)
    assert drive(port, change=4) == expected()
    [mismatch] = port.mismatches
    assert mismatch.write_index == 4 * len(DEVICES) + 1
    assert mismatch.expected == request(DEVICES[1]) and mismatch.actual != mismatch.expected
    with pytest.raises(replay.ReplayMismatchError, match="write #13"):
        port.check()


def test_unrecorded_writes_and_missing_writes_are_reported(bag: Path) -> None:
    port = serial.serial_for_url(f"replay://{bag}?pace=tx", timeout=0.01)
    drive(port, cycles=3)
    port.check()  # what was written matches so far
    with pytest.raises(replay.ReplayMismatchError, match="never made"):
        port.check(complete=True)
    drive(port, cycles=7)
    port.write(b"\x00extra")
    assert port.mismatches[-1].expected == b""
    with pytest.raises(replay.ReplayMismatchError, match="no more writes recorded"):
        port.check()


def test_read_blocks_until_timeout_like_a_port(bag: Path) -> None:
    port = serial.serial_for_url(f"replay://{bag}?pace=tx", timeout=0.02)
    assert port.read(1) == b""  # no request yet: times out with nothing
    port.write(request(DEVICES[0]))
    assert port.read(1) == b""  # the replies were recorded after all three requests
    for device in DEVICES[1:]:
        port.write(request(device))
    assert port.read(1000) == b"".join(reply(d, 0) for d in DEVICES)  # short read at the timeout
    port.write(request(DEVICES[0]))
    port.reset_input_buffer()
    assert port.in_waiting == 0


def test_bad_urls_are_serial_exceptions(bag: Path, tmp_path: Path) -> None:
    with pytest.raises(serial.SerialException, match="cannot open"):
        serial.serial_for_url(f"replay://{tmp_path}/missing")
    with pytest.raises(serial.SerialException, match="unknown option"):
        serial.serial_for_url(f"replay://{bag}?sped=2")
    with pytest.raises(serial.SerialException, match="no topic /other"):
        serial.serial_for_url(f"replay://{bag}?topic=/other")
    with pytest.raises(serial.SerialException, match="pace"):
        serial.serial_for_url(f"replay://{bag}?pace=fast")


def test_replay_is_found_the_way_pyserial_looks_for_url_handlers(bag: Path) -> None:
    # serial_for_url imports <package>.protocol_<scheme> for each package of protocol_handler_packages: the handler is
    # the module reach_nnmpc.replay.protocol_replay itself, under its own name (no sys.modules alias)
    assert "reach_nnmpc.replay" in serial.protocol_handler_packages
    port = serial.serial_for_url(f"replay://{bag}", do_not_open=True)
    assert type(port) is replay.Serial and replay.__name__ == "reach_nnmpc.replay.protocol_replay"
    assert [name for name in sys.modules if name.endswith("protocol_replay")] == [replay.__name__]


def test_serial_link_reads_through_the_replay_port(bag: Path) -> None:
    link_module = pytest.importorskip("reach_nnmpc.driver.link")
    link = link_module.SerialLink(f"replay://{bag}?pace=tx", write_pause=0.0)
    received: list[bytes] = []
    link.on_rx = received.append
    with link:
        decoder = StreamDecoder()
        packets = []
        for device in DEVICES:
            link.write(request(device))
        deadline = time.monotonic() + 5.0
        while len(packets) < len(DEVICES) and time.monotonic() < deadline:
            packets += decoder.feed(link.read_available())
        assert [(int(p.device_id), p.float()) for p in packets] == expected(1)
        assert b"".join(received) == b"".join(reply(d, 0) for d in DEVICES)
