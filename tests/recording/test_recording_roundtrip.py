"""A recorded planning bag, read back by independent readers, holds exactly what was published.

Readers: ``rosbags`` (its own MCAP parser and CDR decoder, types built from the definitions
embedded in the bag), ``mcap_ros2`` (the MCAP project's ROS 2 decoder), and our reader. Each
must give every message, with its topic, type and payload, in the order written.
"""
import json
import re
from pathlib import Path

import pytest
import yaml
from mcap.reader import make_reader
from recording_helpers import assert_plain_equal, build_sample_bag, to_plain

from contact_planner.recording import (channels, definitions, iter_messages, load_plan,
                                       load_posture_results, load_postures, qos, topics)
from contact_planner.recording.writer import bag_file_name, sanitize_request_id

TYPES = sorted({topics.STRING, topics.MARKER_ARRAY, topics.JOINT_STATE})


def test_file_name_is_request_id_and_utc_time(sample_bag):
    path, _ = sample_bag
    assert re.fullmatch(r"test_run_1_\d{8}T\d{6}\.\d{6}Z\.mcap", path.name), path.name
    assert sanitize_request_id("../../etc/passwd") == "etc_passwd"
    assert sanitize_request_id("") == "request"
    assert sanitize_request_id("a" * 300) == "a" * 80
    assert bag_file_name("x y").startswith("x_y_")


def test_two_recorders_of_one_request_do_not_overwrite(tmp_path, sample_plan):
    import datetime as dt

    from contact_planner.recording import PlanRecorder

    when = dt.datetime(2025, 1, 2, 3, 4, 5, tzinfo=dt.timezone.utc)
    first = PlanRecorder(tmp_path, "same", when=when)
    second = PlanRecorder(tmp_path, "same", when=when)
    assert first.path != second.path
    first.close()
    second.close()
    assert first.close() == str(first.path)  # idempotent


def test_rosbags_reads_every_message_in_order(sample_bag):
    from rosbags.highlevel import AnyReader

    path, expected = sample_bag
    with AnyReader([path]) as reader:
        by_topic = {c.topic: c for c in reader.connections}
        assert set(by_topic) == {e["topic"] for e in expected}
        for connection in reader.connections:
            assert connection.msgtype == next(e["type"] for e in expected
                                              if e["topic"] == connection.topic)
        got = list(reader.messages())
        assert len(got) == len(expected)
        for i, ((connection, timestamp, raw), want) in enumerate(zip(got, expected)):
            assert connection.topic == want["topic"], f"message {i}"
            assert connection.msgtype == want["type"], f"message {i}"
            assert timestamp == want["log_time"], f"message {i}"
            assert bytes(raw) == want["data"], f"message {i}: CDR bytes differ"
            decoded = reader.deserialize(raw, connection.msgtype)
            assert_plain_equal(to_plain(decoded), want["plain"], f"message {i} ({want['topic']})")
            if want["json"] is not None:
                assert json.loads(decoded.data) == want["json"]
        # QoS read back by rosbags' own parser of offered_qos_profiles
        events_qos = by_topic[topics.EVENTS].ext.offered_qos_profiles[0]
        assert events_qos.depth == 1000
        assert events_qos.reliability.name == "RELIABLE"
        assert events_qos.durability.name == "VOLATILE"
        plan_qos = by_topic[topics.PLAN].ext.offered_qos_profiles[0]
        assert plan_qos.durability.name == "TRANSIENT_LOCAL" and plan_qos.depth == 1


def test_embedded_definitions_hash_to_the_installed_type_hashes(sample_bag):
    """rosbags builds each type from the bag's definition text alone; its RIHS01 hash of that
    type must equal the hash ROS computed when it generated the type (share/<pkg>/msg/*.json):
    the definitions are complete and correct, down to every nested type."""
    from rosbags.highlevel import AnyReader

    path, _ = sample_bag
    with AnyReader([path]) as reader:
        for type_name in TYPES:
            want = definitions.type_hash(type_name)
            assert want.startswith("RIHS01_")
            assert reader.typestore.hash_rihs01(type_name) == want, type_name


def test_mcap_ros2_decoder_reads_every_message_in_order(sample_bag):
    """The MCAP project's own reader (CRCs checked) with its ROS 2 decoder (mcap_ros2)."""
    from mcap_ros2.decoder import DecoderFactory

    path, expected = sample_bag
    with open(path, "rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        got = list(reader.iter_decoded_messages(log_time_order=False))
    assert len(got) == len(expected)
    for i, ((schema, channel, message, decoded), want) in enumerate(zip(got, expected)):
        assert channel.topic == want["topic"]
        assert schema.name == want["type"]
        assert message.log_time == want["log_time"]
        assert bytes(message.data) == want["data"]
        assert_plain_equal(to_plain(decoded), want["plain"], f"message {i}")


def test_mcap_stream_reader_validates_every_crc(sample_bag):
    from mcap.records import DataEnd, Footer, Message
    from mcap.stream_reader import StreamReader

    path, expected = sample_bag
    with open(path, "rb") as stream:
        records = list(StreamReader(stream, validate_crcs=True).records)
    assert isinstance(records[-1], Footer)
    assert any(isinstance(r, DataEnd) for r in records)
    assert sum(isinstance(r, Message) for r in records) == len(expected)


def test_our_reader(sample_bag, sample_plan):
    path, expected = sample_bag
    got = list(iter_messages(path))
    assert [(m.topic, m.type, m.log_time_ns) for m in got] == \
        [(e["topic"], e["type"], e["log_time"]) for e in expected]
    for message, want in zip(got, expected):
        if want["json"] is not None:
            assert message.msg == want["json"]
        else:
            assert_plain_equal(to_plain(message.msg), want["plain"])
    plan = load_plan(path)
    assert plan == dict(sample_plan, request_id="test/run 1")
    assert load_postures(path) == [p["result"] for p in sample_plan["postures"]]
    assert load_posture_results(path) == [p["result"] for p in sample_plan["postures"]]
    info = channels(path)
    assert {t: c.type for t, c in info.items()} == {e["topic"]: e["type"] for e in expected}
    for topic, channel in info.items():
        assert channel.message_count == sum(1 for e in expected if e["topic"] == topic)
    # sequence numbers count per channel
    for topic in info:
        assert [m.sequence for m in got if m.topic == topic] == \
            list(range(sum(1 for m in got if m.topic == topic)))


def test_file_structure_is_what_rosbag2_writes(sample_bag):
    path, expected = sample_bag
    with open(path, "rb") as stream:
        reader = make_reader(stream)
        header = reader.get_header()
        summary = reader.get_summary()
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    assert header.profile == "ros2"
    assert summary is not None and summary.statistics is not None
    stats = summary.statistics
    assert stats.message_count == len(expected)
    assert stats.channel_count == len({e["topic"] for e in expected})
    assert stats.schema_count == len(TYPES)
    # chunked (one chunk per planning step here), every chunk compressed and indexed
    assert stats.chunk_count >= 4
    assert len(summary.chunk_indexes) == stats.chunk_count
    assert {c.compression for c in summary.chunk_indexes} == {"zstd"}
    assert all(c.message_index_offsets for c in summary.chunk_indexes)
    for schema in summary.schemas.values():
        assert schema.encoding == "ros2msg"
        assert schema.data.decode() == definitions.full_definition(schema.name)
    for channel in summary.channels.values():
        assert channel.message_encoding == "cdr"
        assert channel.metadata["topic_type_hash"] == definitions.type_hash(
            summary.schemas[channel.schema_id].name)
        parsed = yaml.safe_load(channel.metadata["offered_qos_profiles"])
        assert isinstance(parsed, list) and len(parsed) == 1
        assert set(parsed[0]) == {"history", "depth", "reliability", "durability", "deadline",
                                  "lifespan", "liveliness", "liveliness_lease_duration",
                                  "avoid_ros_namespace_conventions"}
        assert parsed[0]["reliability"] in ("reliable", "best_effort")
    # rosbag2's own metadata record (version 9), as its MCAP plugin writes it
    bag_metadata = yaml.safe_load(metadata["rosbag2"]["serialized_metadata"])
    assert bag_metadata["version"] == 9
    assert bag_metadata["storage_identifier"] == "mcap"
    assert bag_metadata["message_count"] == len(expected)
    assert bag_metadata["relative_file_paths"] == [path.name]
    counts = {t["topic_metadata"]["name"]: t["message_count"]
              for t in bag_metadata["topics_with_message_count"]}
    assert counts == {t: sum(1 for e in expected if e["topic"] == t)
                      for t in {e["topic"] for e in expected}}


def test_definitions_follow_rosbag2_concatenation():
    """Root text first, then each dependency once: a newline, 80 '=', 'MSG: pkg/Type', text."""
    text = definitions.full_definition(topics.MARKER_ARRAY)
    delimiter = "\n" + "=" * 80 + "\n"
    parts = text.split(delimiter)
    root_file = definitions.msg_file(topics.MARKER_ARRAY).read_text()
    assert parts[0] == root_file
    names = []
    for part in parts[1:]:
        head, body = part.split("\n", 1)
        assert head.startswith("MSG: ")
        names.append(head[5:])
        assert body == definitions.msg_file(head[5:]).read_text()
    assert len(names) == len(set(names))
    assert {"visualization_msgs/Marker", "std_msgs/Header", "builtin_interfaces/Time",
            "builtin_interfaces/Duration", "geometry_msgs/Pose", "geometry_msgs/Point",
            "geometry_msgs/Quaternion", "geometry_msgs/Vector3", "std_msgs/ColorRGBA",
            "sensor_msgs/CompressedImage", "visualization_msgs/UVCoordinate",
            "visualization_msgs/MeshFile"} == set(names)
    # String has no dependencies at all
    assert definitions.full_definition(topics.STRING) == \
        definitions.msg_file(topics.STRING).read_text()


def test_qos_yaml_roundtrip():
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    profile = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=7,
                         reliability=ReliabilityPolicy.BEST_EFFORT,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    text = qos.qos_profile_yaml(profile)
    assert qos.parse_qos_yaml(text) == [qos.QosSpec("keep_last", 7, "best_effort",
                                                    "transient_local")]
    # older (metadata version <= 8) integer encoding is read too
    old = ("- history: 1\n  depth: 5\n  reliability: 1\n  durability: 1\n"
           "  deadline: {sec: 0, nsec: 0}\n  lifespan: {sec: 0, nsec: 0}\n  liveliness: 1\n"
           "  liveliness_lease_duration: {sec: 0, nsec: 0}\n"
           "  avoid_ros_namespace_conventions: false")
    assert qos.parse_qos_yaml(old) == [qos.QosSpec("keep_last", 5, "reliable", "transient_local")]
    assert qos.qos_profile_yaml(text) == text


def test_record_rejects_a_second_type_on_a_topic_and_writes_after_close(tmp_path):
    from std_msgs.msg import String

    from contact_planner.recording import PlanRecorder

    recorder = PlanRecorder(tmp_path, "types")
    recorder.record("/t", "std_msgs/msg/String", String(data="a"), None, 1)
    with pytest.raises(ValueError):
        recorder.record("/t", "std_msgs/msg/Int32", b"\x00\x01\x00\x00\x05\x00\x00\x00", None, 2)
    recorder.close()
    with pytest.raises(ValueError):
        recorder.record("/t", "std_msgs/msg/String", String(data="b"), None, 3)
    assert [m.msg for m in iter_messages(recorder.path)] == ["a"]


def test_a_bag_of_a_fresh_recorder_per_request(tmp_path, sample_plan):
    """Two requests, two files, each complete on its own."""
    first, _ = build_sample_bag(tmp_path, sample_plan, request_id="one")
    second, _ = build_sample_bag(tmp_path, sample_plan, request_id="two")
    assert first != second and first.name.startswith("one_") and second.name.startswith("two_")
    assert load_plan(first)["request_id"] == "one"
    assert load_plan(second)["request_id"] == "two"
    assert sorted(Path(tmp_path).glob("*.mcap")) == sorted([first, second])
