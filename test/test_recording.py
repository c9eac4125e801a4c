"""recording/: schema text, BagWriter and BagReader, checked against independent readers (rosbags, mcap)."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from mcap.writer import Writer as McapWriter
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from reach_nnmpc.recording.reader import BagReader, BagReadError
from reach_nnmpc.recording.schemas import SchemaNotFoundError, get_schema, type_hash
from reach_nnmpc.recording.writer import BagWriteError, BagWriter, qos_profiles_yaml

TS = get_typestore(Stores.ROS2_JAZZY)
TYPES = (
    "sensor_msgs/msg/JointState",
    "std_msgs/msg/Float64MultiArray",
    "diagnostic_msgs/msg/DiagnosticArray",
    "std_msgs/msg/UInt8MultiArray",
)
T0 = 1_700_000_000_000_000_000
RELIABLE = qos_profiles_yaml([{"depth": 10}])
BEST_EFFORT = qos_profiles_yaml([{"depth": 5, "reliability": "best_effort"}])


def _t(cls: str) -> Any:
    return TS.types[cls]


def joint_state(i: int) -> bytes:
    header = _t("std_msgs/msg/Header")(_t("builtin_interfaces/msg/Time")(i, 1000 * i), "base")
    msg = _t("sensor_msgs/msg/JointState")(
        header, ["axis_e", "axis_d", "axis_c", "axis_b", "axis_a"],
        np.arange(5, dtype=np.float64) + i, np.zeros(5), np.full(5, 0.5),
    )
    return bytes(TS.serialize_cdr(msg, "sensor_msgs/msg/JointState"))


def command(i: int) -> bytes:
    layout = _t("std_msgs/msg/MultiArrayLayout")([], 0)
    msg = _t("std_msgs/msg/Float64MultiArray")(layout, np.array([0.1 * i, -0.1, 0.2, 0.0]))
    return bytes(TS.serialize_cdr(msg, "std_msgs/msg/Float64MultiArray"))


def diagnostics(i: int) -> bytes:
    kv = _t("diagnostic_msgs/msg/KeyValue")("count", str(i))
    status = _t("diagnostic_msgs/msg/DiagnosticStatus")(0, "driver_node: link", "ok", "alpha5", [kv])
    header = _t("std_msgs/msg/Header")(_t("builtin_interfaces/msg/Time")(i, 0), "")
    msg = _t("diagnostic_msgs/msg/DiagnosticArray")(header, [status])
    return bytes(TS.serialize_cdr(msg, "diagnostic_msgs/msg/DiagnosticArray"))


def serial_bytes(data: bytes) -> bytes:
    msg = _t("std_msgs/msg/UInt8MultiArray")(_t("std_msgs/msg/MultiArrayLayout")([], 0), np.frombuffer(data, np.uint8))
    return bytes(TS.serialize_cdr(msg, "std_msgs/msg/UInt8MultiArray"))


def write_stack_bag(directory: Path, seconds: float = 2.0, **options: Any) -> dict[str, int]:
    """The stack's traffic: 20 Hz states and commands, 1 Hz diagnostics, 40 Hz serial rx; returns the counts."""
    counts = {"/joint_states": 0, "/effort_controller/commands": 0, "/diagnostics": 0, "/driver_node/serial/rx": 0}
    with BagWriter(directory, **options) as bag:
        bag.add_topic("/joint_states", "sensor_msgs/msg/JointState", RELIABLE)
        bag.add_topic("/effort_controller/commands", "std_msgs/msg/Float64MultiArray", RELIABLE)
        bag.add_topic("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", BEST_EFFORT)
        bag.add_topic("/driver_node/serial/rx", "std_msgs/msg/UInt8MultiArray")
        for k in range(int(seconds * 40)):
            t = T0 + k * 25_000_000
            bag.write("/driver_node/serial/rx", serial_bytes(bytes([k % 256]) * 30), t, t - 1000)
            counts["/driver_node/serial/rx"] += 1
            if k % 2 == 0:
                bag.write("/joint_states", joint_state(k), t + 1_000_000)
                bag.write("/effort_controller/commands", command(k), t + 3_000_000)
                counts["/joint_states"] += 1
                counts["/effort_controller/commands"] += 1
            if k % 40 == 0:
                bag.write("/diagnostics", diagnostics(k), t + 2_000_000)
                counts["/diagnostics"] += 1
        assert bag.message_counts == counts
        assert bag.message_count == sum(counts.values())
        assert bag.byte_counts["/joint_states"] == counts["/joint_states"] * len(joint_state(0))
    return counts


# ---- schemas ------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("msgtype", TYPES)
def test_schema_text_and_hash_equal_rosbags(msgtype: str) -> None:
    schema = get_schema(msgtype)
    text, _ = TS.generate_msgdef(msgtype, ros_version=2)
    assert schema.text == text
    assert schema.encoding == "ros2msg"
    assert schema.name == msgtype
    assert schema.type_hash == TS.hash_rihs01(msgtype)


def test_schema_accepts_short_names_and_rejects_unknown_types() -> None:
    assert get_schema("sensor_msgs/JointState") == get_schema("sensor_msgs/msg/JointState")
    assert type_hash("sensor_msgs/msg/JointState").startswith("RIHS01_a13ee3a3")
    with pytest.raises(SchemaNotFoundError, match="no_such_pkg/msg/Nope"):
        get_schema("no_such_pkg/msg/Nope")


def test_computed_hash_equals_installed_type_descriptions() -> None:
    from reach_nnmpc.recording import schemas

    for msgtype in (*TYPES, "std_msgs/msg/Char", "trajectory_msgs/msg/JointTrajectory"):
        assert schemas._computed_hash(msgtype) == type_hash(msgtype), msgtype


# ---- writer → independent readers ----------------------------------------------------------------------------


def test_bag_opens_with_rosbags_anyreader(tmp_path: Path) -> None:
    bag = tmp_path / "run"
    counts = write_stack_bag(bag)
    seen: dict[str, int] = dict.fromkeys(counts, 0)
    last = -1
    with AnyReader([bag], default_typestore=TS) as reader:
        for connection in reader.connections:
            assert connection.ext.serialization_format == "cdr"
            assert connection.digest == TS.hash_rihs01(connection.msgtype)
        by_topic = {c.topic: c for c in reader.connections}
        assert by_topic["/diagnostics"].ext.offered_qos_profiles[0].reliability.name == "BEST_EFFORT"
        assert by_topic["/joint_states"].ext.offered_qos_profiles[0].depth == 10
        for connection, log_time, raw in reader.messages():
            msg = reader.deserialize(raw, connection.msgtype)
            assert log_time >= last
            last = log_time
            seen[connection.topic] += 1
            if connection.topic == "/joint_states":
                assert msg.name[0] == "axis_e"
                assert msg.effort[0] == 0.5
    assert seen == counts


def test_bag_opens_with_mcap_reader(tmp_path: Path) -> None:
    bag = tmp_path / "run"
    counts = write_stack_bag(bag)
    [path] = sorted(bag.glob("*.mcap"))
    assert path.name == "run_0.mcap"
    with path.open("rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        assert summary.statistics.message_count == sum(counts.values())
        assert {c.topic: summary.statistics.channel_message_counts[c.id] for c in summary.channels.values()} == counts
        assert summary.chunk_indexes and all(c.compression == "zstd" for c in summary.chunk_indexes)
        for schema in summary.schemas.values():
            assert schema.encoding == "ros2msg"
            assert schema.data.decode() == TS.generate_msgdef(schema.name, ros_version=2)[0]
        for channel in summary.channels.values():
            assert channel.message_encoding == "cdr"
            assert channel.metadata["topic_type_hash"].startswith("RIHS01_")
            assert isinstance(yaml.safe_load(channel.metadata["offered_qos_profiles"]), list)
        [record] = [m for m in reader.iter_metadata() if m.name == "rosbag2"]
        assert yaml.safe_load(record.metadata["serialized_metadata"])["message_count"] == sum(counts.values())
        n, last = 0, -1
        for _, channel, message, decoded in reader.iter_decoded_messages():
            assert message.log_time >= last
            last = message.log_time
            n += 1
            if channel.topic == "/effort_controller/commands":
                assert len(decoded.data) == 4
        assert n == sum(counts.values())


def test_metadata_yaml_is_rosbag2_version_9(tmp_path: Path) -> None:
    bag = tmp_path / "run"
    counts = write_stack_bag(bag)
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["version"] == 9
    assert info["storage_identifier"] == "mcap"
    assert info["relative_file_paths"] == ["run_0.mcap"]
    assert info["message_count"] == sum(counts.values())
    assert info["files"][0]["path"] == "run_0.mcap"
    assert info["files"][0]["message_count"] == sum(counts.values())
    assert info["starting_time"]["nanoseconds_since_epoch"] == T0
    assert info["duration"]["nanoseconds"] > 0
    topics = {t["topic_metadata"]["name"]: t for t in info["topics_with_message_count"]}
    assert {name: t["message_count"] for name, t in topics.items()} == counts
    joint = topics["/joint_states"]["topic_metadata"]
    assert joint["type"] == "sensor_msgs/msg/JointState"
    assert joint["serialization_format"] == "cdr"
    assert joint["type_description_hash"] == TS.hash_rihs01("sensor_msgs/msg/JointState")
    assert joint["offered_qos_profiles"][0]["reliability"] == "reliable"


def test_split_by_size_and_duration(tmp_path: Path) -> None:
    counts = write_stack_bag(tmp_path / "size", seconds=10.0, split_bytes=40_000)
    files = sorted((tmp_path / "size").glob("*.mcap"))
    assert len(files) >= 3
    info = yaml.safe_load((tmp_path / "size" / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["relative_file_paths"] == [f"size_{i}.mcap" for i in range(len(files))]
    assert sum(f["message_count"] for f in info["files"]) == sum(counts.values())
    with AnyReader([tmp_path / "size"], default_typestore=TS) as reader:
        assert sum(1 for _ in reader.messages()) == sum(counts.values())
    reader2 = BagReader(tmp_path / "size")
    assert reader2.message_counts == counts
    times = [m.log_time_ns for m in reader2.messages()]
    assert times == sorted(times) and len(times) == sum(counts.values())

    write_stack_bag(tmp_path / "time", seconds=5.0, split_seconds=1.0)
    assert len(list((tmp_path / "time").glob("*.mcap"))) == 5
    assert BagReader(tmp_path / "time").message_counts == counts_for(5.0)


def counts_for(seconds: float) -> dict[str, int]:
    n = int(seconds * 40)
    return {"/joint_states": (n + 1) // 2, "/effort_controller/commands": (n + 1) // 2,
            "/diagnostics": (n + 39) // 40, "/driver_node/serial/rx": n}


def test_writer_api_errors(tmp_path: Path) -> None:
    with BagWriter(tmp_path / "bag") as bag:
        with pytest.raises(KeyError, match="/nope"):
            bag.write("/nope", b"", T0)
        bag.add_topic("/x", "std_msgs/msg/UInt8MultiArray")
        bag.add_topic("/x", "std_msgs/msg/UInt8MultiArray")  # same type again: fine
        with pytest.raises(ValueError, match="already recorded"):
            bag.add_topic("/x", "sensor_msgs/msg/JointState")
    with pytest.raises(ValueError, match="closed"):
        bag.write("/x", serial_bytes(b"1"), T0)
    with pytest.raises(BagWriteError, match="not empty"):
        BagWriter(tmp_path / "bag")  # never overwrite a recording


def test_unwritable_directory_is_a_clear_oserror(tmp_path: Path) -> None:
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    target = blocker / "bag"  # a path under a regular file cannot be created, even by root
    with pytest.raises(BagWriteError) as info:
        BagWriter(target)
    assert isinstance(info.value, OSError)
    assert info.value.filename == str(target)
    assert str(target) in str(info.value)


def test_full_disk_raises_not_silently_stops(tmp_path: Path) -> None:
    """RLIMIT_FSIZE makes writes fail with EFBIG as a full disk fails with ENOSPC: a BagWriteError, every time."""
    script = textwrap.dedent(f"""
        import resource, signal, sys
        sys.path.insert(0, {str(Path(__file__).parent)!r})
        from test_recording import joint_state
        from reach_nnmpc.recording.writer import BagWriteError, BagWriter
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (200_000, resource.RLIM_INFINITY))
        bag = BagWriter({str(tmp_path / "bag")!r}, chunk_size=16_384)
        bag.add_topic("/joint_states", "sensor_msgs/msg/JointState")
        data = joint_state(1)
        try:
            for i in range(100_000):
                bag.write("/joint_states", data, i)
        except BagWriteError as exc:
            print("ERROR", exc.errno, exc.filename, i)
            try:
                bag.write("/joint_states", data, i)
            except BagWriteError:
                print("AGAIN")
            sys.exit(0)
        sys.exit(1)
    """)
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    words = result.stdout.split()
    assert words[0] == "ERROR" and words[1] == "27"  # EFBIG
    assert words[2].endswith("bag_0.mcap")
    assert "AGAIN" in result.stdout


# ---- reader --------------------------------------------------------------------------------------------------


def test_reader_topics_counts_decode(tmp_path: Path) -> None:
    counts = write_stack_bag(tmp_path / "bag")
    for path in (tmp_path / "bag", tmp_path / "bag" / "bag_0.mcap"):
        reader = BagReader(path)
        assert not reader.recovered
        assert reader.topics["/joint_states"] == "sensor_msgs/msg/JointState"
        assert reader.message_counts == counts
        first = next(iter(reader.messages(["/joint_states"])))
        assert first.topic == "/joint_states" and first.log_time_ns == T0 + 1_000_000
        msg = reader.decode(first)
        assert list(msg.position) == [0.0, 1.0, 2.0, 3.0, 4.0]
        assert msg.header.frame_id == "base"
        rx = [reader.decode(m) for m in reader.messages(["/driver_node/serial/rx"])]
        assert bytes(rx[1].data) == bytes([1]) * 30
        assert "reliability: best_effort" in reader.qos_profiles["/diagnostics"]


def test_reader_errors_on_missing_and_corrupt_files(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError):
        BagReader(tmp_path / "nothing")
    (tmp_path / "empty_dir").mkdir()
    with pytest.raises(FileNotFoundError):
        BagReader(tmp_path / "empty_dir")
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file at all" * 10)
    with pytest.raises(BagReadError, match=r"junk\.mcap"):
        BagReader(junk)
    foreign = tmp_path / "foreign.mcap"
    with foreign.open("wb") as stream:
        writer = McapWriter(stream)
        writer.start(profile="", library="test")
        writer.finish()
    with pytest.raises(BagReadError, match="profile"):
        BagReader(foreign)
    write_stack_bag(tmp_path / "bag")
    (tmp_path / "bag" / "bag_0.mcap").unlink()
    with pytest.raises(FileNotFoundError, match=r"bag_0\.mcap"):
        BagReader(tmp_path / "bag")


def test_reader_recovers_a_file_without_summary(tmp_path: Path) -> None:
    counts = write_stack_bag(tmp_path / "bag", seconds=10.0, chunk_size=4096)
    data = (tmp_path / "bag" / "bag_0.mcap").read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) * 2 // 3])  # a writer killed hard: no summary, a torn chunk
    reader = BagReader(cut)
    assert reader.recovered and reader.warnings
    recovered = list(reader.messages())
    assert 0 < len(recovered) < sum(counts.values())
    assert [m.log_time_ns for m in recovered] == sorted(m.log_time_ns for m in recovered)
    for message in recovered:
        reader.decode(message)


# ---- crash safety and recovery ---------------------------------------------------------------------------------


def _rosbags_count(bag: Path) -> dict[str, int]:
    counts: dict[str, int] = {}
    with AnyReader([bag], default_typestore=TS) as reader:
        for connection, _, raw in reader.messages():
            reader.deserialize(raw, connection.msgtype)
            counts[connection.topic] = counts.get(connection.topic, 0) + 1
    return counts


def _killed_writer(bag: Path, messages: int, flush_at: int, *limits: str) -> int:
    """A child process writes ``messages`` states, flushes once after ``flush_at`` of them, keeps writing and then
    dies by SIGKILL (no handler, no close). Returns how many messages it said were on disk."""
    script = textwrap.dedent(f"""
        import os, resource, signal, sys
        sys.path.insert(0, {str(Path(__file__).parent)!r})
        from test_recording import joint_state
        from reach_nnmpc.recording.writer import BagWriteError, BagWriter
        {'; '.join(limits)}
        bag = BagWriter({str(bag)!r}, chunk_size=16_384, max_chunk_age_s=None)
        bag.add_topic("/joint_states", "sensor_msgs/msg/JointState")
        try:
            for i in range({messages}):
                bag.write("/joint_states", joint_state(i), {T0} + i * 50_000_000)
                if i + 1 == {flush_at}:
                    bag.flush()
        except BagWriteError as exc:
            print("FAILED", exc.errno, flush=True)
        print("ON_DISK", bag.flushed_messages, flush=True)
        os.kill(os.getpid(), signal.SIGKILL)
    """)
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert result.returncode == -9, result.stderr
    return int(result.stdout.split("ON_DISK")[1].split()[0])


def test_a_killed_writer_leaves_a_bag_recover_finishes(tmp_path: Path) -> None:
    from reach_nnmpc.recording.recover import recover_bag

    bag = tmp_path / "bag"
    on_disk = _killed_writer(bag, messages=3000, flush_at=1234)
    assert on_disk >= 1234
    with pytest.raises(Exception, match="magic"):  # what rosbags says about an unfinished file
        _rosbags_count(bag)
    report = recover_bag(bag)
    [recovered] = report.rewritten
    assert on_disk <= recovered.messages < 3000  # everything said to be on disk, not the chunk in memory
    assert _rosbags_count(bag) == {"/joint_states": recovered.messages}
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["message_count"] == recovered.messages
    assert meta["topics_with_message_count"][0]["topic_metadata"]["type_description_hash"].startswith("RIHS01_")
    [mcap_file] = bag.glob("*.mcap")
    with mcap_file.open("rb") as stream:
        summary = make_reader(stream).get_summary()
    assert summary is not None and summary.statistics is not None
    assert summary.statistics.message_count == recovered.messages
    assert not recover_bag(bag).rewritten  # idempotent: a finished bag is left alone
    reader = BagReader(bag)
    assert not reader.recovered
    positions = [reader.decode(m).position[0] for m in reader.messages()]
    assert positions == [float(i) for i in range(recovered.messages)]  # in order, none lost before the cut


def test_chunks_are_written_out_by_age(tmp_path: Path) -> None:
    """A message waits in memory at most max_chunk_age_s; then the chunk is on disk and metadata.yaml counts it."""
    import time

    bag = BagWriter(tmp_path / "bag", max_chunk_age_s=0.5, fsync_period_s=0.0)
    bag.add_topic("/joint_states", "sensor_msgs/msg/JointState")
    before = time.monotonic()
    bag.write("/joint_states", joint_state(0), T0)
    after = time.monotonic()
    assert not bag.flush_if_due(before + 0.4) and bag.flushed_messages == 0
    assert bag.flush_if_due(after + 0.5) and bag.flushed_messages == 1
    meta = yaml.safe_load((tmp_path / "bag" / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["message_count"] == 1
    copy = tmp_path / "copy.mcap"  # the file as a hard kill would leave it now
    copy.write_bytes((tmp_path / "bag" / "bag_0.mcap").read_bytes())
    assert [m.log_time_ns for m in BagReader(copy).messages()] == [T0]
    assert not bag.flush_if_due(after + 10.0)  # nothing new in memory: nothing to do
    bag.close()


def test_recovery_refuses_a_file_a_live_writer_holds(tmp_path: Path) -> None:
    from reach_nnmpc.recording.recover import BagLockedError, recover_bag, unfinished_bags

    bag = BagWriter(tmp_path / "live")
    bag.add_topic("/joint_states", "sensor_msgs/msg/JointState")
    bag.write("/joint_states", joint_state(0), T0)
    bag.flush()
    with pytest.raises(BagLockedError, match="running logger"):
        recover_bag(tmp_path / "live")
    assert unfinished_bags(tmp_path) == []
    bag.close()
    assert BagReader(tmp_path / "live").message_count == 1


def test_a_resumed_bag_is_recovered_and_continued(tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    on_disk = _killed_writer(bag, messages=500, flush_at=300)
    with BagWriter(bag, resume=True) as writer:  # what the logger does on its next start in the same place
        assert writer.resumed_from >= on_disk
        writer.write("/joint_states", joint_state(9999), T0 + 10**12)
        kept = writer.resumed_from
    assert sorted(p.name for p in bag.glob("*.mcap")) == ["bag_0.mcap", "bag_1.mcap"]
    assert _rosbags_count(bag) == {"/joint_states": kept + 1}
    with pytest.raises(BagWriteError, match="not empty"):
        BagWriter(bag)  # without resume an existing bag is never written into


def test_a_full_disk_leaves_a_recoverable_bag_and_no_temporary_file(tmp_path: Path) -> None:
    """RLIMIT_FSIZE stands in for a full disk (write(2) fails the same way, EFBIG instead of ENOSPC)."""
    from reach_nnmpc.recording.recover import recover_bag

    bag = tmp_path / "bag"
    on_disk = _killed_writer(bag, 100_000, 500, "signal.signal(signal.SIGXFSZ, signal.SIG_IGN)",
                             "resource.setrlimit(resource.RLIMIT_FSIZE, (150_000, resource.RLIM_INFINITY))")
    assert not (bag / "metadata.yaml.tmp").exists()
    report = recover_bag(bag)
    assert report.message_count >= on_disk > 0
    assert sum(_rosbags_count(bag).values()) == report.message_count


def test_metadata_pointing_outside_the_bag_is_refused(tmp_path: Path) -> None:
    from reach_nnmpc.recording.recover import recover_bag

    write_stack_bag(tmp_path / "bag")
    meta_path = tmp_path / "bag" / "metadata.yaml"
    for name in ("../../../etc/hostname", "/etc/hostname"):
        meta = yaml.safe_load(meta_path.read_text())
        meta["rosbag2_bagfile_information"]["relative_file_paths"] = [name]
        meta_path.write_text(yaml.safe_dump(meta))
        with pytest.raises(BagReadError, match="outside the bag folder"):
            BagReader(tmp_path / "bag")
        with pytest.raises(ValueError, match="outside the bag folder"):
            recover_bag(tmp_path / "bag")


def test_bag_recover_command(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from reach_nnmpc.cli import main

    bag = tmp_path / "bag"
    _killed_writer(bag, messages=200, flush_at=100)
    assert main(["bag", "recover", str(bag)]) == 0
    out = capsys.readouterr().out
    assert "rewritten" in out and "metadata.yaml rewritten" in out
    assert sum(_rosbags_count(bag).values()) >= 100
    assert main(["bag", "recover", str(tmp_path / "missing")]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "missing" in err
