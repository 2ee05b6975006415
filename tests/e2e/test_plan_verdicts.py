"""Honest verdicts over ROS (issue 13): a refusal that proves nothing is tried again before a plan
says no_plan, a plan cut by its time says budget_exhausted, and refusals read as sentences.

One posture generator and one planner of their own names (so that nodes of other test modules on
the same DDS domain cannot answer), real Ipopt, every posture of every plan re-verified
independently.
"""
from __future__ import annotations

import json

import pytest

from contact_planning_interfaces.srv import PlanContacts
from tests.support.ros_harness import (MODEL_DIRS, event_collector, generator_and_planner,  # noqa: F401
                                       ros_client, ros_log_dir)
from tests.support.heavy_stick import heavy_stick_system
from tests.support.verify_posture import validate_json, verify_posture

GENERATOR = "posture_generator_verdicts"
PLANNER = "contact_planner_verdicts"
PLAN_SERVICE = f"/{PLANNER}/plan_contacts"
PLAN_TIMEOUT = 900.0   # a safety net only: every request has a time budget below it
S2_PLAN = [["C1"], ["C1", "C2"], ["C2"], ["C2", "C3"], ["C3"], ["C3", "C4"], ["C4"]]
SOLVER_INTERNALS = ("call-back", "callback", "intermediate_", "Ipopt", "premature")


@pytest.fixture(scope="module")
def nodes(ros_client, ros_log_dir):
    yield from generator_and_planner(ros_client, ros_log_dir, GENERATOR, PLANNER)


@pytest.fixture(scope="module")
def events(ros_client, nodes):
    yield from event_collector(ros_client, PLANNER, depth=2000)


def plan(client, events, request):
    rid = request["request_id"]
    msg = PlanContacts.Request()
    msg.request_json = json.dumps(request)
    response = client.call(PlanContacts, PLAN_SERVICE, msg, timeout=PLAN_TIMEOUT)
    assert response.success, f"{response.error_code}: {response.message}"
    result = json.loads(response.plan_json)
    validate_json(result, "plan")
    received = events.wait_for(lambda ms: any(m.get("request_id") == rid
                                              and m.get("kind") == "finished" for m in ms),
                               timeout=60)
    mine = [m for m in received if m.get("request_id") == rid]
    for event in mine:
        validate_json(event, "planner_event")
    return result, mine


def sequence(result):
    return [p["contacts"] for p in result["postures"]]


def assert_verified(result, system=None):
    """Every posture re-verified; an inline system's models (reported as "inline") are handed
    to the verifier as the URDF text the request sent."""
    for index, posture in enumerate(result["postures"]):
        checked = json.loads(json.dumps(posture["result"]))
        for name, entity in checked["entities"].items():
            if system is not None and entity["model"] == "inline":
                entity["model"] = system["entities"][name]["model"]
        violations = verify_posture(checked, MODEL_DIRS)
        assert violations == [], f"posture {index} {posture['contacts']}: {violations}"


def test_s2_with_a_20_kg_stick_plans_the_seven_postures(ros_client, events):
    """The arms carry 20 kg (the worst torque near its limit): the plan of postures still
    exists. (Postures only: its transit {C1,C2} -> {C2} has no quasi-static motion, since the
    retreat of C1's pad leaves C2 alone holding 20 kg where the hand-over put it.)"""
    system = heavy_stick_system("seed_s2_two_platforms", 20.0)
    result, _ = plan(ros_client, events, {"system": system, "strategy": "greedy",
                                          "request_id": "verdicts-s2-20kg", "motions": False,
                                          "budgets": {"time_limit_s": 600.0}})
    assert result["status"] == "goal_reached", result["message"]
    assert sequence(result) == S2_PLAN
    assert_verified(result, system)


def test_children_a_small_budget_refuses_are_retried_and_the_plan_found(ros_client, events):
    """With 3 feasibility iterations every posture is refused at first (not_found: a budget,
    not a proof); each is solved again with retry_options before the search gives up, so S1's
    hand-over is still found, with its motions, and the retried postures verify. (Until the
    approach's waypoints could move every dof where the pad's arm alone cannot hold the
    contacts, motion_not_found: from the retried {C1,C2}, C2's approach along the normal could
    not keep C1 held.)"""
    result, mine = plan(ros_client, events, {
        "scenario": "seed_s1_one_platform", "strategy": "greedy",
        "solver_options": {"max_iterations": 3}, "request_id": "verdicts-retry",
        "budgets": {"time_limit_s": 600.0}})
    assert result["status"] == "goal_reached", result["message"]
    assert sequence(result) == [["C1"], ["C1", "C2"], ["C2"]]
    assert all(p["result"]["motion"]["status"] == "found" for p in result["postures"][1:])
    assert_verified(result)
    stats = result["statistics"]
    assert stats["retried"] >= 1 and stats["retried_solved"] >= 1
    assert stats["refused"]["not_found"] >= 1
    first = [e for e in mine if e["kind"] == "child_solved" and not e.get("retry")]
    again = [e for e in mine if e["kind"] == "child_solved" and e.get("retry")]
    assert any(e["status"] == "not_found" for e in first)
    assert again and all(e["status"] == "solved" for e in again)
    assert all("options.max_iterations = 3" in e["message"] for e in first
               if e["status"] == "not_found")


@pytest.mark.parametrize("strategy", ["greedy", "optimal"])
def test_a_plan_cut_by_its_time_budget_is_budget_exhausted(ros_client, events, strategy):
    """S2 needs eight solves; 0.3 s of plan time cuts it, and the children whose solves the
    remaining time cut short are not proofs: the plan says budget_exhausted, not no_plan."""
    result, mine = plan(ros_client, events, {
        "scenario": "seed_s2_two_platforms", "strategy": strategy,
        "budgets": {"time_limit_s": 0.3}, "request_id": f"verdicts-time-{strategy}"})
    assert result["status"] == "budget_exhausted", result["message"]
    assert [e["which"] for e in mine if e["kind"] == "budget_exhausted"] == ["time"]
    assert_verified(result)


def test_a_refused_initial_posture_says_what_stopped_it(ros_client, events):
    """S2 starting from {C1, C4} (two arms 4.8 m apart on one 1 m stick), the reach check off so
    that Ipopt has to give up on it: the root is refused, retried, refused again. The plan's
    message is the generator's sentence (the limit that stopped each start, the constraint
    farthest from holding, the option to change), not Ipopt's internal text."""
    result, mine = plan(ros_client, events, {
        "scenario": "seed_s2_two_platforms", "strategy": "greedy",
        "initial_posture": ["C1", "C4"], "request_id": "verdicts-far-root",
        "solver_options": {"reach_check": False, "max_iterations": 40},
        "retry_options": {"max_iterations": 80, "restarts": 1},
        "budgets": {"time_limit_s": 600.0}})
    assert result["status"] == "initial_infeasible"
    message = result["message"]
    assert "options.max_iterations = 80" in message, message
    assert not any(text in message for text in SOLVER_INTERNALS), message
    assert "contact C" in message or "torque of" in message, message
    refusals = [e for e in mine if e["kind"] == "child_solved"]
    assert len(refusals) == 2 and refusals[1].get("retry")   # the root, then its retry
    assert all(e["status"] in ("not_found", "infeasible") for e in refusals)
    # with the reach check (the default) the same root is refused at once, with the proof
    result, _ = plan(ros_client, events, {
        "scenario": "seed_s2_two_platforms", "strategy": "greedy",
        "initial_posture": ["C1", "C4"], "request_id": "verdicts-far-root-proof"})
    assert result["status"] == "initial_infeasible"
    assert "status unreachable" in result["message"] and "4.800 m apart" in result["message"]
    assert result["statistics"]["retried"] == 0
