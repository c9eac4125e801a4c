"""Replay a recorded bag byte for byte through the real driver code and report every difference (no ROS).

``replay_driver(bag)`` — tier 4 of design.md for the driver. The bag's serial capture (``/driver_node/serial/rx``,
``/driver_node/serial/tx``) is opened through the ``replay://`` port in lockstep (``pace=tx``), and the driver classes
driver_node uses (SerialLink + ArmClient + DriverLoop) are stepped through the recorded session:

- **Schedule** (:mod:`reach_nnmpc.replay.driver_schedule`). The recorded writes, in the driver's own order (the
  DDS source timestamps, ``publish_time``: all from the driver's one executor thread), say what the driver did: a
  write of REQUEST frames is one poll cycle (``DriverLoop.cycle``; the safe-action write of the watchdog, VELOCITY 0
  or MODE DISABLE, belongs to that cycle), a write of CURRENT frames is one applied command
  (``DriverLoop.apply_command``); the writes before the first cycle are the driver's start-up (driver_node's
  configure and activate): the info request (``ArmClient.info``), the hold (``ArmClient.hold_position``) and the
  jaws' current limits (``DriverLoop.limit_gripper_current``). The replay makes the same calls in the same order;
  when the capture begins with start-up writes it cannot make, it starts after them and says so. A command's input
  is the ``/effort_controller/commands`` message the driver got for that write (the newest valid one published since the
  previous command write; rejected ones are fed too, and must write nothing); when the logger had not recorded it
  (it subscribes late), the ``/driver_node/applied_effort`` that the driver published after the write. ``now`` of
  each call = the recorded write time, so the watchdog decides as it did (to the sub-millisecond jitter between
  the callback start and the write).
- **Replies.** Recorded rx message *i* is released when the driver has made the number of writes made before it was
  read. One correction: bytes that came after a poll had ended (its /joint_states published) and were read by the
  next cycle's drain, before the next request, are released with that request — the port can only release at a
  write, and releasing them with the old request would make the old poll see replies it missed. (Same cache values
  either way; see ``driver_schedule._release_counts``.) The bag's order is by ``publish_time`` (the logger's
  receive time, ``log_time``, reorders rx and tx under load), so the port is re-loaded with that order after
  opening.
- **Checks** (:mod:`reach_nnmpc.replay.driver_checks`). Every write against the recorded tx bytes; every state the
  driver returns against the recorded /joint_states of that cycle (bit-identical); every applied torque against
  /driver_node/applied_effort; a state where the recording has none or the reverse; and the driver's counters
  against the driver's own /diagnostics, as changes between consecutive recorded diagnostics.

``replay_driver`` is these steps: read the recording, take the joints, derive the schedule, trim what the capture
missed, open the driver on the replay port, drive it through the schedule, compare.
"""

from __future__ import annotations

import bisect
import math
import time
import urllib.parse
from collections.abc import Sequence
from pathlib import Path

from reach_nnmpc.arm import JointSpec
from reach_nnmpc.driver.client import STATE_PACKETS, ArmClient
from reach_nnmpc.driver.driver_loop import CommandRejectedError, DriverLoop, SafeAction
from reach_nnmpc.driver.link import SerialLink
from reach_nnmpc.driver.reply_matcher import Request
from reach_nnmpc.interfaces import (
    APPLIED_EFFORT_TOPIC,
    DRIVER_PARAMETERS,
    EFFORT_COMMANDS_TOPIC,
)
from reach_nnmpc.replay import protocol_replay
from reach_nnmpc.replay.driver_checks import (
    APPLIED_ATOL,
    DECODER_KEYS,
    Snapshot,
    compare_applied,
    compare_counters,
    compare_state,
    compare_writes,
)
from reach_nnmpc.replay.driver_schedule import (
    DriverRecording,
    Step,
    add_drain_cycles,
    note_capture_losses,
    port_traffic,
    read_recording,
    recorded_joints,
    schedule,
    skip_unreproducible_start,
    trim_to_the_capture,
)
from reach_nnmpc.replay.recorded import RecordedMessage, floats
from reach_nnmpc.replay.report import Difference, DriverReplayReport

__all__ = ["replay_driver"]

WATCHDOG_JITTER_S = 0.010
"""How far a recorded write time may be from the driver's clock read of that callback: the write waits for the
previous write to leave the wire (≤ 4 ms for a 45-byte request at 115200 baud) and for the scheduler. A watchdog
decision within this margin of ``command_timeout`` is taken as recorded (see ``_cycle_now``)."""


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
    recording = read_recording(bag, report)
    if joints is None:
        joints = recorded_joints(recording)
        report.notes.append("driver parameters are not recorded: driver_node defaults assumed (command_timeout "
                            f"{command_timeout} s, safe_action {safe_action}, datasheet joint constants)")
    skip_unreproducible_start(recording, joints, report)
    steps = schedule(recording, report)
    trim_to_the_capture(recording, report)
    steps = add_drain_cycles(recording, steps, report, 1.0 / DRIVER_PARAMETERS["rate_hz"])
    note_capture_losses(recording, report)
    session = _DriverSession(bag, port_traffic(recording, recorded_reply_timeout), list(joints), command_timeout,
                             safe_action, replay_reply_timeout)
    try:
        snapshots = _Drive(session, recording, steps, report, command_timeout).run()
    finally:
        session.close()
    compare_writes(report, recording.tx, recording.tx_bytes, session.written, recording.rel)
    compare_counters(report, snapshots, recording.rel)
    return report


# --- the driver on the replay port ---------------------------------------------------------------------------------


class _DriverSession:
    """SerialLink + ArmClient + DriverLoop on the bag's replay port, built as driver_node builds them."""

    def __init__(self, bag: Path, traffic: protocol_replay.SerialCapture, reported: list[JointSpec],
                 command_timeout: float, safe_action: str, reply_timeout: float) -> None:
        self.written: list[bytes] = []
        self.controlled = [j for j in reported if not j.prismatic]
        self.jaws = next((j for j in reported if j.prismatic), None)  # driver_node's publish_jaws
        self.reply_timeout = reply_timeout
        url = "replay://" + urllib.parse.quote(str(bag.resolve())) + "?pace=tx"
        self.link = SerialLink(url, on_tx=self.written.append)
        self.link.open()
        port = self.link.serial  # the replay port the link opened: re-timed to the driver's order
        if not isinstance(port, protocol_replay.Serial):
            self.link.close()
            raise TypeError(f"{url} did not open a replay port")
        port.load(traffic)
        self.port = port
        # max_state_age: whether the client drains depends on the wall clock; the replay drains where the recording
        # shows it did (drain steps, _Drive._drain), never by itself
        self.client = ArmClient(self.link, joints=reported, max_state_age=math.inf)
        self.loop = DriverLoop(self.client, self.controlled, command_timeout=command_timeout,
                               safe_action=SafeAction.parse(safe_action), reply_timeout=reply_timeout)
        self.seen: set[tuple[int, int]] = set()  # (device, packet id) of every reply decoded
        # Replies to requests made before the capture began: the recorded driver's matcher still owed them, the
        # replay's never saw them (see _Drive.run). Up to this many per (device, packet id) are taken as answering
        # such a request (a late reply, as the driver took it) instead of being dropped as answering nothing.
        self.owed_before_capture: dict[tuple[int, int], int] = {}
        self.answered_before_capture = 0
        matcher = self.matcher = self.client._matcher
        match = matcher.match

        def match_or_before_capture(device_id: int, packet_id: int) -> Request | None:
            request = match(device_id, packet_id)
            key = (device_id, packet_id)
            if request is None and self.owed_before_capture.get(key, 0) > 0:
                self.owed_before_capture[key] -= 1
                self.answered_before_capture += 1
                matcher.unmatched -= 1
                return Request(0, time.time(), time.monotonic())
            return request

        matcher.match = match_or_before_capture  # type: ignore[method-assign]
        self.client.on_packet = lambda packet: self.seen.add((int(packet.device_id), int(packet.packet_id)))

    def counters(self) -> dict[str, int]:
        """The driver's counters under the names of its /diagnostics."""
        c = self.loop.counters
        stats = dict(self.client.stats)
        stats.update({"cycles": c.cycles, "missed_cycles": c.missed_cycles, "partial_cycles": c.partial_cycles,
                      "commands_applied": c.commands_applied, "watchdog_trips": c.watchdog_trips})
        return stats

    def close(self) -> None:
        self.link.close()


class _Drive:
    """The driver stepped through the schedule: a cycle per poll step, an applied command per command step."""

    def __init__(self, session: _DriverSession, recording: DriverRecording, steps: list[Step],
                 report: DriverReplayReport, command_timeout: float) -> None:
        self.session, self.recording, self.steps, self.report = session, recording, steps, report
        self.command_timeout = command_timeout
        self.state_of_poll = self._states_per_poll()
        self.command_steps = [s for s in steps if s.kind == "command"]
        self.applied_of = self._applied_per_command()
        self.next_command = 0  # the next recorded /effort_controller/commands not yet considered
        self.carried: list[list[float]] = []  # commands that reached the driver after the write they preceded
        self.last_command_now: float | None = None
        self.polls = 0
        self.lost_commands = 0  # command writes whose /effort_controller/commands the logger lost

    def _states_per_poll(self) -> dict[int, tuple[int, RecordedMessage]]:
        """Recorded states per poll step: the last poll whose request precedes the state."""
        rec, report = self.recording, self.report
        poll_t = [s.t for s in self.steps if s.kind == "poll"]
        state_of_poll: dict[int, tuple[int, RecordedMessage]] = {}
        for k, msg in enumerate(rec.states):
            p = bisect.bisect_left(poll_t, msg.t) - 1
            if p < 0:
                report.notes.append(f"/joint_states #{k} precedes the first recorded write: not compared")
                continue
            if p in state_of_poll:
                report.differences.append(Difference("schedule", k, rec.rel(msg.t), "/joint_states", "one per poll",
                                                     "two for one poll"))
            state_of_poll[p] = (k, msg)
        report.states_recorded = len(rec.states)
        return state_of_poll

    def _applied_per_command(self) -> dict[int, RecordedMessage]:
        """The /driver_node/applied_effort the driver published after each command write."""
        command_t = [s.t for s in self.command_steps]
        applied_of: dict[int, RecordedMessage] = {}
        for msg in self.recording.applied:
            c = bisect.bisect_left(command_t, msg.t) - 1
            if c >= 0 and c not in applied_of:
                applied_of[c] = msg
        return applied_of

    def run(self) -> list[Snapshot]:
        """Every step in order; returns the driver's counters at each recorded driver diagnostics."""
        diags = self.recording.diagnostics
        snapshots: list[Snapshot] = []
        commands = 0
        session, rec = self.session, self.recording
        if rec.prefix_missing and rec.missing_writes > 0:  # at most one per request the capture missed
            session.owed_before_capture = {(j.device_id, pid): rec.missing_writes for j in session.client.joints
                                           for pid in STATE_PACKETS}
        horizon = rec.tx[0].t + int(session.matcher.horizon_s * 1e9)
        for step in self.steps:
            if step.t > horizon or step.kind == "drain":  # given up by the recorded driver, or resynchronised
                session.owed_before_capture.clear()
            while len(snapshots) < len(diags) and diags[len(snapshots)][0] < step.t:
                t, values = diags[len(snapshots)]
                snapshots.append(Snapshot(values, self.session.counters(), t))
            if step.kind == "poll":
                self._poll(step)
            elif step.kind == "command":
                self._command(commands, step)
                commands += 1
            elif step.kind == "drain":
                self._drain(step)
            else:
                self._startup(step)
        for t, values in diags[len(snapshots):]:
            snapshots.append(Snapshot(values, self.session.counters(), t))
        if self.lost_commands > max(2, self.report.commands // 50):  # a driver applying what it was not sent
            self.report.differences.append(Difference("applied", 0, 0.0, "command writes given by no recorded command",
                                                      f"at most {max(2, self.report.commands // 50)} (commands the "
                                                      "logger lost)", self.lost_commands))
        if self.lost_commands:
            self.report.notes.append(f"{self.lost_commands} command writes came from /effort_controller/commands "
                                     f"messages the bag does not hold (the logger lost them): their recorded "
                                     f"{APPLIED_EFFORT_TOPIC} taken as the input")
        if session.answered_before_capture:
            self.report.notes.append(f"{session.answered_before_capture} replies at the start of the capture answered "
                                     "requests made before it (taken as the driver took them: late replies)")
        self.report.port_mismatches = len(self.session.port.mismatches)
        self.report.decoder_totals = {k: int(self.session.client.stats[k]) for k in DECODER_KEYS}
        return snapshots

    def _poll(self, step: Step) -> None:
        now = _cycle_now(step.t / 1e9, self.last_command_now, self.command_timeout, step.safe_follows, self.report)
        client = self.session.client
        # Which device is asked for its temperature depends on how long the driver had been running before the
        # capture began: an input taken from the recording, like the commands.
        health = None if step.health_device is None else client.joint_name(step.health_device)
        result = self.session.loop.cycle(now, health=health)
        states = self.recording.states
        compare_state(self.report, self.polls, result.state, self.state_of_poll.get(self.polls), step.t,
                      states[0].t if states else None,
                      states[-1].t if states else 0,  # a state of the last poll(s) may be published after the logger
                      self.recording.prefix_missing, self.session.seen, self.recording.rel)
        self.polls += 1
        self.report.polls += 1

    def _drain(self, step: Step) -> None:
        """A cycle in which the recorded client drained (no request written; see driver_schedule.add_drain_cycles):
        the client is put in the state its wall-clock decisions had it in — draining, and at the last cycle of the
        run the line quiet for long enough (the owed requests are given up)."""
        sync = self.session.client._sync  # the clock-driven decision, as recorded
        sync.phase = "draining"
        sync.heard_at = -math.inf if step.resync else math.inf
        now = _cycle_now(step.t / 1e9, self.last_command_now, self.command_timeout, step.safe_follows, self.report)
        self.session.loop.cycle(now, health=None)

    def _startup(self, step: Step) -> None:
        """A write of the driver's start-up, made as driver_node makes it (on_configure, on_activate)."""
        session = self.session
        if step.kind == "info":
            # the recorded driver waited up to 0.5 s for the replies; in lockstep everything due has been released
            session.client.info(timeout=session.reply_timeout)
        elif step.kind == "hold":  # activate: VELOCITY 0 until the first effort command
            session.client.hold_position(session.loop.names)
        elif step.kind == "safe_action":  # the capture began between a poll's request and its safe action
            session.loop.take_safe_action()
        elif session.jaws is not None:  # limits: activate, with the jaws reported
            session.loop.limit_gripper_current(session.jaws)

    def _command(self, c: int, step: Step) -> None:
        now = step.t / 1e9
        applied_msg = self.applied_of.get(c)
        torques, source = self._command_input(c, step, applied_msg, now)
        if torques is None:
            self.report.differences.append(Difference("schedule", step.tx_index, self.recording.rel(step.t),
                                                      "command", "a recorded command for this write", "none recorded"))
            return
        self.report.command_sources[source] = self.report.command_sources.get(source, 0) + 1
        self.report.commands += 1
        applied = self.session.loop.apply_command(torques, now)
        self.last_command_now = now
        if applied_msg is not None:
            compare_applied(self.report, c, applied_msg, applied, self.session.controlled, self.recording.rel)

    def _lost_command(self, torques: list[float], recorded: list[float]) -> bool:
        """The recorded applied torques come from none of the recorded commands but from a command the logger lost:
        ``torques`` do not give them, and they give themselves (as a command the driver applied does: a torque
        that went through the float32 current on the wire comes back through it unchanged)."""
        joints = self.session.controlled
        if len(torques) != len(joints) or len(recorded) != len(joints):
            return False

        def gives(command: list[float]) -> bool:
            return all(abs(j.applied_torque(t) - r) <= APPLIED_ATOL for j, t, r in zip(joints, command, recorded,
                                                                                     strict=True))

        return not gives(torques) and gives(recorded)

    def _command_input(self, c: int, step: Step, applied_msg: RecordedMessage | None,
                       now: float) -> tuple[list[float] | None, str]:
        """The torques the driver got for command write ``c`` and the topic they are taken from.

        The valid commands published since the previous command write. Immediate mode has one per write. In
        command_sync "cycle" a newer command replaces a pending one, but one published just before the cycle may
        reach the driver only after it (one executor thread): of several candidates, the one the recorded applied
        effort shows (nearest), else the newest; the candidates newer than the one applied reached the driver after
        this write and stay pending for the next. Without a recorded command, the recorded applied effort.
        """
        commands = self.recording.commands
        prev_t = self.command_steps[c - 1].t if c > 0 else -1
        candidates, self.carried = self.carried, []
        while self.next_command < len(commands) and commands[self.next_command].t < step.t:
            msg = commands[self.next_command]
            self.next_command += 1
            if msg.t <= prev_t:
                continue  # published before the previous command write: the driver did not get it in time
            values = floats(msg.value.data)
            try:
                if len(values) != len(self.session.controlled) or not all(math.isfinite(v) for v in values):
                    self.session.loop.apply_command(values, now)  # rejected, as the driver did: raises, writes nothing
            except CommandRejectedError:
                continue
            candidates.append(values)
        if candidates:
            torques = candidates[-1]
            if len(candidates) > 1 and applied_msg is not None:
                recorded = floats(applied_msg.value.data)
                chosen = min(range(len(candidates)), key=lambda i: (max(  # ties: the newest, as the driver
                    abs(a - b) for a, b in zip(candidates[i], recorded, strict=False)), -i))
                torques, self.carried = candidates[chosen], candidates[chosen + 1:]
            if applied_msg is not None and self._lost_command(torques, floats(applied_msg.value.data)):
                self.carried = []  # the lost command replaced them all (a newer command replaces a pending one)
                self.lost_commands += 1
                return floats(applied_msg.value.data), APPLIED_EFFORT_TOPIC
            return torques, EFFORT_COMMANDS_TOPIC
        if applied_msg is not None:
            return floats(applied_msg.value.data), APPLIED_EFFORT_TOPIC
        return None, ""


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
