"""Helpers of the recording tests: a representative planning bag and plain-value comparison.

The bag holds what the planner records for a request: events (std_msgs/String JSON), the posture
results it received, per posture a MarkerArray and the robots' JointStates (built by
``contact_planner.visualization`` from the plan's results), and the plan at the end. Message
times are strictly increasing (1 ms apart, or ``spacing_ns``), so file order = time order.

``expected`` is what a subscriber would receive: each message serialized with rclpy and
deserialized again (float32 fields rounded as on the wire), turned into plain Python values.
"""
from __future__ import annotations

import array
import dataclasses
import json
import math
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]
DATA = Path(__file__).resolve().parent / "data"
SAMPLE_PLAN = DATA / "seed_s1_plan.json"
MODEL_DIRS = [str(REPO / "config")]
JS_DIR = REPO / "tests" / "js"


def load_sample_plan() -> dict:
    with open(SAMPLE_PLAN, encoding="utf-8") as stream:
        return json.load(stream)


def to_plain(value):
    """rclpy messages, rosbags dataclasses, mcap_ros2 objects, numpy -> dict/list/float/int/str."""
    if isinstance(value, (str, bool)) or value is None:
        return value
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value)
    if isinstance(value, (bytes, bytearray)):
        return list(value)
    if isinstance(value, (np.ndarray, array.array, list, tuple)):
        return [to_plain(v) for v in value]
    if hasattr(value, "get_fields_and_field_types"):          # rclpy message
        return {name: to_plain(getattr(value, name)) for name in value.get_fields_and_field_types()}
    if hasattr(value, "__dataclass_fields__"):                 # rosbags message
        # its constants are class fields too; ROS 2 field names start with a lowercase letter,
        # constants are upper case
        return {f.name: to_plain(getattr(value, f.name)) for f in dataclasses.fields(value)
                if f.name[:1].islower()}
    if hasattr(value, "__slots__"):                            # mcap_ros2 dynamic message
        return {name: to_plain(getattr(value, name)) for name in value.__slots__}
    if isinstance(value, dict):
        return {k: to_plain(v) for k, v in value.items()}
    if hasattr(value, "__dict__"):
        return {k: to_plain(v) for k, v in vars(value).items() if not k.startswith("_")}
    raise TypeError(f"cannot make {type(value)} plain")


def assert_plain_equal(actual, expected, where="message"):
    """Exact equality of plain values (floats bit for bit, NaN = NaN)."""
    if isinstance(expected, dict):
        assert isinstance(actual, dict), f"{where}: {type(actual)} is not a dict"
        assert set(actual) == set(expected), f"{where}: keys {sorted(actual)} != {sorted(expected)}"
        for key in expected:
            assert_plain_equal(actual[key], expected[key], f"{where}.{key}")
    elif isinstance(expected, list):
        assert isinstance(actual, list), f"{where}: {type(actual)} is not a list"
        assert len(actual) == len(expected), f"{where}: length {len(actual)} != {len(expected)}"
        for i, (a, e) in enumerate(zip(actual, expected)):
            assert_plain_equal(a, e, f"{where}[{i}]")
    elif isinstance(expected, float):
        assert isinstance(actual, (int, float)), f"{where}: {actual!r} is not a number"
        if math.isnan(expected):
            assert math.isnan(actual), f"{where}: {actual!r} != nan"
        else:
            assert float(actual) == expected, f"{where}: {actual!r} != {expected!r}"
    else:
        assert actual == expected, f"{where}: {actual!r} != {expected!r}"


def synthetic_events(plan: dict, request_id: str) -> list[dict]:
    """Planner events (planner_event.schema.json) that a run producing ``plan`` could publish."""
    postures = plan["postures"]
    events = [{"kind": "started", "strategy": plan["strategy"],
               "initial_posture": postures[0]["contacts"],
               "final_posture": postures[-1]["contacts"]}]
    parent = None
    for depth, posture in enumerate(postures):
        if depth:
            events.append({"kind": "node_expanded", "contacts": parent, "depth": depth - 1,
                           "metric": postures[depth - 1]["metric"],
                           "cumulative_cost": postures[depth - 1]["cumulative_cost"],
                           "n_children": 1})
        events.append({"kind": "child_solved", "contacts": posture["contacts"], "parent": parent,
                       "transition": posture["transition"],
                       "changed_contact": posture["changed_contact"],
                       "status": posture["result"]["status"], "metric": posture["metric"],
                       "solve_time_s": posture["result"]["solver"]["time_s"]})
        parent = posture["contacts"]
    events.append({"kind": "goal_reached", "contacts": parent,
                   "cumulative_cost": postures[-1]["cumulative_cost"]})
    events.append({"kind": "finished", "status": plan["status"],
                   "statistics": plan["statistics"]})
    for seq, event in enumerate(events):
        event.update(request_id=request_id, seq=seq, time_s=0.01 * seq)
    return events


def sample_messages(plan: dict, request_id: str, visualizer=None, stamp_ns: int = 0):
    """What the planner publishes for a request producing ``plan``, in order:
    [(topic, type, rclpy message, QoS dict)]."""
    from std_msgs.msg import String

    from contact_planner.recording import topics
    from contact_planner.visualization import PostureVisualizer

    plan = dict(plan, request_id=request_id)
    visualizer = visualizer or PostureVisualizer(MODEL_DIRS)
    out = []
    events = iter(synthetic_events(plan, request_id))

    def event():
        out.append((topics.EVENTS, topics.STRING, String(data=json.dumps(next(events))),
                    topics.EVENTS_QOS))

    event()                                                        # started
    for index, posture in enumerate(plan["postures"]):
        if index:
            event()                                                # node_expanded
        result = posture["result"]
        out.append((topics.POSTURE_RESULTS, topics.STRING, String(data=json.dumps(result)),
                    topics.POSTURE_RESULTS_QOS))
        event()                                                    # child_solved
        stamp = stamp_ns + index
        out.append((topics.MARKERS, topics.MARKER_ARRAY,
                    visualizer.marker_array(result, stamp=stamp, caption=f"posture {index + 1}"),
                    topics.MARKERS_QOS))
        for joint_state in visualizer.joint_states(result, stamp=stamp):
            out.append((topics.JOINT_STATES, topics.JOINT_STATE, joint_state,
                        topics.JOINT_STATES_QOS))
        out.append(None)                                           # end of a search step
    event()                                                        # goal_reached
    event()                                                        # finished
    out.append((topics.PLAN, topics.STRING, String(data=json.dumps(plan)), topics.PLAN_QOS))
    return out


def build_sample_bag(directory, plan: dict | None = None, *, request_id="test/run 1",
                     start_ns: int = 1_700_000_000_000_000_000, spacing_ns: int = 1_000_000,
                     **recorder_options):
    """Record a representative planning bag; returns (path, expected messages in order).

    Each expected entry: dict(topic, type, data (CDR bytes), plain (the deserialized message
    as plain values), json (the parsed JSON of a std_msgs/String, else None), log_time).
    """
    from rclpy.serialization import deserialize_message, serialize_message

    from contact_planner.recording import PlanRecorder, topics
    from contact_planner.recording.cdr import wire_bytes

    plan = plan or load_sample_plan()
    recorder = PlanRecorder(directory, request_id, **recorder_options)
    expected = []
    clock = start_ns
    try:
        for item in sample_messages(plan, request_id, stamp_ns=start_ns):
            if item is None:
                recorder.flush()                                   # one chunk per search step
                continue
            topic, type_name, msg, qos = item
            clock += spacing_ns
            # as on the wire (serialize_message leaves slack bytes and unzeroed alignment gaps)
            data = wire_bytes(serialize_message(msg), type_name)
            recorder.record(topic, type_name, data, qos, clock)
            received = deserialize_message(data, type(msg))
            payload = json.loads(received.data) if type_name == topics.STRING else None
            expected.append(dict(topic=topic, type=type_name, data=data,
                                 plain=to_plain(received), json=payload, log_time=clock))
    finally:
        recorder.close()
    return Path(recorder.path), expected
