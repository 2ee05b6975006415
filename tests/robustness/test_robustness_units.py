"""Unit tests (no ROS graph) of the pieces behind the robustness guarantees: the URDF scan and
the limits (core/limits.py), request parsing (service_core.parse_json_request), the plan queue
(planning_service.PlanQueue), the posture client's dispatch, timeouts, health checks, BUSY
answers, lost requests and cancellation (posture_client.ServicePostureSolver, with a fake
node), the posture generator's admission (service_core.SolveQueue), and the search core's
answer to a cancelled batch.
"""
from __future__ import annotations

import json
import threading
import time

import pytest

from posture_generator.core import ModelLibrary, RequestError, System
from posture_generator.core.limits import Limits, parse_urdf, scan_scenario
from posture_generator.service_core import parse_json_request
from tests.support.ros_harness import REPO

CONFIG = REPO / "config"


# --------------------------------------------------------------------------------------------
# URDF scan and limits
# --------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def library():
    return ModelLibrary([str(CONFIG)], [str(CONFIG / "scenarios")])


@pytest.mark.parametrize("name", ["seed_s1_one_platform", "seed_s2_two_platforms",
                                  "biped_standing", "panda_ur5_box_handover"])
def test_scan_matches_the_system(library, name):
    """Joints and collision pairs counted from the XML match what Pinocchio builds (pairs: an
    upper bound of the pairs System keeps, equal to those it considers before its own reach
    pruning when the scenario excludes none: these layouts keep no entity out of another's
    reach)."""
    scenario = library.load_scenario(name)
    shape = scan_scenario(scenario, library, Limits())
    system = System(scenario, library)
    dofs = sum(len(e.actuated_joints) + (1 if e.root_joint_id else 0)
               for e in system.entities.values())
    assert shape.joints() == dofs
    pairs = len(system.collision_pairs([]))
    assert shape.collision_pairs() >= pairs
    if not scenario.get("collision", {}).get("exclude"):
        assert shape.collision_pairs() == system.pairs_before_pruning


BAD_URDF = [
    ("", "empty model"),
    ("<robot name='x'><link name='a'>", "not well-formed"),
    ("<robot name='x'/>", "no <link>"),
    ("<sdf/>", "root element is <sdf>"),
    ("<robot><link name='a'/><link name='a'/></robot>", "defined twice"),
    ("<robot><link/></robot>", "has no name"),
    ("<robot><link name='a'/><link name='b'/></robot>", "2 root links"),
    ("<robot><link name='a'/><link name='b'/><joint name='j' type='fixed'><parent link='a'/>"
     "<child link='b'/></joint><joint name='k' type='fixed'><parent link='b'/>"
     "<child link='a'/></joint></robot>", "no root link"),
    ("<robot><link name='a'/><joint name='j' type='revolute'><parent link='a'/>"
     "<child link='z'/></joint></robot>", "child link 'z'"),
    ("<robot><link name='a'/><link name='b'/><joint name='j' type='screw'><parent link='a'/>"
     "<child link='b'/></joint></robot>", "type 'screw'"),
    ('<!DOCTYPE r [<!ENTITY e "x">]><robot name="&e;"><link name="a"/></robot>', "DTD"),
]


@pytest.mark.parametrize("xml, words", BAD_URDF)
def test_bad_urdf_is_invalid_model(xml, words):
    with pytest.raises(RequestError) as info:
        parse_urdf(xml, "system/entities/x/model")
    assert info.value.code == "INVALID_MODEL" and info.value.field == "system/entities/x/model"
    assert words in info.value.message, info.value.message


def test_rigid_bodies_follow_fixed_joints():
    xml = ("<robot name='r'><link name='base'/><link name='plate'/><link name='arm'/>"
           "<link name='hand'/><joint name='f' type='fixed'><parent link='base'/>"
           "<child link='plate'/></joint><joint name='r1' type='revolute'><parent link='plate'/>"
           "<child link='arm'/></joint><joint name='f2' type='fixed'><parent link='arm'/>"
           "<child link='hand'/></joint></robot>")
    shape = parse_urdf(xml, "m")
    assert shape.body_of == {"base": "base", "plate": "base", "arm": "arm", "hand": "arm"}
    assert shape.parent_body == {"base": None, "arm": "base"}
    assert shape.movable_joints == 1 and shape.links == 4


def test_a_deep_chain_does_not_exhaust_the_recursion_limit():
    n = 5000
    links = "".join(f"<link name='l{i}'/>" for i in range(n + 1))
    joints = "".join(f"<joint name='j{i}' type='fixed'><parent link='l{i}'/>"
                     f"<child link='l{i + 1}'/></joint>" for i in range(n))
    shape = parse_urdf(f"<robot name='deep'>{links}{joints}</robot>", "m")
    assert shape.links == n + 1 and len(set(shape.body_of.values())) == 1


@pytest.mark.parametrize("text, code, field", [
    ("[" * 40 + "]" * 40, "REQUEST_TOO_LARGE", "0/0/0/0/0/0/0/0/0/0/0/0/0/0/0/0/0/0/0/0/0/0/0/0/0/"
                                               "0/0/0/0/0/0/0"),
    ("[" * 100000 + "]" * 100000, "REQUEST_TOO_LARGE", "request_json"),
    ('{"a": 1' + "0" * 400 + "}", "NOT_FINITE", "a"),
    ('{"a": 1' + "0" * 5000 + "}", "NOT_FINITE", "request_json"),
    ('{"a": -1e999}', "NOT_FINITE", "a"),
    ('{"a": [1, NaN]}', "NOT_FINITE", "a/1"),
    ("x" * 2000, "REQUEST_TOO_LARGE", "request_json"),
])
def test_parse_json_request_refusals(text, code, field):
    with pytest.raises(RequestError) as info:
        parse_json_request(text, 1024 if len(text) == 2000 else 10_000_000,
                           field="request_json", max_depth=32)
    assert (info.value.code, info.value.field) == (code, field), info.value


# --------------------------------------------------------------------------------------------
# The plan queue
# --------------------------------------------------------------------------------------------
class _Problem:
    def __init__(self, rid):
        self.request_id = rid
        self.strategy = "greedy"


def _queue(max_running, max_queued, release):
    from contact_planner.planning_service import PlanQueue
    order = []

    def run(job):
        order.append(("start", job.request_id))
        while not job.token.is_set() and not release.is_set():
            time.sleep(0.005)
        order.append(("end", job.request_id))
        return {"status": "cancelled" if job.token.is_set() else "goal_reached",
                "request_id": job.request_id}

    return PlanQueue(max_running, max_queued, run), order


def test_plan_queue_order_busy_in_use_and_cancel():
    from contact_planner.planning_service import PlanJob
    release = threading.Event()
    queue, order = _queue(1, 1, release)
    done = {}
    jobs = [PlanJob(_Problem(r), on_done=lambda plan, r=r: done.__setitem__(r, plan))
            for r in ("a", "b")]
    for job in jobs:
        queue.submit(job)
    with pytest.raises(RequestError) as info:
        queue.submit(PlanJob(_Problem("a")))
    assert info.value.code == "REQUEST_ID_IN_USE"
    deadline = time.monotonic() + 5
    while queue.request_ids() != {"running": ["a"], "queued": ["b"]}:
        assert time.monotonic() < deadline
        time.sleep(0.005)
    with pytest.raises(RequestError) as info:
        queue.submit(PlanJob(_Problem("c")))
    assert info.value.code == "BUSY"
    # a queued plan cancelled is answered at once, in the cancelling thread
    assert [j.request_id for j in queue.cancel("b")] == ["b"]
    assert done["b"]["status"] == "cancelled"
    release.set()
    deadline = time.monotonic() + 5
    while "a" not in done:
        assert time.monotonic() < deadline
        time.sleep(0.005)
    assert done["a"]["status"] == "goal_reached"
    assert order[0] == ("start", "a")
    queue.stop()


# --------------------------------------------------------------------------------------------
# The posture client with a fake node
# --------------------------------------------------------------------------------------------
class _Logger:
    def __init__(self):
        self.lines = []

    def warning(self, text):
        self.lines.append(text)

    info = warning


class _Client:
    """A SolvePosture or GeneratorHealth client of the fake node. A service behaves as the
    node says: "answer" (solves, and answers health requests listing what it holds),
    "silent" (dead or frozen: answers nothing), "busy" (answers BUSY), "lose_first" (alive,
    but the first request it is sent never arrives), "no_health" (answers, offers no health
    service)."""

    def __init__(self, node, name):
        self.node, self.name = node, name
        self.health = name.endswith("/health")
        self.service = name[:-len("/health")] if self.health else name
        self.pending = []

    def service_is_ready(self):
        if self.health and self.node.behaviour.get(self.service) == "no_health":
            return False
        return self.service in self.node.alive

    def call_async(self, request):
        from rclpy.task import Future
        future = Future()
        behaviour = self.node.behaviour.get(self.service, "answer")
        if self.health:
            self.node.health_calls.append(self.service)
            if behaviour != "silent":
                threading.Timer(self.node.delay / 5, self._health, (future,)).start()
            return future
        problem = json.loads(request.problem_json)
        self.node.sent.append((self.name, problem))
        lost = behaviour == "lose_first" and not self.node.lost_once.get(self.name)
        if lost:
            self.node.lost_once[self.name] = True
            return future
        self.pending.append((future, problem["request_id"]))
        if behaviour in ("answer", "no_health", "lose_first"):
            threading.Timer(self.node.delay, self._answer, (future, request)).start()
        elif behaviour == "busy":
            threading.Timer(0.001, self._busy, (future,)).start()
        return future

    def _health(self, future):
        from contact_planning_interfaces.srv import GeneratorHealth
        response = GeneratorHealth.Response()
        held = [rid for f, rid in self.node.clients[self.service].pending if not f.done()]
        response.solving = held[0] if held else ""
        response.queued = held[1:]
        if not future.done():
            future.set_result(response)

    def _answer(self, future, request):
        from contact_planning_interfaces.srv import SolvePosture
        problem = json.loads(request.problem_json)
        response = SolvePosture.Response()
        response.success = True
        response.result_json = json.dumps({"status": "solved",
                                           "request_id": problem["request_id"],
                                           "by": self.name})
        if not future.done():
            future.set_result(response)

    def _busy(self, future):
        from contact_planning_interfaces.srv import SolvePosture
        response = SolvePosture.Response(success=False, error_code="BUSY", message="(root): busy")
        if not future.done():
            future.set_result(response)

    def remove_pending_request(self, future):
        self.pending = [(f, rid) for f, rid in self.pending if f is not future]


class _FakeNode:
    def __init__(self, services, behaviour=None, delay=0.05):
        self.alive = set(services)
        self.behaviour = dict(behaviour or {})
        self.delay = delay
        self.sent = []
        self.health_calls = []
        self.lost_once = {}
        self.logger = _Logger()
        self.clients = {}

    def get_service_names_and_types(self):
        return [(n, ["contact_planning_interfaces/srv/SolvePosture"]) for n in sorted(self.alive)]

    def create_client(self, _type, name, qos_profile=None, callback_group=None):
        self.clients[name] = _Client(self, name)
        return self.clients[name]

    def get_logger(self):
        return self.logger


def _requests(n, rid="r"):
    return [{"scenario": "s", "contacts": ["C1"], "request_id": f"{rid}/{i}"} for i in range(n)]


def _solver(node, **kwargs):
    from contact_planner.posture_client import ServicePostureSolver
    kwargs.setdefault("call_timeout_s", 0.5)
    kwargs.setdefault("discovery_timeout_s", 0.2)
    kwargs.setdefault("health_interval_s", 0.1)
    kwargs.setdefault("health_timeout_s", 0.3)
    return ServicePostureSolver(node, **kwargs)


def test_batch_is_spread_over_the_services():
    node = _FakeNode(["/a", "/b"])
    results = _solver(node).solve_many(_requests(6))
    assert [r["request_id"] for r in results] == [f"r/{i}" for i in range(6)]
    by = [r["by"] for r in results]
    assert by.count("/a") == 3 and by.count("/b") == 3


def test_a_silent_service_times_out_is_retried_elsewhere_and_left_out():
    node = _FakeNode(["/a", "/b"], behaviour={"/a": "silent"})
    solver = _solver(node, health_timeout_s=5.0)  # the call timeout comes first
    plan = solver.for_plan()
    results = plan.solve_many(_requests(4))
    assert all(r["by"] == "/b" for r in results)
    assert solver.suspects() == {"/a": "timed out after 0.5 s"}
    assert [(f["service"], f["fault"], f["request_id"]) for f in plan.faults] == \
        [("/a", "timed_out", "r/0")]
    sent_before = len([s for s in node.sent if s[0] == "/a"])
    results = solver.solve_many(_requests(4, "s"))  # the next batch avoids /a
    assert all(r["by"] == "/b" for r in results)
    assert len([s for s in node.sent if s[0] == "/a"]) == sent_before


def test_a_generator_that_stops_answering_its_health_check_costs_no_call_timeout():
    """A killed or frozen generator among two: its call goes to the other one as soon as its
    health request goes unanswered, long before the call timeout; later batches and plans
    leave it out."""
    node = _FakeNode(["/a", "/b"], behaviour={"/a": "silent"}, delay=0.3)
    solver = _solver(node, call_timeout_s=60.0)
    plan = solver.for_plan()
    started = time.monotonic()
    results = plan.solve_many(_requests(2))
    assert time.monotonic() - started < 30.0  # the 60 s call timeout was not waited for
    assert all(r["by"] == "/b" for r in results)
    assert [(f["service"], f["fault"]) for f in plan.faults] == [("/a", "not_answering")]
    assert "/a" in solver.suspects() and "health check" in solver.suspects()["/a"]
    sent_to_a = len([s for s in node.sent if s[0] == "/a"])
    again = solver.for_plan()
    assert all(r["by"] == "/b" for r in again.solve_many(_requests(3, "next")))
    assert again.faults == [] and len([s for s in node.sent if s[0] == "/a"]) == sent_to_a


def test_a_suspect_generator_gets_work_again_once_it_answers_its_health_check():
    node = _FakeNode(["/a", "/b"], behaviour={"/a": "silent"})
    solver = _solver(node)
    solver.solve_many(_requests(2))
    assert "/a" in solver.suspects()
    node.behaviour["/a"] = "answer"  # back (SIGCONT): it answers the next health request
    deadline = time.monotonic() + 10.0
    while solver.suspects() and time.monotonic() < deadline:
        solver.solve_many(_requests(2, f"t{time.monotonic()}"))
    assert solver.suspects() == {}
    results = solver.solve_many(_requests(4, "u"))
    assert {r["by"] for r in results} == {"/a", "/b"}


def test_a_lost_request_is_sent_again_without_waiting_for_the_call_timeout():
    """The generator is alive but never got the request (or its answer was lost): its health
    answers do not list it, and the request is sent again."""
    node = _FakeNode(["/a"], behaviour={"/a": "lose_first"})
    solver = _solver(node, call_timeout_s=60.0)
    plan = solver.for_plan()
    started = time.monotonic()
    results = plan.solve_many(_requests(1))
    assert time.monotonic() - started < 30.0
    assert results[0]["by"] == "/a" and results[0]["request_id"] == "r/0"
    assert [f["fault"] for f in plan.faults] == ["lost"]
    assert solver.suspects() == {}  # alive: not suspect
    assert len(node.sent) == 2


def test_busy_answers_send_the_request_elsewhere_and_back_off():
    node = _FakeNode(["/a", "/b"], behaviour={"/a": "busy"})
    solver = _solver(node, call_timeout_s=5.0)
    plan = solver.for_plan()
    results = plan.solve_many(_requests(4))
    assert all(r["by"] == "/b" for r in results)  # never infeasible for being busy
    busy = [f for f in plan.faults if f["fault"] == "busy"]
    assert busy and all(f["service"] == "/a" for f in busy)
    assert len(busy) <= 3  # backed off, not asked again and again
    assert solver.suspects() == {}


def test_a_lone_busy_generator_is_waited_for_then_reported():
    from contact_planner.core.solver_interface import SolverUnavailable
    node = _FakeNode(["/a"], behaviour={"/a": "busy"})
    solver = _solver(node, call_timeout_s=1.0)
    with pytest.raises(SolverUnavailable) as info:
        solver.solve_many(_requests(1))
    assert "answered BUSY" in str(info.value) and "/a" in str(info.value)
    node.behaviour["/a"] = "answer"
    assert solver.solve_many(_requests(1, "free"))[0]["by"] == "/a"


def test_a_generator_without_health_service_is_quarantined_instead():
    node = _FakeNode(["/a", "/b"], behaviour={"/a": "silent"})
    solver = _solver(node, quarantine_s=0.5)
    solver.solve_many(_requests(2))
    assert "/a" in solver.suspects()
    node.behaviour["/a"] = "no_health"  # alive again, but nothing can tell the planner so
    deadline = time.monotonic() + 10.0
    while solver.suspects() and time.monotonic() < deadline:
        solver.solve_many(_requests(1, f"v{time.monotonic()}"))
        time.sleep(0.05)
    assert solver.suspects() == {}  # the quarantine ended
    results = solver.solve_many(_requests(4, "w"))
    assert {r["by"] for r in results} == {"/a", "/b"}


def test_alone_a_silent_service_ends_the_batch_with_solver_unavailable():
    from contact_planner.core.solver_interface import SolverUnavailable
    node = _FakeNode(["/a"], behaviour={"/a": "silent"})
    solver = _solver(node, health_timeout_s=5.0)
    started = time.monotonic()
    with pytest.raises(SolverUnavailable) as info:
        solver.solve_many(_requests(2))
    assert time.monotonic() - started < 10.0
    assert "/a timed out after 0.5 s" in str(info.value)
    # suspect, it is asked for its health when it is the only one: once it answers, all is well
    node.behaviour["/a"] = "answer"
    assert all(r["by"] == "/a" for r in solver.solve_many(_requests(2, "t")))
    assert solver.suspects() == {}


def test_cancel_abandons_the_batch_at_once_and_keeps_the_load_counted():
    from contact_planner.core.solver_interface import Cancelled
    node = _FakeNode(["/a", "/b"], behaviour={"/a": "silent", "/b": "silent"})
    solver = _solver(node, call_timeout_s=30.0)
    flag = threading.Event()
    threading.Timer(0.2, flag.set).start()
    started = time.monotonic()
    with pytest.raises(Cancelled):
        solver.solve_many(_requests(3), flag.is_set)
    assert time.monotonic() - started < 0.5
    assert solver.load() == {"/a": 1, "/b": 1}  # the abandoned calls still occupy both
    node.behaviour["/b"] = "answer"
    # /b's abandoned call answers late: its load is released, /a stays busy
    node.clients["/b"]._answer(node.clients["/b"].pending[0][0],
                               _request_text({"request_id": "late"}))
    node.delay = 0.01
    results = solver.solve_many(_requests(2, "u"))
    assert all(r["by"] == "/b" for r in results)
    assert solver.load()["/a"] == 1


def test_abandon_if_ends_the_batch_on_the_first_result_and_keeps_the_load_counted():
    """A speculative batch (run.py, SearchRun.enter_expanding): once the first request's result
    says the others are not wanted, the batch returns at once, None for the request in flight
    (abandoned: its generator's load counted until it answers) and for the one not sent."""
    node = _FakeNode(["/a", "/b"], behaviour={"/b": "silent"})
    solver = _solver(node, call_timeout_s=30.0, health_timeout_s=30.0)
    assert solver.concurrency() == 2
    started = time.monotonic()
    results = solver.solve_many(_requests(3), abandon_if=lambda result: result["by"] == "/a")
    assert time.monotonic() - started < 5.0   # not the call timeout
    assert results[0]["by"] == "/a" and results[1:] == [None, None]
    assert [problem["request_id"] for _, problem in node.sent] == ["r/0", "r/1"]
    assert solver.load() == {"/a": 0, "/b": 1}
    assert solver.abandoned == 1
    # a result that does not abandon: the whole batch
    node.behaviour["/b"] = "answer"
    results = solver.solve_many(_requests(2, "u"), abandon_if=lambda result: False)
    assert [r["request_id"] for r in results] == ["u/0", "u/1"]


def _request_text(problem):
    from contact_planning_interfaces.srv import SolvePosture
    request = SolvePosture.Request()
    request.problem_json = json.dumps(problem)
    return request


def test_no_service_at_all_is_reported_after_the_discovery_timeout():
    from contact_planner.core.solver_interface import SolverUnavailable
    node = _FakeNode([])
    with pytest.raises(SolverUnavailable) as info:
        _solver(node).solve_many(_requests(1))
    assert "available after 0.2 s" in str(info.value)


# --------------------------------------------------------------------------------------------
# The search core: a cancelled batch
# --------------------------------------------------------------------------------------------
def test_search_answers_cancelled_with_partial_statistics():
    from contact_planner.core import search
    from contact_planner.core.problem import PlanningProblem
    from contact_planner.core.solver_interface import Cancelled

    class Solver:
        calls = 0

        def solve_many(self, requests):
            Solver.calls += 1
            if Solver.calls > 1:
                raise Cancelled("cancelled")
            return [{"status": "solved", "request_id": r["request_id"], "contacts": [],
                     "entities": {}, "objective": {"total": 0.0, "object_distance": 0.0,
                                                   "torque": 0.0}} for r in requests]

    problem = PlanningProblem.from_dict({
        "scenario": "x", "contacts": {"C1": ["a", "b"], "C2": ["c", "d"]},
        "initial_posture": ["C1"], "final_posture": ["C2"], "request_id": "p"})
    events = []
    plan = search.plan(problem, Solver(), events.append)
    assert plan["status"] == "cancelled"
    assert plan["statistics"]["postures_solved"] == 1  # the root; the batch is not counted
    assert plan["statistics"]["nodes_expanded"] == 1
    assert [e["kind"] for e in events][-2:] == ["cancelled", "finished"]


# --------------------------------------------------------------------------------------------
# The posture generator's admission: one solving, max_queued waiting, BUSY beyond
# --------------------------------------------------------------------------------------------
def test_solve_queue_takes_one_plus_max_queued_and_refuses_the_rest_at_once():
    from posture_generator.service_core import BUSY, SolveQueue
    gate, order = threading.Event(), []

    def solve(text):
        gate.wait(10)
        order.append(json.loads(text)["request_id"])
        return True, "", "status solved", text

    queue = SolveQueue(solve, max_queued=2)
    outcomes = {}
    done = threading.Semaphore(0)
    refused = []
    for i in range(6):
        text = json.dumps({"request_id": f"q{i}"})
        try:
            queue.submit(text, lambda outcome, i=i: (outcomes.__setitem__(i, outcome),
                                                     done.release()))
        except RequestError as exc:
            refused.append((i, exc.code, exc.message))
    deadline = time.monotonic() + 5
    while queue.status()["solving"] != "q0" and time.monotonic() < deadline:
        time.sleep(0.01)
    status = queue.status()
    assert status["solving"] == "q0" and status["queued"] == ["q1", "q2"]
    assert status["max_queued"] == 2 and status["busy"] == 3
    assert [i for i, _code, _msg in refused] == [3, 4, 5]
    assert all(code == BUSY and "max_queued_requests = 2" in msg for _i, code, msg in refused)
    gate.set()
    for _ in range(3):
        assert done.acquire(timeout=10)
    assert order == ["q0", "q1", "q2"] and sorted(outcomes) == [0, 1, 2]
    assert queue.status()["answered"] == 3 and queue.status()["solving"] == ""
    queue.stop()


def test_solve_queue_runs_a_request_with_its_own_handler_in_the_same_line():
    """PlanMotion requests go through the posture solver's line: in order, counted alike."""
    from posture_generator.service_core import BUSY, SolveQueue
    gate, order = threading.Event(), []

    def solve(text):
        gate.wait(10)
        order.append(("posture", json.loads(text)["request_id"]))
        return True, "", "status solved", text

    def motion(text):
        order.append(("motion", json.loads(text)["request_id"]))
        return True, "", "motion found", text

    queue = SolveQueue(solve, max_queued=1)
    done = threading.Semaphore(0)
    queue.submit(json.dumps({"request_id": "p0"}), lambda _o: done.release())
    queue.submit(json.dumps({"request_id": "m1"}), lambda _o: done.release(), motion)
    with pytest.raises(RequestError) as refused:
        queue.submit(json.dumps({"request_id": "m2"}), lambda _o: done.release(), motion)
    assert refused.value.code == BUSY
    gate.set()
    for _ in range(2):
        assert done.acquire(timeout=10)
    assert order == [("posture", "p0"), ("motion", "m1")]
    assert queue.status()["answered"] == 2 and queue.status()["busy"] == 1
    queue.stop()


def test_solve_queue_answers_even_when_the_solver_raises():
    from posture_generator.service_core import SolveQueue

    def solve(_text):
        raise RuntimeError("boom")

    queue = SolveQueue(solve, max_queued=0)
    got = []
    ready = threading.Event()
    queue.submit("{}", lambda outcome: (got.append(outcome), ready.set()))
    assert ready.wait(10)
    success, code, message, _ = got[0]
    assert not success and code == "INTERNAL_ERROR" and "boom" in message
    queue.stop()


# --------------------------------------------------------------------------------------------
# Fast DDS profiles of the nodes
# --------------------------------------------------------------------------------------------
def test_the_nodes_give_services_two_seconds_to_discover_a_new_client(monkeypatch):
    """rmw_fastrtps answers a request only once the client's response reader is discovered,
    waiting at most the response writer's max_blocking_time (Fast DDS: 100 ms), and drops the
    answer after it: test_load's burst waited 600 s for an answer so dropped ("client will
    not receive response" in the planner's log). Both nodes' main() point Fast DDS at the
    shipped profile, whose "service" data-writer profile (the one rmw_fastrtps applies to every
    response writer) allows 2 s; a user's own FASTRTPS_DEFAULT_PROFILES_FILE is left alone."""
    import xml.etree.ElementTree as ElementTree
    from posture_generator.posture_generator_node import SERVICE_PROFILES, use_service_profiles
    namespace = {"p": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}
    root = ElementTree.parse(SERVICE_PROFILES).getroot()
    (writer,) = [w for w in root.findall("p:data_writer", namespace)
                 if w.get("profile_name") == "service"]
    blocking = writer.find("p:qos/p:reliability/p:max_blocking_time", namespace)
    seconds = (float(blocking.find("p:sec", namespace).text)
               + 1e-9 * float(blocking.find("p:nanosec", namespace).text))
    assert seconds >= 1.0
    monkeypatch.delenv("FASTRTPS_DEFAULT_PROFILES_FILE", raising=False)
    use_service_profiles()
    import os
    assert os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"] == str(SERVICE_PROFILES)
    monkeypatch.setenv("FASTRTPS_DEFAULT_PROFILES_FILE", "/users/own/profiles.xml")
    use_service_profiles()
    assert os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"] == "/users/own/profiles.xml"
    for main_module in ("posture_generator/posture_generator_node.py",
                        "contact_planner/contact_planner_node.py"):
        package = "posture_generator_node" if "posture" in main_module else "contact_planner_node"
        text = (REPO / package / main_module).read_text(encoding="utf-8")
        main = text[text.index("def main("):]
        assert main.index("use_service_profiles()") < main.index("rclpy.init(")
