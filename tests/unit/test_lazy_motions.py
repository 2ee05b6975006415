"""Lazy motions (contact_planner/core/run.py, SearchRun.enter): the search solves children's
postures without their motions, and asks for a child's motion from its parent only when it
enters the child. A child without a motion is not entered: the search goes on elsewhere, and
retries it (with its motion) before it answers no_plan.

The fake solver is test_search.py's, whose results gain a motion when the request asks for one:
found, unless the (parent, child) transition is in ``blocked``.
"""
from __future__ import annotations

import copy
import math

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_search import (S1, S3, FakeSolver, P, arm_contacts, brute_force, feasibility_graphs,
                         make_problem)

from contact_planner.core import adjacent_postures, plan
from contact_planner.core.solver_interface import repeated_request_id


class MotionFake(FakeSolver):
    def __init__(self, table, blocked=()):
        super().__init__(table)
        self.blocked = {(P(a), P(b)) for a, b in blocked}

    def _solve(self, request):
        result = super()._solve(request)
        if "motion" in request and result["status"] == "solved":
            self._add_motion(request, result)
        return result

    def _add_motion(self, request, result):
        parent = P(c["id"] for c in request["motion"]["from"]["contacts"])
        found = (parent, P(request["contacts"])) not in self.blocked
        result["motion"] = {"status": "found" if found else "not_found",
                            "message": "fake" if found else "no motion found: a wall",
                            "compute_time_s": 0.5}

    def motion_requests(self):
        return [r for call in self.calls for r in call if "motion" in r]


class GeneratorsFake(MotionFake):
    """As the node's solver with ``generators`` posture generators (its concurrency()), each
    with its result cache: a motion request gets the posture solved for the request it
    repeats (unless ``forget``: the generator asked has not got it, and solves it again)."""

    def __init__(self, table, blocked=(), generators=2, forget=False):
        super().__init__(table, blocked)
        self.generators, self.forget = generators, forget
        self.solved = {}
        self.abandoned = 0

    def concurrency(self):
        return self.generators

    def solve_many(self, requests, abandon_if=None):
        """As the node's: the first request answered first; when its result makes abandon_if
        true, the others are left unanswered (None)."""
        self.calls.append(requests)
        first = self._solve(requests[0])
        if abandon_if is not None and abandon_if(first):
            self.abandoned += len(requests) - 1
            return [first] + [None] * (len(requests) - 1)
        return [first] + [self._solve(r) for r in requests[1:]]

    def _solve(self, request):
        repeated = repeated_request_id(request["request_id"])
        if repeated in self.solved and not self.forget:
            result = copy.deepcopy(self.solved[repeated])
            result["request_id"] = request["request_id"]
            self._add_motion(request, result)
            return result
        result = super()._solve(request)
        self.solved[request["request_id"]] = result
        return result


def run(table, init, final, strategy="greedy", blocked=(), contacts=None, solver=None, **kw):
    problem = make_problem(contacts or arm_contacts(4), init, final, strategy, motions=True, **kw)
    solver, events = solver or MotionFake(table, blocked), []
    return plan(problem, solver, events.append), solver, events


def sequence(out):
    return [p["contacts"] for p in out["postures"]]


def assert_every_transition_has_its_motion(out):
    for entry in out["postures"][1:]:
        assert entry["result"]["motion"]["status"] == "found", entry["contacts"]


@pytest.mark.parametrize("strategy", ["greedy", "optimal"])
def test_motions_are_asked_for_the_entered_children_only(strategy):
    """S3's graph: {C1}'s children {C1,C2} and {C1,C4} are both solved; the search enters the
    better {C1,C4}, so {C1,C2}'s motion is never planned."""
    out, solver, events = run(S3, ["C1"], ["C4"], strategy)
    assert out["status"] == "goal_reached"
    assert sequence(out) == [["C1"], ["C1", "C4"], ["C4"]]
    assert_every_transition_has_its_motion(out)
    solved = [r["contacts"] for r in solver.requests if "motion" not in r]
    assert ["C1", "C2"] in solved
    assert [r["contacts"] for r in solver.motion_requests()] == [["C1", "C4"], ["C4"]]
    planned = [e for e in events if e["kind"] == "motion_planned"]
    assert [(e["parent"], e["contacts"], e["status"]) for e in planned] == [
        (["C1"], ["C1", "C4"], "found"), (["C1", "C4"], ["C4"], "found")]
    assert out["statistics"]["postures_solved"] == len(solved)
    assert out["statistics"]["motions_not_found"] == 0


@pytest.mark.parametrize("strategy", ["greedy", "optimal"])
def test_a_child_without_a_motion_is_not_entered_and_the_search_goes_round(strategy):
    """The direct hand-over {C1} -> {C1,C4} has no motion: the plan is the long way round,
    every transition of it with its motion, and the refusal is counted and announced."""
    out, solver, events = run(S3, ["C1"], ["C4"], strategy, blocked=[(["C1"], ["C1", "C4"])])
    assert out["status"] == "goal_reached"
    assert sequence(out) == [["C1"], ["C1", "C2"], ["C2"], ["C2", "C3"], ["C3"], ["C3", "C4"],
                             ["C4"]]
    assert_every_transition_has_its_motion(out)
    refused = [e for e in events if e["kind"] == "motion_planned" and e["status"] == "not_found"]
    assert [(e["parent"], e["contacts"]) for e in refused] == [(["C1"], ["C1", "C4"])]
    assert refused[0]["reason"] == "no motion found: a wall"
    assert out["statistics"]["motions_not_found"] == 1
    assert all(e["contacts"] != ["C1", "C4"] for e in events if e["kind"] == "node_expanded")


@pytest.mark.parametrize("strategy", ["greedy", "optimal"])
def test_a_goal_without_a_motion_is_not_the_plan(strategy):
    """S1's graph with the last transition {C1,C2} -> {C2} blocked: the goal child is solved
    but never reached; with retries the child is solved again with its motion (still none) and
    the plan ends no_plan, saying why."""
    out, solver, events = run(S1, ["C1"], ["C2"], strategy, blocked=[(["C1", "C2"], ["C2"])],
                              retry_options={"max_iterations": 500})
    assert out["status"] == "no_plan", out["message"]
    assert not any(e["kind"] == "goal_reached" for e in events)
    retried = [r for r in solver.requests if r["contacts"] == ["C2"] and "motion" in r
               and not r["request_id"].endswith("/motion")]
    assert len(retried) == 1 and retried[0]["options"]["max_iterations"] == 500
    assert out["statistics"]["retried"] == 1 and out["statistics"]["retried_solved"] == 0
    assert out["statistics"]["motions_not_found"] == 2   # on entering, then the retry's
    assert "2 without a motion from the parent" in out["message"]
    assert "unusable" not in out["message"]   # the retry's refusal is counted once, as motionless


def test_motions_off_asks_for_none():
    problem = make_problem(arm_contacts(4), ["C1"], ["C4"], motions=False)
    solver = MotionFake(S3)
    out = plan(problem, solver)
    assert out["status"] == "goal_reached" and not solver.motion_requests()
    assert all("motion" not in p["result"] for p in out["postures"])


@pytest.mark.parametrize("b_metric", [2.0, 1.5])
def test_optimal_does_not_skip_a_path_for_a_waiting_node_without_a_motion(b_metric):
    """{C1,C2,C3} is reached from {C1,C2} (cost 2) before {C1,C3} (cost b_metric) is expanded.
    There, A* keeps the child {C1,C2,C3} out for the cheaper one waiting in the frontier: not
    solved (b_metric 2: it cannot cost less than 2) or solved and dropped (1.5: it costs 2.5).
    The waiting one's motion is blocked: its motion is checked when it keeps another out, it
    leaves the frontier, and the plan goes through {C1,C3}."""
    table = {("C1",): (1.0, 0.0), ("C1", "C2"): (1.0, 0.0),
             ("C1", "C3"): (1.0, math.sqrt(b_metric - 1.0)),
             ("C1", "C2", "C3"): (1.0, 0.0), ("C2", "C3"): (0.0, 0.0)}
    out, solver, events = run(table, ["C1"], ["C2", "C3"], "optimal",
                              blocked=[(["C1", "C2"], ["C1", "C2", "C3"])])
    assert out["status"] == "goal_reached", out["message"]
    assert sequence(out) == [["C1"], ["C1", "C3"], ["C1", "C2", "C3"], ["C2", "C3"]]
    assert_every_transition_has_its_motion(out)


@st.composite
def graphs_with_blocked_motions(draw):
    contacts, table, init, final, n_min, step = draw(feasibility_graphs())
    table.setdefault(init, (4.0, 1.0))
    edges = sorted((tuple(sorted(p)), tuple(sorted(c))) for p in table
                   for c, _, _ in adjacent_postures(p, contacts, n_min) if c in table)
    blocked = draw(st.lists(st.sampled_from(edges), unique=True,
                            max_size=len(edges) // 2)) if edges else []
    return contacts, table, init, final, n_min, step, blocked


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(graphs_with_blocked_motions())
def test_property_lazy_motions_keep_both_searches_complete_and_optimal_optimal(graph):
    """On random graphs with random transitions without a motion: a plan exists iff both
    searches find one, none of its transitions is blocked, and optimal's cost is the cheapest
    over the transitions that have a motion."""
    contacts, table, init, final, n_min, step, blocked = graph
    blocked_sets = {(P(a), P(b)) for a, b in blocked}
    found, best = brute_force(contacts, table, init, final, n_min, step, blocked_sets)
    for strategy in ("greedy", "optimal"):
        out, _, _ = run(table, sorted(init), sorted(final), strategy, blocked=blocked,
                        contacts=contacts, n_min=n_min, contact_change=step)
        if found != "found":
            assert out["status"] == "no_plan", out["message"]
            continue
        assert out["status"] == "goal_reached", (strategy, out["message"])
        path = [P(p["contacts"]) for p in out["postures"]]
        assert all((a, b) not in blocked_sets for a, b in zip(path, path[1:]))
        assert_every_transition_has_its_motion(out)
        if strategy == "optimal":
            assert out["postures"][-1]["cumulative_cost"] == pytest.approx(best)


# --- two generators: an entered child's children solved while its motion is planned --------

def solve_batches(solver):
    """Per solve_many call: its motion requests' contacts, and its postures' contacts."""
    return [([r["contacts"] for r in call if r["request_id"].endswith("/motion")],
             [r["contacts"] for r in call if not r["request_id"].endswith("/motion")])
            for call in solver.calls]


def outcome(out):
    stats = out["statistics"]
    return (out["status"], sequence(out), stats["postures_solved"], stats["nodes_expanded"],
            stats["motions_not_found"], stats["feasible"], stats["infeasible"])


def test_two_generators_solve_a_childs_children_while_its_motion_is_planned():
    """S3's graph, greedy: entering {C1,C4}, the search sends its motion request and its
    children in one batch; the plan, its statistics and its events' order are those of one
    generator, in fewer solver calls."""
    one, one_solver, one_events = run(S3, ["C1"], ["C4"], solver=GeneratorsFake(S3, generators=1))
    two, two_solver, two_events = run(S3, ["C1"], ["C4"], solver=GeneratorsFake(S3))
    assert outcome(two) == outcome(one) and two["status"] == "goal_reached"
    assert_every_transition_has_its_motion(two)
    assert solve_batches(two_solver)[2] == ([["C1", "C4"]], [["C1", "C2", "C4"],
                                                              ["C1", "C3", "C4"], ["C4"]])
    assert len(two_solver.calls) < len(one_solver.calls)
    assert two["statistics"]["speculative_solves"] == 0
    kinds = lambda events: [(e["kind"], e.get("contacts")) for e in events]  # noqa: E731
    assert kinds(two_events) == kinds(one_events)
    # the children of the entered node start from the posture the motion reaches
    entered = two["postures"][1]["result"]
    child = next(r for r in two_solver.requests if r["contacts"] == ["C4"]
                 and not r["request_id"].endswith("/motion"))
    assert child["fixed_locations"]["C4"] == next(
        c["location"] for c in entered["contacts"] if c["id"] == "C4")


def test_two_generators_drop_the_children_of_a_child_without_a_motion():
    """{C1} -> {C1,C4} blocked: the children sent with its motion are abandoned when the
    motion is refused (counted as speculative_solves, not as postures_solved) and the search
    goes round as with one generator; request ids stay unique."""
    blocked = [(["C1"], ["C1", "C4"])]
    one, _, _ = run(S3, ["C1"], ["C4"], solver=GeneratorsFake(S3, blocked, generators=1))
    two, solver, events = run(S3, ["C1"], ["C4"], solver=GeneratorsFake(S3, blocked))
    assert outcome(two) == outcome(one)
    assert sequence(two)[1] == ["C1", "C2"]
    assert two["statistics"]["speculative_solves"] == 3   # {C4}, {C1,C2,C4}, {C1,C3,C4}
    assert solver.abandoned == 3   # the motion's refusal ended the batch
    assert all(e["contacts"] != ["C1", "C4"] for e in events if e["kind"] == "node_expanded")
    assert not any(e["kind"] == "child_solved" and e["parent"] == ["C1", "C4"] for e in events)
    ids = [r["request_id"] for r in solver.requests]
    assert len(ids) == len(set(ids))


def test_two_generators_solve_the_children_again_when_the_motion_moved_the_posture():
    """A motion request that reaches a generator without the child in its cache gets another
    posture of it: the children solved beside it (from the first posture) are dropped, and
    the node is expanded again from the posture the motion reaches."""
    two, solver, _ = run(S3, ["C1"], ["C4"], solver=GeneratorsFake(S3, forget=True))
    assert two["status"] == "goal_reached" and sequence(two) == [["C1"], ["C1", "C4"], ["C4"]]
    assert two["statistics"]["speculative_solves"] == 3
    entered = two["postures"][1]["result"]
    location = next(c["location"] for c in entered["contacts"] if c["id"] == "C4")
    last = [r for r in solver.requests if r["contacts"] == ["C4"]
            and not r["request_id"].endswith("/motion")][-1]
    assert last["fixed_locations"]["C4"] == location


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(graphs_with_blocked_motions())
def test_property_two_generators_search_as_one(graph):
    """On random graphs with random transitions without a motion, two generators (children
    solved beside their parent's motion) give greedy's plan and statistics with one, and
    optimal's status and cost (the cheapest over the transitions with a motion)."""
    contacts, table, init, final, n_min, step, blocked = graph
    for strategy in ("greedy", "optimal"):
        outs = [run(table, sorted(init), sorted(final), strategy, contacts=contacts,
                    n_min=n_min, contact_change=step,
                    solver=GeneratorsFake(table, blocked, generators=generators))[0]
                for generators in (1, 2)]
        if strategy == "greedy":
            assert outcome(outs[1]) == outcome(outs[0])
        else:
            assert outs[1]["status"] == outs[0]["status"], outs[1]["message"]
            if outs[0]["status"] == "goal_reached":
                assert outs[1]["postures"][-1]["cumulative_cost"] == pytest.approx(
                    outs[0]["postures"][-1]["cumulative_cost"])
