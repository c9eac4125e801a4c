"""What a bag says the driver did, for the driver replay (:mod:`reach_nnmpc.replay.driver`).

- ``read_recording``: the driver's topics of a bag (serial capture, states, commands, applied torques, its
  /diagnostics) in the driver's own order;
- ``schedule``: one step per recorded poll write and per command write, and one per write of the driver's start-up
  (configure's info request, activate's hold and the jaws' current limits: driver_node.on_configure / on_activate);
- ``add_drain_cycles``: the cycles that wrote no request (the client draining, see ``client._Sync``), from the
  driver's /diagnostics;
- ``skip_unreproducible_start``: a capture that begins with start-up writes the replay cannot make starts after them;
- ``trim_to_the_capture``: when the logger subscribed after the driver's first writes, what the capture misses;
- ``port_traffic``: the capture re-timed for the replay port in lockstep (``pace=tx``): recorded rx message *i* is
  released when the driver has made the number of writes made before it was read, bytes read by the next cycle's
  drain with the next request (see ``_release_counts``).
"""

from __future__ import annotations

import bisect
import itertools
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from reach_nnmpc.arm import ALPHA5_JOINTS, JointSpec, joint_by_name
from reach_nnmpc.driver.client import HEALTH_PACKETS
from reach_nnmpc.driver.decoder import StreamDecoder
from reach_nnmpc.driver.info_queries import INFO_PACKETS
from reach_nnmpc.driver.protocol import PacketID
from reach_nnmpc.interfaces import (
    APPLIED_EFFORT_TOPIC,
    DIAGNOSTICS_TOPIC,
    DRIVER_STATUS_NAME,
    EFFORT_COMMANDS_TOPIC,
    JOINT_STATES_TOPIC,
    SERIAL_RX_TOPIC,
    SERIAL_TX_TOPIC,
)
from reach_nnmpc.recording.reader import BagReader
from reach_nnmpc.replay import protocol_replay
from reach_nnmpc.replay.recorded import RecordedMessage, array_bytes, key_values, read_messages
from reach_nnmpc.replay.report import Difference, DriverReplayReport

SAME_CYCLE_S = 0.05
"""A safe-action write more than this after a poll's request is not that cycle's: a cycle waits reply_timeout
(35 ms) for the replies and then decides; one period (20 Hz) later the next cycle is due."""
DRAIN_WINDOW_NS = 2_000_000
"""A read this close before a request write is that cycle's drain of late bytes."""


# --- the recording -------------------------------------------------------------------------------------------------


@dataclass
class DriverRecording:
    """The driver's side of a bag, each topic in the driver's own order."""

    rx: list[RecordedMessage]
    tx: list[RecordedMessage]
    tx_bytes: list[bytes]
    states: list[RecordedMessage]
    applied: list[RecordedMessage]
    commands: list[RecordedMessage]
    diagnostics: list[tuple[int, dict[str, str]]]  # (publish time, driver_node's status values)
    t0: int  # the first serial message of the capture
    prefix_missing: bool = False  # the capture began after the driver's first writes
    start_skipped: int = 0  # leading recorded writes left out (skip_unreproducible_start)
    missing_writes: int = 0  # writes the driver made before the capture began (its /diagnostics' link_writes)

    def rel(self, t: int) -> float:
        """Seconds since the first serial message of the capture."""
        return (t - self.t0) / 1e9


TRUNCATION_MARGIN_NS = 50_000_000
"""In a bag cut short, recorded states later than this before the last capture chunk kept are not compared (one
control period: far more than the logger's arrival-order skew between topics, ~1–10 ms)."""


def read_recording(bag: Path, report: DriverReplayReport) -> DriverRecording:
    reader = BagReader(bag)
    for topic in (SERIAL_RX_TOPIC, SERIAL_TX_TOPIC):
        if topic not in reader.topics:
            raise ValueError(f"{bag}: no {topic} (record with driver_node capture_serial:=true)")
    msgs = read_messages(reader, (SERIAL_RX_TOPIC, SERIAL_TX_TOPIC, JOINT_STATES_TOPIC, APPLIED_EFFORT_TOPIC,
                                  EFFORT_COMMANDS_TOPIC, DIAGNOSTICS_TOPIC))
    rx, tx = msgs[SERIAL_RX_TOPIC], msgs[SERIAL_TX_TOPIC]
    report.writes_recorded = len(tx)
    if not tx:
        raise ValueError(f"{bag}: the serial capture holds no writes")
    diagnostics = [(m.t, v) for m in msgs[DIAGNOSTICS_TOPIC] if (v := _driver_values(m.value)) is not None]
    if reader.recovered:  # a file without its summary: read by scanning, its torn tail dropped
        # The logger writes topics in arrival order, not publish order: a state near the cut may be kept while
        # capture chunks published before it (its own replies among them) were logged after it and lost. States
        # within one period of the last kept capture chunk are left out rather than reported as differences.
        last_rx = max((m.t for m in rx), default=0)
        msgs[JOINT_STATES_TOPIC] = [m for m in msgs[JOINT_STATES_TOPIC] if m.t <= last_rx - TRUNCATION_MARGIN_NS]
        report.truncated_states = len(msgs[JOINT_STATES_TOPIC])
        report.expected_states = _listed_count(reader, JOINT_STATES_TOPIC)
        report.notes.extend(reader.warnings)
    return DriverRecording(rx, tx, [array_bytes(m.value) for m in tx], msgs[JOINT_STATES_TOPIC],
                           msgs[APPLIED_EFFORT_TOPIC], msgs[EFFORT_COMMANDS_TOPIC], diagnostics,
                           min(m.t for m in (*rx[:1], *tx[:1])))


def _listed_count(reader: BagReader, topic: str) -> int | None:
    """How many messages of ``topic`` the bag's metadata.yaml lists (None: no metadata.yaml, or not listed)."""
    for entry in (reader.metadata or {}).get("topics_with_message_count", []):
        meta = entry.get("topic_metadata", {})
        if meta.get("name") == topic:
            return int(entry.get("message_count", 0))
    return None


def _driver_values(diag: Any) -> dict[str, str] | None:
    for status in diag.status:
        if status.name == DRIVER_STATUS_NAME:
            return key_values(status.values)
    return None


def recorded_joints(recording: DriverRecording) -> list[JointSpec]:
    """The joints of the recorded /joint_states (every joint of the arm when none was recorded)."""
    states = recording.states
    names = list(states[0].value.name) if states else [j.name for j in ALPHA5_JOINTS]
    return [joint_by_name(n) for n in names]


# --- the schedule --------------------------------------------------------------------------------------------------


STARTUP_KINDS = ("info", "hold", "limits")
"""The writes of the driver's start-up, made before its first cycle: configure's info request
(``ArmClient.info``), activate's hold of the controlled joints (``ArmClient.hold_position``) and, with the jaws
reported, their current limits (``DriverLoop.limit_gripper_current``)."""


@dataclass
class Step:
    kind: str  # poll | command | info | hold | limits (STARTUP_KINDS) | safe_action (see schedule) | drain
    tx_index: int
    t: int
    safe_follows: bool = False  # poll: the recorded cycle ended with the watchdog's safe-action write
    health_device: int | None = None  # poll: the device asked for temperature/voltage on this cycle's write
    resync: bool = False  # drain: the last of its run (the owed requests given up, requesting resumes)


def classify(frames: bytes) -> str:
    """poll | command | safe (a safe action, or activate's hold) | info | limits | other."""
    packets = StreamDecoder().feed(frames)
    ids = {p.packet_id for p in packets}
    if ids == {PacketID.REQUEST} and all(tuple(p.data) == INFO_PACKETS for p in packets):
        return "info"
    if PacketID.REQUEST in ids:
        return "poll"
    if PacketID.CURRENT in ids:
        return "command"
    if ids and ids <= {PacketID.VELOCITY, PacketID.MODE}:
        return "safe"
    if ids == {PacketID.CURRENT_LIMITS}:
        return "limits"
    return "other"


def _health_device(frames: bytes) -> int | None:
    """The device a poll write asks for temperature and voltage (client.HEALTH_PACKETS), if any."""
    for packet in StreamDecoder().feed(frames):
        if packet.packet_id == PacketID.REQUEST and tuple(packet.data) == HEALTH_PACKETS:
            return packet.device_id
    return None


def schedule(recording: DriverRecording, report: DriverReplayReport) -> list[Step]:
    """One step per poll, per command write and per start-up write, in the recorded order.

    A safe-action write belongs to the poll before it; one before the first poll and command is activate's hold
    (VELOCITY 0 to the controlled joints: ``hold``) — or, if the capture began between a poll's request and its safe
    action, that safe action (the same bytes with safe_action hold; ``safe_action`` when they are not: MODE DISABLE).
    """
    steps: list[Step] = []
    tx_bytes = recording.tx_bytes
    kinds = [classify(b) for b in tx_bytes]
    for i, (kind, msg) in enumerate(zip(kinds, recording.tx, strict=True)):
        if kind in ("poll", "command"):
            steps.append(Step(kind, i, msg.t, kind == "poll" and i + 1 < len(kinds) and kinds[i + 1] == "safe",
                               _health_device(tx_bytes[i]) if kind == "poll" else None))
        elif kind == "safe":
            if steps and steps[-1].kind == "poll":
                poll = steps[-1]
                # the cycle's safe action precedes the state it publishes: after that state (or a period after the
                # request) it was a later cycle's, one that wrote no request (the client draining)
                published = any(poll.t < m.t < msg.t for m in recording.states)
                if published or msg.t - poll.t > SAME_CYCLE_S * 1e9:
                    poll.safe_follows = False
                    steps.append(Step("drain", i, msg.t, safe_follows=True))
                continue
            if any(s.kind in ("poll", "command") for s in steps):
                report.differences.append(Difference("schedule", i, recording.rel(msg.t), "write", "a poll before a "
                                                     "safe action", "none"))
            else:
                velocity = {p.packet_id for p in StreamDecoder().feed(tx_bytes[i])} == {PacketID.VELOCITY}
                steps.append(Step("hold" if velocity else "safe_action", i, msg.t))
        elif kind in ("info", "limits"):
            steps.append(Step(kind, i, msg.t))
        else:
            report.notes.append(f"write #{i} ({tx_bytes[i].hex(' ')}) is neither a poll nor a command: not "
                                "reproduced")
    return steps


def add_drain_cycles(recording: DriverRecording, steps: list[Step], report: DriverReplayReport,
                     period: float) -> list[Step]:
    """``steps`` with the cycles that wrote no request: a client *draining* (``client._Sync``: replies so late that
    the matching is in doubt) polls without requesting until the line has been quiet, then gives up the owed
    requests and requests again. Whether it drains depends on the wall clock (the age of the replies), so it is
    taken from the recording, like the health requests: between two recorded /diagnostics, ``Δcycles`` minus the
    poll writes is the number of such cycles. Each sits in the cycle of a command write that no poll write follows
    (command_sync cycle: the cycle sent the command, then drained), the others in the longest gaps between the
    cycles' writes (one per ``period`` of room). The last of each run gives up the owed requests (``resync``)."""
    diags = recording.diagnostics
    if len(diags) < 2 and recording.prefix_missing:
        return _mark_resyncs(steps)
    cycle_sync = all(v.get("command_sync", "cycle") == "cycle" for _, v in diags)
    bounds = [(t, int(v["cycles"])) for t, v in diags if "cycles" in v]
    if not recording.prefix_missing:
        bounds.insert(0, (-1, 0))  # the capture holds every cycle since the start
    drains: list[Step] = []
    for (t0, c0), (t1, c1) in itertools.pairwise(bounds):
        inside = [k for k, s in enumerate(steps) if t0 <= s.t < t1]
        missing = c1 - c0 - sum(steps[k].kind in ("poll", "drain") for k in inside)  # drain: one with a safe action
        if missing <= 0:
            continue
        chosen: list[Step] = []
        if cycle_sync:  # a command write without its poll write
            for k in inside:
                if steps[k].kind == "command" and (k + 1 >= len(steps) or steps[k + 1].kind != "poll") \
                        and len(chosen) < missing:
                    chosen.append(Step("drain", steps[k].tx_index, steps[k].t + 1))
        cycle_t = [steps[k].t for k in inside if steps[k].kind in ("poll", "drain")] + [s.t for s in chosen]
        cycle_t.sort()
        room = {i: (b - a) / 1e9 / period - 1 for i, (a, b) in enumerate(itertools.pairwise(cycle_t))}
        placed = dict.fromkeys(room, 0)
        while len(chosen) < missing and room:
            i = max(room, key=lambda g: room[g] - placed[g])
            if room[i] - placed[i] < 0.5:
                break
            placed[i] += 1
            tx_index = next(s.tx_index for s in steps if s.t >= cycle_t[i])
            chosen.append(Step("drain", tx_index, cycle_t[i] + int(placed[i] * period * 1e9)))
        if len(chosen) < missing:
            report.differences.append(Difference("schedule", 0, recording.rel(t1), "cycles without a request",
                                                 missing, len(chosen)))
        drains += chosen
    drains += [s for s in steps if s.kind == "drain"]
    if not drains:
        return steps
    report.notes.append(f"{len(drains)} cycles wrote no request (the client drained after late replies; "
                        "placed from the recorded /diagnostics)")
    return _mark_resyncs(sorted({id(s): s for s in steps + drains}.values(), key=lambda s: s.t))


def _mark_resyncs(merged: list[Step]) -> list[Step]:
    for k, step in enumerate(merged):
        if step.kind == "drain":  # a run of drain cycles ends at the next poll
            following = next((s.kind for s in merged[k + 1:] if s.kind in ("poll", "drain")), "poll")
            step.resync = following == "poll"
    return merged


def skip_unreproducible_start(recording: DriverRecording, joints: Sequence[JointSpec],
                              report: DriverReplayReport) -> None:
    """Writes before the driver's first cycle that the replay cannot make (not a start-up write it knows, the jaws'
    limits without the jaws reported): the replay starts after the last of them, as a capture that began there
    (``trim_to_the_capture`` then drops the rx bytes before it), and says so."""
    kinds = [classify(b) for b in recording.tx_bytes]
    first_cycle = next((i for i, k in enumerate(kinds) if k in ("poll", "command")), len(kinds))
    jaws = any(j.prismatic for j in joints)
    unreproducible = [i for i in range(first_cycle)
                      if kinds[i] not in ("info", "safe", "limits") or (kinds[i] == "limits" and not jaws)]
    if not unreproducible:
        return
    skip = unreproducible[-1] + 1
    report.notes.append(f"the capture's first {skip} writes (the driver's start-up) cannot be reproduced "
                        f"(write #{unreproducible[-1]}: {recording.tx_bytes[unreproducible[-1]].hex(' ')}): the "
                        f"replay starts at write #{skip}")
    recording.tx, recording.tx_bytes = recording.tx[skip:], recording.tx_bytes[skip:]
    if not recording.tx:
        raise ValueError(f"{report.bag}: no reproducible write in the serial capture")
    recording.start_skipped = skip


def trim_to_the_capture(recording: DriverRecording, report: DriverReplayReport) -> None:
    """Did the capture begin with the driver's first write? If not (the logger subscribed late), keep only the
    diagnostics and the rx bytes of the captured cycles."""
    tx, rx = recording.tx, recording.rx
    tx_t = [m.t for m in tx]
    all_diags = recording.diagnostics
    recording.prefix_missing = recording.start_skipped > 0 or any(
        int(v.get("link_writes", "0")) > bisect.bisect_left(tx_t, t) for t, v in all_diags)
    if not all_diags:
        report.notes.append("no driver /diagnostics recorded: counters not compared; the capture is assumed to "
                            "begin with the driver's first write")
    if not recording.prefix_missing:
        return
    diags = recording.diagnostics = [(t, v) for t, v in all_diags if t >= tx[0].t]
    # the logger subscribes to rx and tx separately: bytes read before the first recorded write belong to polls whose
    # requests were not recorded
    kept = [m for m in rx if m.t >= tx[0].t - DRAIN_WINDOW_NS]  # the first cycle's drain read is kept
    dropped, recording.rx = len(rx) - len(kept), kept
    missing_writes = {int(v["link_writes"]) - bisect.bisect_left(tx_t, t) for t, v in diags if "link_writes" in v}
    recording.missing_writes = min(missing_writes, default=recording.start_skipped)
    report.notes.append(f"the capture starts after the driver's first {min(missing_writes, default='?')} writes "
                        f"(the logger subscribed late; {dropped} rx messages before the first recorded write "
                        "dropped): counters are compared as changes, values never seen are not verifiable")
    if len(missing_writes) > 1:
        report.differences.append(Difference("schedule", 0, 0.0, "link_writes - recorded writes",
                                             "constant (no write lost from the capture)", sorted(missing_writes)))


def note_capture_losses(recording: DriverRecording, report: DriverReplayReport) -> None:
    """Bytes the driver read or wrote (its /diagnostics: ``link_bytes_in`` / ``link_bytes_out``) that are not in the
    capture between two diagnostics: serial messages the logger lost. What depends on them cannot be reproduced;
    the note says where, so the differences there are read as the recording's, not the driver's."""
    diags = recording.diagnostics
    for k, ((t0, v0), (t1, v1)) in enumerate(itertools.pairwise(diags), start=1):
        for key, messages, data in (("link_bytes_in", recording.rx, [array_bytes(m.value) for m in recording.rx]),
                                    ("link_bytes_out", recording.tx, recording.tx_bytes)):
            if key not in v0 or key not in v1:
                continue
            expected = int(v1[key]) - int(v0[key])
            captured = sum(len(b) for m, b in zip(messages, data, strict=True) if t0 <= m.t < t1)
            if captured < expected:
                topic = SERIAL_RX_TOPIC if key == "link_bytes_in" else SERIAL_TX_TOPIC
                report.notes.append(f"{topic} lost {expected - captured} of {expected} bytes between /diagnostics "
                                    f"#{k - 1} and #{k} (t={recording.rel(t0):.3f}-{recording.rel(t1):.3f} s; the "
                                    "logger dropped messages): the replay cannot reproduce what depends on them")


def _release_counts(rx: Sequence[RecordedMessage], tx: Sequence[RecordedMessage], states: Sequence[RecordedMessage],
                    reply_timeout: float) -> list[int]:
    """For each rx message: the number of writes after which the replay port makes it readable."""
    polls = [classify(array_bytes(m.value)) == "poll" for m in tx]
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


def port_traffic(recording: DriverRecording, reply_timeout: float) -> protocol_replay.SerialCapture:
    """The capture re-timed for the port in pace=tx: rx message i released after its write count (see above)."""
    counts = _release_counts(recording.rx, recording.tx, recording.states, reply_timeout)
    return protocol_replay.SerialCapture(
        rx=[(10 * n + 5, array_bytes(m.value)) for n, m in zip(counts, recording.rx, strict=True)],
        tx=[(10 * (i + 1), b) for i, b in enumerate(recording.tx_bytes)],
    )
