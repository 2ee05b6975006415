"""Fuzzing both services of running nodes with hypothesis (issue 4, "What it must show").

At least FUZZ_REQUESTS generated malformed and adversarial requests go to SolvePosture and as
many to PlanContacts (strategies.py: random JSON, mutated valid requests, NaN/Infinity/1e400,
wrong types, deep nesting, long strings, path escapes, broken inline URDF, raw text, payloads
over the size limit). Every response must be well formed: success=false with a known, non-empty
error code (INTERNAL_ERROR is not accepted: it would be a bug), an empty payload and a message;
or success=true with a payload that validates against its schema. The node must stay up, still
solve a good request afterwards, and its resident memory (VmRSS) must grow by less than
MAX_RSS_GROWTH_MB over the run.

The fuzzed nodes clamp solves to 0.1 s and plans to 3 postures and 2 s, so the requests that
happen to be valid stay cheap.
"""
from __future__ import annotations

import collections
import json
import os

import pytest
from hypothesis import HealthCheck, Phase, given, settings

from tests.robustness import strategies
from tests.robustness.helpers import ERROR_CODES, PLANNER_CODES, plan, rss_mb, scenario_dict, solve
from tests.support.ros_harness import contact_planner_process, posture_generator_process, started
from tests.support.verify_posture import validate_json

FUZZ_REQUESTS = int(os.environ.get("CONTACT_PLANNING_FUZZ_REQUESTS", "1000"))
MAX_RSS_GROWTH_MB = 100.0
GEN = "/posture_generator/solve_posture"
PLAN = "/contact_planner/plan_contacts"
GEN_MAX_BYTES = 1_000_000
PLAN_MAX_BYTES = 4_000_000

pytestmark = pytest.mark.fuzz


@pytest.fixture(scope="module")
def fuzz_nodes(ros_client, ros_log_dir):
    from contact_planning_interfaces.srv import PlanContacts, SolvePosture
    generator = posture_generator_process(ros_log_dir, overrides={
        "max_solve_time_s": 0.1, "max_request_bytes": GEN_MAX_BYTES})
    planner = contact_planner_process(ros_log_dir, overrides={
        "posture_services": [GEN], "max_solve_time_s": 0.1, "max_plan_time_s": 2.0,
        "max_plan_postures": 3, "max_plan_nodes": 2, "posture_call_timeout_s": 30.0,
        "max_request_bytes": PLAN_MAX_BYTES})
    started([generator, planner], ros_client, [(SolvePosture, GEN), (PlanContacts, PLAN)])
    yield {"generator": generator, "planner": planner}
    for process in (generator, planner):
        process.stop()


def _s1_inline():
    system = scenario_dict("seed_s1_one_platform")
    system["name"] = "s1_fuzz"
    return system


TINY = {"time_limit_s": 0.05, "max_iterations": 20, "optimization_iterations": 5}
GEN_BASES = [
    {"scenario": "seed_s1_one_platform", "contacts": ["C1"], "options": TINY,
     "request_id": "fuzz"},
    {"scenario": "seed_s2_two_platforms", "contacts": ["C1", "C2"],
     "fixed_locations": {"C1": {"x": 0.0, "y": 0.0, "theta": 0.0}},
     "initial_guess": {"platform1": {"joints": {"left_a1": 0.1},
                                     "base": {"position": [0, 0, 0],
                                              "quaternion": [0, 0, 0, 1]}}},
     "goal": {"object": "stick", "position": [0.5, -4.0, 0.45]},
     "weights": {"object_distance": 1.0, "torque": 1e-4}, "options": TINY},
    {"system": _s1_inline(), "contacts": ["C2"], "options": TINY},
]
PLAN_BASES = [
    {"scenario": "seed_s1_one_platform", "strategy": "greedy", "request_id": "fuzz-plan",
     "budgets": {"max_postures": 1, "time_limit_s": 1.0}, "solver_options": TINY},
    {"scenario": "seed_s2_two_platforms", "strategy": "optimal", "initial_posture": ["C1"],
     "final_posture": ["C4"], "goal": {"object": "stick", "position": [0.5, -4.0, 0.45],
                                       "tolerance": 0.1},
     "weights": {"object_distance": 100.0, "torque": 1e-5}, "n_min": 1,
     "final_match": "superset", "budgets": {"max_nodes": 1, "max_postures": 2},
     "solver_options": TINY},
    {"system": _s1_inline(), "budgets": {"max_postures": 1}, "solver_options": TINY},
]


def _check(response, payload_field, schema, codes, tally):
    payload = getattr(response, payload_field)
    if response.success:
        assert response.error_code == "", response.error_code
        validate_json(json.loads(payload), schema)
        tally["success"] += 1
    else:
        assert response.error_code in codes and response.error_code != "INTERNAL_ERROR", \
            f"{response.error_code}: {response.message}"
        assert response.message and len(response.message) <= 2000, response.message[:300]
        assert payload == ""
        tally[response.error_code] += 1


def _fuzz(node, send, strategy, check):
    tally = collections.Counter()

    @settings(max_examples=FUZZ_REQUESTS, deadline=None, database=None, derandomize=False,
              phases=(Phase.generate, Phase.shrink), print_blob=True,
              suppress_health_check=list(HealthCheck))
    @given(text=strategy)
    def one(text):
        response = send(text)
        check(response, tally)
        tally["requests"] += 1
        assert node.alive(), node.describe()

    one()
    return tally


def _report(name, tally, before, after):
    codes = {k: v for k, v in sorted(tally.items()) if k not in ("requests", "success")}
    print(f"\n{name}: {tally['requests']} requests, {tally['success']} accepted, refusals "
          f"{codes}; VmRSS {before:.1f} -> {after:.1f} MB")


def test_fuzz_solve_posture(ros_client, fuzz_nodes):
    node = fuzz_nodes["generator"]
    for base in GEN_BASES:  # warm up: caches filled, before the first measurement
        assert solve(ros_client, GEN, base).success
    before = rss_mb(node.pid)
    tally = _fuzz(node, lambda text: solve(ros_client, GEN, text, timeout=60),
                  strategies.requests(GEN_BASES, GEN_MAX_BYTES),
                  lambda r, t: _check(r, "result_json", "posture_result", ERROR_CODES, t))
    after = rss_mb(node.pid)
    _report("SolvePosture", tally, before, after)
    assert tally["requests"] >= FUZZ_REQUESTS
    assert after - before < MAX_RSS_GROWTH_MB, (before, after)
    assert len([k for k in tally if k not in ("requests", "success")]) >= 5, tally  # variety
    response = solve(ros_client, GEN, {"scenario": "seed_s1_one_platform", "contacts": ["C1"],
                                       "request_id": "after-fuzz"})
    assert response.success and json.loads(response.result_json)["request_id"] == "after-fuzz"
    assert node.alive()


def test_fuzz_plan_contacts(ros_client, fuzz_nodes):
    node = fuzz_nodes["planner"]
    for base in PLAN_BASES:
        response, _ = plan(ros_client, PLAN, base, timeout=60)
        assert response.success, response.message
    before = rss_mb(node.pid)

    def send(text):
        from contact_planning_interfaces.srv import PlanContacts
        msg = PlanContacts.Request()
        msg.request_json = text
        return ros_client.call(PlanContacts, PLAN, msg, timeout=60)

    tally = _fuzz(node, send, strategies.requests(PLAN_BASES, PLAN_MAX_BYTES),
                  lambda r, t: _check(r, "plan_json", "plan", PLANNER_CODES, t))
    after = rss_mb(node.pid)
    _report("PlanContacts", tally, before, after)
    assert tally["requests"] >= FUZZ_REQUESTS
    assert after - before < MAX_RSS_GROWTH_MB, (before, after)
    assert len([k for k in tally if k not in ("requests", "success")]) >= 5, tally
    response, plan_dict = plan(ros_client, PLAN, {"scenario": "seed_s1_one_platform",
                                                  "request_id": "after-fuzz-plan",
                                                  "budgets": {"max_postures": 1}})
    assert response.success and plan_dict["request_id"] == "after-fuzz-plan", response.message
    assert node.alive() and fuzz_nodes["generator"].alive()
