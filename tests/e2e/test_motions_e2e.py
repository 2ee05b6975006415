"""An S2 plan with motions over DDS: its bag holds the trajectories (read back with rosbags),
and `replay` publishes them and plays the motions (issue 16, "What it must show").

Both nodes run in their own processes; the bag is read by rosbags (independent of the
product's reader) and compared with the plan's motions; then `replay` runs in a process of its
own and a subscriber of this test receives the trajectories and the joint states that move
along them.
"""
from __future__ import annotations

import json
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from contact_planner.recording import topics
from contact_planning_interfaces.srv import PlanContacts, PlanMotion, SolvePosture
from tests.support.ros_harness import (contact_planner_process, node_env,  # noqa: F401
                                       posture_generator_process, qos, ros_client, ros_log_dir,
                                       started)

PLAN_SERVICE = "/contact_planner/plan_contacts"
pytestmark = pytest.mark.slow


class Typed:
    """Every message of one topic of a given type, with waiting on a condition."""

    def __init__(self, node, topic, msg_type, depth):
        self.messages, self._cond = [], threading.Condition()
        self.subscription = node.create_subscription(msg_type, topic, self._on, qos(depth=depth))

    def _on(self, msg):
        with self._cond:
            self.messages.append(msg)
            self._cond.notify_all()

    def wait_for(self, predicate, timeout):
        deadline = time.monotonic() + timeout
        with self._cond:
            while not predicate(self.messages):
                if time.monotonic() > deadline:
                    raise TimeoutError(f"{len(self.messages)} messages")
                self._cond.wait(0.2)
            return list(self.messages)


@pytest.fixture(scope="module")
def s2_plan(ros_client, ros_log_dir, tmp_path_factory):
    recordings = tmp_path_factory.mktemp("recordings")
    generator = posture_generator_process(ros_log_dir)
    planner = contact_planner_process(ros_log_dir, overrides={"recording_dir": str(recordings)})
    try:
        started([generator, planner], ros_client,
                [(SolvePosture, "/posture_generator/solve_posture"), (PlanContacts, PLAN_SERVICE)])
        response = ros_client.call(PlanContacts, PLAN_SERVICE, PlanContacts.Request(
            request_json=json.dumps({"scenario": "seed_s2_two_platforms",
                                     "request_id": "motions-s2"})), timeout=900)
        assert response.success, response.message
        yield json.loads(response.plan_json)
    finally:
        for process in (planner, generator):
            process.stop()


def _expected(plan):
    """(joint names with the entity prefix, number of points) of every trajectory, in order."""
    out = []
    for posture in plan["postures"][1:]:
        for trajectory in posture["result"]["motion"]["trajectories"]:
            out.append(([f"{trajectory['entity']}/{j}" for j in trajectory["joint_names"]],
                        len(trajectory["points"])))
    return out


def test_the_bag_holds_every_transitions_trajectories(s2_plan):
    assert s2_plan["status"] == "goal_reached", s2_plan["message"]
    assert len(s2_plan["postures"]) == 7
    assert all(p["result"]["motion"]["status"] == "found" for p in s2_plan["postures"][1:])
    path = Path(s2_plan["recording"]["path"])
    typestore = get_typestore(Stores.ROS2_JAZZY)
    recorded = []
    with AnyReader([path], default_typestore=typestore) as reader:
        connections = [c for c in reader.connections if c.topic == topics.TRAJECTORIES]
        assert connections and connections[0].msgtype == topics.JOINT_TRAJECTORY
        for connection, _t, data in reader.messages(connections=connections):
            message = reader.deserialize(data, connection.msgtype)
            recorded.append((list(message.joint_names), len(message.points), message))
    assert [(names, count) for names, count, _ in recorded] == _expected(s2_plan)
    # the points are the plan's, time stamps included
    first = s2_plan["postures"][1]["result"]["motion"]["trajectories"][0]
    message = recorded[0][2]
    assert list(message.points[-1].positions) == pytest.approx(first["points"][-1]["positions"])
    stamp = first["points"][-1]["time_from_start"]
    assert (message.points[-1].time_from_start.sec,
            message.points[-1].time_from_start.nanosec) == (stamp["sec"], stamp["nanosec"])


def test_the_generator_plans_a_motion_on_request(s2_plan, ros_client):
    """/posture_generator/plan_motion: the motion between two postures of the plan."""
    # what a motion needs of each posture: its entities and contacts (the results' own motions
    # would make the request larger than the node's max_request_bytes)
    first, second = ({"entities": p["result"]["entities"], "contacts": p["result"]["contacts"]}
                     for p in s2_plan["postures"][3:5])
    response = ros_client.call(PlanMotion, "/posture_generator/plan_motion", PlanMotion.Request(
        request_json=json.dumps({"scenario": "seed_s2_two_platforms", "from": first,
                                 "to": second})), timeout=120)
    assert response.success, response.message
    motion = json.loads(response.motion_json)
    assert motion["status"] == "found" and motion["broken"] == "C2"
    bad = ros_client.call(PlanMotion, "/posture_generator/plan_motion", PlanMotion.Request(
        request_json="{"), timeout=60)
    assert not bad.success and bad.error_code == "INVALID_JSON"


def test_replay_publishes_the_trajectories_and_plays_the_motions(s2_plan, ros_client,
                                                                 ros_log_dir):
    path = s2_plan["recording"]["path"]
    trajectories = Typed(ros_client.node, topics.TRAJECTORIES, JointTrajectory, 100)
    states = Typed(ros_client.node, topics.JOINT_STATES, JointState, 1000)
    log = open(Path(ros_log_dir) / "replay_motions.log", "w")
    replay = subprocess.Popen([sys.executable, "-m", "contact_planner.replay", path,
                               "--rate", "20", "--wait-for-subscribers", "20",
                               "--topics", topics.TRAJECTORIES, topics.JOINT_STATES],
                              stdout=log, stderr=subprocess.STDOUT, env=node_env(),
                              start_new_session=True)
    try:
        assert replay.wait(timeout=300) == 0, Path(log.name).read_text()[-2000:]
    finally:
        if replay.poll() is None:
            replay.kill()
        log.close()
    expected = _expected(s2_plan)
    got = trajectories.wait_for(lambda ms: len(ms) >= len(expected), timeout=30)
    assert [(list(m.joint_names), len(m.points)) for m in got] == expected
    # joint states move along the motions: the first platform's left arm passes through the
    # trajectory's intermediate positions, not only the postures'
    moving = states.wait_for(lambda ms: len(ms) > 50, timeout=30)
    left_a1 = {round(m.position[list(m.name).index("platform1/left_a1")], 4)
               for m in moving if "platform1/left_a1" in m.name}
    postures = {round(p["result"]["entities"]["platform1"]["joints"]["left_a1"], 4)
                for p in s2_plan["postures"]}
    assert len(left_a1 - postures) > 5
    for collector in (trajectories, states):
        ros_client.node.destroy_subscription(collector.subscription)
