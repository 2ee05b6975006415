"""Cancellation, concurrent plans, the plan queue, and generators joining (issue 4, items 2-4).

Cancellation: a plan whose batch holds a posture solve of SLOW_SOLVE_S seconds (the s2 child
{C1, C4} is infeasible: with a huge iteration budget Ipopt runs to its time limit) is cancelled
while that solve runs; the PlanContacts response must come within CANCEL_BOUND_S of the
CancelPlan call, with status cancelled and the statistics of what was done. The generator still
busy with the abandoned solve is not given the next plan's requests while another is free.

Concurrency: plans with different request_ids run at the same time and get their own plans
and their own events; with one plan slot they are queued and served in order; a full queue
answers BUSY; a request_id in use answers REQUEST_ID_IN_USE. (The last two use a planner whose
only posture service does not exist, so that its plans wait, cheaply, until cancelled.)
"""
from __future__ import annotations

import time

import pytest

from tests.robustness.helpers import PlanCall, cancel, events_of, finished, plan
from tests.support.ros_harness import qos
from tests.support.verify_posture import validate_json

S1 = "seed_s1_one_platform"
S2 = "seed_s2_two_platforms"
S3 = "seed_s3_swapped"
CANCEL_BOUND_S = 1.0
SLOW_SOLVE_S = 15.0
# the infeasible child {C1, C4} then runs to its time limit: no iteration budget, no plateau rule,
# and Ipopt decides it (the reach check would refuse it at once)
SLOW = {"max_iterations": 100000, "stall_iterations": 0, "time_limit_s": SLOW_SOLVE_S,
        "reach_check": False}
PLANNER = "contact_planner_cc"
PLAN_SERVICE = f"/{PLANNER}/plan_contacts"
CANCEL_SERVICE = f"/{PLANNER}/cancel"
GENERATORS = ("posture_generator_cc1", "posture_generator_cc2")
PARAMS = {"max_solve_time_s": 60.0, "posture_call_timeout_s": 90.0,
          "posture_services": [f"/{g}/solve_posture" for g in GENERATORS]}


@pytest.fixture(scope="module")
def cc_nodes(ros_client, ros_log_dir):
    from contact_planning_interfaces.srv import PlanContacts, SolvePosture
    from tests.support.ros_harness import (contact_planner_process, posture_generator_process,
                                           started)
    gens = [posture_generator_process(ros_log_dir, name=g) for g in GENERATORS]
    planner = contact_planner_process(ros_log_dir, name=PLANNER, overrides=PARAMS)
    services = [(SolvePosture, f"/{g}/solve_posture") for g in GENERATORS]
    started(gens + [planner], ros_client, services + [(PlanContacts, PLAN_SERVICE)])
    yield {"generators": gens, "planner": planner}
    for process in gens + [planner]:
        process.stop()


@pytest.fixture(scope="module")
def cc_events(ros_client, cc_nodes):
    collector = ros_client.subscribe(f"/{PLANNER}/events", qos(depth=1000))
    collector.wait_matched(1)
    yield collector
    ros_client.unsubscribe(collector)


@pytest.fixture(scope="module")
def cc_solutions(ros_client, cc_nodes):
    collectors = {g: ros_client.subscribe(f"/{g}/solutions", qos(depth=1000))
                  for g in GENERATORS}
    for collector in collectors.values():
        collector.wait_matched(1)
    yield collectors
    for collector in collectors.values():
        ros_client.unsubscribe(collector)


def _wait_any(collectors, predicate, timeout):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        for collector in collectors.values():
            if any(predicate(m) for m in collector.snapshot()):
                return
        time.sleep(0.02)
    raise TimeoutError("no such posture result published")


# --------------------------------------------------------------------------------------------
# Cancellation
# --------------------------------------------------------------------------------------------
def test_cancel_during_a_long_solve_answers_within_a_second(ros_client, cc_nodes, cc_events,
                                                             cc_solutions):
    rid = "cancel-long"
    call = PlanCall(ros_client, PLAN_SERVICE, {"scenario": S2, "strategy": "greedy",
                                               "request_id": rid, "solver_options": SLOW})
    # the root is solved and expanded; of its two children, {C1, C2} (request .../1) is
    # solved (its generator published it), while {C1, C4} (.../2) runs on
    for collector in cc_solutions.values():
        collector.clear()
    cc_events.wait_for(lambda ms: any(m.get("request_id") == rid and
                                      m.get("kind") == "node_expanded" for m in ms), 120)
    _wait_any(cc_solutions, lambda m: m.get("request_id") == f"{rid}/1", timeout=60)
    assert not call.done()
    sent = time.monotonic()
    status = cancel(ros_client, CANCEL_SERVICE, rid)
    assert status.success, status.message
    response, plan_dict = call.wait(SLOW_SOLVE_S)
    elapsed = call.answered_at - sent
    assert elapsed < CANCEL_BOUND_S, f"answered {elapsed:.3f} s after the cancel call"
    assert response.success, response.message
    validate_json(plan_dict, "plan")
    assert plan_dict["status"] == "cancelled" and plan_dict["request_id"] == rid
    stats = plan_dict["statistics"]
    # partial statistics: the root was solved and expanded; the abandoned batch is not counted
    assert stats["postures_solved"] == 1 and stats["nodes_expanded"] == 1, stats
    assert [p["contacts"] for p in plan_dict["postures"]] == [["C1"]]
    received = cc_events.wait_for(finished(rid), timeout=30)
    mine = events_of(received, rid)
    assert [e["kind"] for e in mine][-2:] == ["cancelled", "finished"]
    assert mine[-1]["statistics"] == stats

    # one generator is still busy with the abandoned solve: the next plan goes to the other
    # and does not wait for it
    started_at = time.monotonic()
    response, again = plan(ros_client, PLAN_SERVICE, {"scenario": S1, "request_id": rid + "-2"},
                           timeout=120)
    assert response.success and again["status"] == "goal_reached", response.message
    assert time.monotonic() - started_at < SLOW_SOLVE_S / 2


def test_cancel_all_and_unknown(ros_client, cc_nodes, cc_events):
    calls = [PlanCall(ros_client, PLAN_SERVICE, {"scenario": S2, "strategy": "greedy",
                                                 "request_id": f"cancel-all-{i}",
                                                 "solver_options": SLOW}) for i in range(2)]
    for i in range(2):
        cc_events.wait_for(lambda ms, i=i: any(
            m.get("request_id") == f"cancel-all-{i}" and m.get("kind") == "started"
            for m in ms), timeout=60)
    assert not cancel(ros_client, CANCEL_SERVICE, "no-such-plan").success
    sent = time.monotonic()
    status = cancel(ros_client, CANCEL_SERVICE, "")
    assert status.success and status.message == "cancelling 2 plan(s)", status.message
    for call in calls:
        response, plan_dict = call.wait(SLOW_SOLVE_S)
        assert call.answered_at - sent < CANCEL_BOUND_S
        assert response.success and plan_dict["status"] == "cancelled", response.message


# --------------------------------------------------------------------------------------------
# Concurrent plans: their own plans, their own events
# --------------------------------------------------------------------------------------------
def _check_own_events(messages, rid, plan_dict):
    mine = events_of(messages, rid)
    assert [e["seq"] for e in mine] == list(range(len(mine))), rid
    assert mine[0]["kind"] == "started" and mine[-1]["kind"] == "finished"
    assert mine[-1]["status"] == plan_dict["status"]
    for event in mine:
        validate_json(event, "planner_event")
    return mine


def test_concurrent_plans_are_not_mixed_up(ros_client, cc_nodes, cc_events):
    requests = [{"scenario": S1, "strategy": "greedy", "request_id": "conc-s1"},
                {"scenario": S3, "strategy": "greedy", "request_id": "conc-s3"},
                {"scenario": S1, "strategy": "optimal", "request_id": "conc-s1-optimal"}]
    expected = {"conc-s1": [["C1"], ["C1", "C2"], ["C2"]],
                "conc-s3": [["C1"], ["C1", "C4"], ["C4"]],
                "conc-s1-optimal": [["C1"], ["C1", "C2"], ["C2"]]}
    calls = [PlanCall(ros_client, PLAN_SERVICE, r) for r in requests]
    plans = {}
    for request, call in zip(requests, calls):
        response, plan_dict = call.wait()
        assert response.success, response.message
        rid = request["request_id"]
        assert plan_dict["request_id"] == rid and plan_dict["scenario"] == request["scenario"]
        assert plan_dict["strategy"] == request["strategy"]
        assert plan_dict["status"] == "goal_reached", plan_dict["message"]
        assert [p["contacts"] for p in plan_dict["postures"]] == expected[rid]
        for posture in plan_dict["postures"]:  # every result is one of this plan's requests
            assert posture["result"]["request_id"].startswith(rid + "/")
            assert posture["result"]["scenario"] == request["scenario"]
        plans[rid] = plan_dict
    received = cc_events.wait_for(lambda ms: all(finished(r)(ms) for r in plans), timeout=60)
    spans = {}
    for rid, plan_dict in plans.items():
        mine = _check_own_events(received, rid, plan_dict)
        for event in mine:
            if event["kind"] == "started":
                assert event["strategy"] == plan_dict["strategy"]
        spans[rid] = (received.index(mine[0]), received.index(mine[-1]))
    # two plan slots (the default): two of the three ran at the same time, never three
    def running_at(index):
        return sum(start <= index <= end for start, end in spans.values())
    assert max(running_at(start) for start, _ in spans.values()) == 2, spans


@pytest.fixture
def waiting_planner(ros_client, nodes):
    """A planner whose plans wait for a posture service that never comes (until cancelled)."""
    def start(name, **overrides):
        _, planner = nodes(generators=(), planner=name, planner_overrides={
            "posture_services": ["/nobody/solve_posture"], "posture_discovery_timeout_s": 600.0,
            **overrides})
        return f"/{name}/plan_contacts", f"/{name}/cancel"

    return start


def _wait_listed(client, cancel_service, rid, where, timeout=30.0):
    """Wait until the planner lists `rid` as running or queued (`where`: "running" or
    "queued"), from the message of a CancelPlan for an id that no plan has."""
    deadline = time.monotonic() + timeout
    while True:
        message = cancel(client, cancel_service, "no-plan-has-this-id").message
        listed = message.split("(running or queued: ", 1)[-1].rstrip(")").split(", ")
        if rid in listed:
            return message
        if time.monotonic() > deadline:
            raise TimeoutError(f"{rid} not {where} within {timeout} s: {message}")
        time.sleep(0.05)


def test_request_id_in_use_is_refused(ros_client, waiting_planner):
    service, cancel_service = waiting_planner("contact_planner_in_use")
    rid = "in-use"
    call = PlanCall(ros_client, service, {"scenario": S1, "request_id": rid})
    _wait_listed(ros_client, cancel_service, rid, "running")
    response, _ = plan(ros_client, service, {"scenario": S3, "request_id": rid}, timeout=60)
    assert not response.success and response.error_code == "REQUEST_ID_IN_USE"
    assert response.message.startswith("request_id:")
    assert cancel(ros_client, cancel_service, rid).success
    response, plan_dict = call.wait(30)
    assert plan_dict["status"] == "cancelled"
    # the id is free again
    call = PlanCall(ros_client, service, {"scenario": S3, "request_id": rid})
    _wait_listed(ros_client, cancel_service, rid, "running")
    assert cancel(ros_client, cancel_service, rid).success
    response, plan_dict = call.wait(30)
    assert plan_dict["status"] == "cancelled" and plan_dict["scenario"] == S3


# --------------------------------------------------------------------------------------------
# The queue (one plan slot), BUSY
# --------------------------------------------------------------------------------------------
def test_plans_are_queued_and_served_in_order(ros_client, nodes, cc_nodes):
    name = "contact_planner_queue"
    _, planner = nodes(generators=(), planner=name, planner_overrides={
        **PARAMS, "max_concurrent_plans": 1, "max_queued_plans": 4})
    events = ros_client.subscribe(f"/{name}/events", qos(depth=1000))
    events.wait_matched(1)
    rids = [f"queued-{i}" for i in range(3)]
    calls = [PlanCall(ros_client, f"/{name}/plan_contacts",
                      {"scenario": S1, "request_id": rid}) for rid in rids]
    for rid, call in zip(rids, calls):
        response, plan_dict = call.wait()
        assert response.success and plan_dict["status"] == "goal_reached", response.message
        assert plan_dict["request_id"] == rid
    received = events.wait_for(lambda ms: all(finished(r)(ms) for r in rids), timeout=60)
    spans = sorted((received.index(events_of(received, r)[0]),
                    received.index(events_of(received, r)[-1])) for r in rids)
    for (_, end), (start, _) in zip(spans, spans[1:]):
        assert end < start, spans  # one at a time: each started after the previous finished
    ros_client.unsubscribe(events)


def test_full_queue_answers_busy_and_a_queued_plan_cancels_at_once(ros_client,
                                                                    waiting_planner):
    service, cancel_service = waiting_planner(
        "contact_planner_busy", max_concurrent_plans=1, max_queued_plans=1)
    running = PlanCall(ros_client, service, {"scenario": S1, "request_id": "busy-running"})
    _wait_listed(ros_client, cancel_service, "busy-running", "running")
    queued = PlanCall(ros_client, service, {"scenario": S1, "request_id": "busy-queued"})
    _wait_listed(ros_client, cancel_service, "busy-queued", "queued")
    response, _ = plan(ros_client, service, {"scenario": S1, "request_id": "busy-third"}, 60)
    assert not response.success and response.error_code == "BUSY", response.message
    assert "max_queued_plans = 1" in response.message
    sent = time.monotonic()
    assert cancel(ros_client, cancel_service, "busy-queued").success
    response, plan_dict = queued.wait(30)
    assert queued.answered_at - sent < CANCEL_BOUND_S
    assert response.success and plan_dict["status"] == "cancelled"
    validate_json(plan_dict, "plan")
    assert plan_dict["statistics"]["postures_solved"] == 0 and plan_dict["postures"] == []
    assert not running.done()
    sent = time.monotonic()
    assert cancel(ros_client, cancel_service, "busy-running").success
    response, plan_dict = running.wait(30)
    assert running.answered_at - sent < CANCEL_BOUND_S
    assert plan_dict["status"] == "cancelled"
