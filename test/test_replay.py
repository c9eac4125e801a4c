"""Tier 4: the recorded bags of test/data/ replayed through the real driver and controller code.

The driver runs (SerialLink + ArmClient + DriverLoop) against the bag's serial capture through the ``replay://``
port in lockstep and must decode every reply as recorded and write exactly the recorded bytes; the NNMPC, fed the
recorded memory and inputs, must find every recorded plan at its recorded cost, within its bounds, no worse than its
warm start, and give the recorded command and memory (checked the same way on any machine; the exact re-solve is
test_demo.py's, on a bag recorded in the same run). The mutation checks show that these tests can fail: a decoder
that changes one value, a torque conversion that changes the bytes, a changed cost weight, a slightly different
model, an edited memory record, one edited joint state in a copy of a bag.

Bags: ``tools/make_test_bags.sh`` (see test/data/README.md).
"""

from __future__ import annotations

import json
import re
import shutil
import struct
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore

import reach_nnmpc.driver.decoder as decoder_module
from reach_nnmpc.arm import JointSpec
from reach_nnmpc.driver.info_queries import INFO_PACKETS
from reach_nnmpc.driver.protocol import Packet, PacketID, encode_float_packet, encode_packet
from reach_nnmpc.interfaces import CONFIG_TOPIC, STATUS_TOPIC
from reach_nnmpc.model.fast import FastMLP
from reach_nnmpc.model.modelfile import load_model, save_model
from reach_nnmpc.recording.reader import BagReader
from reach_nnmpc.recording.writer import BagWriter
from reach_nnmpc.replay.controller import COMMAND_ATOL, COST_RTOL, NotReplayableError, replay_controller
from reach_nnmpc.replay.driver import replay_driver
from reach_nnmpc.replay.recorded_solves import read_run
from reach_nnmpc.replay.report import DriverReplayReport

DATA = Path(__file__).resolve().parent / "data"
BAGS = ("unloaded", "wrench", "faults")
ROOT = DATA.parent.parent
TS = get_typestore(Stores.ROS2_JAZZY)

pytestmark = pytest.mark.skipif(not all((DATA / b / "metadata.yaml").is_file() for b in BAGS),
                                reason="test/data bags missing: run tools/make_test_bags.sh")

_driver_reports: dict[str, DriverReplayReport] = {}


def driver_report(name: str) -> DriverReplayReport:
    """The unmodified replay of a bag (computed once per session: it is deterministic)."""
    if name not in _driver_reports:
        _driver_reports[name] = replay_driver(DATA / name)
    return _driver_reports[name]


# --- the bags ------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", BAGS)
def test_bag_is_small_and_complete(name: str) -> None:
    bag = DATA / name
    assert sum(p.stat().st_size for p in bag.iterdir()) <= 2_000_000
    counts = BagReader(bag).message_counts
    for topic in ("/driver_node/serial/rx", "/driver_node/serial/tx", "/joint_states",
                  "/driver_node/applied_effort", "/effort_controller/commands", "/nnmpc_node/status",
                  "/nnmpc_node/predicted", "/nnmpc_node/config"):
        assert counts.get(topic, 0) > 0, topic
    assert counts["/joint_states"] >= 60  # a few seconds at 20 Hz


# --- driver --------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", BAGS)
def test_driver_decodes_and_writes_exactly_as_recorded(name: str) -> None:
    report = driver_report(name)
    assert report.ok, report.format()
    assert report.writes_made == report.writes_recorded > 150
    assert report.port_mismatches == 0  # the replay port's own comparison agrees
    assert report.states_recorded - 2 <= report.states_compared >= 60  # a state before the first write: skipped
    assert report.max_state_diff == 0.0  # bit-identical, not merely within float32 rounding
    assert report.values_unverifiable <= 5  # only values whose reply came before the capture began
    assert report.commands >= 30 and report.applied_compared == report.commands  # faults: stale states refuse some
    assert report.diagnostics_compared >= 3


def test_faults_bag_has_the_recorded_error_counts() -> None:
    report = driver_report("faults")
    assert report.ok, report.format()
    recorded, replayed = report.recorded_decoder_totals, report.replayed_decoder_totals
    assert recorded == replayed
    assert recorded["crc_errors"] > 10 and recorded["resyncs"] > 10 and recorded["framing_errors"] > 0
    # The clean bag is clean between its first and last driver diagnostics. (Its whole capture may begin with one
    # partial frame: the logger starts recording ~serial/rx while bytes are flowing, i.e. mid-frame.)
    clean = driver_report("unloaded")
    assert clean.recorded_decoder_totals == clean.replayed_decoder_totals
    window = clean.replayed_decoder_totals
    assert window["crc_errors"] == window["framing_errors"] == window["resyncs"] == 0
    assert clean.decoder_totals["crc_errors"] == 0 and clean.decoder_totals["framing_errors"] <= 1


def _perturb_one_position(monkeypatch: pytest.MonkeyPatch, device: int, occurrence: int, delta: float) -> None:
    """Mutation: the decoder returns the ``occurrence``-th POSITION of ``device`` off by ``delta`` (float32)."""
    real = decoder_module.decode_frame
    seen = [0]

    def mutated(frame: bytes) -> Packet:
        packet = real(frame)
        if packet.device_id == device and packet.packet_id == PacketID.POSITION:
            seen[0] += 1
            if seen[0] == occurrence:
                value = struct.unpack("<f", packet.data[:4])[0] + delta
                return Packet(packet.device_id, packet.packet_id, struct.pack("<f", value) + packet.data[4:])
        return packet

    # decoder.py binds decode_frame at import: patch the name the StreamDecoder calls
    monkeypatch.setattr(decoder_module, "decode_frame", mutated)


def test_mutation_changed_decoder_is_reported(monkeypatch: pytest.MonkeyPatch) -> None:
    _perturb_one_position(monkeypatch, device=0x03, occurrence=60, delta=1e-3)
    report = replay_driver(DATA / "unloaded")
    print(report.format())
    assert not report.ok
    states = [d for d in report.differences if d.kind == "state"]
    assert states and all(d.field == "position[axis_c]" for d in states)
    assert abs(states[0].got - states[0].expected) == pytest.approx(1e-3, rel=1e-3)
    # the perturbed reply is the 60th of that device: one state, one value (its cache is overwritten next cycle)
    assert len(states) == 1


def test_mutation_changed_torque_conversion_is_reported(monkeypatch: pytest.MonkeyPatch) -> None:
    real = JointSpec.torque_to_current_ma

    def mutated(self: JointSpec, torque_nm: float) -> float:
        return real(self, torque_nm) * 1.001

    monkeypatch.setattr(JointSpec, "torque_to_current_ma", mutated)
    report = replay_driver(DATA / "wrench")
    kinds = {d.kind for d in report.differences}
    assert "write" in kinds and "applied" in kinds, report.format()
    writes = [d for d in report.differences if d.kind == "write"]
    assert 0.9 * report.commands <= len(writes) <= report.commands  # command writes differ, no poll does


# --- controller ----------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", BAGS)
def test_every_recorded_solve_checks_out_on_any_machine(name: str) -> None:
    """The portable check: each recorded plan's cost recomputed from the recorded memory and inputs, the solver's
    part (bounds, constraints, no worse than its warm start), the command and the memory each solve leaves."""
    report = replay_controller(DATA / name)
    assert report.ok, report.format()
    assert report.mode == "checked" and report.solves_compared == report.solves_recorded >= 30
    assert report.warm_starts_compared >= report.solves_compared // 2
    assert report.max_cost_rel_diff <= COST_RTOL and report.max_command_diff <= COMMAND_ATOL


def test_the_replay_uses_the_recorded_configuration(tmp_path: Path) -> None:
    """Change one recorded weight in ~/config (as if the bag had been recorded with another tuning): the recorded
    plans no longer cost what the recording says, so the replay reads the bag's configuration, not today's."""
    def edit(topic: str, index: int, data: bytes) -> bytes:
        if topic != CONFIG_TOPIC:
            return data
        msg: Any = TS.deserialize_cdr(data, "std_msgs/msg/String")
        recorded = json.loads(msg.data)
        recorded["config"]["q2"] = [1.01 * v for v in recorded["config"]["q2"]]
        msg.data = json.dumps(recorded)
        return bytes(TS.serialize_cdr(msg, "std_msgs/msg/String"))

    _copy_bag(DATA / "wrench", tmp_path / "retuned", edit)
    report = replay_controller(tmp_path / "retuned", DATA / "recorded_model.npz")
    assert not report.ok and report.kinds().get("cost", 0) > 0.5 * report.solves_compared, report.format(3)
    unchanged = replay_controller(DATA / "wrench")
    assert unchanged.ok, unchanged.format()


def test_mutation_changed_cost_weight_fails() -> None:
    recorded = read_run(DATA / "wrench").config
    q1 = list(recorded["q1"])
    q1[1] *= 1.01  # one joint's position weight, 1 %
    report = replay_controller(DATA / "wrench", config_overrides={"q1": tuple(q1)})
    assert not report.ok and report.kinds().get("cost", 0) > 0.5 * report.solves_compared, report.format(3)
    assert report.max_cost_rel_diff > 100 * COST_RTOL  # far beyond the tolerance, not at its edge


def test_mutation_changed_model_fails_on_its_numbers_too(tmp_path: Path) -> None:
    fast = load_model(DATA / "recorded_model.npz").fast
    weights = [np.array(w) for w in fast.weights]
    weights[-1] = weights[-1] * 1.01  # a 1 % different output layer
    changed = FastMLP(weights, fast.biases, fast.input_mean, fast.input_std, fast.output_scale, fast.output_offset,
                      fast.joint_names, fast.dt, fast.activation)
    model = save_model(tmp_path / "changed.npz", changed)
    report = replay_controller(DATA / "wrench", model)
    kinds = report.kinds()
    assert not report.ok and kinds.get("model") == 1, report.format(3)  # the recorded sha256 differs
    assert kinds.get("cost", 0) > 0.5 * report.solves_compared, report.format(3)  # and so do the costs


def test_mutation_changed_memory_record_fails(tmp_path: Path) -> None:
    """Edit the integral in one solve's recorded memory: the previous solve no longer leaves that memory, and the
    edited solve's plan no longer costs what was recorded."""
    from diagnostic_msgs.msg import DiagnosticStatus
    from rclpy.serialization import deserialize_message, serialize_message

    def edit(topic: str, index: int, data: bytes) -> bytes:
        if topic != STATUS_TOPIC or index != 20:
            return data
        status = deserialize_message(data, DiagnosticStatus)
        for kv in status.values:
            if kv.key == "memory":
                memory = json.loads(kv.value)
                memory["integral"][1] += 0.01
                kv.value = json.dumps(memory)
        return serialize_message(status)

    _copy_bag(DATA / "wrench", tmp_path / "edited", edit)
    report = replay_controller(tmp_path / "edited", DATA / "recorded_model.npz")
    memory = [d for d in report.differences if d.kind == "memory"]
    assert not report.ok and memory and memory[0].field == "integral", report.format(5)


def test_a_bag_without_the_recorded_configuration_is_refused_clearly(tmp_path: Path) -> None:
    reader = BagReader(DATA / "unloaded")
    with BagWriter(tmp_path / "old") as writer:
        for topic, msgtype in reader.topics.items():
            if topic != CONFIG_TOPIC:
                writer.add_topic(topic, msgtype, reader.qos_profiles.get(topic, ""))
        for msg in reader.messages():
            if msg.topic != CONFIG_TOPIC:
                writer.write(msg.topic, msg.data, msg.log_time_ns, msg.publish_time_ns)
    with pytest.raises(NotReplayableError, match="configuration is not recorded"):
        replay_controller(tmp_path / "old", DATA / "recorded_model.npz")


def test_a_missing_model_file_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="model file"):
        replay_controller(DATA / "wrench", tmp_path / "nowhere.npz")


# --- the command ---------------------------------------------------------------------------------------------------


def _copy_bag(src: Path, dst: Path, edit: Callable[[str, int, bytes], bytes]) -> None:
    """Rewrite every message of ``src`` into a new bag with BagWriter; ``edit(topic, index, cdr)`` may change one."""
    reader = BagReader(src)
    index: dict[str, int] = {}
    with BagWriter(dst) as writer:
        for topic, msgtype in reader.topics.items():
            writer.add_topic(topic, msgtype, reader.qos_profiles.get(topic, ""))
        for msg in reader.messages():
            i = index[msg.topic] = index.get(msg.topic, -1) + 1
            writer.write(msg.topic, edit(msg.topic, i, msg.data), msg.log_time_ns, msg.publish_time_ns)
    shutil.copy(src / "run.json", dst / "run.json")


def _replay_cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "reach_nnmpc.cli", "replay", *args], capture_output=True, text=True,
                          cwd=ROOT, timeout=120)


def test_replay_check_exits_0_on_a_good_bag_and_1_on_a_tampered_copy(tmp_path: Path) -> None:
    good = _replay_cli(str(DATA / "unloaded"), "--check", "--controller")
    assert good.returncode == 0, good.stdout + good.stderr
    assert "driver replay of" in good.stdout and ": OK" in good.stdout
    assert "controller replay of" in good.stdout and "(checked" in good.stdout

    def edit(topic: str, index: int, data: bytes) -> bytes:
        if topic != "/joint_states" or index != 40:
            return data
        msg: Any = TS.deserialize_cdr(data, "sensor_msgs/msg/JointState")
        msg.velocity = msg.velocity.copy()
        msg.velocity[1] += 0.5
        return bytes(TS.serialize_cdr(msg, "sensor_msgs/msg/JointState"))

    tampered = tmp_path / "tampered"
    _copy_bag(DATA / "unloaded", tampered, edit)
    bad = _replay_cli(str(tampered), "--check")
    assert bad.returncode == 1, bad.stdout + bad.stderr
    assert "state #40" in bad.stdout and "velocity[axis_d]" in bad.stdout
    assert "differs from its recording" in bad.stderr

    unchanged = tmp_path / "unchanged"  # the copy itself is faithful: only the edit makes it fail
    _copy_bag(DATA / "unloaded", unchanged, lambda topic, index, data: data)
    assert _replay_cli(str(unchanged), "--check", "--json").returncode == 0


def test_a_truncated_bag_says_so_and_fails_the_check_unless_allowed(tmp_path: Path,
                                                                    capsys: pytest.CaptureFixture[str]) -> None:
    """A bag cut at 100 kB (a copy interrupted, a disk that filled): the replay checks what is left, says how much
    that is, and --check does not pass it as a whole bag."""
    from reach_nnmpc.cli import main

    source = Path(__file__).parent / "data" / "unloaded"
    cut = tmp_path / "unloaded"
    shutil.copytree(source, cut)
    [mcap_file] = cut.glob("*.mcap")
    mcap_file.write_bytes(mcap_file.read_bytes()[:100_000])
    listed = BagReader(source).message_counts["/joint_states"]
    assert main(["replay", str(cut), "--check"]) == 1
    captured = capsys.readouterr()
    kept = len(list(BagReader(cut).messages(["/joint_states"])))
    assert 0 < kept < listed
    # the states it compared: those it holds, less the last period's (their capture may be lost with the tail)
    match = re.search(rf"truncated: (\d+) states of {listed}", captured.out)
    assert match is not None, captured.out
    assert kept - 3 <= int(match.group(1)) <= kept
    assert "truncated" in captured.err
    assert main(["replay", str(cut), "--check", "--allow-truncated"]) == 0
    capsys.readouterr()
    assert main(["replay", str(source), "--check"]) == 0  # the whole bag: no such line
    assert "truncated" not in capsys.readouterr().out


# --- the driver's start-up -----------------------------------------------------------------------------------------


def _uint8_array(data: bytes) -> bytes:
    msg = TS.types["std_msgs/msg/UInt8MultiArray"](
        layout=TS.types["std_msgs/msg/MultiArrayLayout"](dim=[], data_offset=0),
        data=np.frombuffer(data, dtype=np.uint8).copy())
    return bytes(TS.serialize_cdr(msg, "std_msgs/msg/UInt8MultiArray"))


def _with_startup_writes(src: Path, dst: Path, writes: list[bytes]) -> None:
    """A copy of ``src`` whose serial capture begins with ``writes`` (1 ms apart, just before its first write)."""
    reader = BagReader(src)
    first_tx = min(m.publish_time_ns for m in reader.messages(["/driver_node/serial/tx"]))
    with BagWriter(dst) as writer:
        for topic, msgtype in reader.topics.items():
            writer.add_topic(topic, msgtype, reader.qos_profiles.get(topic, ""))
        for k, data in enumerate(writes):
            t = first_tx - (len(writes) - k) * 1_000_000
            writer.write("/driver_node/serial/tx", _uint8_array(data), t, t)
        for msg in reader.messages():
            writer.write(msg.topic, msg.data, msg.log_time_ns, msg.publish_time_ns)
    shutil.copy(src / "run.json", dst / "run.json")


JAWS_CURRENT_LIMITS = bytes.fromhex("01 01 03 c8 42 01 07 c8 c2 12 01 0c 9f 00")
"""What driver_node's activation sends the jaws (device 1): CURRENT_LIMITS [+400, -400] mA."""


def _startup_writes(controlled_devices: list[int]) -> list[bytes]:
    """driver_node's start-up: configure's info request to every device, activate's VELOCITY 0 hold of the
    controlled joints, the jaws' current limits."""
    info = b"".join(encode_packet(d, PacketID.REQUEST, INFO_PACKETS) for d in [*controlled_devices, 0x01])
    hold = b"".join(encode_float_packet(d, PacketID.VELOCITY, 0.0) for d in controlled_devices)
    return [info, hold, JAWS_CURRENT_LIMITS]


@pytest.mark.parametrize("first", [0, 1, 2], ids=["from_configure", "from_activate", "from_the_jaws_limits"])
def test_a_capture_that_begins_in_the_start_up_replays_exactly(tmp_path: Path, first: int) -> None:
    """A capture that begins before (or during) driver_node's start-up: the replayed driver makes the start-up writes
    the recording shows, then everything else exactly as recorded."""
    base = driver_report("wrench")
    assert base.ok
    controlled = [0x05, 0x04, 0x03, 0x02]  # axis_e .. axis_b, the order of driver_node's `joints`
    bag = tmp_path / "startup"
    _with_startup_writes(DATA / "wrench", bag, _startup_writes(controlled)[first:])
    report = replay_driver(bag)
    print(report.format())
    assert report.ok
    assert report.writes_made == report.writes_recorded == base.writes_recorded + 3 - first
    assert (report.polls, report.states_compared, report.applied_compared) == (
        base.polls, base.states_compared, base.applied_compared)
    assert not any("not reproduced" in n for n in report.notes)


def test_a_start_up_write_the_driver_does_not_make_is_skipped_and_said(tmp_path: Path) -> None:
    """A write before the first cycle that driver_node's start-up never makes (a HEARTBEAT_FREQUENCY): the replay
    starts after it (the jaws' limits that follow are made), and the report says so."""
    unknown = encode_packet(0x05, PacketID.HEARTBEAT_FREQUENCY, (0,))
    bag = tmp_path / "startup"
    _with_startup_writes(DATA / "wrench", bag, [unknown, JAWS_CURRENT_LIMITS])
    report = replay_driver(bag)
    print(report.format())
    assert report.ok
    assert any("cannot be reproduced" in n and "starts at write #1" in n for n in report.notes)


def test_cycles_that_wrote_no_request_are_placed_from_the_diagnostics() -> None:
    """A client that drains (late replies) polls without writing a request: those cycles are only in the driver's
    /diagnostics. One in the cycle of a command write that no poll write follows, one in a gap of the polls; each the
    last of its run (the owed requests are given up)."""
    from reach_nnmpc.replay.driver_schedule import DriverRecording, Step, add_drain_cycles

    ms = 1_000_000
    polls = [Step("poll", i, t * ms) for i, t in enumerate([0, 50, 100, 200, 250, 300, 350])]  # 150 missing
    command = Step("command", 7, 400 * ms)  # a command write, no poll after it: its cycle drained
    steps = [*polls, command, Step("poll", 8, 450 * ms)]
    diags = [(-ms, {"cycles": "0", "command_sync": "cycle"}), (500 * ms, {"cycles": "10", "command_sync": "cycle"})]
    recording = DriverRecording([], [], [], [], [], [], diags, 0, prefix_missing=True)
    report = DriverReplayReport("synthetic")
    merged = add_drain_cycles(recording, steps, report, 0.05)
    drains = [s for s in merged if s.kind == "drain"]
    assert [s.t // ms for s in drains] == [150, 400] and all(s.resync for s in drains)
    assert [s.kind for s in merged].index("drain") == 3 and merged[-2].kind == "drain"  # after the command write
    assert not report.differences and any("2 cycles wrote no request" in n for n in report.notes)


def test_a_command_the_bag_does_not_hold_is_taken_from_the_applied_effort(tmp_path: Path) -> None:
    """A command write whose /effort_controller/commands message the logger lost (here: replaced by another) is
    replayed from the /driver_node/applied_effort it produced, and the report says so; the writes stay exact."""

    def edit(topic: str, index: int, data: bytes) -> bytes:
        if topic != "/effort_controller/commands" or index != 20:
            return data
        msg: Any = TS.deserialize_cdr(data, "std_msgs/msg/Float64MultiArray")
        msg.data = msg.data * 0.5 + 0.01
        return bytes(TS.serialize_cdr(msg, "std_msgs/msg/Float64MultiArray"))

    bag = tmp_path / "lost_command"
    _copy_bag(DATA / "wrench", bag, edit)
    report = replay_driver(bag)
    print(report.format())
    assert report.ok
    assert any(n.startswith("1 command writes came from") for n in report.notes)
    before = driver_report("wrench").command_sources.get("/driver_node/applied_effort", 0)
    assert report.command_sources["/driver_node/applied_effort"] == before + 1


def test_a_safe_action_after_the_polls_state_is_a_later_cycle_that_wrote_no_request() -> None:
    """The watchdog's safe action is written before the cycle publishes its state: one written after the state of
    the poll before it came from a later cycle, one that drained (no request), and is replayed as that cycle."""
    from reach_nnmpc.replay.driver_schedule import DriverRecording, schedule
    from reach_nnmpc.replay.recorded import RecordedMessage

    ms = 1_000_000
    poll = b"".join(encode_packet(d, PacketID.REQUEST, (PacketID.POSITION, PacketID.VELOCITY, PacketID.CURRENT))
                    for d in (5, 4, 3, 2, 1))
    hold = b"".join(encode_float_packet(d, PacketID.VELOCITY, 0.0) for d in (5, 4, 3, 2))
    tx = [RecordedMessage("tx", t * ms, k, None) for k, t in enumerate((0, 30, 100, 300))]
    # the first poll's state comes after its safe action; the second's before the next safe action
    states = [RecordedMessage("js", t * ms, k, None) for k, t in enumerate((40, 140))]
    recording = DriverRecording([], tx, [poll, hold, poll, hold], states, [], [], [], 0)
    report = DriverReplayReport("synthetic")
    steps = schedule(recording, report)
    assert [(s.kind, s.safe_follows) for s in steps] == [("poll", True), ("poll", False), ("drain", True)]
    assert not report.differences


def test_a_recording_made_before_the_damping_estimate_replays_with_it_off() -> None:
    """The committed bags predate ``disturbance_damping_*``: their config lacks the keys, and the replay must run
    the controller they ran (β off), not today's defaults (β on), or the memory's 8 × 8 covariance would not fit."""
    from reach_nnmpc.mpc.config import MPCConfig
    from reach_nnmpc.replay.recorded_solves import OFF_WHEN_MISSING, config_fields, mpc_config_fields

    recorded = {k: v for k, v in MPCConfig().__dict__.items() if k not in OFF_WHEN_MISSING}
    kwargs, notes = config_fields(json.loads(json.dumps(recorded)), mpc_config_fields())
    assert all(kwargs[name] == (0.0,) * 4 for name in OFF_WHEN_MISSING)
    assert any("added after the recording" in note for note in notes)
    assert any(MPCConfig().disturbance_damping_limit) and not any(MPCConfig(**kwargs).disturbance_damping_limit)


def test_a_recording_without_the_command_mode_replays_in_the_mode_it_ran() -> None:
    """Recordings made while the cycle mode was the default may lack ``delay_fraction`` (or ``delay_steps``): they
    replay with the values they ran with (1 and 0.0), not with today's same-cycle defaults, which would also be an
    invalid pairing with a recorded ``delay_steps`` 1."""
    from reach_nnmpc.mpc.config import MPCConfig
    from reach_nnmpc.replay.recorded_solves import AS_RECORDED_WHEN_MISSING, config_fields, mpc_config_fields

    assert (MPCConfig().delay_steps, MPCConfig().delay_fraction) != (1, 0.0)  # the defaults did change
    for lacking in (("delay_fraction",), ("delay_steps", "delay_fraction")):
        recorded = {k: v for k, v in MPCConfig().__dict__.items() if k not in lacking}
        if "delay_steps" not in lacking:
            recorded["delay_steps"] = 1  # what it ran with
        kwargs, notes = config_fields(json.loads(json.dumps(recorded)), mpc_config_fields())
        config = MPCConfig(**kwargs)
        assert (config.delay_steps, config.delay_fraction) == (1, 0.0)
        assert all(name in AS_RECORDED_WHEN_MISSING for name in lacking)
        assert any("as they were when it ran" in note for note in notes)
