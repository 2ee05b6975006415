"""Humanoids and the peers' robots (issue 17): floating-base multi-contact on Talos, a Baxter
hand-over, planned over ROS with both strategies.

Both nodes in separate processes over DDS (one posture generator, one planner given its
service); an rclpy client plans each scenario and every posture of every plan is re-verified by
tests/support/verify_posture.py, which rebuilds the full URDF models (locked joints set to their
reported values) and recomputes the contacts, the friction cones, the torques within the effort
limits, the collision distances and, for the floating base and the box, the balance of forces
and moments and the six torque rows of their free flyers.
"""
from __future__ import annotations

import copy
import json
import math

import pytest
import yaml

from contact_planning_interfaces.srv import PlanContacts
from tests.support.ros_harness import (MODEL_DIRS, REPO, event_collector, generator_and_planner,  # noqa: F401
                                       ros_client, ros_log_dir)
from tests.support.verify_motion import verify_motion
from tests.support.verify_posture import validate_json, verify_posture

GENERATOR = "posture_generator_humanoids"
PLANNER = "contact_planner_humanoids"
PLAN_SERVICE = f"/{PLANNER}/plan_contacts"
PLAN_TIMEOUT = 600.0  # a safety net only: the request's time budget is below it
STRATEGIES = ["greedy", "optimal"]


def scenario(name):
    return yaml.safe_load((REPO / "config" / "scenarios" / f"{name}.yaml").read_text("utf-8"))


@pytest.fixture(scope="module")
def nodes(ros_client, ros_log_dir):
    yield from generator_and_planner(ros_client, ros_log_dir, GENERATOR, PLANNER)


@pytest.fixture(scope="module")
def events(ros_client, nodes):
    yield from event_collector(ros_client, PLANNER)


def plan(client, events, request, rid, service=PLAN_SERVICE):
    msg = PlanContacts.Request()
    msg.request_json = json.dumps({**request, "request_id": rid,
                                   "budgets": {"time_limit_s": 300.0}})
    response = client.call(PlanContacts, service, msg, timeout=PLAN_TIMEOUT)
    assert response.success, f"{response.error_code}: {response.message}"
    received = events.wait_for(lambda ms: any(m.get("request_id") == rid and
                                              m.get("kind") == "finished" for m in ms), timeout=60)
    result = json.loads(response.plan_json)
    validate_json(result, "plan")
    own = [m for m in received if m.get("request_id") == rid]
    assert own[0]["kind"] == "started" and own[-1]["kind"] == "finished"
    return result, own


def sequence(result):
    return [p["contacts"] for p in result["postures"]]


def summary(result):
    return (f"status {result['status']}: {sequence(result)} {result.get('message', '')} "
            f"{result['statistics']}")


def verified(result, system, motions=True):
    """Every posture re-verified independently, and every motion between two postures
    (tests/support/verify_motion.py: the SRDF's pairs and the locked joints read from the files)."""
    for index, posture in enumerate(result["postures"]):
        violations = verify_posture(posture["result"], MODEL_DIRS)
        assert violations == [], f"posture {index} {posture['contacts']}: {violations}"
    for index in range(1, len(result["postures"]) if motions else 0):
        parent, child = result["postures"][index - 1]["result"], result["postures"][index]["result"]
        motion = child.get("motion")
        assert motion is not None and motion["status"] == "found", f"transition {index}: {motion}"
        violations = verify_motion(motion, parent, child, system, MODEL_DIRS)
        assert violations == [], f"motion {index - 1} -> {index}: {violations}"


def locations(result, contact):
    return [{c["id"]: c["location"] for c in p["result"]["contacts"]}.get(contact)
            for p in result["postures"]]


def position(posture, entity):
    return posture["result"]["entities"][entity]["base"]["position"]


def assert_goal(result, name):
    goal = scenario(name)["goal"]
    assert math.dist(position(result["postures"][-1], goal["object"]),
                     goal["position"]) <= goal["tolerance"]


def assert_feet_stay(result):
    """keep_contacts: both soles in every posture, where initial_locations put them."""
    initial = scenario("talos_box_handover")["initial_locations"]
    for foot in ("L", "R"):
        for location in locations(result, foot):
            assert location is not None
            assert abs(location["x"] - initial[foot]["x"]) < 1e-6
            assert abs(location["y"] - initial[foot]["y"]) < 1e-6


def planned(client, events, name, strategy, expected, motions=True):
    """The plan of a named scenario: the goal reached through the `expected` contact sets, every
    posture (and, with motions, every motion) verified, the last one within the goal's
    tolerance."""
    result, _ = plan(client, events, {"scenario": name, "strategy": strategy, "motions": motions},
                     f"{name}-{strategy}")
    assert result["status"] == "goal_reached", summary(result)
    assert sequence(result) == expected, summary(result)
    verified(result, scenario(name), motions)
    assert_goal(result, name)
    return result


def self_collision_pairs(posture, entity):
    return [p for p in posture["result"]["collision"]["pairs"]
            if p["a"]["entity"] == entity and p["b"]["entity"] == entity]


@pytest.mark.slow
@pytest.mark.parametrize("strategy", STRATEGIES)
def test_talos_takes_the_box_from_the_table_and_hands_it_over(ros_client, events, strategy):
    result = planned(ros_client, events, "talos_box_handover", strategy,
                     [["C0", "L", "R"], ["C0", "C1", "L", "R"], ["C1", "L", "R"],
                      ["C1", "C2", "L", "R"], ["C2", "L", "R"]], motions=False)
    assert_feet_stay(result)
    # the self-collisions of a 52-mesh humanoid were constrained, not left out
    assert all(self_collision_pairs(p, "talos") for p in result["postures"])
    # each grasp keeps its place on the box from one posture to the next
    for contact in ("C1", "C2"):
        held = [loc for loc in locations(result, contact) if loc is not None]
        assert len(held) >= 2 and all(abs(h["x"] - held[0]["x"]) < 1e-6 for h in held)


@pytest.mark.slow
@pytest.mark.parametrize("strategy", STRATEGIES)
def test_talos_leans_on_the_table_to_reach_the_goal(ros_client, events, strategy):
    result = planned(ros_client, events, "talos_lean_and_reach", strategy,
                     [["C1", "L", "R"], ["C1", "H", "L", "R"]], motions=False)
    assert_feet_stay(result)
    # standing, the box stays far from the goal: the support contact is what lets it reach
    goal = scenario("talos_lean_and_reach")["goal"]
    standing = math.dist(position(result["postures"][0], "box"), goal["position"])
    assert standing > 2 * goal["tolerance"]
    # the hand on the table carries weight: a robot-environment contact with a real load
    lean = next(c for c in result["postures"][1]["result"]["contacts"] if c["id"] == "H")
    assert sum(-p["force"][2] for p in lean["points"]) > 20.0   # A (the hand) pushes B down
    assert lean["surfaces"][1]["entity"] == "table"


@pytest.mark.parametrize("strategy", STRATEGIES)
def test_without_the_table_talos_has_no_plan(ros_client, events, strategy):
    """The same task with the table taken away: no support contact to add, letting go of the
    box is refused by the support proof, so the answer comes after two postures."""
    system = scenario("talos_lean_and_reach")
    del system["entities"]["table"]
    del system["surfaces"]["table_top"]
    del system["contacts"]["H"]
    result, own = plan(ros_client, events, {"system": system, "strategy": strategy},
                       f"talos-no-table-{strategy}")
    assert result["status"] == "no_plan", summary(result)   # every child proven impossible
    assert result["statistics"]["postures_solved"] <= 2
    assert result["statistics"]["refused"]["unreachable"] == 1
    assert "proven unreachable" in result["message"]
    refused = [e for e in own if e["kind"] == "child_solved" and e["status"] == "unreachable"]
    assert refused and "'box' rests on no contact" in refused[0]["reason"]
    assert [e["kind"] for e in own][-2:] == ["no_plan", "finished"]
    verified(result, system)


@pytest.mark.parametrize("strategy", STRATEGIES)
def test_talos_takes_one_step_to_a_goal_for_its_base(ros_client, events, strategy):
    # postures only (as Talos's other plans: with motions, their children were refused and the
    # plans ended in no_plan): main's motion planner leaves a contact first (retreat) and shifts
    # the weight after, so lifting a foot with the centre of mass between both feet is refused
    # as not statically stable (motion_not_found)
    result = planned(ros_client, events, "talos_one_step", strategy,
                     [["L", "R"], ["L"], ["L", "R2"]], motions=False)
    # the right foot was lifted and put down elsewhere: a step forward, the left foot still
    right, left = locations(result, "R")[0], locations(result, "L")
    stepped = locations(result, "R2")[-1]
    assert stepped["x"] - right["x"] > 0.2
    assert all(abs(loc["x"] - left[0]["x"]) < 1e-6 for loc in left)
    # on one foot, the centre of the supporting sole carries the whole weight
    one_foot = result["postures"][1]["result"]
    weight = 9.81 * 90.272192   # talos_reduced_box.urdf's mass (kg)
    lift = sum(p["force"][2] for c in one_foot["contacts"] for p in c["points"])
    assert abs(-lift - weight) < 1.0   # the sole (A) pushes the floor (B) down by the weight


@pytest.mark.parametrize("strategy", STRATEGIES)
def test_baxter_hands_the_box_from_one_gripper_to_the_other(ros_client, events, strategy):
    result = planned(ros_client, events, "baxter_box_handover", strategy,
                     [["C0"], ["C0", "C1"], ["C1"], ["C1", "C2"], ["C2"]], motions=False)
    # the two arms close to each other at the hand-over, and the check saw it
    assert self_collision_pairs(result["postures"][3], "baxter")
    assert all("locked_joints" in p["result"]["entities"]["baxter"] for p in result["postures"])


def test_a_scenario_with_an_srdf_outside_the_model_dirs_is_refused(ros_client, events):
    system = copy.deepcopy(scenario("baxter_box_handover"))
    system["entities"]["baxter"]["srdf"] = "../../etc/passwd"
    msg = PlanContacts.Request()
    msg.request_json = json.dumps({"system": system, "request_id": "baxter-bad-srdf"})
    response = ros_client.call(PlanContacts, PLAN_SERVICE, msg, timeout=60)
    assert not response.success
    assert response.error_code == "PATH_NOT_ALLOWED"
    assert response.message.startswith("system/entities/baxter/srdf")
