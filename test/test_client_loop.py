"""ArmClient and SerialLink over real bytes: pyserial's loop:// and a small byte-level arm on a pty written here.

The peer (`PtyArm`) decodes what the client writes with the project's StreamDecoder and answers REQUESTs with
frames from encode_packet, like a device would; it can drop replies, echo every frame back (an RS-485 adapter,
docs/protocol.md §5.11), send unsolicited HARDWARE_STATUS (§5.7), and be unplugged. Nothing in the driver is mocked.
"""

from __future__ import annotations

import contextlib
import math
import os
import select
import subprocess
import sys
import threading
import time
import tty
from collections.abc import Iterator
from pathlib import Path

import pytest

from reach_nnmpc.arm import joint_by_name
from reach_nnmpc.driver.client import ArmClient
from reach_nnmpc.driver.decoder import StreamDecoder
from reach_nnmpc.driver.link import LinkDownError, SerialLink
from reach_nnmpc.driver.protocol import (
    FORBIDDEN_PACKET_IDS,
    ForbiddenPacketError,
    Mode,
    Packet,
    PacketID,
    decode_frame,
    encode_float_packet,
    encode_packet,
)
from reach_nnmpc.driver.status_flags import decode_status_flags

from waits import wait_for

DEVICES = (0x05, 0x04, 0x03, 0x02, 0x01)


class PtyArm:
    """A byte-level stand-in for the arm on a pty, behind a stable symlink like a udev name."""

    def __init__(self, directory: Path) -> None:
        self.path = str(directory / "ttyARM")
        # native units: rad, rad/s, mA (jaws mm, mm/s)
        self.values: dict[tuple[int, int], float] = {}
        for device in DEVICES:
            self.values[(device, PacketID.POSITION)] = 1.0 + device / 10
            self.values[(device, PacketID.VELOCITY)] = -0.1 * device
            self.values[(device, PacketID.CURRENT)] = 20.0 * device
        self.values[(0x01, PacketID.POSITION)] = 7.5  # jaws half open, mm
        self.values[(0x01, PacketID.VELOCITY)] = 2.0  # mm/s
        self.drop: set[tuple[int, int]] = set()
        self.reply_delay = 0.0
        self.echo = False
        self.silent = False
        self.unsolicited: bytes = b""  # sent once, before the next reply batch
        self.received: list[Packet] = []
        self.replies_written = 0  # REQUEST replies written to the pty: frames and bytes
        self.reply_bytes_written = 0
        self.handled = 0  # frames received and answered (or, silent, not)
        self._decoder = StreamDecoder()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._master: int | None = None
        self._slave: int | None = None
        self._open()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _open(self) -> None:
        master, slave = os.openpty()
        tty.setraw(slave)
        with self._lock:
            self._master, self._slave = master, slave
        if os.path.lexists(self.path):
            os.unlink(self.path)
        os.symlink(os.ttyname(slave), self.path)

    def unplug(self) -> None:
        with self._lock:
            for fd in (self._master, self._slave):
                if fd is not None:
                    os.close(fd)
            self._master = self._slave = None
        os.unlink(self.path)
        self._decoder.reset()

    def replug(self) -> None:
        self._open()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2)
        if self._master is not None:
            self.unplug()

    def packets(self, packet_id: int | None = None) -> list[Packet]:
        with self._lock:
            return [p for p in self.received if packet_id is None or p.packet_id == packet_id]

    def _run(self) -> None:
        while not self._stop.is_set():
            master = self._master
            if master is None:
                time.sleep(0.005)
                continue
            try:
                ready, _, _ = select.select([master], [], [], 0.02)
                data = os.read(master, 4096) if ready else b""
            except OSError:
                time.sleep(0.005)  # unplugged under our feet
                continue
            if not data:
                continue
            if self.echo:
                self._write(data)
            replies = bytearray()
            packets = self._decoder.feed(data)
            for packet in packets:
                with self._lock:
                    self.received.append(packet)
                replies += self._answer(packet)
            if replies and not self.silent:
                if self.reply_delay:
                    time.sleep(self.reply_delay)
                self._write(self.unsolicited + bytes(replies))
                self.unsolicited = b""
                with self._lock:
                    self.replies_written += bytes(replies).count(0)  # one 0x00 delimiter per frame
                    self.reply_bytes_written += len(replies)
            with self._lock:
                self.handled += len(packets)

    def _answer(self, packet: Packet) -> bytes:
        if packet.packet_id != PacketID.REQUEST:
            return b""
        out = bytearray()
        for pid in packet.data:
            key = (packet.device_id, pid)
            if key in self.drop:
                continue
            if key in self.values:
                out += encode_float_packet(packet.device_id, pid, self.values[key])
            elif pid == PacketID.SOFTWARE_VERSION:
                out += encode_packet(packet.device_id, pid, (1, 12, packet.device_id))
            elif pid == PacketID.CURRENT_LIMITS:
                out += encode_float_packet(packet.device_id, pid, 450.0, -450.0)
            elif pid in (PacketID.SERIAL_NUMBER, PacketID.MODEL_NUMBER):
                out += encode_float_packet(packet.device_id, pid, 2400.0 + packet.device_id + (pid & 1) * 100)
            elif pid == PacketID.INTERNAL_TEMPERATURE:
                out += encode_float_packet(packet.device_id, pid, 21.5)
            elif pid == PacketID.VOLTAGE:
                out += encode_float_packet(packet.device_id, pid, 24.0)
            elif pid == PacketID.HARDWARE_STATUS:
                out += encode_packet(packet.device_id, pid, bytes(4))
        return bytes(out)

    def _write(self, data: bytes) -> None:
        with self._lock:
            master = self._master
            if master is not None:
                with contextlib.suppress(OSError):
                    os.write(master, data)


@pytest.fixture
def arm(tmp_path: Path) -> Iterator[PtyArm]:
    peer = PtyArm(tmp_path)
    yield peer
    peer.close()


@pytest.fixture
def tx_log() -> list[bytes]:
    return []


@pytest.fixture
def client(arm: PtyArm, tx_log: list[bytes]) -> Iterator[ArmClient]:
    link = SerialLink(arm.path, reconnect_interval=0.05, on_tx=tx_log.append)
    link.open()
    yield ArmClient(link)
    link.close()


# --- state ------------------------------------------------------------------------------------------------------


def test_poll_state_requests_each_device_and_converts_units(arm: PtyArm, client: ArmClient) -> None:
    before = time.time()
    state = client.poll_state(timeout=0.5)
    assert state is not None
    assert before <= state.stamp <= time.time()
    assert state.names == ("axis_e", "axis_d", "axis_c", "axis_b", "axis_a")
    assert state.fresh == (True,) * 5
    e = joint_by_name("axis_e")
    assert state.position[0] == pytest.approx(1.5)
    assert state.velocity[0] == pytest.approx(-0.5)
    assert state.effort[0] == pytest.approx(100.0 / 1000 * e.kt * e.gear_ratio * e.efficiency)
    # jaws: mm -> m, mm/s -> m/s; effort is the same current map (documented: not a force)
    assert state.position[4] == pytest.approx(0.0075)
    assert state.velocity[4] == pytest.approx(0.002)
    assert state.effort[4] == pytest.approx(joint_by_name("axis_a").current_ma_to_torque(20.0))
    requests = arm.packets(PacketID.REQUEST)
    assert [p.device_id for p in requests] == list(DEVICES)  # one per device, never broadcast
    assert all(p.data == bytes([PacketID.POSITION, PacketID.VELOCITY, PacketID.CURRENT]) for p in requests)
    assert client.stats["complete_polls"] == 1 and client.last_latency is not None


def test_missing_replies_give_stale_joints_and_count_timeouts(arm: PtyArm, client: ArmClient) -> None:
    arm.drop = {(0x02, PacketID.VELOCITY)}
    state = client.poll_state(timeout=0.5)  # waited out in full (one reply never comes): room for a stall
    assert state is not None
    assert state.fresh == (True, True, True, False, True)
    assert math.isnan(state.velocity[3])  # never reported yet
    assert state.position[3] == pytest.approx(1.2)  # what did arrive is used
    assert client.stats["timeouts_axis_b"] == 1 and client.stats["timeouts_total"] == 1
    arm.drop = set()
    assert client.poll_state(timeout=0.5) is not None
    arm.drop = {(0x02, p) for p in (PacketID.POSITION, PacketID.VELOCITY, PacketID.CURRENT)}
    arm.values[(0x02, PacketID.POSITION)] = 2.0
    state = client.poll_state(timeout=0.5)
    assert state is not None and state.fresh[3] is False
    assert state.velocity[3] == pytest.approx(-0.2)  # last known value kept
    assert client.stats["timeouts_axis_b"] == 2


def test_nothing_arriving_returns_none(arm: PtyArm, client: ArmClient) -> None:
    arm.silent = True
    start = time.monotonic()
    assert client.poll_state(timeout=0.05) is None
    assert time.monotonic() - start >= 0.05
    stats = client.stats
    assert stats["empty_polls"] == 1 and stats["timeouts_total"] == 5


def test_late_replies_are_stamped_with_the_request_they_answer(arm: PtyArm, client: ArmClient) -> None:
    """Replies held up 0.4 s on the link: the state they make is 0.4 s old, not new (the protocol has no sequence
    numbers; the client gives each reply to the request it answers by order)."""
    arm.reply_delay = 0.4
    first_request = time.time()
    assert client.poll_state(timeout=0.03) is None  # the replies are still on their way

    def all_late_replies_readable() -> bool:
        # Written to the pty master is not yet readable on the slave (the tty layer hands bytes over in a worker):
        # wait until the client's input buffer holds every byte of the 15 late replies.
        waiting = client.link.stats.bytes_in + client.link._serial.in_waiting
        return arm.replies_written == 15 and waiting == arm.reply_bytes_written

    wait_for(all_late_replies_readable, timeout=2.0)
    arm.silent = True
    second_request = time.time()
    state = client.poll_state(timeout=0.05)  # the first request's replies: used, with the first request's time
    assert state is not None and state.all_fresh
    assert first_request <= state.stamp <= second_request - 0.4  # at least the 0.4 s the arm held them back
    assert state.stamp_of(["axis_e", "axis_d"]) == state.stamp
    assert client.stats["late_replies"] == 15
    # the silent arm is done with the second poll's requests: no reply to them
    wait_for(lambda: arm.handled == 10, timeout=2.0)
    arm.silent, arm.reply_delay = False, 0.0
    arm.values[(0x05, PacketID.POSITION)] = 3.0
    third_request = time.time()
    state = client.poll_state(timeout=0.5)
    assert state is not None and state.all_fresh and state.position[0] == pytest.approx(3.0)
    # The arm never answered the second request; order alone cannot tell, so the reply is taken as the second
    # request's (older: the safe side). The third request then goes unanswered and the state is over
    # max_state_age: the client stops requesting until the line is quiet, gives the owed requests up, and from the
    # next request on the stamps are right again.
    assert state.stamp < third_request
    drains = client.stats["drain_polls"]
    assert client.poll_state(timeout=0.05) is None  # the drain: no request, nothing heard
    assert client.stats["reply_resyncs"] == 1 and client.stats["drain_polls"] == drains + 1
    fifth_request = time.time()
    state = client.poll_state(timeout=0.5)
    assert state is not None and state.all_fresh and state.stamp >= fifth_request
    assert client.last_latency is not None and client.last_latency < 0.5


def test_unsolicited_hardware_status_is_recorded(arm: PtyArm, client: ArmClient) -> None:
    seen: list[tuple[int, tuple[str, ...]]] = []
    client.on_status = lambda device, flags: seen.append((device, flags))
    arm.unsolicited = encode_packet(0x03, PacketID.HARDWARE_STATUS, bytes([0x20, 0x00, 0x08, 0x10]))
    state = client.poll_state(timeout=0.5)
    assert state is not None and state.all_fresh
    flags = ("over_temperature", "service_due", "low_supply_voltage")
    assert seen == [(0x03, flags)]
    assert client.status_flags("axis_c") == flags
    assert client.status_flags("axis_e") is None
    assert client.stats["status_packets"] == 1


def test_echoing_adapter_is_filtered(arm: PtyArm, client: ArmClient) -> None:
    arm.echo = True
    state = client.poll_state(timeout=0.5)
    assert state is not None and state.all_fresh
    assert client.stats["echoes_ignored"] == 5  # our five REQUEST frames came back
    client.send_torques(["axis_e"], [5.0])  # the echoed CURRENT setpoint must not read as a measured current
    time.sleep(0.05)
    state = client.poll_state(timeout=0.5)
    assert state is not None and state.all_fresh
    assert state.effort[0] == pytest.approx(joint_by_name("axis_e").current_ma_to_torque(100.0))
    assert client.stats["echoes_ignored"] == 5 + 2 + 5  # MODE + CURRENT, and the next five requests


def test_unknown_device_packets_are_counted_not_used(arm: PtyArm, client: ArmClient) -> None:
    arm.unsolicited = encode_float_packet(0x07, PacketID.POSITION, 9.0)
    state = client.poll_state(timeout=0.5)
    assert state is not None and state.all_fresh
    assert client.stats["unexpected_packets"] == 1


# --- commands ---------------------------------------------------------------------------------------------------


def test_send_torques_converts_clamps_and_switches_mode_once(arm: PtyArm, client: ArmClient) -> None:
    e, b = joint_by_name("axis_e"), joint_by_name("axis_b")
    sent = client.send_torques(["axis_e", "axis_b"], [2.0, -100.0])
    assert sent[0] == pytest.approx(2.0 / (e.kt * e.gear_ratio * e.efficiency) * 1000, rel=1e-6)
    assert sent[1] == -b.current_limit_ma  # clamped
    wait_for(lambda: len(arm.packets(PacketID.CURRENT)) == 2, timeout=2.0)
    modes = arm.packets(PacketID.MODE)
    assert [(p.device_id, p.data) for p in modes] == [(0x05, bytes([Mode.CURRENT])), (0x02, bytes([Mode.CURRENT]))]
    assert [p.float() for p in arm.packets(PacketID.CURRENT)] == sent
    client.send_torques(["axis_e", "axis_b"], [0.0, 0.0])
    wait_for(lambda: len(arm.packets(PacketID.CURRENT)) == 4, timeout=2.0)
    assert len(arm.packets(PacketID.MODE)) == 2  # already in current mode: no second MODE
    client.hold_position()
    client.send_torques(["axis_e"], [0.0])
    wait_for(lambda: len(arm.packets(PacketID.MODE)) == 3, timeout=2.0)
    assert client.commanded_mode("axis_e") is Mode.CURRENT
    assert client.commanded_mode("axis_d") is Mode.VELOCITY


@pytest.mark.parametrize(
    ("names", "torques"),
    [
        (["axis_e", "axis_d"], [1.0]),
        (["axis_e"], [math.nan]),
        (["axis_e", "axis_d"], [0.0, math.inf]),
        (["axis_e"], [-math.inf]),
        (["axis_x"], [0.0]),
        (["axis_e", "axis_e"], [0.0, 0.0]),
    ],
)
def test_invalid_torques_raise_before_anything_is_sent(
    client: ArmClient, tx_log: list[bytes], names: list[str], torques: list[float]
) -> None:
    with pytest.raises(ValueError):
        client.send_torques(names, torques)
    assert tx_log == [] and client.link.stats.bytes_out == 0


def test_hold_disable_velocity_position_and_mode(arm: PtyArm, client: ArmClient) -> None:
    client.hold_position()
    wait_for(lambda: len(arm.packets(PacketID.VELOCITY)) == 5, timeout=2.0)
    assert [(p.device_id, p.float()) for p in arm.packets(PacketID.VELOCITY)] == [(d, 0.0) for d in DEVICES]
    client.disable()
    client.set_mode("axis_c", Mode.POSITION)
    client.set_velocity("axis_a", 0.004)  # m/s -> mm/s
    client.set_position("axis_a", 0.010)  # m -> mm
    client.set_position(0x03, 1.0)
    wait_for(lambda: len(arm.packets(PacketID.POSITION)) == 2, timeout=2.0)
    assert [p.data for p in arm.packets(PacketID.MODE)] == [bytes([Mode.DISABLE])] * 5 + [bytes([Mode.POSITION])]
    assert arm.packets(PacketID.VELOCITY)[-1].float() == pytest.approx(4.0)
    assert [p.float() for p in arm.packets(PacketID.POSITION)] == pytest.approx([10.0, 1.0])


def test_out_of_limit_positions_and_foreign_devices_are_refused(client: ArmClient, tx_log: list[bytes]) -> None:
    for device, position in [("axis_c", 3.3), ("axis_c", -0.1), ("axis_a", 0.02), ("axis_e", math.nan)]:
        with pytest.raises(ValueError):
            client.set_position(device, position)
    foreign: tuple[int | str, ...] = (0xFF, 0x06, "base")
    for target in foreign:
        with pytest.raises(ValueError):
            client.set_mode(target, Mode.STANDBY)
    with pytest.raises(ValueError):
        client.set_velocity("axis_e", math.nan)
    for ids in ([PacketID.BOOTLOADER], [PacketID.DEVICE_ID], [], list(range(1, 12))):
        with pytest.raises(ValueError):
            client.configure_heartbeat(ids, 10)
    assert tx_log == []


def test_info_reports_identity_limits_and_status(arm: PtyArm, client: ArmClient) -> None:
    info = client.info(timeout=1.0)
    assert [d.device_id for d in info.devices] == list(DEVICES)
    e = info.by_name("axis_e")
    assert e.serial_number == 2505 and e.model_number == 2405
    assert e.software_version == (1, 12, 5)
    assert e.temperature_c == pytest.approx(21.5) and e.voltage_v == pytest.approx(24.0)
    assert e.current_limits_ma == (450.0, -450.0)  # as received; the order is ambiguous (§2.1)
    assert e.status_flags == () and e.status_bytes == bytes(4)


def test_info_with_no_answer_is_all_none(arm: PtyArm, client: ArmClient) -> None:
    arm.silent = True
    device = client.info(timeout=0.05).devices[0]
    assert device.serial_number is None and device.software_version is None and device.status_flags is None


def test_decode_status_flags_names_every_byte() -> None:
    assert decode_status_flags(bytes([0x81, 0x40, 0x02, 0x01])) == (
        "flash_read_failed",
        "encoder_not_detected",
        "motor_not_connected",
        "encoder_fault_backlash",
        "position_report_not_received",
    )
    assert decode_status_flags(bytes([0, 0, 0x01, 0])) == ("byteC_bit0",)


def test_no_public_method_emits_a_forbidden_or_broadcast_packet(
    arm: PtyArm, client: ArmClient, tx_log: list[bytes]
) -> None:
    """Every public path, with every frame checked on the wire: canonical encode_packet output, never 0xFF/0x64."""
    client.poll_state(timeout=0.3)
    client.info(timeout=0.3)
    client.send_torques(["axis_e", "axis_d", "axis_c", "axis_b"], [1.0, -1.0, 0.5, 0.1])
    client.hold_position()
    client.hold_position(["axis_b"])
    client.disable()
    for mode in Mode:
        client.set_mode("axis_d", mode)
    client.set_velocity("axis_b", 0.1)
    client.set_position("axis_b", 1.0)
    client.configure_heartbeat([PacketID.POSITION], 0)
    frames = b"".join(tx_log)
    packets = StreamDecoder().feed(frames)
    assert b"".join(encode_packet(p.device_id, p.packet_id, p.data) for p in packets) == frames
    assert {p.packet_id for p in packets}.isdisjoint(FORBIDDEN_PACKET_IDS)
    assert {p.device_id for p in packets} <= set(DEVICES)
    # ...and the builder underneath refuses them whatever is asked
    for packet_id in FORBIDDEN_PACKET_IDS:
        with pytest.raises(ForbiddenPacketError):
            encode_packet(0x01, packet_id, b"\x00")


# --- link and reconnect -------------------------------------------------------------------------------------------


def test_unplug_and_replug_recover_without_a_new_client(arm: PtyArm, client: ArmClient) -> None:
    assert client.poll_state(timeout=0.5) is not None
    client.send_torques(["axis_e"], [1.0])
    arm.unplug()
    with pytest.raises(OSError):  # LinkDownError is an OSError: the node's handler catches it
        for _ in range(3):
            client.send_torques(["axis_e"], [1.0])
    assert client.poll_state(timeout=0.05) is None
    assert not client.link.connected and client.stats["link_disconnects"] == 1
    arm.replug()
    deadline = time.monotonic() + 3.0
    state = None
    while time.monotonic() < deadline and not (state and state.all_fresh):
        state = client.poll_state(timeout=0.1)
    assert state is not None and state.all_fresh
    stats = client.stats
    assert stats["link_reconnects"] == 1 and stats["stream_restarts"] == 1 and stats["link_connected"] == 1
    modes_before = len(arm.packets(PacketID.MODE))
    client.send_torques(["axis_e"], [1.0])  # the arm may have power-cycled: MODE CURRENT is sent again
    wait_for(lambda: len(arm.packets(PacketID.MODE)) == modes_before + 1, timeout=2.0)


def test_loop_url_round_trip_counters_and_callbacks() -> None:
    rx: list[bytes] = []
    tx: list[bytes] = []
    link = SerialLink("loop://", on_rx=rx.append, on_tx=tx.append)
    with link:
        frame = encode_float_packet(0x01, PacketID.POSITION, 4.123)
        assert link.write(frame) == len(frame)
        data = b""
        deadline = time.monotonic() + 1.0
        while len(data) < len(frame) and time.monotonic() < deadline:
            data += link.read_available()
        assert data == frame and b"".join(rx) == frame and tx == [frame]
        assert link.read_available(wait=False) == b""
        assert link.stats.bytes_in == link.stats.bytes_out == len(frame) and link.stats.writes == 1
    assert not link.connected


def test_loop_url_echo_gives_no_state_and_no_exception() -> None:
    with SerialLink("loop://") as link:
        client = ArmClient(link)
        assert client.poll_state(timeout=0.03) is None
        assert client.stats["echoes_ignored"] == 5


def test_writes_are_paced_to_the_wire_rate() -> None:
    with SerialLink("loop://", baud=115200) as link:
        frame = encode_packet(0x01, PacketID.REQUEST, bytes(range(1, 11))) * 10  # 170 B: 14.8 ms at 115200
        start = time.monotonic()
        link.write(frame)
        link.write(b"\x00")  # waits until the first write has left the wire
        assert time.monotonic() - start >= 0.9 * link.byte_time(len(frame))


def test_closed_port_retries_at_the_interval(tmp_path: Path) -> None:
    # A long interval, so no stall between the calls can reach it; the wait is then skipped by moving the last
    # attempt back in time rather than by sleeping.
    link = SerialLink(str(tmp_path / "nothing"), reconnect_interval=60.0)
    assert link.open_or_retry() is False
    assert link.ensure_open() is False  # too soon: not even tried
    assert link.stats.open_failures == 1
    with pytest.raises(LinkDownError):
        link.write(b"\x01\x00")
    assert link.read_available(wait=False) == b""
    assert link.stats.open_failures == 1
    link._last_attempt -= 50.0  # 50 of the 60 s: still not tried
    assert link.ensure_open() is False and link.stats.open_failures == 1
    link._last_attempt -= 10.0  # the full interval
    assert link.ensure_open() is False and link.stats.open_failures == 2


def test_concurrent_writes_never_interleave() -> None:
    with SerialLink("loop://", write_pause=0.0) as link:
        frames = [encode_float_packet(d, PacketID.CURRENT, float(i)) for d in (1, 2, 3) for i in range(30)]

        def writer(chunk: list[bytes]) -> None:
            for f in chunk:
                link.write(f)

        threads = [threading.Thread(target=writer, args=(frames[i::3],)) for i in range(3)]
        for t in threads:
            t.start()
        received = b""
        deadline = time.monotonic() + 5.0
        while len(received) < sum(map(len, frames)) and time.monotonic() < deadline:
            received += link.read_available()
        for t in threads:
            t.join()
        decoder = StreamDecoder()
        packets = decoder.feed(received)
        assert decoder.stats.errors == 0
        assert sorted(packets, key=repr) == sorted((decode_frame(f[:-1]) for f in frames), key=repr)


def test_replay_urls_work_without_importing_the_handler_first(tmp_path: Path) -> None:
    # In a fresh interpreter: importing reach_nnmpc names the replay:// handler's package in pyserial's
    # protocol_handler_packages, so the open fails on the missing bag, not on an unknown URL scheme.
    code = (
        "import serial, sys\n"
        "from reach_nnmpc.driver.link import SerialLink\n"
        f"link = SerialLink('replay://{tmp_path}/missing')\n"
        "try:\n"
        "    link.open()\n"
        "except serial.SerialException as exc:\n"
        "    print(exc)\n"
    )
    output = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60).stdout
    assert "cannot open" in output and "not known" not in output, output
