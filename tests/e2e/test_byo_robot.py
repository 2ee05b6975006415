"""Bring your own robot (issue 5): a Franka Panda and a UR5 from example-robot-data hand over a box.

Both nodes in separate processes over DDS (one posture generator, one planner given its
service), an rclpy client plans `panda_ur5_box_handover` with both strategies. The robots' collision
geometry is their example-robot-data meshes (convex hulls); every posture of the plan is
re-verified independently by tests/support/verify_posture.py, which builds the hulls itself.
"""
from __future__ import annotations

import json
import math

import pytest
import yaml

from contact_planning_interfaces.srv import PlanContacts
from tests.support.ros_harness import (MODEL_DIRS, event_collector, generator_and_planner,  # noqa: F401
                                       ros_client, ros_log_dir)
from tests.support.ros_harness import REPO
from tests.support.verify_posture import validate_json, verify_posture

SCENARIO = "panda_ur5_box_handover"
SCENARIO_DATA = yaml.safe_load((REPO / "config" / "scenarios" / f"{SCENARIO}.yaml")
                               .read_text(encoding="utf-8"))
# Names of their own, so that nodes of other test modules (same DDS domain) cannot answer
GENERATOR = "posture_generator_byo"
PLANNER = "contact_planner_byo"
PLAN_SERVICE = f"/{PLANNER}/plan_contacts"
EXPECTED = [["C1"], ["C1", "C2"], ["C2"]]
PLAN_TIMEOUT = 600.0  # a safety net only: the request's time budget is below it


@pytest.fixture(scope="module")
def nodes(ros_client, ros_log_dir):
    yield from generator_and_planner(ros_client, ros_log_dir, GENERATOR, PLANNER)


@pytest.fixture(scope="module")
def events(ros_client, nodes):
    yield from event_collector(ros_client, PLANNER)


def plan(client, events, strategy):
    rid = f"byo-{strategy}"
    msg = PlanContacts.Request()
    msg.request_json = json.dumps({"scenario": SCENARIO, "strategy": strategy, "request_id": rid,
                                   "budgets": {"time_limit_s": 300.0}})
    response = client.call(PlanContacts, PLAN_SERVICE, msg, timeout=PLAN_TIMEOUT)
    assert response.success, f"{response.error_code}: {response.message}"
    received = events.wait_for(lambda ms: any(m.get("request_id") == rid and
                                              m.get("kind") == "finished" for m in ms), timeout=60)
    return json.loads(response.plan_json), [m for m in received if m.get("request_id") == rid]


@pytest.mark.parametrize("strategy", ["greedy", "optimal"])
def test_panda_hands_the_box_to_the_ur5(ros_client, events, strategy):
    result, own_events = plan(ros_client, events, strategy)
    summary = (f"status {result['status']}: {[p['contacts'] for p in result['postures']]} "
               f"{result.get('message', '')} {result['statistics']}")
    validate_json(result, "plan")
    assert result["status"] == "goal_reached", summary
    assert [p["contacts"] for p in result["postures"]] == EXPECTED, summary
    assert [e["kind"] for e in own_events][0] == "started"
    assert [e["kind"] for e in own_events][-1] == "finished"

    entities = None
    for index, posture in enumerate(result["postures"]):
        posture_result = posture["result"]
        violations = verify_posture(posture_result, MODEL_DIRS)
        assert violations == [], f"posture {index} {posture['contacts']}: {violations}"
        entities = posture_result["entities"]
        # the meshes were used: collision pairs between mesh links were checked and reported
        links = {(p["a"]["entity"], p["a"]["link"]) for p in posture_result["collision"]["pairs"]}
        assert ("panda", "panda_link5") in links or ("panda", "panda_link4") in links
    # the goal is met in the last posture (box centre within the tolerance of the goal)
    goal = SCENARIO_DATA["goal"]
    box = entities["box"]["base"]["position"]
    assert math.dist(box, goal["position"]) <= goal["tolerance"]
    # the hand-over keeps the UR5's grip: C2 does not slide from {C1, C2} to {C2}
    c2 = [{c["id"]: c["location"] for c in p["result"]["contacts"]}["C2"]
          for p in result["postures"][1:]]
    assert abs(c2[0]["x"] - c2[1]["x"]) < 1e-3 and abs(c2[0]["y"] - c2[1]["y"]) < 1e-3
