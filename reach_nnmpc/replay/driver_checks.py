"""The comparisons of the driver replay (:mod:`reach_nnmpc.replay.driver`) with the recording.

- every write against the recorded tx bytes (index, time, both hex);
- every state the driver returns against the recorded /joint_states of that cycle (names, positions, velocities,
  efforts; exact to one float32 ulp, ``STATE_RTOL``: the values are float32 on the wire and the replay computes the
  same float64 arithmetic, so the measured difference is 0), and a state where the recording has none or the
  reverse;
- every applied torque against /driver_node/applied_effort;
- the driver's counters (decoder errors, polls, timeouts, writes, ...) against the driver's own /diagnostics: the
  change between consecutive recorded diagnostics must equal the change in the replay over the same cycles
  (differences, not totals: the logger may start after the driver).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import NamedTuple

from reach_nnmpc.arm import JointSpec, joint_by_name
from reach_nnmpc.driver.client import ArmState
from reach_nnmpc.driver.protocol import PacketID
from reach_nnmpc.replay.recorded import RecordedMessage, floats
from reach_nnmpc.replay.report import Difference, DriverReplayReport

STATE_RTOL = 2.0**-23
"""Relative tolerance of decoded values: one float32 ulp (the replay is expected to be bit-identical: 0)."""
STATE_ATOL = 1e-12
APPLIED_ATOL = 1e-9
"""N·m; applied torques are float32 mA times a constant, recomputed identically (expected difference 0)."""

COUNTER_KEYS: tuple[str, ...] = (
    "cycles", "missed_cycles", "partial_cycles", "commands_applied", "watchdog_trips",
    "packets", "bytes_in", "framing_errors", "length_errors", "crc_errors", "resyncs", "overflow_bytes",
    "polls", "empty_polls", "commands_sent", "status_packets", "unexpected_packets",
    "link_writes", "link_bytes_out", "link_bytes_in",
)
"""Driver counters compared with the recorded /diagnostics (as changes between consecutive diagnostics). Not
``complete_polls`` and the timeouts: a poll is complete when the replies to *its own* request arrive within its
window (the client matches replies to requests), and the replay paces bytes by the driver's writes, not by the
recorded clock, so a reply the live driver got in time may come a poll late in the replay (values and states are
still compared, exactly)."""
DECODER_KEYS: tuple[str, ...] = (
    "packets", "bytes_in", "framing_errors", "length_errors", "crc_errors", "resyncs", "overflow_bytes",
)

Seconds = Callable[[int], float]
"""A recorded time [ns] → seconds since the first serial message of the capture."""


class Snapshot(NamedTuple):
    """One recorded driver /diagnostics and the replayed driver's counters at that moment."""

    recorded: dict[str, str]
    replayed: dict[str, int]
    t: int


def _close(a: float, b: float) -> bool:
    if math.isnan(a) or math.isnan(b):
        return math.isnan(a) and math.isnan(b)
    return abs(a - b) <= STATE_ATOL + STATE_RTOL * abs(a)


def compare_state(report: DriverReplayReport, poll_index: int, state: ArmState | None,
                  recorded: tuple[int, RecordedMessage] | None, step_t: int, first_state_t: int | None,
                  last_state_t: int, prefix_missing: bool, seen: set[tuple[int, int]], rel: Seconds) -> None:
    """The state of poll ``poll_index`` (written at ``step_t``) against the recorded one (index, message), if any.
    A value the replay could not know (NaN: its reply came before the capture began) is counted, not compared."""
    if recorded is None:
        if state is not None and first_state_t is not None and first_state_t < step_t < last_state_t:
            report.differences.append(Difference("extra_state", poll_index, rel(step_t), "/joint_states",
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
        expected = floats(getattr(msg.value, attr))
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


def compare_applied(report: DriverReplayReport, command_index: int, recorded: RecordedMessage, applied: Sequence[float],
                    controlled: Sequence[JointSpec], rel: Seconds) -> None:
    """The torques the replayed driver applied against the recorded /driver_node/applied_effort."""
    expected = floats(recorded.value.data)
    report.applied_compared += 1
    for j, (e, g) in enumerate(zip(expected, applied, strict=False)):
        if not abs(e - g) <= APPLIED_ATOL:
            report.differences.append(Difference("applied", command_index, rel(recorded.t),
                                                 f"effort[{controlled[j].name}]", e, g))
    if len(expected) != len(applied):
        report.differences.append(Difference("applied", command_index, rel(recorded.t), "length", len(expected),
                                             len(applied)))


def compare_writes(report: DriverReplayReport, tx: Sequence[RecordedMessage], tx_bytes: Sequence[bytes],
                   written: Sequence[bytes], rel: Seconds) -> None:
    """Every write against the recorded one of the same index (a write missing on either side is a difference)."""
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


def compare_counters(report: DriverReplayReport, snapshots: Sequence[Snapshot], rel: Seconds) -> None:
    """The counters, as changes between consecutive recorded diagnostics; the decoder totals between the first and
    the last."""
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
        report.recorded_decoder_totals = {k: int(last.recorded[k]) - int(first.recorded[k]) for k in DECODER_KEYS
                                          if k in last.recorded}
        report.replayed_decoder_totals = {k: int(last.replayed[k]) - int(first.replayed[k]) for k in DECODER_KEYS}

