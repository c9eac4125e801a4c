"""Replay a recorded bag through the real driver and controller code and report every difference (no ROS).

``replay_driver(bag)`` — tier 4 of design.md for the driver. The bag's serial capture (``/driver_node/serial/rx``,
``/driver_node/serial/tx``) is opened through the ``replay://`` port in lockstep (``pace=tx``), and the driver classes
driver_node uses (SerialLink + ArmClient + DriverLoop) are stepped through the recorded session:

- **Schedule.** The recorded writes, in the driver's own order (the DDS source timestamps, ``publish_time``: all
  from the driver's one executor thread), say what the driver did: a write of REQUEST frames is one poll cycle
  (``DriverLoop.cycle``; the safe-action write of the watchdog, VELOCITY 0 or MODE DISABLE, belongs to that cycle),
  a write of CURRENT frames is one applied command (``DriverLoop.apply_command``). The replay makes the same calls in
  the same order. A command's input is the ``/effort_controller/commands`` message the driver got for that write
  (the newest valid one published since the previous command write; rejected ones are fed too, and must write
  nothing); when the logger had not recorded it (it subscribes late), the ``/driver_node/applied_effort`` that the
  driver published after the write. ``now`` of each call = the recorded write time, so the watchdog decides as it
  did (to the sub-millisecond jitter between the callback start and the write).
- **Replies.** Recorded rx message *i* is released when the driver has made the number of writes made before it was
  read. One correction: bytes that came after a poll had ended (its /joint_states published) and were read by the
  next cycle's drain, before the next request, are released with that request — the port can only release at a
  write, and releasing them with the old request would make the old poll see replies it missed. (Same cache values
  either way; see ``_release_counts``.) The bag's order is by ``publish_time`` (the logger's receive time,
  ``log_time``, reorders rx and tx under load), so the port is re-loaded with that order after opening.
- **Checks.** Every write against the recorded tx bytes (index, time, both hex); every state the driver returns
  against the recorded /joint_states of that cycle (names, positions, velocities, efforts; exact to one float32
  ulp, ``STATE_RTOL``: the values are float32 on the wire and the replay computes the same float64 arithmetic, so
  the measured difference is 0); every applied torque against /driver_node/applied_effort; a state where the
  recording has none or the reverse; and the driver's counters (decoder errors, polls, timeouts, writes, ...)
  against the driver's own /diagnostics: the change between consecutive recorded diagnostics must equal the change
  in the replay over the same cycles (differences, not totals: the logger may start after the driver).

``replay_controller(bag, model=...)`` feeds the recorded states to ``NNMPC`` — see its docstring for what is and is
not recorded, and the tolerance.
"""

from __future__ import annotations

import bisect
import copy
import json
import math
import urllib.parse
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from reach_nnmpc.arm import JointSpec, joint_by_name
from reach_nnmpc.driver.client import HEALTH_PACKETS, ArmClient, ArmState
from reach_nnmpc.driver.decoder import StreamDecoder
from reach_nnmpc.driver.driver_loop import CommandRejectedError, DriverLoop, SafeAction
from reach_nnmpc.driver.link import SerialLink
from reach_nnmpc.driver.protocol import PacketID
from reach_nnmpc.interfaces import (
    APPLIED_EFFORT_TOPIC,
    DIAGNOSTICS_TOPIC,
    DRIVER_PARAMETERS,
    DRIVER_STATUS_NAME,
    EFFORT_COMMANDS_TOPIC,
    JOINT_STATES_TOPIC,
    NNMPC_NODE_PARAMETERS,
    PREDICTED_TOPIC,
    REFERENCE_TOPIC,
    SERIAL_RX_TOPIC,
    SERIAL_TX_TOPIC,
    STATUS_TOPIC,
)
from reach_nnmpc.recording import replay as replay_port
from reach_nnmpc.recording.reader import BagMessage, BagReader

__all__ = [
    "COMMAND_ATOL",
    "STATE_RTOL",
    "ControllerReplayReport",
    "Difference",
    "DriverReplayReport",
    "replay_controller",
    "replay_driver",
]


STATE_RTOL = 2.0**-23
"""Relative tolerance of decoded values: one float32 ulp (the replay is expected to be bit-identical: 0)."""
STATE_ATOL = 1e-12
APPLIED_ATOL = 1e-9
"""N·m; applied torques are float32 mA times a constant, recomputed identically (expected difference 0)."""
COMMAND_ATOL = 1e-6
"""N·m: the controller replay tolerance when the recording holds everything the solve depends on (exact mode)."""

COUNTER_KEYS: tuple[str, ...] = (
    "cycles", "missed_cycles", "partial_cycles", "commands_applied", "watchdog_trips",
    "packets", "bytes_in", "framing_errors", "length_errors", "crc_errors", "resyncs", "overflow_bytes",
    "polls", "complete_polls", "empty_polls", "commands_sent", "status_packets", "unexpected_packets",
    "link_writes", "link_bytes_out", "link_bytes_in", "timeouts_total",
)
"""Driver counters compared with the recorded /diagnostics (as changes between consecutive diagnostics)."""
DECODER_KEYS: tuple[str, ...] = (
    "packets", "bytes_in", "framing_errors", "length_errors", "crc_errors", "resyncs", "overflow_bytes",
)


# --- reports -------------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Difference:
    """One place where the replay differs from the recording."""

    kind: str  # write | state | missing_state | extra_state | applied | counter | unsent | schedule | command
    index: int  # write index, state index (recorded /joint_states order), diagnostics index, solve index
    time_s: float  # seconds since the first serial message of the capture (controller: since the first solve)
    field: str  # e.g. position[axis_d], bytes, crc_errors, u[axis_e]
    expected: Any
    got: Any

    def __str__(self) -> str:
        return f"{self.kind} #{self.index} t={self.time_s:.3f}s {self.field}: expected {self.expected}, got {self.got}"


def _format_diffs(differences: Sequence[Difference], limit: int) -> list[str]:
    lines = [f"  {d}" for d in differences[:limit]]
    if len(differences) > limit:
        lines.append(f"  ... and {len(differences) - limit} more")
    return lines


@dataclass
class DriverReplayReport:
    bag: str
    writes_recorded: int = 0
    writes_made: int = 0
    polls: int = 0
    commands: int = 0
    command_sources: dict[str, int] = field(default_factory=dict)
    states_recorded: int = 0
    states_compared: int = 0
    values_compared: int = 0
    values_unverifiable: int = 0
    max_state_diff: float = 0.0
    applied_compared: int = 0
    diagnostics_compared: int = 0
    port_mismatches: int = 0
    clock_adjustments: int = 0  # watchdog decisions within WATCHDOG_JITTER_S of the timeout, taken as recorded
    decoder_totals: dict[str, int] = field(default_factory=dict)
    recorded_decoder_totals: dict[str, int] = field(default_factory=dict)  # first → last recorded diagnostics
    replayed_decoder_totals: dict[str, int] = field(default_factory=dict)  # the replay over the same cycles
    notes: list[str] = field(default_factory=list)
    differences: list[Difference] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.differences

    def as_dict(self) -> dict[str, Any]:
        out = asdict(self)
        out["ok"] = self.ok
        return out

    def format(self, limit: int = 20) -> str:
        lines = [
            f"driver replay of {self.bag}: {'OK' if self.ok else f'{len(self.differences)} difference(s)'}",
            f"  writes {self.writes_made} made / {self.writes_recorded} recorded (polls {self.polls}, commands "
            f"{self.commands} from {self.command_sources}); port mismatches {self.port_mismatches}",
            f"  states {self.states_compared} compared of {self.states_recorded} recorded, {self.values_compared} "
            f"values (max |diff| {self.max_state_diff:g}, {self.values_unverifiable} not verifiable), applied "
            f"torques {self.applied_compared}, diagnostics {self.diagnostics_compared}, watchdog clock "
            f"adjustments {self.clock_adjustments}",
            f"  decoder (replay, whole capture): {self.decoder_totals}",
        ]
        if self.recorded_decoder_totals:
            lines.append(f"  decoder between the first and last recorded /diagnostics: recorded "
                         f"{self.recorded_decoder_totals}, replayed {self.replayed_decoder_totals}")
        lines += [f"  note: {n}" for n in self.notes]
        lines += _format_diffs(self.differences, limit)
        return "\n".join(lines)


# --- reading the bag -----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Msg:
    topic: str
    t: int  # publish_time_ns (the publisher's source timestamp), falling back to log_time_ns
    order: int  # position in the bag's log-time order (ties)
    value: Any


def _read(reader: BagReader, topics: Iterable[str]) -> dict[str, list[_Msg]]:
    wanted = [t for t in topics if t in reader.topics]
    out: dict[str, list[_Msg]] = {t: [] for t in topics}
    for order, msg in enumerate(reader.messages(wanted)):
        out[msg.topic].append(_Msg(msg.topic, _publish_ns(msg), order, reader.decode(msg)))
    for msgs in out.values():
        msgs.sort(key=lambda m: (m.t, m.order))
    return out


def _publish_ns(msg: BagMessage) -> int:
    return msg.publish_time_ns if msg.publish_time_ns > 0 else msg.log_time_ns


def _bytes(value: Any) -> bytes:
    data = value.data
    if isinstance(data, bytes | bytearray | memoryview):
        return bytes(data)
    return bytes(bytearray(int(b) & 0xFF for b in data))


def _floats(values: Any) -> list[float]:
    return [float(v) for v in values]


def _kv(values: Any) -> dict[str, str]:
    return {str(kv.key): str(kv.value) for kv in values}


def _classify(frames: bytes) -> str:
    ids = {p.packet_id for p in StreamDecoder().feed(frames)}
    if PacketID.REQUEST in ids:
        return "poll"
    if PacketID.CURRENT in ids:
        return "command"
    if ids and ids <= {PacketID.VELOCITY, PacketID.MODE}:
        return "safe"
    return "other"


# --- driver replay -------------------------------------------------------------------------------------------------


@dataclass
class _Step:
    kind: str  # poll | command
    tx_index: int
    t: int
    safe_follows: bool = False  # poll: the recorded cycle ended with the watchdog's safe-action write
    health_device: int | None = None  # poll: the device asked for temperature/voltage on this cycle's write


def _health_device(frames: bytes) -> int | None:
    """The device a poll write asks for temperature and voltage (client.HEALTH_PACKETS), if any."""
    for packet in StreamDecoder().feed(frames):
        if packet.packet_id == PacketID.REQUEST and tuple(packet.data) == HEALTH_PACKETS:
            return packet.device_id
    return None


DRAIN_WINDOW_NS = 2_000_000
"""A read this close before a request write is that cycle's drain of late bytes."""
WATCHDOG_JITTER_S = 0.010
"""How far a recorded write time may be from the driver's clock read of that callback: the write waits for the
previous write to leave the wire (≤ 4 ms for a 45-byte request at 115200 baud) and for the scheduler. A watchdog
decision within this margin of ``command_timeout`` is taken as recorded (see ``_cycle_now``)."""


def _release_counts(rx: Sequence[_Msg], tx: Sequence[_Msg], states: Sequence[_Msg], reply_timeout: float) -> list[int]:
    """For each rx message: the number of writes after which the replay port makes it readable."""
    polls = [_classify(_bytes(m.value)) == "poll" for m in tx]
    tx_t = [m.t for m in tx]
    js_t = [m.t for m in states]
    counts = []
    for msg in rx:
        n = bisect.bisect_right(tx_t, msg.t)
        if 0 < n < len(tx) and polls[n - 1] and polls[n]:
            last, following = tx_t[n - 1], tx_t[n]
            ended = bisect.bisect_left(js_t, msg.t) > bisect.bisect_right(js_t, last)  # its state came before
            in_poll = bisect.bisect_left(js_t, following) > bisect.bisect_right(js_t, msg.t)  # its state comes after
            # a poll that published nothing: the drain is the read just before the next request
            drain_read = following - msg.t < 2e6 and msg.t - last > reply_timeout * 1e9
            if ended or (not in_poll and drain_read):
                n += 1  # read by the next cycle's drain: release it with the next request
        counts.append(n)
    return counts


def _port_url(bag: Path) -> str:
    return "replay://" + urllib.parse.quote(str(bag.resolve())) + "?pace=tx"


def _driver_values(diag: Any) -> dict[str, str] | None:
    for status in diag.status:
        if status.name == DRIVER_STATUS_NAME:
            return _kv(status.values)
    return None


def _close(a: float, b: float) -> bool:
    if math.isnan(a) or math.isnan(b):
        return math.isnan(a) and math.isnan(b)
    return abs(a - b) <= STATE_ATOL + STATE_RTOL * abs(a)


def replay_driver(
    bag: str | Path,
    *,
    command_timeout: float = DRIVER_PARAMETERS["command_timeout"],
    safe_action: str = DRIVER_PARAMETERS["safe_action"],
    recorded_reply_timeout: float = DRIVER_PARAMETERS["reply_timeout"],
    replay_reply_timeout: float = 0.01,
    joints: Sequence[JointSpec] | None = None,
) -> DriverReplayReport:
    """Run the driver through the bag's serial capture and compare everything it produces with the recording.

    driver_node does not record its parameters, so the defaults of driver_node are assumed (``command_timeout``,
    ``safe_action``, ``recorded_reply_timeout``: ``interfaces.DRIVER_PARAMETERS``; datasheet joint constants); the
    joints are those of the recorded /joint_states (controlled = the rotary ones, jaws reported if present).
    ``replay_reply_timeout`` only bounds the wall time a partial poll waits in lockstep (nothing more arrives until
    the next write).
    """
    bag = Path(bag)
    report = DriverReplayReport(str(bag))
    reader = BagReader(bag)
    for topic in (SERIAL_RX_TOPIC, SERIAL_TX_TOPIC):
        if topic not in reader.topics:
            raise ValueError(f"{bag}: no {topic} (record with driver_node capture_serial:=true)")
    msgs = _read(reader, (SERIAL_RX_TOPIC, SERIAL_TX_TOPIC, JOINT_STATES_TOPIC, APPLIED_EFFORT_TOPIC,
                          EFFORT_COMMANDS_TOPIC, DIAGNOSTICS_TOPIC))
    rx, tx, states = msgs[SERIAL_RX_TOPIC], msgs[SERIAL_TX_TOPIC], msgs[JOINT_STATES_TOPIC]
    tx_bytes = [_bytes(m.value) for m in tx]
    report.writes_recorded = len(tx)
    if not tx:
        raise ValueError(f"{bag}: the serial capture holds no writes")
    t0 = min(m.t for m in (*rx[:1], *tx[:1]))

    def rel(t: int) -> float:
        return (t - t0) / 1e9

    # joints from the recorded states
    if joints is None:
        names = list(states[0].value.name) if states else ["axis_e", "axis_d", "axis_c", "axis_b", "axis_a"]
        joints = [joint_by_name(n) for n in names]
        report.notes.append("driver parameters are not recorded: driver_node defaults assumed (command_timeout "
                            f"{command_timeout} s, safe_action {safe_action}, datasheet joint constants)")
    reported = list(joints)
    controlled = [j for j in reported if not j.prismatic]

    # the schedule: one step per poll and per command write
    steps: list[_Step] = []
    kinds = [_classify(b) for b in tx_bytes]
    for i, (kind, msg) in enumerate(zip(kinds, tx, strict=True)):
        if kind in ("poll", "command"):
            steps.append(_Step(kind, i, msg.t, kind == "poll" and i + 1 < len(kinds) and kinds[i + 1] == "safe",
                               _health_device(tx_bytes[i]) if kind == "poll" else None))
        elif kind == "safe":
            if not steps or steps[-1].kind != "poll":
                report.differences.append(Difference("schedule", i, rel(msg.t), "write", "a poll before a safe "
                                                     "action", "none"))
        else:
            report.notes.append(f"write #{i} ({tx_bytes[i].hex(' ')}) is neither a poll nor a command: not "
                                "reproduced")

    # recorded driver diagnostics; did the capture begin with the driver's first write?
    tx_t = [m.t for m in tx]
    all_diags = [(m.t, v) for m in msgs[DIAGNOSTICS_TOPIC] if (v := _driver_values(m.value)) is not None]
    prefix_missing = any(int(v.get("link_writes", "0")) > bisect.bisect_left(tx_t, t) for t, v in all_diags)
    if not all_diags:
        report.notes.append("no driver /diagnostics recorded: counters not compared; the capture is assumed to "
                            "begin with the driver's first write")
    diags = [(t, v) for t, v in all_diags if t >= tx[0].t] if prefix_missing else all_diags
    if prefix_missing:
        # the logger subscribes to rx and tx separately: bytes read before the first recorded write belong to
        # polls whose requests were not recorded
        kept = [m for m in rx if m.t >= tx[0].t - DRAIN_WINDOW_NS]  # the first cycle's drain read is kept
        dropped, rx = len(rx) - len(kept), kept
        missing_writes = {int(v["link_writes"]) - bisect.bisect_left(tx_t, t) for t, v in diags if "link_writes" in v}
        report.notes.append(f"the capture starts after the driver's first {min(missing_writes, default='?')} writes "
                            f"(the logger subscribed late; {dropped} rx messages before the first recorded write "
                            "dropped): counters are compared as changes, values never seen are not verifiable")
        if len(missing_writes) > 1:
            report.differences.append(Difference("schedule", 0, 0.0, "link_writes - recorded writes",
                                                 "constant (no write lost from the capture)", sorted(missing_writes)))

    # rx release points, in the driver's order
    counts = _release_counts(rx, tx, states, recorded_reply_timeout)
    capture = replay_port.SerialCapture(
        rx=[(10 * n + 5, _bytes(m.value)) for n, m in zip(counts, rx, strict=True)],
        tx=[(10 * (i + 1), b) for i, b in enumerate(tx_bytes)],
    )

    # recorded states per poll step: the last poll whose request precedes the state
    poll_t = [s.t for s in steps if s.kind == "poll"]
    state_of_poll: dict[int, tuple[int, _Msg]] = {}
    for k, msg in enumerate(states):
        p = bisect.bisect_left(poll_t, msg.t) - 1
        if p < 0:
            report.notes.append(f"/joint_states #{k} precedes the first recorded write: not compared")
            continue
        if p in state_of_poll:
            report.differences.append(Difference("schedule", k, rel(msg.t), "/joint_states", "one per poll",
                                                 "two for one poll"))
        state_of_poll[p] = (k, msg)
    report.states_recorded = len(states)
    first_state_t = states[0].t if states else None
    last_state_t = states[-1].t if states else 0  # a state of the last poll(s) may be published after the logger

    # command inputs and recorded applied torques per command step
    cmd_steps = [s for s in steps if s.kind == "command"]
    cmd_t = [s.t for s in cmd_steps]
    applied_of: dict[int, _Msg] = {}
    for msg in msgs[APPLIED_EFFORT_TOPIC]:
        c = bisect.bisect_left(cmd_t, msg.t) - 1
        if c >= 0 and c not in applied_of:
            applied_of[c] = msg
    commands = msgs[EFFORT_COMMANDS_TOPIC]
    next_command = 0
    carried: list[list[float]] = []  # commands that reached the driver after the write they were logged before


    # the driver
    written: list[bytes] = []
    link = SerialLink(_port_url(bag), on_tx=written.append)
    link.open()
    port = link._serial  # the replay port the link opened: re-timed to the driver's order (see module docstring)
    if not isinstance(port, replay_port.Serial):
        link.close()
        raise TypeError(f"{_port_url(bag)} did not open a replay port")
    port.load(capture)
    client = ArmClient(link, joints=reported)
    loop = DriverLoop(client, controlled, command_timeout=command_timeout, safe_action=SafeAction.parse(safe_action),
                      reply_timeout=replay_reply_timeout)
    seen: set[tuple[int, int]] = set()

    def on_packet(packet: Any) -> None:
        seen.add((int(packet.device_id), int(packet.packet_id)))

    client.on_packet = on_packet
    snapshots: list[tuple[dict[str, str], dict[str, int], int]] = []

    def snapshot() -> dict[str, int]:
        c = loop.counters
        stats = dict(client.stats)
        stats.update({"cycles": c.cycles, "missed_cycles": c.missed_cycles, "partial_cycles": c.partial_cycles,
                      "commands_applied": c.commands_applied, "watchdog_trips": c.watchdog_trips})
        return stats

    diag_i = 0
    poll_i = 0
    cmd_i = 0
    last_command_now: float | None = None
    try:
        for step in steps:
            while diag_i < len(diags) and diags[diag_i][0] < step.t:
                snapshots.append((diags[diag_i][1], snapshot(), diags[diag_i][0]))
                diag_i += 1
            now = step.t / 1e9
            if step.kind == "poll":
                now = _cycle_now(now, last_command_now, command_timeout, step.safe_follows, report)
                # Which device is asked for its temperature depends on how long the driver had been running before
                # the capture began: an input taken from the recording, like the commands.
                health = None if step.health_device is None else client.joint_name(step.health_device)
                result = loop.cycle(now, health=health)
                _compare_state(report, poll_i, result.state, state_of_poll.get(poll_i), step, first_state_t,
                               last_state_t, prefix_missing, seen, rel)
                poll_i += 1
                report.polls += 1
                continue
            c = cmd_i
            cmd_i += 1
            torques, source = None, ""
            prev_t = cmd_steps[c - 1].t if c > 0 else -1
            # The valid commands published since the previous command write. Immediate mode has one per write. In
            # command_sync "cycle" a newer command replaces a pending one, but one published just before the cycle
            # may reach the driver only after it (one executor thread): of several candidates, the one the
            # recorded applied effort shows (nearest), else the newest; the candidates newer than the one applied
            # reached the driver after this write and stay pending for the next.
            candidates: list[list[float]] = carried
            carried = []
            while next_command < len(commands) and commands[next_command].t < step.t:
                msg = commands[next_command]
                next_command += 1
                if msg.t <= prev_t:
                    continue  # published before the previous command write: the driver did not get it in time
                values = _floats(msg.value.data)
                try:
                    if len(values) != len(controlled) or not all(math.isfinite(v) for v in values):
                        loop.apply_command(values, now)  # rejected, as the driver did: raises, writes nothing
                except CommandRejectedError:
                    continue
                candidates.append(values)
            applied_msg = applied_of.get(c)
            if candidates:
                torques, source = candidates[-1], EFFORT_COMMANDS_TOPIC
                if len(candidates) > 1 and applied_msg is not None:
                    recorded = _floats(applied_msg.value.data)
                    chosen = min(range(len(candidates)), key=lambda i: (max(  # ties: the newest, as the driver
                        abs(a - b) for a, b in zip(candidates[i], recorded, strict=False)), -i))
                    torques, carried = candidates[chosen], candidates[chosen + 1:]
            if torques is None and applied_msg is not None:
                torques, source = _floats(applied_msg.value.data), APPLIED_EFFORT_TOPIC
            if torques is None:
                report.differences.append(Difference("schedule", step.tx_index, rel(step.t), "command",
                                                     "a recorded command for this write", "none recorded"))
                continue
            report.command_sources[source] = report.command_sources.get(source, 0) + 1
            report.commands += 1
            applied = loop.apply_command(torques, now)
            last_command_now = now
            if applied_msg is not None:
                expected = _floats(applied_msg.value.data)
                report.applied_compared += 1
                for j, (e, g) in enumerate(zip(expected, applied, strict=False)):
                    if not abs(e - g) <= APPLIED_ATOL:
                        report.differences.append(Difference("applied", c, rel(applied_msg.t),
                                                             f"effort[{controlled[j].name}]", e, g))
                if len(expected) != len(applied):
                    report.differences.append(Difference("applied", c, rel(applied_msg.t), "length",
                                                         len(expected), len(applied)))
        while diag_i < len(diags):
            snapshots.append((diags[diag_i][1], snapshot(), diags[diag_i][0]))
            diag_i += 1
        report.port_mismatches = len(port.mismatches)
        report.decoder_totals = {k: int(client.stats[k]) for k in DECODER_KEYS}
    finally:
        link.close()

    # writes
    report.writes_made = len(written)
    for i in range(max(len(written), len(tx_bytes))):
        exp = tx_bytes[i] if i < len(tx_bytes) else b""
        got = written[i] if i < len(written) else b""
        if exp != got:
            t = rel(tx[i].t) if i < len(tx) else rel(tx[-1].t)
            if not got:
                report.differences.append(Difference("unsent", i, t, "bytes", exp.hex(" "), "(not written)"))
            else:
                report.differences.append(Difference("write", i, t, "bytes", exp.hex(" ") or "(no more recorded)",
                                                     got.hex(" ")))

    # counters, as changes between consecutive recorded diagnostics
    for k in range(1, len(snapshots)):
        (rec0, rep0, _), (rec1, rep1, t1) = snapshots[k - 1], snapshots[k]
        report.diagnostics_compared += 1
        for key in COUNTER_KEYS:
            if key in rec0 and key in rec1 and key in rep1:
                expected_delta = int(rec1[key]) - int(rec0[key])
                got_delta = int(rep1[key]) - int(rep0[key])
                if expected_delta != got_delta:
                    report.differences.append(Difference("counter", k, rel(t1), f"Δ{key}", expected_delta,
                                                         got_delta))
    if len(snapshots) >= 2:
        first, last = snapshots[0], snapshots[-1]
        report.recorded_decoder_totals = {k: int(last[0][k]) - int(first[0][k]) for k in DECODER_KEYS if k in last[0]}
        report.replayed_decoder_totals = {k: int(last[1][k]) - int(first[1][k]) for k in DECODER_KEYS}
    return report


def _cycle_now(now: float, last_command: float | None, timeout: float, tripped: bool,
               report: DriverReplayReport) -> float:
    """The clock of a poll cycle: its recorded write time, unless the watchdog decision (gap > timeout) is within
    WATCHDOG_JITTER_S of the timeout — then a time on the side of the timeout the recording shows the driver was."""
    if last_command is None:
        return now
    gap = now - last_command
    if abs(gap - timeout) > WATCHDOG_JITTER_S or (gap > timeout) == tripped:
        return now
    report.clock_adjustments += 1
    return last_command + timeout + (1e-6 if tripped else -1e-6)


def _compare_state(report: DriverReplayReport, poll_index: int, state: ArmState | None,
                   recorded: tuple[int, _Msg] | None, step: _Step, first_state_t: int | None, last_state_t: int,
                   prefix_missing: bool,
                   seen: set[tuple[int, int]], rel: Any) -> None:
    if recorded is None:
        if state is not None and first_state_t is not None and first_state_t < step.t < last_state_t:
            report.differences.append(Difference("extra_state", poll_index, rel(step.t), "/joint_states",
                                                 "no state published", "a state"))
        return
    index, msg = recorded
    if state is None:
        report.differences.append(Difference("missing_state", index, rel(msg.t), "/joint_states", "a state",
                                             "none (no reply decoded)"))
        return
    report.states_compared += 1
    names = list(msg.value.name)
    if names != list(state.names):
        report.differences.append(Difference("state", index, rel(msg.t), "name", names, list(state.names)))
        return
    for attr, pid in (("position", PacketID.POSITION), ("velocity", PacketID.VELOCITY),
                      ("effort", PacketID.CURRENT)):
        expected = _floats(getattr(msg.value, attr))
        got = list(getattr(state, attr))
        if len(expected) != len(got):
            report.differences.append(Difference("state", index, rel(msg.t), f"len({attr})", len(expected),
                                                 len(got)))
            continue
        for j, (e, g) in enumerate(zip(expected, got, strict=True)):
            report.values_compared += 1
            device = joint_by_name(names[j]).device_id
            if math.isnan(g) and not math.isnan(e) and prefix_missing and (device, pid) not in seen:
                report.values_unverifiable += 1  # replied before the capture began
                continue
            if not (math.isnan(e) or math.isnan(g)):
                report.max_state_diff = max(report.max_state_diff, abs(e - g))
            if not _close(e, g):
                report.differences.append(Difference("state", index, rel(msg.t), f"{attr}[{names[j]}]", e, g))


# --- controller replay ---------------------------------------------------------------------------------------------


@dataclass
class ControllerReplayReport:
    bag: str
    model: str
    mode: str = "reconstructed"  # exact: every input of every solve is in the bag; reconstructed: see notes
    tolerance: float = COMMAND_ATOL
    allowed_outliers: float = 0.0  # fraction of compared solves that may exceed the tolerance
    solves_recorded: int = 0
    solves_compared: int = 0
    solves_unrecorded_before: int = 0
    budget_inferred: int = 0  # solves stopped by the wall-time budget, re-run with the evaluation count inferred
    budget_ambiguous: int = 0
    budget_unmatched: int = 0
    max_abs_diff: float = 0.0
    max_abs_diff_per_joint: list[float] = field(default_factory=list)
    p95_abs_diff: float = 0.0
    max_gain_diff: float = 0.0
    config: dict[str, Any] = field(default_factory=dict)
    solves: list[dict[str, Any]] = field(default_factory=list)  # per solve: nfev recorded / replayed, evals, diff
    notes: list[str] = field(default_factory=list)
    differences: list[Difference] = field(default_factory=list)

    @property
    def outlier_solves(self) -> int:
        return len({d.index for d in self.differences if d.kind == "command"})

    @property
    def ok(self) -> bool:
        if self.solves_compared == 0:
            return False
        if any(d.kind != "command" for d in self.differences):
            return False
        return self.outlier_solves <= self.allowed_outliers * self.solves_compared

    def as_dict(self) -> dict[str, Any]:
        out = asdict(self)
        out["ok"] = self.ok
        out["outlier_solves"] = self.outlier_solves
        return out

    def format(self, limit: int = 20) -> str:
        lines = [
            f"controller replay of {self.bag} ({self.mode}, model {self.model}): {'OK' if self.ok else 'DIFFERS'}: "
            f"{self.outlier_solves} of {self.solves_compared} solves beyond {self.tolerance:g} N·m (allowed "
            f"{self.allowed_outliers:.0%})",
            f"  solves {self.solves_compared} compared of {self.solves_recorded} recorded "
            f"({self.solves_unrecorded_before} before the capture); budget inferred {self.budget_inferred} "
            f"(ambiguous {self.budget_ambiguous}, unmatched {self.budget_unmatched})",
            f"  |u - recorded| max {self.max_abs_diff:.3g} N·m (per joint "
            f"{', '.join(f'{v:.3g}' for v in self.max_abs_diff_per_joint)}), p95 {self.p95_abs_diff:.3g}; "
            f"adaptation gain max diff {self.max_gain_diff:.3g}",
        ]
        lines += [f"  note: {n}" for n in self.notes]
        lines += _format_diffs(self.differences, limit)
        return "\n".join(lines)


class _BudgetCobyla:
    """``make_solver`` of a config whose evaluation budget can be set per solve, with no wall-time budget."""

    def __init__(self, config: Any) -> None:
        self.config = replace(config, max_solve_ms=1e9)
        self.max_evals: int = config.max_evals
        self.name = config.solver

    def solve(self, problem: Any, v0: Any) -> Any:
        from reach_nnmpc.mpc.solvers import make_solver

        return make_solver(replace(self.config, max_evals=self.max_evals)).solve(problem, v0)


class _RecordedGain:
    """The adaptation of the replayed controller: the weights of each solve use the gain the node recorded for it
    (status ``adaptation_gain``, 3 decimals: the law's filter state is not recorded, and one period's update moves
    ln(gain) by up to dt·γ_up·z_cap = 0.15). The real law runs beside it on the same inputs (``law.gain`` is
    compared with the recorded gain in the report)."""

    def __init__(self, law: Any) -> None:
        self.law = law
        self.recorded: np.ndarray | None = None

    @property
    def gain(self) -> np.ndarray:
        return self.recorded if self.recorded is not None else np.ones(0)

    def reset(self) -> None:
        self.law.reset()

    def update(self, base: Any, obs: Any) -> Any:
        law_weights = self.law.update(base, obs)
        if self.recorded is None:
            return law_weights
        g = self.recorded
        return base.scaled(q1=g ** self.law.config.q1_exponent, p=g)


@dataclass
class _Solve:
    command: _Msg
    status: dict[str, str]
    predicted: Any
    state: Any
    now: float


def _nearest_after(msgs: Sequence[_Msg], t: int, within_ns: int) -> _Msg | None:
    i = bisect.bisect_left([m.t for m in msgs], t)
    return msgs[i] if i < len(msgs) and msgs[i].t - t <= within_ns else None


def _stamp(msg: Any) -> tuple[int, int]:
    return int(msg.header.stamp.sec), int(msg.header.stamp.nanosec)


def _pick(msg: Any, values: Sequence[float], joints: Sequence[str]) -> np.ndarray:
    index = {name: i for i, name in enumerate(msg.name)}
    return np.asarray([float(values[index[j]]) for j in joints], dtype=float)


def _run_json(bag: Path) -> dict[str, Any]:
    for path in (bag / "run.json", bag.parent / "run.json"):
        if path.is_file():
            loaded = json.loads(path.read_text())
            return loaded if isinstance(loaded, dict) else {}
    return {}


def replay_controller(
    bag: str | Path,
    model: str | Path | None = None,
    *,
    reference: Sequence[float] | None = None,
    tolerance: float | None = None,
    config_overrides: Mapping[str, Any] | None = None,
    state_timeout: float = NNMPC_NODE_PARAMETERS["state_timeout"],
) -> ControllerReplayReport:
    """Feed the recorded states and reference to ``NNMPC`` and compare its commands with the recorded ones.

    What a solve depends on, and where it comes from:

    - the state [q, q̇]: the /joint_states message whose stamp the solve's /nnmpc_node/predicted carries (exact);
    - the configuration: joints, horizon and dt from /nnmpc_node/predicted, the solver and whether adaptation is on
      from /nnmpc_node/status; everything else (weights, bounds, max_evals, rhobeg, xtol) is NOT recorded by
      nnmpc_node: MPCConfig defaults plus ``config_overrides``. The wall-time budget is disabled;
    - the reference: ``reference``, else /nnmpc_node/reference if recorded, else ``run.json`` beside the bag (the
      demo's step; nnmpc_node takes it as a parameter and does not record it);
    - the evaluation budget actually used: a solve the recording shows stopped by the wall-time budget
      (``max_time``) is re-run with the evaluation count that reproduces the recorded ``nfev`` (rollouts: the
      objective evaluations plus 0–2 re-evaluations of the chosen point), tried in the order nfev−1, nfev−2, nfev;
    - the solver's memory between periods (previous command, warm-start plan, last one-step prediction): restored
      before every solve from the recorded previous command and /nnmpc_node/predicted (exact, float64) — so one
      solve's difference does not propagate;
    - the clock ``now`` of each solve (it sets the integral step Δt and the adaptation filter): not recorded;
      estimated as the command's publish time minus the recorded ``solve_ms`` (the node reads the clock just before
      solving and publishes just after). The integral and the adaptation state are carried by the replayed
      controller from these estimates;
    - solves before the capture began (the logger subscribes to the controller's topics only after they appear):
      counted from the driver's /driver_node/applied_effort; their integral and adaptation state are rebuilt by
      solving the states just before the first recorded solve.

    Mode ``exact`` (tolerance ``COMMAND_ATOL`` = 1e-6 N·m) when the status carries ``now`` and ``evals`` and either
    no solve is missing or the status also carries the controller's memory after each solve (``MEMORY_KEYS``:
    the integral, the torque offset and the model correction, full precision; restored before every solve, so
    from the second recorded solve on nothing is guessed for delay_steps ≤ 1, except the age of a fallback plan;
    adaptation off) — same model, same configuration,
    same inputs, the same compiled COBYLA on the same machine give the same floating point. The previous command
    without the torque offset is taken from the recorded plan (``~/predicted``), not recomputed as command −
    offset, which differs in the last bit. Otherwise ``reconstructed`` with a measured tolerance (see the report).
    """
    from reach_nnmpc.model.modelfile import load_model, packaged_model_path
    from reach_nnmpc.mpc.adaptation import WeightAdaptation
    from reach_nnmpc.mpc.config import MPCConfig
    from reach_nnmpc.mpc.controller import NNMPC

    bag = Path(bag)
    run = _run_json(bag)
    if model is None:
        model = run.get("model") or packaged_model_path()
        if not Path(model).exists() and (bag.parent / Path(str(model)).name).exists():
            model = bag.parent / Path(str(model)).name
    report = ControllerReplayReport(str(bag), str(model))
    reader = BagReader(bag)
    msgs = _read(reader, (EFFORT_COMMANDS_TOPIC, STATUS_TOPIC, PREDICTED_TOPIC, JOINT_STATES_TOPIC, REFERENCE_TOPIC,
                          APPLIED_EFFORT_TOPIC))
    commands, statuses, predicted = msgs[EFFORT_COMMANDS_TOPIC], msgs[STATUS_TOPIC], msgs[PREDICTED_TOPIC]
    if not commands:
        raise ValueError(f"{bag}: no {EFFORT_COMMANDS_TOPIC} recorded")
    if not predicted:
        raise ValueError(f"{bag}: no {PREDICTED_TOPIC} recorded: the solved states cannot be identified")
    states_by_stamp = {_stamp(m.value): m for m in msgs[JOINT_STATES_TOPIC]}

    # configuration from the bag
    first = predicted[0].value
    joints = tuple(first.joint_names)
    status_values = [_kv(m.value.values) for m in statuses]
    # /nnmpc_node/predicted holds the measured state, the delay steps through the committed commands, then the
    # plan's rollout: delay_steps + horizon + 1 points (older bags: no delay, horizon + 1).
    delay_steps = int(status_values[0].get("delay_steps", "0")) if status_values else 0
    horizon = int(status_values[0]["horizon"]) if status_values and "horizon" in status_values[0] else \
        len(first.points) - 1 - delay_steps
    dt = first.points[1].time_from_start.sec + first.points[1].time_from_start.nanosec * 1e-9
    solver = status_values[0].get("solver", "cobyla") if status_values else "cobyla"
    adaptive = any("adaptation_gain" in v for v in status_values)
    overrides = dict(config_overrides or {})
    cfg = MPCConfig(**{"joints": joints, "horizon": horizon, "dt": round(dt, 9), "solver": solver,
                       "delay_steps": delay_steps, **overrides})
    report.config = {"joints": list(joints), "horizon": horizon, "dt": cfg.dt, "solver": solver,
                     "adaptation": adaptive, "max_evals": cfg.max_evals, **{k: str(v) for k, v in overrides.items()}}
    report.notes.append("nnmpc_node does not record its weights, bounds or budgets: MPCConfig defaults assumed "
                        f"(+ overrides {sorted(overrides)})" if overrides else
                        "nnmpc_node does not record its weights, bounds or budgets: MPCConfig defaults assumed")
    ref_msgs = msgs[REFERENCE_TOPIC]
    if reference is None and not ref_msgs:
        if "reference" not in run:
            raise ValueError(f"{bag}: the reference is not recorded (no {REFERENCE_TOPIC}, no run.json): pass it")
        reference = [float(v) for v in run["reference"]]
        report.notes.append(f"reference {reference} from run.json (not in the bag)")
    fast = load_model(model, expect_joints=joints, expect_dt=cfg.dt).fast

    # the recorded solves
    solves: list[_Solve] = []
    for cmd in commands:
        status_msg = _nearest_after(statuses, cmd.t, 40_000_000)
        pred_msg = _nearest_after(predicted, cmd.t, 40_000_000)
        if status_msg is None or pred_msg is None:
            report.notes.append(f"command at {cmd.t} has no status / predicted beside it: skipped")
            continue
        state = states_by_stamp.get(_stamp(pred_msg.value))
        if state is None:
            report.notes.append(f"the state of the solve at {cmd.t} is not in the bag: skipped")
            continue
        values = _kv(status_msg.value.values)
        now = float(values["now"]) if "now" in values else cmd.t / 1e9 - float(values.get("solve_ms", "0")) / 1e3
        solves.append(_Solve(cmd, values, pred_msg.value, state.value, now))
    report.solves_recorded = len(solves)
    if not solves:
        report.notes.append("no solve could be identified in the bag")
        return report
    applied_t = [m.t for m in msgs[APPLIED_EFFORT_TOPIC]]
    before = bisect.bisect_left(applied_t, solves[0].command.t) if applied_t else 0
    report.solves_unrecorded_before = before
    # exact: every input of every compared solve is recorded — the clock and evaluation count of each solve, and
    # either the whole run or (from the second recorded solve on) the controller memory the status carries
    timed = all("now" in s.status and "evals" in s.status for s in solves)
    memory = all(all(k in s.status for k in MEMORY_KEYS) for s in solves) and not adaptive
    exact = timed and (before == 0 or memory)
    report.mode = "exact" if exact else "reconstructed"
    report.tolerance = tolerance if tolerance is not None else (COMMAND_ATOL if exact else RECONSTRUCTED_ATOL)
    report.allowed_outliers = 0.0 if exact else RECONSTRUCTED_OUTLIERS
    if not exact:
        report.notes.append("the clock of each solve and its evaluation count are not recorded (status keys 'now' "
                            "and 'evals'): estimated; tolerance " + f"{report.tolerance:g} N·m (measured, see "
                            "RECONSTRUCTED_ATOL)")

    def reference_at(t: int) -> tuple[np.ndarray, np.ndarray | None]:
        if reference is not None:
            return np.asarray(reference, dtype=float), None
        i = bisect.bisect_right([m.t for m in ref_msgs], t) - 1
        if i < 0:
            raise ValueError(f"{bag}: no reference published before the solve at {t}")
        msg = ref_msgs[i].value
        vel = _pick(msg, msg.velocity, joints) if len(msg.velocity) else None
        return _pick(msg, msg.position, joints), vel

    controller = NNMPC(fast, cfg, _RecordedGain(WeightAdaptation()) if adaptive else None,  # type: ignore[arg-type]
                       solver=_BudgetCobyla(cfg))
    budget = cast_solver(controller)

    # solves before the capture: rebuild the integral and adaptation state from the states before the first one
    if before:
        first_state = solves[0].state
        stamps = sorted(states_by_stamp)
        k0 = stamps.index(_stamp(first_state))
        warm = [states_by_stamp[s] for s in stamps[max(0, k0 - before):k0]]
        latency = float(np.median([s.now - _state_time(s.state) for s in solves]))
        nfev = int(np.median([int(s.status.get("nfev", cfg.max_evals)) for s in solves]))
        for msg in warm:
            r_q, r_dq = reference_at(msg.t)
            budget.max_evals = max(1, nfev - 1)
            controller.solve(_pick(msg.value, msg.value.position, joints), _pick(msg.value, msg.value.velocity, joints),
                             r_q, r_dq, now=_state_time(msg.value) + latency)
        report.notes.append(f"{before} solve(s) before the capture: integral and adaptation rebuilt from the "
                            f"{len(warm)} states before the first recorded solve")

    diffs: list[np.ndarray] = []
    previous: _Solve | None = None
    t_first = solves[0].now
    for index, solve in enumerate(solves):
        q = _pick(solve.state, solve.state.position, joints)
        dq = _pick(solve.state, solve.state.velocity, joints)
        r_q, r_dq = reference_at(solve.command.t)
        if previous is not None and solve.now - previous.now > state_timeout:
            controller.reset()
        elif previous is not None or before:
            _restore_memory(controller, previous, msgs[APPLIED_EFFORT_TOPIC], solve)
        gain = _recorded_gain(solve.status)
        if isinstance(controller.adaptation, _RecordedGain):
            controller.adaptation.recorded = gain
        status = solve.status.get("status", "")
        nfev = int(solve.status.get("nfev", "0"))
        controller, result = _solve_as_recorded(controller, (q, dq, r_q, r_dq, solve.now), solve.status,
                                                cfg.max_evals, report)
        expected = np.asarray(_floats(solve.command.value.data))
        diff = np.abs(result.u - expected)
        evals = cast_solver(controller).max_evals
        report.solves.append({"index": index, "status": status, "nfev": nfev, "replay_nfev": result.nfev,
                              "evals": evals, "max_diff": float(diff.max())})
        if index == 0 and before:
            report.notes.append("solve #0 follows unrecorded solves (its warm start is unknown): not compared, "
                                f"|u - recorded| max {float(diff.max()):.3g} N·m")
            previous = solve
            continue
        diffs.append(diff)
        report.solves_compared += 1
        for j, name in enumerate(joints):
            if not diff[j] <= report.tolerance:
                report.differences.append(Difference("command", index, solve.now - t_first, f"u[{name}]",
                                                     float(expected[j]), float(result.u[j])))
        if gain is not None and isinstance(controller.adaptation, _RecordedGain):
            law_gain = controller.adaptation.law.gain
            if law_gain.shape == gain.shape:
                report.max_gain_diff = max(report.max_gain_diff, float(np.max(np.abs(gain - law_gain))))
        previous = solve
    stacked = np.vstack(diffs)
    report.max_abs_diff = float(stacked.max())
    report.max_abs_diff_per_joint = [float(v) for v in stacked.max(axis=0)]
    report.p95_abs_diff = float(np.percentile(stacked.max(axis=1), 95))
    return report


def _solve_as_recorded(controller: Any, inputs: tuple[Any, Any, Any, Any, float], status: Mapping[str, str],
                       max_evals: int, report: ControllerReplayReport) -> tuple[Any, Any]:
    """Solve once with the evaluation budget the recorded solve had; returns (controller after, result).

    A solve the node's wall-time budget stopped (``max_time``) is re-run with each evaluation budget that
    reproduces the recorded rollout count ``nfev`` (= a few warm-start rollouts + the solver's evaluations + 0–2
    re-evaluations of the chosen point; nondecreasing in the budget); of those, the one whose cost matches the
    recorded cost (6 significant digits) is kept, so the command stays an independent check.
    """
    q, dq, r_q, r_dq, now = inputs
    trials: dict[int, tuple[Any, Any]] = {}

    def trial(k: int) -> tuple[Any, Any]:
        if k not in trials:
            c = copy.deepcopy(controller)
            cast_solver(c).max_evals = k
            trials[k] = (c, c.solve(q, dq, r_q, r_dq, now=now))
        return trials[k]

    if int(status.get("evals", "0")) > 0:  # 0: the solver raised before evaluating (the node fell back)
        return trial(int(status["evals"]))
    nfev = int(status.get("nfev", "0"))
    if status.get("status") != "max_time" or nfev <= 0:
        return trial(max_evals)
    report.budget_inferred += 1
    k = max(1, nfev - 4)
    for _ in range(6):
        got = trial(k)[1].nfev
        if got == nfev:
            break
        k = max(1, k + (nfev - got))
        if k in trials:
            break
    matching = {kk for kk, (_, res) in trials.items() if res.nfev == nfev}
    if not matching:
        report.budget_unmatched += 1
        return min(trials.values(), key=lambda item: abs(item[1].nfev - nfev))
    for step in (-1, 1):
        kk = min(matching) if step < 0 else max(matching)
        for _ in range(4):
            kk += step
            if kk < 1 or trial(kk)[1].nfev != nfev:
                break
            matching.add(kk)
    report.budget_ambiguous += int(len(matching) > 1)
    recorded_cost = float(status.get("cost", "nan"))
    if not math.isfinite(recorded_cost):
        return trials[min(matching)]
    return min((trials[kk] for kk in sorted(matching)), key=lambda item: abs(float(item[1].cost) - recorded_cost))


RECONSTRUCTED_ATOL = 0.02
"""N·m: per-command tolerance of a reconstructed replay. Measured on test/data (38–52 compared solves per bag):
median max|Δu| 1e-4, 5e-4 and 5e-5 N·m (unloaded, wrench, faults); 95, 87 and 100 % of the solves within
0.02 N·m. The residual comes from what is not recorded — the clock of each solve (Δt of the integral), the
adaptation gain beyond 3 decimals, the state of the solves before the logger subscribed — and is amplified, in
isolated solves, by COBYLA runs cut by the wall-time budget whose path flips on a 1e-5 change (0.03–1.5 N·m; the
next solve agrees again because the memory is restored from the recording). A 1 % change of the model's output
layer puts 71 % of the solves beyond it (test_mutation_changed_model_is_reported)."""
RECONSTRUCTED_OUTLIERS = 0.2
"""Fraction of solves allowed beyond RECONSTRUCTED_ATOL in a reconstructed replay (exact mode allows none)."""


def cast_solver(controller: Any) -> _BudgetCobyla:
    solver = controller.solver
    if not isinstance(solver, _BudgetCobyla):
        raise TypeError("the replayed controller must use the replay's solver")
    return solver


def _recorded_gain(status: Mapping[str, str]) -> np.ndarray | None:
    text = status.get("adaptation_gain")
    return None if not text else np.asarray([float(v) for v in text.split(",")], dtype=float)


def _state_time(state: Any) -> float:
    return float(state.header.stamp.sec) + float(state.header.stamp.nanosec) * 1e-9


MEMORY_KEYS = ("integral", "torque_offset", "bias")
"""nnmpc_node status keys with the controller's state after each solve (full precision)."""


def _restore_memory(controller: Any, previous: _Solve | None, applied: Sequence[_Msg], solve: _Solve) -> None:
    """Set the controller's memory of the previous period to what the recording shows the node had."""
    if previous is None:  # the first recorded solve after unrecorded ones: the driver's last applied command
        i = bisect.bisect_left([m.t for m in applied], solve.command.t) - 1
        if i >= 0:
            controller.set_last_command(_floats(applied[i].value.data))
        return
    if all(k in previous.status for k in MEMORY_KEYS):
        controller.integral, controller.torque_offset, controller.bias = (
            np.asarray([float(v) for v in previous.status[k].split(",")], dtype=float) for k in MEMORY_KEYS)
    d = controller.config.delay_steps
    points = previous.predicted.points
    efforts = [_floats(p.effort) for p in points if len(p.effort)]
    plan = np.asarray(efforts[d:d + controller.config.horizon], dtype=float)
    if plan.shape == (controller.config.horizon, controller.config.n_joints):
        controller._plan = plan
        # The command without the torque offset, as the node's controller held it: the plan's first step (the
        # recorded command minus the offset would differ in the last bit, and COBYLA amplifies that).
        controller.last_u = plan[0].copy()
    else:
        controller.set_last_command(_floats(previous.command.value.data))  # takes the offset off
    if d:
        # committed before this solve: the previous solves' commands (delay 1: the previous one)
        last = controller.last_u.copy()
        controller._sent = [*controller._sent[-(d - 1):], last] if d > 1 else [last]
    if len(points) > 1:
        controller._last_prediction = np.asarray(_floats(points[1].positions) + _floats(points[1].velocities))
