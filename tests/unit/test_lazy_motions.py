"""Lazy motions (contact_planner/core/run.py, SearchRun.enter): the search solves children's
postures without their motions, and asks for a child's motion from its parent only when it
enters the child. A child without a motion is not entered: the search goes on elsewhere, and
retries it (with its motion) before it answers no_plan.

The fake solver is test_search.py's, whose results gain a motion when the request asks for one:
found, unless the (parent, child) transition is in ``blocked``.
"""
from __future__ import annotations

import math

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_search import (S1, S3, FakeSolver, P, arm_contacts, brute_force, feasibility_graphs,
                         make_problem)

from contact_planner.core import adjacent_postures, plan


class MotionFake(FakeSolver):
    def __init__(self, table, blocked=()):
        super().__init__(table)
        self.blocked = {(P(a), P(b)) for a, b in blocked}

    def _solve(self, request):
        result = super()._solve(request)
        if "motion" in request and result["status"] == "solved":
            parent = P(c["id"] for c in request["motion"]["from"]["contacts"])
            found = (parent, P(request["contacts"])) not in self.blocked
            result["motion"] = {"status": "found" if found else "not_found",
                                "message": "fake" if found else "no motion found: a wall",
                                "compute_time_s": 0.5}
        return result

    def motion_requests(self):
        return [r for call in self.calls for r in call if "motion" in r]


def run(table, init, final, strategy="greedy", blocked=(), contacts=None, **kw):
    problem = make_problem(contacts or arm_contacts(4), init, final, strategy, motions=True, **kw)
    solver, events = MotionFake(table, blocked), []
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
