"""Faults (issue 4, item 3; issue 19, item 3): a posture generator killed (SIGKILL), frozen
(SIGSTOP) or stopped (SIGINT) in the middle of a plan, with and without a second generator; a
killed generator costs a plan at most one call timeout, and later plans none; a generator
frozen for longer than a solve's time limit does not turn the plan into no_plan; a planner
killed in the middle of a plan and restarted.

The fault is injected when the planner announces an expansion (`node_expanded`: the batch of
its children is being sent), so that calls are in flight to the victim. Outcomes, within the
configured timeouts (posture_call_timeout_s = CALL_TIMEOUT):

* with a second generator: the victim leaves its health request unanswered (or its calls time
  out, or its service leaves the graph), the children are re-sent to the other generator, the
  plan reaches its goal with the expected sequence, and the later batches go to the other
  generator only (the victim is suspect until it answers a health request, or gone);
* alone: the plan ends with status solver_error and a message naming the service and why;
  nothing hangs, and once the generator is back (SIGCONT) the planner plans again;
* a planner restarted after SIGKILL serves again, with no stale state.
"""
from __future__ import annotations

import signal
import time

import pytest

from tests.robustness.helpers import PlanCall, call_until_answered, events_of, finished, plan
from tests.support.ros_harness import qos
from tests.support.verify_posture import validate_json

CALL_TIMEOUT = 6.0
SOLVE_LIMIT = 4.0
S2 = "seed_s2_two_platforms"
S2_PLAN = [["C1"], ["C1", "C2"], ["C2"], ["C2", "C3"], ["C3"], ["C3", "C4"], ["C4"]]
PLANNER_PARAMS = {"posture_call_timeout_s": CALL_TIMEOUT, "max_solve_time_s": SOLVE_LIMIT,
                  "posture_discovery_timeout_s": 2.0, "posture_quarantine_s": 120.0}
MARGIN = 30.0  # what the rest of a plan may take on a loaded 2-core machine, beyond the timeouts
# The faults are the posture service's: plans without motions, so that a call's time is the
# posture's alone (bounded by SOLVE_LIMIT, below CALL_TIMEOUT); motions add their own budget.
NO_MOTIONS = {"motions": False}


def _subscribe(ros_client, planner):
    collector = ros_client.subscribe(f"/{planner}/events", qos(depth=1000))
    collector.wait_matched(1)
    return collector


def _expanding(request_id):
    return lambda ms: any(m.get("request_id") == request_id and m.get("kind") == "node_expanded"
                          and m.get("n_children", 0) >= 2 for m in ms)


@pytest.fixture
def solutions(ros_client):
    """Collectors of /<generator>/solutions, created on demand."""
    collectors = {}

    def of(name):
        if name not in collectors:
            collectors[name] = ros_client.subscribe(f"/{name}/solutions", qos(depth=1000))
            collectors[name].wait_matched(1)
        return collectors[name]

    yield of
    for collector in collectors.values():
        ros_client.unsubscribe(collector)


@pytest.mark.parametrize("fault", ["SIGKILL", "SIGSTOP", "SIGINT"])
def test_generator_fault_with_a_second_generator(ros_client, nodes, solutions, fault):
    planner_name = f"contact_planner_{fault.lower()}_two"
    # names of this case's own: a generator of the case before (killed, stopped) may still be
    # on the graph for a while under its name
    victim_name, spare_name = (f"posture_generator_{role}_{fault.lower()}"
                               for role in ("victim", "spare"))
    gens, planner = nodes(generators=(victim_name, spare_name),
                          planner=planner_name, planner_overrides=PLANNER_PARAMS)
    victim, spare = gens
    spare_solutions = solutions(spare_name)
    events = _subscribe(ros_client, planner_name)
    rid = f"fault-{fault.lower()}-two"
    call = PlanCall(ros_client, f"/{planner_name}/plan_contacts",
                    {"scenario": S2, "strategy": "greedy", "request_id": rid, **NO_MOTIONS})
    events.wait_for(_expanding(rid), timeout=120)
    victim.signal_group(getattr(signal, fault))
    injected = time.monotonic()
    response, plan_dict = call.wait(CALL_TIMEOUT + MARGIN + 60)
    assert response.success, response.message
    validate_json(plan_dict, "plan")
    assert plan_dict["status"] == "goal_reached", plan_dict["message"]
    assert [p["contacts"] for p in plan_dict["postures"]] == S2_PLAN
    # every posture of the plan from the second batch after the fault on was solved by the
    # spare. (The fault lands after the root's expansion is announced; by then the root's batch
    # (a solve and a reach proof) and the next one's single solve may both have been answered,
    # by either generator: postures[2] came from the victim in 5 of 18 runs, 6 per signal;
    # with postures[3:], 12 of 12 passed.)
    after = plan_dict["postures"][3:]
    spare_ids = {m["request_id"] for m in spare_solutions.wait_for(lambda ms: True, 1)}
    assert all(p["result"]["request_id"] in spare_ids for p in after)
    assert call.answered_at - injected < CALL_TIMEOUT + MARGIN + 60
    received = events.wait_for(finished(rid), timeout=30)
    kinds = [e["kind"] for e in events_of(received, rid)]
    assert kinds[0] == "started" and kinds[-1] == "finished"
    assert planner.alive() and spare.alive()
    # the planner keeps serving, with the spare only (the victim is quarantined or gone)
    response, again = plan(ros_client, f"/{planner_name}/plan_contacts",
                           {"scenario": "seed_s1_one_platform", "request_id": rid + "-again"},
                           timeout=120)
    assert response.success and again["status"] == "goal_reached", response.message
    assert time.monotonic() - call.answered_at < CALL_TIMEOUT + MARGIN + 60
    ros_client.unsubscribe(events)


@pytest.mark.parametrize("fault", ["SIGKILL", "SIGSTOP"])
def test_generator_fault_alone_ends_with_solver_error(ros_client, nodes, fault):
    planner_name = f"contact_planner_{fault.lower()}_alone"
    gens, planner = nodes(generators=("posture_generator_alone",), planner=planner_name,
                          planner_overrides=PLANNER_PARAMS)
    (victim,) = gens
    events = _subscribe(ros_client, planner_name)
    rid = f"fault-{fault.lower()}-alone"
    call = PlanCall(ros_client, f"/{planner_name}/plan_contacts",
                    {"scenario": S2, "strategy": "greedy", "request_id": rid, **NO_MOTIONS})
    events.wait_for(_expanding(rid), timeout=120)
    victim.signal_group(getattr(signal, fault))
    injected = time.monotonic()
    # the call in flight times out (or the service vanishes): the plan ends, it does not hang
    response, plan_dict = call.wait(CALL_TIMEOUT + 30)
    waited = call.answered_at - injected
    assert waited < CALL_TIMEOUT + 5.0, waited
    assert response.success, response.message
    validate_json(plan_dict, "plan")
    assert plan_dict["status"] == "solver_error", plan_dict["message"]
    message = plan_dict["message"]
    assert "/posture_generator_alone/solve_posture" in message, message
    assert "timed out after 6 s" in message or "disappeared from the graph" in message, message
    assert plan_dict["postures"] and plan_dict["postures"][0]["contacts"] == ["C1"]
    received = events.wait_for(finished(rid), timeout=30)
    kinds = [e["kind"] for e in events_of(received, rid)]
    assert kinds[-2:] == ["solver_error", "finished"], kinds
    assert planner.alive()
    if fault == "SIGSTOP":
        # the generator comes back: the planner uses it again (a quarantined service is still
        # used when it is the only one), and the plan succeeds
        victim.signal_group(signal.SIGCONT)
        response, again = plan(ros_client, f"/{planner_name}/plan_contacts",
                               {"scenario": "seed_s1_one_platform", "request_id": rid + "-back"},
                               timeout=120)
        assert response.success and again["status"] == "goal_reached", response.message
    ros_client.unsubscribe(events)


def test_planner_restarted_after_a_crash_serves_again(ros_client, nodes, ros_log_dir):
    from contact_planning_interfaces.srv import CancelPlan, PlanContacts
    from tests.support.ros_harness import contact_planner_process, started
    planner_name = "contact_planner_restart"
    gens, planner = nodes(generators=("posture_generator_r1", "posture_generator_r2"),
                          planner=planner_name, planner_overrides=PLANNER_PARAMS)
    service = f"/{planner_name}/plan_contacts"
    events = _subscribe(ros_client, planner_name)
    rid = "restart"
    PlanCall(ros_client, service,
             {"scenario": S2, "strategy": "optimal", "request_id": rid, **NO_MOTIONS},
             timeout=60)
    events.wait_for(lambda ms: any(m.get("request_id") == rid and m.get("kind") == "child_solved"
                                   for m in ms), timeout=120)
    planner.signal_group(signal.SIGKILL)
    planner.proc.wait(timeout=10)
    assert planner.returncode == -signal.SIGKILL
    ros_client.unsubscribe(events)

    restarted = contact_planner_process(ros_log_dir, name=planner_name,
                                        overrides=PLANNER_PARAMS)
    started([restarted], ros_client, [(PlanContacts, service)])
    try:
        events = _subscribe(ros_client, planner_name)
        # no stale state: nothing is running, and the crashed plan's request_id is free
        status = call_until_answered(ros_client, CancelPlan, f"/{planner_name}/cancel",
                                     CancelPlan.Request())
        assert not status.success and status.message == "no plan is running"
        refused = call_until_answered(ros_client, PlanContacts, service,
                                      PlanContacts.Request(request_json="{}"))
        assert refused.error_code == "SCHEMA_VIOLATION"
        response, plan_dict = plan(ros_client, service, {"scenario": "seed_s1_one_platform",
                                                         "request_id": rid}, timeout=120)
        assert response.success, response.message
        assert plan_dict["status"] == "goal_reached" and plan_dict["request_id"] == rid
        received = events.wait_for(finished(rid), timeout=30)
        mine = events_of(received, rid)
        assert [e["seq"] for e in mine] == list(range(len(mine)))  # one run, from seq 0
        assert all(g.alive() for g in gens)
        ros_client.unsubscribe(events)
    finally:
        restarted.stop()


def test_a_killed_generator_among_two_costs_a_plan_at_most_one_call_timeout(ros_client, nodes,
                                                                           solutions):
    """Counted, not timed: each call that waits out posture_call_timeout_s is a `timed_out`
    fault of the plan (its solver_faults); a call re-sent because its generator left a health
    request unanswered costs a health timeout instead (`not_answering`)."""
    planner_name = "contact_planner_kill_cost"
    victim_name, spare_name = "posture_generator_kc_victim", "posture_generator_kc_spare"
    gens, planner = nodes(generators=(victim_name, spare_name), planner=planner_name,
                          planner_overrides={**PLANNER_PARAMS, "posture_call_timeout_s": 40.0,
                                             "max_solve_time_s": 20.0})
    victim, spare = gens
    victim_service = f"/{victim_name}/solve_posture"
    spare_solutions = solutions(spare_name)
    events = _subscribe(ros_client, planner_name)
    rid = "kill-cost"
    call = PlanCall(ros_client, f"/{planner_name}/plan_contacts",
                    {"scenario": S2, "strategy": "greedy", "request_id": rid, **NO_MOTIONS})
    events.wait_for(_expanding(rid), timeout=120)
    victim.signal_group(signal.SIGKILL)
    response, plan_dict = call.wait(40.0 + MARGIN + 120)
    assert response.success, response.message
    validate_json(plan_dict, "plan")
    assert plan_dict["status"] == "goal_reached", plan_dict["message"]
    assert [p["contacts"] for p in plan_dict["postures"]] == S2_PLAN
    faults = plan_dict.get("solver_faults", [])
    assert sum(f["fault"] == "timed_out" for f in faults) <= 1, faults
    victims = [f for f in faults if f["service"] == victim_service]
    assert len(victims) <= 1, faults  # the call in flight at the kill, sent again once
    assert all(f["fault"] in ("not_answering", "timed_out", "left_graph") for f in victims)
    # the next plan sends nothing to the dead generator, although it is still on the graph
    response, again = plan(ros_client, f"/{planner_name}/plan_contacts",
                           {"scenario": "seed_s1_one_platform", "request_id": rid + "-next"},
                           timeout=120)
    assert response.success and again["status"] == "goal_reached", response.message
    assert "solver_faults" not in again, again["solver_faults"]
    spare_ids = {m["request_id"] for m in spare_solutions.wait_for(
        lambda ms: any(m.get("request_id") == again["postures"][-1]["result"]["request_id"]
                       for m in ms), 30)}
    assert all(p["result"]["request_id"] in spare_ids for p in again["postures"])
    assert planner.alive() and spare.alive()
    ros_client.unsubscribe(events)


FREEZE_S = 10.0   # longer than a solve's time limit, shorter than the call timeout


def _health(ros_client, generator):
    from contact_planning_interfaces.srv import GeneratorHealth
    return ros_client.call(GeneratorHealth, f"/{generator}/solve_posture/health",
                           GeneratorHealth.Request(), timeout=10.0)


def _stop_while_solving(ros_client, generator, process, call, timeout=120.0):
    """SIGSTOP the generator while its health says it is in the middle of a solve (running
    for 20 to 250 ms: not one refused at once, such as a contact set out of reach, which takes
    about 10 ms, and most likely not about to end); returns that request_id, or None if the
    plan ended first."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and not call.done():
        status = _health(ros_client, generator)
        if status.solving and 0.02 <= status.solving_for_s < 0.25:
            process.signal_group(signal.SIGSTOP)
            return status.solving
    if call.done():
        return None
    raise TimeoutError(f"{generator} was never seen in the middle of a solve")


FROZEN_PARAMS = {**PLANNER_PARAMS, "max_solve_time_s": 3.0, "posture_call_timeout_s": 60.0}


# Alone, the frozen generator's solve is answered after the freeze; its time limit counts the
# solving thread's CPU time, which a stopped process does not spend, so the freeze does not
# make it time_limit (and a time_limit is retried before the plan says no_plan: core/run.py).
@pytest.mark.parametrize("generators", [2, 1])
def test_a_generator_frozen_longer_than_a_solve_time_limit_does_not_make_no_plan(
        ros_client, nodes, generators):
    planner_name = f"contact_planner_frozen_{generators}"
    names = [f"posture_generator_frozen_{generators}_{i}" for i in range(generators)]
    gens, planner = nodes(generators=names, planner=planner_name, planner_overrides={
        **FROZEN_PARAMS, "posture_services": [f"/{n}/solve_posture" for n in names]})
    events = _subscribe(ros_client, planner_name)
    for attempt in range(5):  # until the freeze lands in a solve before the plan has ended
        rid = f"frozen-{generators}-{attempt}"
        call = PlanCall(ros_client, f"/{planner_name}/plan_contacts",
                        {"scenario": S2, "strategy": "greedy", "request_id": rid,
                         **NO_MOTIONS})
        events.wait_for(_expanding(rid), timeout=120)
        frozen = _stop_while_solving(ros_client, names[0], gens[0], call)
        if frozen is not None:
            break
    assert frozen is not None, "every plan ended before a solve could be frozen"
    try:
        time.sleep(FREEZE_S)  # the fault itself: the process is stopped this long
    finally:
        gens[0].signal_group(signal.SIGCONT)
    response, plan_dict = call.wait(FREEZE_S + 60.0 + MARGIN + 120)
    assert response.success, response.message
    validate_json(plan_dict, "plan")
    assert plan_dict["status"] == "goal_reached", plan_dict["message"]
    assert [p["contacts"] for p in plan_dict["postures"]] == S2_PLAN
    if generators == 2:  # the solve the freeze caught was sent to the other generator
        victim = f"/{names[0]}/solve_posture"
        # `frozen` is the solve the health reported just before SIGSTOP; that solve can end
        # before the signal lands, and the generator then stops at this plan's next request
        # (seen once: the only fault was frozen-2-0/4's, not the solve the health had reported)
        assert any(f["service"] == victim and f["request_id"].startswith(f"{rid}/")
                   and f["fault"] in ("not_answering", "timed_out")
                   for f in plan_dict.get("solver_faults", [])), \
            (frozen, plan_dict.get("solver_faults"))
    ros_client.unsubscribe(events)
