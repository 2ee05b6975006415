"""The planner records every planning request to MCAP (issue 6, "What it must show").

Both nodes run in their own processes. A subscriber listens to every topic the planner publishes
while it plans; the bag the planner wrote is then read back with an independent reader
(`rosbags`) and compared message by message with what the subscriber received. Signals in the
middle of a plan must leave a finished bag (SIGINT, SIGTERM) or readable chunks (SIGKILL).
"""
from __future__ import annotations

import json
import signal
import threading
import time
import uuid
from pathlib import Path

import pytest
from mcap.reader import make_reader
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from rclpy.serialization import deserialize_message

from contact_planner.recording import iter_messages, load_plan, topics
from contact_planner.recording.cdr import wire_bytes
from contact_planning_interfaces.srv import PlanContacts, SolvePosture
from tests.support.ros_harness import (contact_planner_process, posture_generator_process, qos,
                                       ros_client, ros_log_dir, started)  # noqa: F401

PLAN_SERVICE = "/contact_planner/plan_contacts"
RECORDED_TOPICS = (topics.EVENTS, topics.PLAN, topics.MARKERS, topics.JOINT_STATES,
                   topics.POSTURE_RESULTS, topics.TRAJECTORIES, topics.MOTION_MARKERS)
# published only at the end of a plan with motions (the warm-up plan has none)
MOTION_TOPICS = (topics.TRAJECTORIES, topics.MOTION_MARKERS)


class RawCollector:
    """Every message of one topic as the subscriber got it (serialized, in arrival order)."""

    def __init__(self, node, topic, msg_type, depth=1000, transient_local=False):
        self.messages = []
        self._lock = threading.Lock()
        self.subscription = node.create_subscription(
            msg_type, topic, self._on_message, qos(depth=depth, transient_local=transient_local),
            raw=True)

    def _on_message(self, data):
        with self._lock:
            self.messages.append(bytes(data))

    def snapshot(self):
        with self._lock:
            return list(self.messages)


def message_class(type_name):
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String
    from trajectory_msgs.msg import JointTrajectory
    from visualization_msgs.msg import MarkerArray
    return {topics.STRING: String, topics.MARKER_ARRAY: MarkerArray,
            topics.JOINT_STATE: JointState, topics.JOINT_TRAJECTORY: JointTrajectory}[type_name]


@pytest.fixture(scope="module")
def recording_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("recordings")


@pytest.fixture(scope="module")
def nodes(ros_client, ros_log_dir, recording_dir):
    generator = posture_generator_process(ros_log_dir)
    planner = contact_planner_process(ros_log_dir, overrides={"recording_dir": str(recording_dir)})
    started([generator, planner], ros_client,
            [(SolvePosture, "/posture_generator/solve_posture"), (PlanContacts, PLAN_SERVICE)])
    yield {"generator": generator, "planner": planner}
    for process in (planner, generator):
        process.stop()


def plan(client, request, timeout=600.0):
    response = client.call(PlanContacts, PLAN_SERVICE,
                           PlanContacts.Request(request_json=json.dumps(request)), timeout=timeout)
    assert response.success, response.message
    return json.loads(response.plan_json)


def test_bag_holds_what_a_live_subscriber_received(ros_client, nodes):
    collectors = {topic: RawCollector(ros_client.node, topic, message_class(kind),
                                      transient_local=(topic == topics.PLAN))
                  for topic, kind in topics.TYPES.items()}
    # Matching is not symmetric in time: the subscriber may see the publisher before the
    # publisher sees the subscriber, and a message sent in between is lost. A first small plan
    # that reaches every topic proves both sides matched. Its messages may still be arriving
    # when the second plan starts: what was received is told apart by request_id (JSON topics)
    # and, on the others, by the warm-up's own bag (a topic's messages arrive in order).
    # (ids of this attempt's own: a rerun's transient-local subscriber gets earlier plans too)
    rid, warm_rid = (f"record-{what}-{uuid.uuid4().hex[:6]}" for what in ("s1", "warm-up"))
    warm_up = plan(ros_client, {"scenario": "seed_s1_one_platform",
                                "budgets": {"max_postures": 1}, "request_id": warm_rid})
    deadline = time.monotonic() + 60
    while not all(c.snapshot() for t, c in collectors.items() if t not in MOTION_TOPICS):
        assert time.monotonic() < deadline, "planner topics never reached the subscriber"
        time.sleep(0.05)
    result = plan(ros_client, {"scenario": "seed_s1_one_platform", "strategy": "greedy",
                               "request_id": rid})
    assert result["status"] == "goal_reached"
    path = Path(result["recording"]["path"])
    assert path.is_file() and path.name.startswith(f"{rid}_") and path.suffix == ".mcap"

    recorded = bag_messages(path)
    warm_up_recorded = bag_messages(warm_up["recording"]["path"], optional=MOTION_TOPICS)
    # wait until each topic's last recorded message has arrived (then all before it have)
    deadline = time.monotonic() + 30
    for topic in RECORDED_TOPICS:
        last = recorded[topic][-1]
        while not any(wire_bytes(m, topics.TYPES[topic]) == last
                      for m in collectors[topic].snapshot()[-1:]):
            assert time.monotonic() < deadline, f"{topic}: the subscriber missed messages"
            time.sleep(0.05)

    for topic in RECORDED_TOPICS:
        type_name = topics.TYPES[topic]
        live = [wire_bytes(m, type_name) for m in collectors[topic].snapshot()]
        if type_name == topics.STRING:
            owners = [json_request_id(m) for m in live]
            # other plans: only the history a transient-local subscription starts with
            assert topic == topics.PLAN or set(owners) <= {rid, warm_rid}, \
                f"{topic}: messages of other requests: {set(owners) - {rid, warm_rid}}"
            mine = [m for m, owner in zip(live, owners) if owner == rid]
            earlier = [m for m, owner in zip(live, owners) if owner == warm_rid]
        else:
            mine, earlier = live[len(live) - len(recorded[topic]):], \
                live[:len(live) - len(recorded[topic])]
        # anything before this plan's messages is the tail of the warm-up's
        assert earlier == warm_up_recorded[topic][len(warm_up_recorded[topic]) - len(earlier):], \
            f"{topic}: messages received that neither plan recorded"
        assert len(recorded[topic]) == len(mine), f"{topic}: bag and live subscriber differ"
        msg_type = message_class(type_name)
        for index, (in_bag, received) in enumerate(zip(recorded[topic], mine)):
            # The sender's alignment gaps carry whatever its reused buffer held before (e.g.
            # the tail of a longer string); the bag holds them zeroed, otherwise byte for byte.
            assert in_bag == received, f"{topic} message {index}: bag and live subscriber differ"
            assert deserialize_message(in_bag, msg_type) == deserialize_message(received, msg_type)
    assert len(recorded[topics.EVENTS]) >= 5 and len(recorded[topics.PLAN]) == 1
    assert recorded[topics.MARKERS] and recorded[topics.JOINT_STATES]
    # one JointTrajectory per robot and transition (S1: one robot, two transitions)
    assert len(recorded[topics.TRAJECTORIES]) == 2 and len(recorded[topics.MOTION_MARKERS]) == 1
    assert load_plan(path)["postures"] == result["postures"]
    for collector in collectors.values():
        ros_client.node.destroy_subscription(collector.subscription)


def bag_messages(path, optional=()) -> dict:
    """{topic: [CDR bytes]} of a bag, read with rosbags (independent of the product's reader);
    the topics in `optional` may be absent (a plan without transitions has no motions)."""
    typestore = get_typestore(Stores.ROS2_JAZZY)
    recorded = {topic: [] for topic in RECORDED_TOPICS}
    with AnyReader([Path(path)], default_typestore=typestore) as reader:
        channels = {c.topic: c.msgtype for c in reader.connections}
        expected = {t: kind for t, kind in topics.TYPES.items()
                    if t in channels or t not in optional}
        assert channels == expected
        for connection, _time, data in reader.messages():
            recorded[connection.topic].append(bytes(data))
    return recorded


def json_request_id(cdr: bytes) -> str:
    """The plan a std_msgs/String JSON message belongs to ("<plan>/<n>" for posture results)."""
    from std_msgs.msg import String
    request_id = str(json.loads(deserialize_message(cdr, String).data).get("request_id", ""))
    return request_id.split("/", 1)[0]


def test_recording_can_be_switched_off(ros_client, ros_log_dir, tmp_path):
    # its own planner without recording, on a private service name
    planner = contact_planner_process(ros_log_dir, name="planner_no_recording",
                                      overrides={"record": False, "recording_dir": str(tmp_path)})
    started([planner], ros_client, [(PlanContacts, "/planner_no_recording/plan_contacts")])
    try:
        response = ros_client.call(
            PlanContacts, "/planner_no_recording/plan_contacts",
            PlanContacts.Request(request_json=json.dumps(
                {"scenario": "seed_s1_one_platform", "budgets": {"max_postures": 1}})),
            timeout=300)
        assert response.success
        assert json.loads(response.plan_json).get("recording") is None
        assert not list(tmp_path.glob("*.mcap"))
    finally:
        planner.stop()


def _wait_for_bag(directory, request_id, min_bytes=1, timeout=60.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        bags = list(Path(directory).glob(f"{request_id}_*.mcap"))
        if bags and bags[0].stat().st_size >= min_bytes:
            return bags[0]
        time.sleep(0.05)
    raise TimeoutError(f"no bag for {request_id} in {directory}")


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_signal_mid_plan_leaves_a_finished_bag(ros_client, ros_log_dir, tmp_path, signum):
    generator = posture_generator_process(ros_log_dir, name="pg_signal")
    planner = contact_planner_process(
        ros_log_dir, name="planner_signal",
        overrides={"recording_dir": str(tmp_path),
                   "posture_services": ["/pg_signal/solve_posture"]})
    started([generator, planner], ros_client, [(SolvePosture, "/pg_signal/solve_posture"),
                                               (PlanContacts, "/planner_signal/plan_contacts")])
    try:
        rid = f"signal-{signum.name}"
        thread, _ = _plan_in_background_named(ros_client, "/planner_signal/plan_contacts",
                                              {"scenario": "seed_s2_two_platforms",
                                               "request_id": rid})
        bag = _wait_for_bag(tmp_path, rid, min_bytes=2000)  # a first chunk is written
        planner.signal_group(signum)
        planner.proc.wait(timeout=30)
        assert planner.proc.returncode == 0, planner.log_tail()
        with open(bag, "rb") as stream:  # strict: needs the summary and footer of a closed file
            reader = make_reader(stream)
            summary = reader.get_summary()
            assert summary is not None and summary.statistics.message_count > 0
            count = sum(1 for _ in reader.iter_messages())
        assert count == summary.statistics.message_count
        thread.join(timeout=5)
    finally:
        planner.stop()
        generator.stop()


def _plan_in_background_named(client, service, request):
    outcome = {}

    def call():
        try:
            outcome["response"] = client.call(
                PlanContacts, service, PlanContacts.Request(request_json=json.dumps(request)),
                timeout=120)
        except Exception as exc:
            outcome["error"] = exc
    thread = threading.Thread(target=call, daemon=True)
    thread.start()
    return thread, outcome


def test_sigkill_mid_plan_leaves_readable_chunks(ros_client, ros_log_dir, tmp_path):
    generator = posture_generator_process(ros_log_dir, name="pg_kill")
    planner = contact_planner_process(
        ros_log_dir, name="planner_kill",
        overrides={"recording_dir": str(tmp_path), "posture_services": ["/pg_kill/solve_posture"]})
    started([generator, planner], ros_client, [(SolvePosture, "/pg_kill/solve_posture"),
                                               (PlanContacts, "/planner_kill/plan_contacts")])
    try:
        events = ros_client.subscribe("/planner_kill/events", qos(depth=1000))
        rid = "killed"
        thread, _ = _plan_in_background_named(ros_client, "/planner_kill/plan_contacts",
                                              {"scenario": "seed_s2_two_platforms",
                                               "request_id": rid})
        # wait for two solved postures: each search step ends a chunk
        events.wait_for(lambda ms: sum(m.get("kind") == "child_solved" and m.get("request_id") == rid
                                       for m in ms) >= 2, timeout=120)
        time.sleep(0.2)
        planner.signal_group(signal.SIGKILL)
        planner.proc.wait(timeout=30)
        bag = _wait_for_bag(tmp_path, rid)
        recovered = list(iter_messages(bag, strict=False))
        kinds = [m.msg["kind"] for m in recovered if m.topic.endswith("/events")]
        assert kinds[0] == "started" and kinds.count("child_solved") >= 1
        ros_client.unsubscribe(events)
        thread.join(timeout=5)
    finally:
        planner.stop()
        generator.stop()
