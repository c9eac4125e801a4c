"""The arm client: joint state by request, the dispatch of every received packet, the one write path.

The commands it sends (modes, current setpoints, the safe hold) are the mixin :mod:`reach_nnmpc.driver.arm_commands`,
the device-information requests the mixin :mod:`reach_nnmpc.driver.info_queries`, and the state a poll returns is
:class:`reach_nnmpc.driver.arm_state.ArmState`.

It speaks packets through a SerialLink and a StreamDecoder and converts between the arm's native units (mm, mA) and
SI units (rad, m, N·m) with the JointSpec constants. No ROS here: driver_node wires it to topics.

Every received packet goes through one dispatcher, whatever asked for it: requested replies, unsolicited
HARDWARE_STATUS (1 Hz while a fault is set), heartbeats, and our own frames echoed by an RS-485 adapter
(docs/protocol.md §5.7, §5.11). The protocol carries no sequence number, so each state reply is given to the request
it answers by order (reply_matcher.py) and stamped with the time that request was written: a state is as old as the
question it answers, however late the answer came.

Every frame the client writes is built by :func:`reach_nnmpc.driver.protocol.encode_packet` (directly or through
encode_float_packet), which refuses the destructive bootloader (0xFF) and device-id (0x64) packets (§5.9); device ids
are restricted to the configured joints, so nothing is ever broadcast (replies to 0xFF collide on RS-485, §5.2).
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass, field

from reach_nnmpc.arm import ALPHA5_JOINTS, JointSpec
from reach_nnmpc.driver.arm_commands import MM_PER_M, ArmCommands
from reach_nnmpc.driver.arm_state import ArmState
from reach_nnmpc.driver.decoder import StreamDecoder
from reach_nnmpc.driver.info_queries import INFO_PACKETS, ArmInfoQueries
from reach_nnmpc.driver.link import LinkDownError, SerialLink
from reach_nnmpc.driver.protocol import (
    Mode,
    Packet,
    PacketID,
    encode_packet,
)
from reach_nnmpc.driver.reply_matcher import ReplyMatcher
from reach_nnmpc.driver.status_flags import decode_status_flags

STATE_PACKETS: tuple[int, ...] = (PacketID.POSITION, PacketID.VELOCITY, PacketID.CURRENT)
HEALTH_PACKETS: tuple[int, ...] = (PacketID.INTERNAL_TEMPERATURE, PacketID.VOLTAGE)
"""Asked of one device per poll now and then (``poll_state(health=...)``) for the driver's diagnostics."""
_ECHO_WINDOW_S = 0.5  # an adapter echo comes back within a few byte times; older sent frames cannot be echoes


@dataclass(slots=True)
class _JointCache:
    """Last known native-unit values of one device and when each arrived (time.time())."""

    position: float = math.nan
    velocity: float = math.nan
    current_ma: float = math.nan
    stamps: dict[int, float] = field(default_factory=dict)  # packet id -> time.time() of the request it answers


@dataclass(slots=True)
class _ClientCounters:
    polls: int = 0
    complete_polls: int = 0
    empty_polls: int = 0  # nothing arrived: poll_state returned None
    drain_polls: int = 0  # polls during a drain: no request written (see _Sync)
    link_down_polls: int = 0
    echoes_ignored: int = 0
    status_packets: int = 0
    unexpected_packets: int = 0  # from unknown devices or with ids the client does not use
    commands_sent: int = 0
    stream_restarts: int = 0  # link reopened: decoder reset, commanded modes forgotten
    late_replies: int = 0  # state replies that answered an earlier request than the one last sent
    reply_resyncs: int = 0  # owed requests given up after a quiet line (see _Sync)


@dataclass(slots=True)
class _Sync:
    """Keeps the reply matching honest after requests the arm never answered.

    Order alone cannot tell "the latency went up by 0.2 s" from "the arm missed 0.2 s of requests": either way the
    request just written is not answered within the poll, and the matcher assumes the first (the replies come out
    older, which is safe). If the second was true they would stay too old for good, so once replies flow, a poll
    whose own request goes unanswered makes the matching *suspect*, and a suspect state older than
    ``max_state_age`` starts a *drain*: polls send no request until the line has been quiet for longer than the
    owed requests were spaced, which proves nothing more is on its way, and the owed requests are given up.
    Requesting then resumes (*settling* until the first reply). A link that really is that slow goes through drains
    over and over: its states come rarer, but each with its true age.
    """

    phase: str = "settling"  # settling (no reply since the start or a drain) | flowing | draining
    suspect: bool = False
    heard_at: float = 0.0  # time.monotonic() of the last poll that heard a state reply


PacketCallback = Callable[[Packet], None]


class ArmClient(ArmCommands, ArmInfoQueries):
    """Reach Alpha 5 over a SerialLink. Thread-safe: one lock for receiving, one for commanding."""

    def __init__(self, link: SerialLink, joints: Sequence[JointSpec] = ALPHA5_JOINTS, *,
                 max_reply_age: float = 1.0, max_state_age: float = 0.1) -> None:
        if not joints:
            raise ValueError("an ArmClient needs at least one joint")
        if len({j.device_id for j in joints}) != len(joints) or len({j.name for j in joints}) != len(joints):
            raise ValueError("joint names and device ids must be unique")
        self.link = link
        self.joints: tuple[JointSpec, ...] = tuple(joints)
        self.names: tuple[str, ...] = tuple(j.name for j in self.joints)
        self.decoder = StreamDecoder()
        self.on_packet: PacketCallback | None = None  # called for every dispatched packet (after echo filtering)
        self.on_status: Callable[[int, tuple[str, ...]], None] | None = None  # device id, flag names
        self._by_name = {j.name: j for j in self.joints}
        self._by_device = {j.device_id: j for j in self.joints}
        self._cache = {j.device_id: _JointCache() for j in self.joints}
        # replies older than max_reply_age are given up: their values would be too old to use anyway
        self._matcher = ReplyMatcher(self._by_device, horizon_s=max_reply_age)
        self._matched: list[tuple[tuple[int, int], int, float]] = []  # (device, packet id), request seq, latency
        self.max_state_age = max_state_age
        self._sync = _Sync()
        self._timeouts = {j.device_id: 0 for j in self.joints}
        self._commanded_mode: dict[int, Mode] = {}
        self._status: dict[int, tuple[float, bytes]] = {}
        self._info: dict[tuple[int, int], Packet] = {}
        self._sent: deque[tuple[float, Packet]] = deque(maxlen=64)  # for echo filtering
        self._sent_lock = threading.Lock()  # appended by the tx side, searched by the rx side
        self._link_echoes = False
        self._rx_epoch = link.epoch
        self._tx_epoch = link.epoch
        self._counters = _ClientCounters()
        self._rx_lock = threading.RLock()
        self._tx_lock = threading.RLock()
        self._request_frames = b"".join(
            encode_packet(j.device_id, PacketID.REQUEST, STATE_PACKETS) for j in self.joints
        )
        self.last_latency: float | None = None  # request write → last reply of the last complete poll [s]

    # --- state -------------------------------------------------------------------------------------------------

    def poll_state(self, timeout: float = 0.04, health: str | None = None) -> ArmState | None:
        """Request POSITION, VELOCITY, CURRENT from every device and gather the replies for up to ``timeout`` s.

        Every state reply that arrives, whichever request it answers, updates its joint (fresh this poll) with the
        time of that request; the poll waits for the replies to the request it has just written. Returns None when
        no state reply arrived at all, and at once (without waiting) while the link is down; the link reopens by
        itself every ``reconnect_interval``.
        """
        with self._rx_lock:
            self._counters.polls += 1
            got: set[tuple[int, int]] = set()
            pending = {(j.device_id, pid) for j in self.joints for pid in STATE_PACKETS}
            latency = 0.0
            self._matched.clear()
            self._receive(wait=False)  # replies to earlier requests: used, with their own (older) stamps
            self._take_matched(got, pending, -1)
            draining = self._sync.phase == "draining"
            if draining:
                self._counters.drain_polls += 1
            seq = -1
            if not draining:
                frames = self._request_frames
                if health is not None:
                    # Temperature and voltage of one device ride on the cycle's write; their replies come after
                    # the 15 state replies and are taken in by this poll or the next (2 frames, ~2 ms of wire time).
                    frames += encode_packet(self._joint(health).device_id, PacketID.REQUEST, HEALTH_PACKETS)
                sent_wall, sent_mono = time.time(), time.monotonic()  # taken before the write: never too new
                try:
                    self._write_frames(frames, record=False)
                except LinkDownError:
                    self._counters.link_down_polls += 1
                    self._counters.empty_polls += 1
                    return None
                seq = self._matcher.sent(list(self._by_device), STATE_PACKETS, sent_wall, sent_mono).seq
            deadline = time.monotonic() + timeout
            while (pending or draining) and time.monotonic() < deadline:
                self._receive(wait=True)
                latency = max(latency, self._take_matched(got, pending, seq))
            if pending and not draining:
                # One last look without waiting: if this thread was descheduled past the deadline, the replies may
                # be sitting in the input buffer.
                self._receive(wait=False)
                latency = max(latency, self._take_matched(got, pending, seq))
            self._update_sync(bool(got), bool(pending) and not draining, timeout)
            if not got:
                self._counters.empty_polls += 1
                if not draining:
                    self._count_timeouts(pending)
                return None
            state = self._state(got)
            if draining or pending:
                if not draining:
                    self._count_timeouts(pending)
                self.last_latency = None
            else:
                self._counters.complete_polls += 1
                self.last_latency = latency
            self._check_age(state)
            return state

    def _update_sync(self, heard: bool, unanswered: bool, timeout: float) -> None:
        sync = self._sync
        now = time.monotonic()
        if heard:
            sync.heard_at = now
        if sync.phase == "draining":
            # Quiet for longer than the owed requests were spaced (plus a reply's time): nothing more is on its way
            if now - sync.heard_at > self._matcher.max_send_gap() + timeout:
                self._matcher.reset()
                sync.phase, sync.suspect = "settling", False
                self._counters.reply_resyncs += 1
            return
        if sync.phase == "flowing" and unanswered:
            sync.suspect = True
        if heard:
            sync.phase = "flowing"

    def _check_age(self, state: ArmState) -> None:
        sync = self._sync
        if sync.phase == "flowing" and sync.suspect:
            fresh = [t for t, f in zip(state.sent_at, state.fresh, strict=True) if f and math.isfinite(t)]
            if fresh and time.time() - min(fresh) > self.max_state_age:
                sync.phase = "draining"

    def _take_matched(self, got: set[tuple[int, int]], pending: set[tuple[int, int]], seq: int) -> float:
        """Move the replies dispatched since the last call into ``got`` (and out of ``pending`` if they answer
        request ``seq``); returns the longest latency among those that answer it."""
        latency = 0.0
        for key, answered, reply_latency in self._matched:
            got.add(key)
            if answered == seq:
                pending.discard(key)
                latency = max(latency, reply_latency)
            else:
                self._counters.late_replies += 1
        self._matched.clear()
        return latency

    def drain(self) -> int:
        """Read and dispatch whatever is waiting, without requesting anything (unsolicited status, heartbeats,
        late replies); returns the number of packets dispatched."""
        with self._rx_lock:
            return len(self._receive(wait=False))

    def _count_timeouts(self, pending: Iterable[tuple[int, int]]) -> None:
        for device_id in {device for device, _ in pending}:
            self._timeouts[device_id] += 1

    def _state(self, got: set[tuple[int, int]]) -> ArmState:
        position, velocity, effort, fresh, sent_at = [], [], [], [], []
        for joint in self.joints:
            cache = self._cache[joint.device_id]
            scale = 1.0 / MM_PER_M if joint.prismatic else 1.0
            position.append(cache.position * scale)
            velocity.append(cache.velocity * scale)
            effort.append(joint.current_ma_to_torque(cache.current_ma))
            fresh.append(all((joint.device_id, pid) in got for pid in STATE_PACKETS))
            stamps = [cache.stamps.get(pid, math.nan) for pid in STATE_PACKETS]
            sent_at.append(min(stamps) if all(math.isfinite(t) for t in stamps) else math.nan)
        known = [t for t in sent_at if math.isfinite(t)]
        return ArmState(min(known) if known else math.nan, self.names, tuple(position), tuple(velocity),
                        tuple(effort), tuple(fresh), tuple(sent_at))

    # --- receiving and dispatch ----------------------------------------------------------------------------------

    def _check_stream_restart(self) -> None:
        """Receive side: after a reopen the stream restarts mid-frame (docs/protocol.md §5.4); drop the partial one."""
        if self.link.epoch != self._rx_epoch:
            self._rx_epoch = self.link.epoch
            self.decoder.reset()
            self._matcher.reset()  # nothing asked before the reopen will be answered
            self._counters.stream_restarts += 1

    def _prepare_tx(self) -> None:
        """Send side (under the tx lock): reopen if due, and forget commanded modes after a reopen, since the arm
        may have been power-cycled while unplugged."""
        self.link.ensure_open()
        if self.link.epoch != self._tx_epoch:
            self._tx_epoch = self.link.epoch
            self._commanded_mode.clear()

    def _receive(self, wait: bool) -> list[Packet]:
        """Read what the link has, decode and dispatch it; returns the packets that were not filtered out."""
        data = self.link.read_available(wait=wait)
        self._check_stream_restart()
        if not data:
            return []
        kept = []
        for packet in self.decoder.feed(data):
            if self._dispatch(packet):
                kept.append(packet)
        return kept

    def _dispatch(self, packet: Packet) -> bool:
        now = time.time()
        if packet.packet_id == PacketID.REQUEST:
            # Devices never send REQUEST: this is our own frame echoed by a half-duplex adapter (§5.11). From now
            # on our command frames will come back too, and must not be taken for replies.
            self._link_echoes = True
            self._counters.echoes_ignored += 1
            self._forget_sent(packet)
            return False
        if self._link_echoes and self._forget_sent(packet):
            self._counters.echoes_ignored += 1
            return False
        cache = self._cache.get(packet.device_id)
        if cache is None:
            self._counters.unexpected_packets += 1
            return False
        pid = packet.packet_id
        if pid in STATE_PACKETS and len(packet.data) < 4:  # CRC-valid but not a float: not a reply we can use
            self._counters.unexpected_packets += 1
            return False
        if pid in STATE_PACKETS:
            request = self._matcher.match(packet.device_id, pid)
            if request is None:  # answers nothing we still wait for (given up as too old): its age is unknown
                self._counters.unexpected_packets += 1
                return False
            value = packet.float()
            if pid == PacketID.POSITION:
                cache.position = value
            elif pid == PacketID.VELOCITY:
                cache.velocity = value
            else:
                cache.current_ma = value
            cache.stamps[pid] = request.sent_wall
            self._matched.append(((packet.device_id, pid), request.seq, time.monotonic() - request.sent_mono))
        elif pid == PacketID.HARDWARE_STATUS:
            self._counters.status_packets += 1
            self._status[packet.device_id] = (now, packet.data)
            if self.on_status is not None:
                self.on_status(packet.device_id, decode_status_flags(packet.data))
        elif pid in INFO_PACKETS or pid == PacketID.MODE:
            self._info[(packet.device_id, pid)] = packet
        else:
            self._counters.unexpected_packets += 1
        if self.on_packet is not None:
            self.on_packet(packet)
        return True

    def _forget_sent(self, packet: Packet) -> bool:
        """Remove ``packet`` from the recently sent frames if it is one of them (then it was an echo)."""
        horizon = time.monotonic() - _ECHO_WINDOW_S
        with self._sent_lock:
            while self._sent and self._sent[0][0] < horizon:
                self._sent.popleft()
            for index, (_, sent) in enumerate(self._sent):
                if sent == packet:
                    del self._sent[index]
                    return True
        return False

    # --- sending -----------------------------------------------------------------------------------------------

    def _write_frames(self, frames: bytes, record: bool = True) -> None:
        """The one place bytes reach the link. Every frame was built by protocol.encode_packet."""
        with self._tx_lock:
            self._prepare_tx()
            self.link.write(frames)
            self._counters.commands_sent += 1
            if record:
                now = time.monotonic()
                with self._sent_lock:
                    self._sent.extend((now, packet) for packet in StreamDecoder().feed(frames))

    def _joint(self, device: int | str) -> JointSpec:
        """A configured joint by name or device id; anything else (e.g. broadcast 0xFF) is refused."""
        joint = self._by_name.get(device) if isinstance(device, str) else self._by_device.get(device)
        if joint is None:
            raise ValueError(f"{device!r} is not one of the configured joints {self.names}")
        return joint

    # --- diagnostics -------------------------------------------------------------------------------------------

    @property
    def stats(self) -> dict[str, int]:
        """Decoder counters (unprefixed), link counters (``link_``), client counters, timeouts per joint."""
        flat = dict(self.decoder.stats.as_dict())
        flat.update({f"link_{key}": value for key, value in self.link.stats.as_dict().items()})
        flat.update(asdict(self._counters))
        flat.update({"replies_lost": self._matcher.lost, "link_connected": int(self.link.connected)})
        for device_id, count in self._timeouts.items():
            flat[f"timeouts_{self._by_device[device_id].name}"] = count
        flat["timeouts_total"] = sum(self._timeouts.values())
        return flat
