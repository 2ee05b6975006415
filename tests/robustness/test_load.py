"""Bursts (issue 19, item 1): 30 simultaneous SolvePosture calls and 30 simultaneous PlanContacts
calls, every one answered within its timeout, with a result or BUSY; none lost.

Before issue 19 both services kept rclpy's default service history (10 requests), and a request
beyond it was dropped by the middleware, unanswered: of 20 simultaneous SolvePosture calls, 11
were answered. Now each node takes every request as it arrives and answers BUSY beyond what it
holds (a generator: one solving + max_queued_requests waiting; the planner:
max_concurrent_plans running + max_queued_plans waiting).

The calls come from 30 clients of their own, or from one client. Every client of a service
receives the responses to all of them (rmw_fastrtps), so the clients keep a history as deep as
the burst (README, "Limits and faults").
"""
from __future__ import annotations

import json
import threading
import time

import pytest

from tests.support.verify_posture import validate_json

N = 30
S1 = "seed_s1_one_platform"
GENERATOR_QUEUE = 4    # posture_generator.yaml: max_queued_requests
PLANS_TAKEN = 2 + 8    # contact_planner.yaml: max_concurrent_plans + max_queued_plans


def _clients(ros_client, srv_type, name, how_many):
    from rclpy.qos import QoSProfile
    clients = [ros_client.node.create_client(srv_type, name, qos_profile=QoSProfile(depth=100))
               for _ in range(how_many)]
    for client in clients:
        assert client.wait_for_service(timeout_sec=60.0), name
    return clients


def _burst(clients, requests, timeout):
    """Send every request at once (request i from clients[i % len(clients)]); the responses in
    order, None where none came within `timeout`."""
    answers = [None] * len(requests)
    done = threading.Semaphore(0)
    futures = []
    for i, request in enumerate(requests):
        future = clients[i % len(clients)].call_async(request)

        def answered(f, i=i):
            answers[i] = f.result()
            done.release()
        future.add_done_callback(answered)
        futures.append(future)
    deadline = time.monotonic() + timeout
    for _ in requests:
        if not done.acquire(timeout=max(0.0, deadline - time.monotonic())):
            break
    for i, future in enumerate(futures):
        if not future.done():
            clients[i % len(clients)].remove_pending_request(future)
    return answers


def _destroy(ros_client, clients):
    for client in clients:
        ros_client.node.destroy_client(client)


@pytest.mark.parametrize("senders", [N, 1], ids=["30-clients", "1-client"])
def test_simultaneous_solve_posture_calls_are_all_answered(ros_client, nodes, senders):
    from contact_planning_interfaces.srv import SolvePosture
    name = f"posture_generator_burst_{senders}"
    nodes(generators=(name,), planner=None)
    service = f"/{name}/solve_posture"
    clients = _clients(ros_client, SolvePosture, service, senders)
    requests = [SolvePosture.Request(problem_json=json.dumps(
        {"scenario": S1, "contacts": ["C1", "C2"], "request_id": f"burst-{i}"}))
        for i in range(N)]
    answers = _burst(clients, requests, timeout=180.0)
    lost = [i for i, a in enumerate(answers) if a is None]
    assert not lost, f"{len(lost)} of {N} calls never answered: {lost}"
    solved = [i for i, a in enumerate(answers) if a.success]
    busy = [i for i, a in enumerate(answers) if not a.success and a.error_code == "BUSY"]
    assert sorted(solved + busy) == list(range(N)), [a.error_code for a in answers]
    # the generator takes one solving and max_queued_requests waiting; the rest of a burst
    # that arrives faster than it solves is refused at once, naming the parameter
    assert len(solved) >= 1 + GENERATOR_QUEUE and busy, (len(solved), len(busy))
    assert all("max_queued_requests = 4" in answers[i].message for i in busy)
    for i in solved:
        result = json.loads(answers[i].result_json)
        validate_json(result, "posture_result")
        assert result["request_id"] == f"burst-{i}" and result["status"] == "solved"
    # and it serves on
    (again,) = _burst(clients[:1], [SolvePosture.Request(problem_json=json.dumps(
        {"scenario": S1, "contacts": ["C1"], "request_id": "after"}))], timeout=120.0)
    assert again is not None and again.success, again
    _destroy(ros_client, clients)


@pytest.mark.parametrize("senders", [N, 1], ids=["30-clients", "1-client"])
def test_simultaneous_plan_contacts_calls_are_all_answered(ros_client, nodes, senders):
    from contact_planning_interfaces.srv import PlanContacts
    planner, generator = f"contact_planner_burst_{senders}", f"posture_generator_pburst_{senders}"
    nodes(generators=(generator,), planner=planner,
          planner_overrides={"posture_services": [f"/{generator}/solve_posture"]})
    service = f"/{planner}/plan_contacts"
    clients = _clients(ros_client, PlanContacts, service, senders)
    requests = [PlanContacts.Request(request_json=json.dumps(
        {"scenario": S1, "strategy": "greedy", "request_id": f"pburst-{i}"})) for i in range(N)]
    answers = _burst(clients, requests, timeout=600.0)
    lost = [i for i, a in enumerate(answers) if a is None]
    assert not lost, f"{len(lost)} of {N} calls never answered: {lost}"
    planned = [i for i, a in enumerate(answers) if a.success]
    busy = [i for i, a in enumerate(answers) if not a.success and a.error_code == "BUSY"]
    assert sorted(planned + busy) == list(range(N)), [a.error_code for a in answers]
    assert len(planned) >= PLANS_TAKEN and busy, (len(planned), len(busy))
    assert all("max_queued_plans = 8" in answers[i].message for i in busy)
    for i in planned:
        plan = json.loads(answers[i].plan_json)
        validate_json(plan, "plan")
        assert plan["request_id"] == f"pburst-{i}" and plan["status"] == "goal_reached"
        assert [p["contacts"] for p in plan["postures"]] == [["C1"], ["C1", "C2"], ["C2"]]
    _destroy(ros_client, clients)
