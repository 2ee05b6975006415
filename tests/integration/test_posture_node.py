"""The posture generator node in its own process, seen from an rclpy client (issue 2, item 5).

What only the node does: the service and topic on the wire, errors as responses (the node keeps
serving), parameters, several instances, clean shutdown on SIGINT / SIGTERM.
"""
from __future__ import annotations

import json

import pytest
import yaml

from contact_planning_interfaces.srv import SolvePosture
from tests.support.ros_harness import (MODEL_DIRS, REPO, SOLVE_POSTURE_TYPE, qos,  # noqa: F401
                                       posture_generator_process, ros_client, ros_log_dir,
                                       started)
from tests.support.verify_posture import validate_json, verify_posture

SERVICE = "/posture_generator/solve_posture"
SOLUTIONS = "/posture_generator/solutions"
S1 = "seed_s1_one_platform"
CALL_TIMEOUT = 120.0


@pytest.fixture(scope="module")
def posture_node(ros_client, ros_log_dir):
    process = posture_generator_process(ros_log_dir)
    started([process], ros_client, [(SolvePosture, SERVICE)])
    yield process
    process.stop()


@pytest.fixture(scope="module")
def solutions(ros_client, posture_node):
    collector = ros_client.subscribe(SOLUTIONS, qos(depth=100))
    collector.wait_matched(1)
    yield collector
    ros_client.unsubscribe(collector)


def s1_system() -> dict:
    path = REPO / "config" / "scenarios" / f"{S1}.yaml"
    return yaml.safe_load(path.read_text(encoding="utf-8"))


def solve(client, problem_json: str, service=SERVICE):
    request = SolvePosture.Request()
    request.problem_json = problem_json
    return client.call(SolvePosture, service, request, timeout=CALL_TIMEOUT)


def solve_dict(client, problem: dict, service=SERVICE):
    return solve(client, json.dumps(problem), service)


# --------------------------------------------------------------------------------------------
# A good request
# --------------------------------------------------------------------------------------------
def test_solves_s1_c1_and_publishes_it(ros_client, posture_node, solutions):
    response = solve_dict(ros_client, {"scenario": S1, "contacts": ["C1"],
                                       "request_id": "it-s1-c1"})
    assert response.success, f"{response.error_code}: {response.message}"
    assert response.error_code == ""
    result = json.loads(response.result_json)
    validate_json(result, "posture_result")
    assert result["status"] == "solved"
    assert result["request_id"] == "it-s1-c1"
    assert result["contact_ids"] == ["C1"]
    assert verify_posture(result, MODEL_DIRS) == []

    published = solutions.wait_for(
        lambda ms: any(m.get("request_id") == "it-s1-c1" for m in ms), timeout=30)
    (same,) = [m for m in published if m.get("request_id") == "it-s1-c1"]
    assert same == result


def test_service_found_by_type(ros_client, posture_node):
    assert SERVICE in ros_client.services_of_type(SOLVE_POSTURE_TYPE)


# --------------------------------------------------------------------------------------------
# Bad requests: success=false, a specific code, a message naming the field; the node goes on
# --------------------------------------------------------------------------------------------
def _inline(mutate):
    system = s1_system()
    mutate(system)
    return system


def _reuse(system):
    system["contacts"]["C3"] = {"surfaces": ["left_pad", "stick_top_b"]}


def _unknown_surface(system):
    system["contacts"]["C2"]["surfaces"][0] = "no_such_pad"


def _absolute_model(system):
    system["entities"]["floor"]["model"] = str(REPO / "config" / "environment" / "floor.urdf")


def _escaping_model(system):
    system["entities"]["floor"]["model"] = "../config/environment/floor.urdf"


BAD_REQUESTS = [
    # id, problem_json, error_code, field named in the message
    ("not_json", '{"scenario": "seed_s1_one_platform", "contacts": [C1]', "INVALID_JSON",
     "problem_json"),
    ("empty", "", "INVALID_JSON", "problem_json"),
    ("contacts_not_a_list", json.dumps({"scenario": S1, "contacts": "C1"}), "SCHEMA_VIOLATION",
     "contacts"),
    ("unknown_field", json.dumps({"scenario": S1, "contacts": ["C1"], "colour": "red"}),
     "SCHEMA_VIOLATION", "(root)"),
    ("unknown_scenario", json.dumps({"scenario": "no_such_scenario", "contacts": ["C1"]}),
     "UNKNOWN_SCENARIO", "scenario"),
    ("unknown_contact", json.dumps({"scenario": S1, "contacts": ["C1", "C9"]}),
     "UNKNOWN_CONTACT", "contacts/1"),
    ("unknown_entity", json.dumps({"scenario": S1, "contacts": ["C1"],
                                   "initial_guess": {"robot": {"joints": {"a1": 0.1}}}}),
     "UNKNOWN_ENTITY", "initial_guess/robot"),
    ("unknown_joint", json.dumps({"scenario": S1, "contacts": ["C1"],
                                  "initial_guess": {"platform": {"joints": {"elbow": 0.1}}}}),
     "UNKNOWN_JOINT", "initial_guess/platform/joints/elbow"),
    ("unknown_surface_inline", json.dumps({"system": _inline(_unknown_surface),
                                           "contacts": ["C1"]}),
     "UNKNOWN_SURFACE", "system/contacts/C2/surfaces/0"),
    ("nan", '{"scenario": "seed_s1_one_platform", "contacts": ["C1"], '
            '"weights": {"object_distance": 1.0, "torque": NaN}}', "NOT_FINITE", "weights/torque"),
    ("infinity", '{"scenario": "seed_s1_one_platform", "contacts": ["C1"], '
                 '"goal": {"object": "stick", "position": [0.5, -Infinity, 0.4]}}',
     "NOT_FINITE", "goal/position/1"),
    ("overflow", '{"scenario": "seed_s1_one_platform", "contacts": ["C1"], '
                 '"options": {"time_limit_s": 1e400}}', "NOT_FINITE", "options/time_limit_s"),
    ("surface_reused", json.dumps({"system": _inline(_reuse), "contacts": ["C1", "C3"]}),
     "SURFACE_REUSED", "contacts/1"),
    ("too_large", json.dumps({"scenario": S1, "contacts": ["C1"]}) + " " * 1_000_001,
     "REQUEST_TOO_LARGE", "problem_json"),
    ("absolute_model_path", json.dumps({"system": _inline(_absolute_model), "contacts": ["C1"]}),
     "PATH_NOT_ALLOWED", "system/entities/floor/model"),
    ("model_path_escapes", json.dumps({"system": _inline(_escaping_model), "contacts": ["C1"]}),
     "PATH_NOT_ALLOWED", "system/entities/floor/model"),
]


@pytest.mark.parametrize("problem_json, code, field",
                         [pytest.param(j, c, f, id=i) for i, j, c, f in BAD_REQUESTS])
def test_bad_request_is_refused_and_node_keeps_serving(ros_client, posture_node, problem_json,
                                                       code, field):
    response = solve(ros_client, problem_json)
    assert not response.success
    assert response.error_code == code, response.message
    assert response.message.startswith(field + ":"), response.message
    assert response.result_json == ""
    assert posture_node.alive(), posture_node.describe()


def test_still_serves_after_bad_requests(ros_client, posture_node):
    response = solve_dict(ros_client, {"scenario": S1, "contacts": ["C1"], "request_id": "again"})
    assert response.success, f"{response.error_code}: {response.message}"
    result = json.loads(response.result_json)
    assert result["status"] == "solved" and result["request_id"] == "again"
    assert verify_posture(result, MODEL_DIRS) == []


def test_inline_system_is_solved(ros_client, posture_node):
    system = s1_system()
    system["name"] = "s1_inline_copy"
    response = solve_dict(ros_client, {"system": system, "contacts": ["C1"]})
    assert response.success, f"{response.error_code}: {response.message}"
    result = json.loads(response.result_json)
    validate_json(result, "posture_result")
    assert result["scenario"] == "s1_inline_copy"
    assert verify_posture(result, MODEL_DIRS) == []


# --------------------------------------------------------------------------------------------
# Parameters
# --------------------------------------------------------------------------------------------
def test_parameters_are_declared_with_descriptions(ros_client, posture_node):
    from rcl_interfaces.srv import DescribeParameters, GetParameters
    names = ["model_dirs", "scenario_dirs", "max_request_bytes", "cache_size",
             "result_cache_size", "service_name", "solutions_topic"]
    request = DescribeParameters.Request()
    request.names = names
    ros_client.wait_for_service(DescribeParameters, "/posture_generator/describe_parameters")
    described = ros_client.call(DescribeParameters, "/posture_generator/describe_parameters",
                                request).descriptors
    assert [d.name for d in described] == names
    assert all(d.description for d in described)
    by_name = {d.name: d for d in described}
    assert by_name["max_request_bytes"].integer_range[0].from_value >= 1
    request = GetParameters.Request()
    request.names = ["model_dirs", "max_request_bytes"]
    values = ros_client.call(GetParameters, "/posture_generator/get_parameters", request).values
    assert list(values[0].string_array_value) == ["config"]  # from the params file
    assert values[1].integer_value == 1_000_000


# --------------------------------------------------------------------------------------------
# Several instances; shutdown
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("sig", ["SIGINT", "SIGTERM"])
def test_second_instance_and_clean_exit(ros_client, ros_log_dir, posture_node, sig):
    name = f"posture_generator_{sig.lower()}"
    service = f"/{name}/solve_posture"
    process = posture_generator_process(ros_log_dir, name=name)
    started([process], ros_client, [(SolvePosture, service)])
    try:
        assert {SERVICE, service} <= set(ros_client.services_of_type(SOLVE_POSTURE_TYPE))
        response = solve_dict(ros_client, {"scenario": S1, "contacts": ["C1"]}, service=service)
        assert response.success, f"{response.error_code}: {response.message}"
        import signal
        process.signal_group(getattr(signal, sig))
        returncode = process.proc.wait(timeout=15)
        assert returncode == 0, process.describe()
    finally:
        process.stop()
    assert posture_node.alive()
