"""Both nodes in separate processes over DDS; an rclpy client plans (issue 3, "What it must show").

Two posture generators (/posture_generator, /posture_generator_2) and one planner that finds
them by type. Every plan is checked from its numbers: the contact sequence the scenario's
geometry implies, every posture re-verified independently, kept contacts that do not slide, and
every message the planner emits validated against its schema.
"""
from __future__ import annotations

import json
import math
import signal
import threading

import pytest

from contact_planning_interfaces.srv import CancelPlan, PlanContacts, SolvePosture
from contact_planner.core.metric import Weights
from tests.support.ros_harness import (MODEL_DIRS,  # noqa: F401
                                       contact_planner_process, posture_generator_process, qos,
                                       ros_client, ros_log_dir, started)
from tests.support.verify_posture import validate_json, verify_posture

PLAN_SERVICE = "/contact_planner/plan_contacts"
CANCEL_SERVICE = "/contact_planner/cancel"
EVENTS = "/contact_planner/events"
PLAN_TOPIC = "/contact_planner/plan"
GENERATORS = ["posture_generator", "posture_generator_2"]
PLAN_TIMEOUT = 900.0  # a safety net only: every request has a time budget below it

EXPECTED = {
    "seed_s1_one_platform": [["C1"], ["C1", "C2"], ["C2"]],
    "seed_s2_two_platforms": [["C1"], ["C1", "C2"], ["C2"], ["C2", "C3"], ["C3"], ["C3", "C4"],
                              ["C4"]],
    "seed_s3_swapped": [["C1"], ["C1", "C4"], ["C4"]],
    # the stick lies on the table (C0, friction only); the left arm picks it up, hands it over
    "table_pickup": [["C0"], ["C0", "C1"], ["C1"], ["C1", "C2"], ["C2"]],
}
LOCATION_TOL_M = 1e-3
LOCATION_TOL_RAD = math.radians(1.0)


# --------------------------------------------------------------------------------------------
# Fixtures
# --------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def nodes(ros_client, ros_log_dir):
    generators = [posture_generator_process(ros_log_dir, name) for name in GENERATORS]
    planner = contact_planner_process(ros_log_dir)
    processes = generators + [planner]
    services = [(SolvePosture, f"/{name}/solve_posture") for name in GENERATORS]
    services.append((PlanContacts, PLAN_SERVICE))
    started(processes, ros_client, services)
    yield {"generators": generators, "planner": planner}
    for process in processes:
        process.stop()


@pytest.fixture(scope="module")
def events(ros_client, nodes):
    collector = ros_client.subscribe(EVENTS, qos(depth=1000))
    collector.wait_matched(1)
    yield collector
    ros_client.unsubscribe(collector)


@pytest.fixture(scope="module")
def plans_topic(ros_client, nodes):
    collector = ros_client.subscribe(PLAN_TOPIC, qos(depth=100, transient_local=True))
    collector.wait_matched(1)
    yield collector
    ros_client.unsubscribe(collector)


@pytest.fixture(scope="module")
def solutions(ros_client, nodes):
    collectors = {name: ros_client.subscribe(f"/{name}/solutions", qos(depth=1000))
                  for name in GENERATORS}
    for collector in collectors.values():
        collector.wait_matched(1)
    yield collectors
    for collector in collectors.values():
        ros_client.unsubscribe(collector)


class Run:
    def __init__(self, response, plan, events):
        self.response = response
        self.plan = plan
        self.events = events

    def describe(self) -> str:
        lines = [f"response: success={self.response.success} code={self.response.error_code!r} "
                 f"message={self.response.message!r}"]
        if self.plan:
            lines.append(f"plan status {self.plan['status']}: "
                         f"{[p['contacts'] for p in self.plan['postures']]}; "
                         f"statistics {self.plan['statistics']}")
        for e in self.events:
            detail = {k: v for k, v in e.items() if k not in ("kind", "request_id", "seq")}
            lines.append(f"  {e['seq']:3d} {e['kind']} {detail}")
        return "\n".join(lines)


def run_plan(client, events, request: dict, timeout=PLAN_TIMEOUT, service=PLAN_SERVICE) -> Run:
    rid = request["request_id"]
    msg = PlanContacts.Request()
    msg.request_json = json.dumps(request)
    response = client.call(PlanContacts, service, msg, timeout=timeout)
    plan = json.loads(response.plan_json) if response.plan_json else None
    mine = []
    if response.success:
        received = events.wait_for(lambda ms: any(
            m.get("request_id") == rid and m.get("kind") == "finished" for m in ms), timeout=60)
        mine = [m for m in received if m.get("request_id") == rid]
    return Run(response, plan, mine)


_plans: dict = {}
_plans_lock = threading.Lock()


def planned(client, events, scenario, strategy) -> Run:
    """The plan of (scenario, strategy), computed once per module."""
    key = (scenario, strategy)
    with _plans_lock:
        if key not in _plans:
            _plans[key] = run_plan(client, events, {"scenario": scenario, "strategy": strategy,
                                                    "request_id": f"e2e-{scenario}-{strategy}"})
        return _plans[key]


# --------------------------------------------------------------------------------------------
# Checks shared by the tests
# --------------------------------------------------------------------------------------------
def check_events(run: Run):
    events = run.events
    assert events, "no events received"
    for event in events:
        validate_json(event, "planner_event")
    assert [e["seq"] for e in events] == list(range(len(events))), "events out of order or lost"
    assert events[0]["kind"] == "started"
    assert events[-1]["kind"] == "finished"
    assert [e["kind"] for e in events].count("finished") == 1
    assert events[-1]["status"] == run.plan["status"]
    assert events[-1]["statistics"]["postures_solved"] == run.plan["statistics"]["postures_solved"]
    times = [e["time_s"] for e in events]
    assert times == sorted(times)


# every posture after the root costs its metric plus the contact change (no scenario sets it)
CONTACT_CHANGE = Weights().contact_change


def check_plan_consistency(plan: dict):
    validate_json(plan, "plan")
    postures = plan["postures"]
    cumulative = 0.0
    for index, posture in enumerate(postures):
        assert posture["contacts"] == sorted(posture["result"]["contact_ids"])
        if index == 0:
            assert posture["transition"] is None and posture["cumulative_cost"] == 0.0
            continue
        before, after = set(postures[index - 1]["contacts"]), set(posture["contacts"])
        if len(after) > len(before):
            assert posture["transition"] == "transfer"
            assert after - before == {posture["changed_contact"]} and before < after
        else:
            assert posture["transition"] == "transit"
            assert before - after == {posture["changed_contact"]} and after < before
        cumulative += posture["metric"] + CONTACT_CHANGE
        assert posture["cumulative_cost"] == pytest.approx(cumulative, rel=1e-9, abs=1e-12)


def check_postures_verified(plan: dict):
    for index, posture in enumerate(plan["postures"]):
        violations = verify_posture(posture["result"], MODEL_DIRS)
        assert violations == [], f"posture {index} {posture['contacts']}: {violations}"


def check_kept_contacts_do_not_slide(plan: dict):
    postures = plan["postures"]
    for index in range(1, len(postures)):
        before = {c["id"]: c["location"] for c in postures[index - 1]["result"]["contacts"]}
        after = {c["id"]: c["location"] for c in postures[index]["result"]["contacts"]}
        for cid in sorted(set(before) & set(after)):
            a, b = before[cid], after[cid]
            assert math.hypot(a["x"] - b["x"], a["y"] - b["y"]) <= LOCATION_TOL_M, \
                f"{cid} slid between postures {index - 1} and {index}: {a} -> {b}"
            dtheta = math.atan2(math.sin(a["theta"] - b["theta"]), math.cos(a["theta"] - b["theta"]))
            assert abs(dtheta) <= LOCATION_TOL_RAD, \
                f"{cid} turned between postures {index - 1} and {index}: {a} -> {b}"


def check_published_plan(plans_topic, plan):
    rid = plan["request_id"]
    received = plans_topic.wait_for(lambda ms: any(m.get("request_id") == rid for m in ms),
                                    timeout=60)
    (same,) = [m for m in received if m.get("request_id") == rid]
    assert same == plan


# --------------------------------------------------------------------------------------------
# The thesis's scenarios, both strategies
# --------------------------------------------------------------------------------------------
CASES = [
    pytest.param("seed_s1_one_platform", "greedy", id="s1-greedy"),
    pytest.param("seed_s1_one_platform", "optimal", id="s1-optimal"),
    pytest.param("seed_s3_swapped", "greedy", id="s3-greedy"),
    pytest.param("seed_s3_swapped", "optimal", id="s3-optimal", marks=pytest.mark.slow),
    pytest.param("seed_s2_two_platforms", "greedy", id="s2-greedy", marks=pytest.mark.slow),
    pytest.param("seed_s2_two_platforms", "optimal", id="s2-optimal", marks=pytest.mark.slow),
    pytest.param("table_pickup", "greedy", id="table-greedy"),
    pytest.param("table_pickup", "optimal", id="table-optimal", marks=pytest.mark.slow),
]


@pytest.mark.parametrize("scenario, strategy", CASES)
def test_plan_has_expected_sequence(ros_client, events, plans_topic, scenario, strategy):
    run = planned(ros_client, events, scenario, strategy)
    assert run.response.success, run.describe()
    plan = run.plan
    assert plan["strategy"] == strategy and plan["scenario"] == scenario
    assert plan["status"] == "goal_reached", run.describe()
    assert [p["contacts"] for p in plan["postures"]] == EXPECTED[scenario], run.describe()
    check_plan_consistency(plan)
    check_postures_verified(plan)
    check_kept_contacts_do_not_slide(plan)
    check_events(run)
    check_published_plan(plans_topic, plan)


@pytest.mark.parametrize("scenario", [
    pytest.param("seed_s1_one_platform", id="s1"),
    pytest.param("seed_s3_swapped", id="s3", marks=pytest.mark.slow),
    pytest.param("seed_s2_two_platforms", id="s2", marks=pytest.mark.slow),
])
def test_optimal_costs_at_most_greedy(ros_client, events, scenario):
    greedy = planned(ros_client, events, scenario, "greedy")
    optimal = planned(ros_client, events, scenario, "optimal")
    assert greedy.plan["status"] == "goal_reached", greedy.describe()
    assert optimal.plan["status"] == "goal_reached", optimal.describe()
    assert optimal.plan["postures"][-1]["cumulative_cost"] <= \
        greedy.plan["postures"][-1]["cumulative_cost"] + 1e-6


@pytest.mark.slow
def test_batches_use_both_generators(ros_client, events, solutions):
    for collector in solutions.values():
        collector.clear()
    run = run_plan(ros_client, events, {"scenario": "seed_s2_two_platforms",
                                        "strategy": "greedy", "request_id": "e2e-spread",
                                        "budgets": {"max_postures": 8}})
    assert run.response.success, run.describe()
    solved = run.plan["statistics"]["postures_solved"]
    counts = {}
    for name, collector in solutions.items():
        msgs = collector.wait_for(lambda ms: True, timeout=1)
        ids = [str(m.get("request_id", "")) for m in msgs]
        # the postures (not the lazy motions' requests, the children's again: request_id/motion)
        counts[name] = sum(1 for i in ids if i.startswith("e2e-spread/")
                           and not i.endswith("/motion"))
    assert sum(counts.values()) == solved, counts
    assert all(n > 0 for n in counts.values()), counts


# --------------------------------------------------------------------------------------------
# Topics
# --------------------------------------------------------------------------------------------
def test_early_subscriber_gets_events_in_order_and_the_plan(ros_client, nodes):
    early_events = ros_client.subscribe(EVENTS, qos(depth=1000))
    early_plan = ros_client.subscribe(PLAN_TOPIC, qos(depth=10))
    try:
        early_events.wait_matched(1)
        early_plan.wait_matched(1)
        run = run_plan(ros_client, early_events, {"scenario": "seed_s1_one_platform",
                                                  "strategy": "greedy",
                                                  "request_id": "e2e-early"})
        assert run.response.success, run.describe()
        check_events(run)
        check_published_plan(early_plan, run.plan)
    finally:
        ros_client.unsubscribe(early_events)
        ros_client.unsubscribe(early_plan)


def test_late_subscriber_gets_the_last_plan(ros_client, events):
    run = run_plan(ros_client, events, {"scenario": "seed_s1_one_platform", "strategy": "greedy",
                                        "request_id": "e2e-late"})
    assert run.response.success, run.describe()
    late = ros_client.subscribe(PLAN_TOPIC, qos(depth=1, transient_local=True))
    try:
        received = late.wait_for(lambda ms: any(m.get("request_id") == "e2e-late" for m in ms),
                                 timeout=30)
        (plan,) = [m for m in received if m.get("request_id") == "e2e-late"]
        assert plan == run.plan
        validate_json(plan, "plan")
    finally:
        ros_client.unsubscribe(late)


# --------------------------------------------------------------------------------------------
# Budgets and hopeless goals
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("strategy", ["greedy", "optimal"])
def test_tiny_budget_ends_budget_exhausted(ros_client, events, strategy):
    run = run_plan(ros_client, events, {"scenario": "seed_s2_two_platforms", "strategy": strategy,
                                        "budgets": {"max_postures": 3},
                                        "request_id": f"e2e-tiny-{strategy}"})
    assert run.response.success, run.describe()
    plan = run.plan
    assert plan["status"] == "budget_exhausted", run.describe()
    assert plan["statistics"]["postures_solved"] <= 3
    kinds = [e["kind"] for e in run.events]
    assert kinds[-2:] == ["budget_exhausted", "finished"], run.describe()
    assert run.events[-2]["which"] == "postures"
    check_events(run)
    check_plan_consistency(plan)
    check_postures_verified(plan)
    assert plan["postures"] and plan["postures"][0]["contacts"] == ["C1"]


@pytest.mark.parametrize("strategy", ["greedy", "optimal"])
def test_unreachable_goal_ends_with_no_plan(ros_client, events, strategy):
    budgets = {"max_postures": 40, "max_nodes": 20, "time_limit_s": 300.0}
    run = run_plan(ros_client, events, {
        "scenario": "seed_s1_one_platform", "strategy": strategy, "budgets": budgets,
        "goal": {"object": "stick", "position": [10.5, -0.8, 0.45], "tolerance": 0.01},
        "request_id": f"e2e-unreachable-{strategy}"})
    assert run.response.success, run.describe()
    plan = run.plan
    assert plan["status"] == "no_plan", run.describe()
    assert "no plan" in plan["message"]
    stats = plan["statistics"]
    assert stats["postures_solved"] <= budgets["max_postures"]
    assert stats["nodes_expanded"] <= budgets["max_nodes"]
    assert stats["wall_time_s"] <= budgets["time_limit_s"]
    assert [e["kind"] for e in run.events][-2:] == ["no_plan", "finished"]
    assert not any(e["kind"] == "goal_reached" for e in run.events)
    check_events(run)
    check_plan_consistency(plan)


# --------------------------------------------------------------------------------------------
# Bad requests, cancellation, shutdown
# --------------------------------------------------------------------------------------------
BAD_PLAN_REQUESTS = [
    ("not_json", "{scenario: s1}", "INVALID_JSON", "request_json"),
    ("bad_strategy", json.dumps({"scenario": "seed_s1_one_platform", "strategy": "best"}),
     "SCHEMA_VIOLATION", "strategy"),
    ("no_scenario", json.dumps({"strategy": "greedy"}), "SCHEMA_VIOLATION", "(root)"),
    ("unknown_scenario", json.dumps({"scenario": "no_such_scenario"}), "UNKNOWN_SCENARIO",
     "scenario"),
    ("unknown_contact", json.dumps({"scenario": "seed_s1_one_platform",
                                    "initial_posture": ["C9"]}),
     "UNKNOWN_CONTACT", "initial_posture/0"),
    ("surface_reused", json.dumps({"scenario": "seed_s2_two_platforms",
                                   "final_posture": ["C1", "C3"]}),
     "SURFACE_REUSED", "final_posture"),
    ("unknown_goal_object", json.dumps({"scenario": "seed_s1_one_platform",
                                        "goal": {"object": "ball", "position": [0, 0, 1]}}),
     "UNKNOWN_ENTITY", "goal/object"),
    ("nan", '{"scenario": "seed_s1_one_platform", "weights": {"torque": NaN}}', "NOT_FINITE",
     "weights/torque"),
]


@pytest.mark.parametrize("request_json, code, field",
                         [pytest.param(j, c, f, id=i) for i, j, c, f in BAD_PLAN_REQUESTS])
def test_bad_plan_request_is_refused(ros_client, nodes, request_json, code, field):
    msg = PlanContacts.Request()
    msg.request_json = request_json
    response = ros_client.call(PlanContacts, PLAN_SERVICE, msg, timeout=60)
    assert not response.success
    assert response.error_code == code, response.message
    assert response.message.startswith(field + ":"), response.message
    assert response.plan_json == ""
    assert nodes["planner"].alive()


@pytest.mark.slow
def test_cancel_a_running_plan(ros_client, events):
    rid = "e2e-cancel"
    result = {}

    def plan_in_background():
        result["run"] = run_plan(ros_client, events, {"scenario": "seed_s2_two_platforms",
                                                      "strategy": "optimal", "request_id": rid})

    thread = threading.Thread(target=plan_in_background, daemon=True)
    thread.start()
    events.wait_for(lambda ms: any(m.get("request_id") == rid and m.get("kind") == "child_solved"
                                   for m in ms), timeout=120)
    request = CancelPlan.Request()
    request.request_id = rid
    response = ros_client.call(CancelPlan, CANCEL_SERVICE, request, timeout=30)
    assert response.success, response.message
    thread.join(timeout=300)
    assert not thread.is_alive()
    run = result["run"]
    assert run.response.success and run.plan["status"] == "cancelled", run.describe()
    assert [e["kind"] for e in run.events][-2:] == ["cancelled", "finished"]
    check_events(run)

    request.request_id = "no-such-run"
    assert not ros_client.call(CancelPlan, CANCEL_SERVICE, request, timeout=30).success


@pytest.mark.slow
def test_planner_exits_cleanly_on_sigterm_while_planning(ros_client, ros_log_dir, nodes):
    # this planner is given its posture service by parameter instead of finding it by type
    planner = contact_planner_process(
        ros_log_dir, name="contact_planner_sigterm",
        overrides={"posture_services": ["/posture_generator_2/solve_posture"]})
    service = "/contact_planner_sigterm/plan_contacts"
    started([planner], ros_client, [(PlanContacts, service)])
    try:
        own_events = ros_client.subscribe("/contact_planner_sigterm/events", qos(depth=1000))
        own_events.wait_matched(1)
        msg = PlanContacts.Request()
        msg.request_json = json.dumps({"scenario": "seed_s2_two_platforms", "strategy": "optimal",
                                       "request_id": "e2e-sigterm"})
        ros_client.client(PlanContacts, service).call_async(msg)
        received = own_events.wait_for(lambda ms: any(m.get("kind") == "child_solved"
                                                      for m in ms), timeout=120)
        # mid-plan: a posture is solved and the plan is not finished (the first event, sent
        # right after discovery, may be lost before the planner's side has matched us)
        assert not any(m.get("kind") == "finished" for m in received)
        planner.signal_group(signal.SIGTERM)
        assert planner.proc.wait(timeout=30) == 0, planner.describe()
        ros_client.unsubscribe(own_events)
    finally:
        planner.stop()
    assert all(g.alive() for g in nodes["generators"])


def test_no_posture_service_ends_with_solver_error(ros_client, ros_log_dir, nodes):
    planner = contact_planner_process(
        ros_log_dir, name="contact_planner_alone",
        overrides={"posture_services": ["/nobody/solve_posture"],
                   "posture_discovery_timeout_s": 1.0})
    service = "/contact_planner_alone/plan_contacts"
    started([planner], ros_client, [(PlanContacts, service)])
    try:
        own_events = ros_client.subscribe("/contact_planner_alone/events", qos(depth=1000))
        own_events.wait_matched(1)
        run = run_plan(ros_client, own_events, {"scenario": "seed_s1_one_platform",
                                                "request_id": "e2e-alone"},
                       timeout=120, service=service)
        assert run.response.success, run.describe()
        assert run.plan["status"] == "solver_error", run.describe()
        assert "/nobody/solve_posture" in run.plan["message"]
        assert [e["kind"] for e in run.events] == ["started", "solver_error", "finished"]
        check_events(run)
        validate_json(run.plan, "plan")
        ros_client.unsubscribe(own_events)
    finally:
        assert planner.stop() == 0, planner.describe()


def test_inline_system_plan(ros_client, events):
    import yaml
    from tests.support.ros_harness import REPO
    system = yaml.safe_load((REPO / "config" / "scenarios" / "seed_s1_one_platform.yaml")
                            .read_text(encoding="utf-8"))
    system["name"] = "s1_inline"
    run = run_plan(ros_client, events, {"system": system, "strategy": "greedy",
                                        "request_id": "e2e-inline"})
    assert run.response.success, run.describe()
    plan = run.plan
    assert plan["status"] == "goal_reached" and plan["scenario"] == "s1_inline", run.describe()
    assert [p["contacts"] for p in plan["postures"]] == EXPECTED["seed_s1_one_platform"]
    check_plan_consistency(plan)
    check_postures_verified(plan)
    check_events(run)


def test_inline_system_with_forbidden_model_path_is_refused(ros_client, nodes):
    import yaml
    from tests.support.ros_harness import REPO
    system = yaml.safe_load((REPO / "config" / "scenarios" / "seed_s1_one_platform.yaml")
                            .read_text(encoding="utf-8"))
    system["entities"]["floor"]["model"] = "/etc/hostname"
    msg = PlanContacts.Request()
    msg.request_json = json.dumps({"system": system})
    response = ros_client.call(PlanContacts, PLAN_SERVICE, msg, timeout=60)
    assert not response.success and response.error_code == "PATH_NOT_ALLOWED", response.message
    assert response.message.startswith("system/entities/floor/model:")
