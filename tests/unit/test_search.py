"""Unit tests of the contact-planner search core with a fake posture solver.

The fake solver holds a table: feasible contact set -> (object position, torque). It answers in the
posture-result shape of docs/contracts.md, honours ``fixed_locations`` (otherwise it invents a new
location at every solve, so a missing memory constraint shows) and records every request.
"""

from __future__ import annotations

import heapq
import itertools
import math
import os
import sys

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.join(REPO, "contact_planner_node"))

from contact_planner.core import (  # noqa: E402
    Budgets, Goal, PlanningProblem, ProblemError, SolverUnavailable, Weights, adjacent_postures,
    is_goal, metric, plan)
from contact_planner.core.postures import TRANSFER, TRANSIT, is_valid_posture  # noqa: E402
from contact_planner.core.requests import (  # noqa: E402
    build_child_request, fixed_locations_from, initial_guess_from)
from contact_planner.core.tree import NodeStore  # noqa: E402

P = frozenset
OBJ = "stick"
GOAL_POS = (0.0, 0.0, 0.0)
EVENT_KINDS = {"started", "child_solved", "node_expanded", "backtrack", "goal_reached",
               "budget_exhausted", "no_plan", "cancelled", "finished", "initial_infeasible",
               "solver_error", "final_targets"}


# ---------------------------------------------------------------------------- fake solver
class FakeSolver:
    """``table``: {frozenset(ids): (x, torque)} for feasible contact sets; the object sits at
    (x, 0, 0), the goal at the origin, so with weights (1, 1) the metric is x^2 + torque^2."""

    def __init__(self, table, raise_on_call=None):
        self.table = {P(k): v for k, v in table.items()}
        self.calls: list[list[dict]] = []
        self.raise_on_call = raise_on_call
        self._counter = itertools.count(1)

    @property
    def requests(self):
        return [r for call in self.calls for r in call]

    def solve_many(self, requests):
        if self.raise_on_call is not None and len(self.calls) + 1 >= self.raise_on_call:
            raise SolverUnavailable("service /solve_posture not available")
        self.calls.append(requests)
        return [self._solve(r) for r in requests]

    def _solve(self, request):
        n = next(self._counter)
        ids = list(request["contacts"])
        spec = self.table.get(P(ids))
        fixed = request.get("fixed_locations", {})
        contacts = [{"id": cid, "mu": 0.8, "adhesion": 0.0, "surfaces": [],
                     "location": fixed.get(cid, {"x": 0.001 * n, "y": -0.002 * n,
                                                 "theta": 0.01 * n}),
                     "points": []} for cid in ids]
        x, tau = spec if spec is not None else (9.0, 0.0)
        return {
            "status": "solved" if spec is not None else "unreachable",  # a proof: no retry
            "request_id": request.get("request_id", ""), "scenario": "fake",
            "contact_ids": ids, "gravity": [0.0, 0.0, -9.81],
            "entities": {
                "robot": {"kind": "fixed_robot", "model": "robots/r.urdf",
                          "base": {"position": [0.0, 0.0, 0.0], "quaternion": [0, 0, 0, 1]},
                          "joints": {"j1": float(n), "j2": -float(n)},
                          "torques": {"j1": float(tau), "j2": 0.0}},
                OBJ: {"kind": "object", "model": "objects/stick.urdf",
                      "base": {"position": [float(x), 0.0, 0.0], "quaternion": [0, 0, 0, 1]},
                      "joints": {}, "torques": {}}},
            "contacts": contacts,
            "collision": {"margin": 0.01, "pairs": []},
            "objective": {"total": 0.0, "object_distance": 0.0, "torque": 0.0},
            "solver": {"iterations": 3, "time_s": 0.01, "max_constraint_violation": 0.0,
                       "ipopt_status": 0 if spec is not None else 2, "ipopt_message": "fake"},
        }


def fake_metric(entry):
    x, tau = entry
    return x * x + tau * tau


def arm_contacts(n):
    """C1..Cn, each between arm_i and its own stick surface (no shared surfaces)."""
    return {f"C{i}": (f"arm{i}", f"stick_s{i}") for i in range(1, n + 1)}


def make_problem(contacts, init, final, strategy="greedy", goal=None, contact_change=0.0,
                 **kw):
    # The fake goals carry no tolerance, so these graphs use the thesis's exact final match;
    # the default (superset with an object tolerance) is exercised on the real scenarios.
    # contact_change 0: the thesis's cost (sum of metrics), for which these graphs were drawn.
    kw.setdefault("final_match", "exact")
    # The fake solver plans no motions; the lazy motions' search is test_lazy_motions.py's.
    kw.setdefault("motions", False)
    if goal is None:
        goal = Goal(object=OBJ, position=GOAL_POS)
    return PlanningProblem(contacts=contacts, initial_posture=P(init), final_posture=P(final),
                           scenario="fake_scenario", goal=goal,
                           weights=Weights(object_distance=1.0, torque=1.0,
                                           contact_change=contact_change),
                           strategy=strategy, request_id="req-1", **kw)


def run_plan(problem, table, cancel=None, **kw):
    solver = FakeSolver(table)
    events = []
    out = plan(problem, solver, events.append, cancel, **kw)
    return out, solver, events


def seq(out):
    return [tuple(p["contacts"]) for p in out["postures"]]


def check_plan_shape(out, problem, solver):
    assert set(out) == {"status", "strategy", "request_id", "postures", "statistics", "message"}
    assert out["strategy"] == problem.strategy and out["request_id"] == problem.request_id
    assert set(out["statistics"]) == {"nodes_expanded", "postures_solved", "feasible",
                                      "infeasible", "backtracks", "wall_time_s",
                                      "peak_stored_nodes", "solver_calls", "refused", "retried",
                                      "retried_solved", "motions_not_found", "target_solves",
                                      "speculative_solves"}
    st_ = out["statistics"]
    assert st_["postures_solved"] == len(solver.requests) == (
        st_["feasible"] + st_["infeasible"] + st_["target_solves"])
    assert st_["infeasible"] == sum(st_["refused"].values())
    assert st_["solver_calls"] == len(solver.calls)
    assert st_["peak_stored_nodes"] <= st_["postures_solved"] + 1
    assert isinstance(out["message"], str) and out["message"]
    ps = out["postures"]
    if ps:
        assert ps[0]["transition"] is None and ps[0]["changed_contact"] is None
        assert ps[0]["cumulative_cost"] == 0.0
        assert P(ps[0]["contacts"]) == problem.initial_posture
    for prev, cur in zip(ps, ps[1:]):
        a, b = P(prev["contacts"]), P(cur["contacts"])
        if cur["transition"] == TRANSFER:
            assert b == a | {cur["changed_contact"]} and cur["changed_contact"] not in a
        else:
            assert cur["transition"] == TRANSIT
            assert b == a - {cur["changed_contact"]} and cur["changed_contact"] in a
        assert cur["cumulative_cost"] == pytest.approx(
            prev["cumulative_cost"] + cur["metric"] + problem.weights.contact_change)
        assert cur["result"]["status"] == "solved"
        assert is_valid_posture(b, problem.contacts)
    for p in ps:
        assert p["contacts"] == sorted(p["contacts"])
        assert p["metric"] == pytest.approx(metric(p["result"], problem.weights, problem.goal))


def check_events(events, out, problem):
    assert [e["seq"] for e in events] == list(range(len(events)))
    assert all(e["request_id"] == problem.request_id for e in events)
    times = [e["time_s"] for e in events]
    assert times == sorted(times) and times[0] >= 0
    kinds = [e["kind"] for e in events]
    assert set(kinds) <= EVENT_KINDS
    assert kinds[0] == "started" and kinds[-1] == "finished"
    assert kinds.count("finished") == 1
    assert events[-1]["status"] == out["status"]
    assert events[-1]["statistics"] == out["statistics"]
    terminal = {"goal_reached": "goal_reached", "no_plan": "no_plan",
                "budget_exhausted": "budget_exhausted", "cancelled": "cancelled",
                "initial_infeasible": "initial_infeasible", "solver_error": "solver_error"}
    assert kinds[-2] == next(k for k, s in terminal.items() if s == out["status"])
    for e in events:
        if e["kind"] == "child_solved":
            assert set(e) >= {"contacts", "parent", "transition", "changed_contact", "status",
                              "metric", "solve_time_s"}
            assert (e["metric"] is None) == (e["status"] != "solved")
        elif e["kind"] == "node_expanded":
            assert set(e) >= {"contacts", "depth", "metric", "cumulative_cost", "n_children"}
        elif e["kind"] == "backtrack":
            assert set(e) >= {"from", "to"}
        elif e["kind"] == "goal_reached":
            assert e["contacts"] == out["postures"][-1]["contacts"]
            assert e["cumulative_cost"] == out["postures"][-1]["cumulative_cost"]
        elif e["kind"] == "budget_exhausted":
            assert e["which"] in ("nodes", "postures", "time")
    assert (kinds.count("child_solved") + kinds.count("final_targets")
            == out["statistics"]["postures_solved"])
    assert kinds.count("node_expanded") == out["statistics"]["nodes_expanded"]
    assert kinds.count("backtrack") == out["statistics"]["backtracks"]


# ---------------------------------------------------------------------------- thesis scenarios
# scenario 1: one platform, C1 = left arm-stick, C2 = right arm-stick; the stick needs a support
S1 = {("C1",): (2.0, 1.0), ("C1", "C2"): (1.0, 1.5), ("C2",): (0.0, 1.0)}

# scenario 2: two platforms, C1..C4; only neighbour hand-overs are feasible
S2 = {("C1",): (6.0, 1.0), ("C1", "C2"): (5.0, 1.0), ("C2",): (4.0, 1.0),
      ("C2", "C3"): (3.0, 1.0), ("C3",): (2.0, 1.0), ("C3", "C4"): (1.0, 1.0),
      ("C4",): (0.0, 1.0)}

# scenario 3: the platforms swapped: C1 and C4 are now side by side, the direct hand-over exists
S3 = dict(S2)
S3.update({("C1", "C4"): (3.0, 1.0)})


@pytest.mark.parametrize("strategy", ["greedy", "optimal"])
def test_scenario1_hand_over(strategy):
    problem = make_problem(arm_contacts(2), ["C1"], ["C2"], strategy)
    out, solver, events = run_plan(problem, S1)
    assert out["status"] == "goal_reached"
    assert seq(out) == [("C1",), ("C1", "C2"), ("C2",)]
    assert [p["transition"] for p in out["postures"]] == [None, "transfer", "transit"]
    assert [p["changed_contact"] for p in out["postures"]] == [None, "C2", "C1"]
    assert out["postures"][2]["cumulative_cost"] == pytest.approx(
        fake_metric(S1[("C1", "C2")]) + fake_metric(S1[("C2",)]))
    check_plan_shape(out, problem, solver)
    check_events(events, out, problem)
    # the empty posture (n_min = 1) and the visited {C1} are never requested
    assert all(r["contacts"] for r in solver.requests)
    assert [r["contacts"] for r in solver.requests].count(["C1"]) == 1


@pytest.mark.parametrize("strategy", ["greedy", "optimal"])
def test_scenario2_seven_postures(strategy):
    problem = make_problem(arm_contacts(4), ["C1"], ["C4"], strategy)
    out, solver, events = run_plan(problem, S2)
    assert out["status"] == "goal_reached"
    assert seq(out) == [("C1",), ("C1", "C2"), ("C2",), ("C2", "C3"), ("C3",), ("C3", "C4"),
                        ("C4",)]
    check_plan_shape(out, problem, solver)
    check_events(events, out, problem)


@pytest.mark.parametrize("strategy", ["greedy", "optimal"])
def test_scenario3_direct_hand_over(strategy):
    problem = make_problem(arm_contacts(4), ["C1"], ["C4"], strategy)
    out, solver, events = run_plan(problem, S3)
    assert out["status"] == "goal_reached"
    assert seq(out) == [("C1",), ("C1", "C4"), ("C4",)]
    check_plan_shape(out, problem, solver)
    check_events(events, out, problem)


def test_scenario1_stick_sharing_one_surface_has_no_plan():
    """If both grasps used the same stick surface, {C1, C2} is not a posture: no hand-over."""
    contacts = {"C1": ("left_pad", "stick_mid"), "C2": ("right_pad", "stick_mid")}
    problem = make_problem(contacts, ["C1"], ["C2"])
    out, solver, events = run_plan(problem, S1)
    assert out["status"] == "no_plan"
    assert all(set(r["contacts"]) != {"C1", "C2"} for r in solver.requests)
    check_events(events, out, problem)


# ---------------------------------------------------------------------------- greedy specifics
def test_greedy_backtracks_from_a_dead_end_that_looks_best():
    # {C1} -> {C1,C2} looks best (metric 1) but leads nowhere; {C1,C3} -> {C3} is the way
    table = {("C1",): (3.0, 0.0), ("C1", "C2"): (1.0, 0.0), ("C1", "C3"): (2.0, 0.0),
             ("C3",): (0.0, 0.0)}
    problem = make_problem(arm_contacts(3), ["C1"], ["C3"])
    out, solver, events = run_plan(problem, table)
    assert out["status"] == "goal_reached"
    assert seq(out) == [("C1",), ("C1", "C3"), ("C3",)]
    assert out["statistics"]["backtracks"] == 1
    bt = [e for e in events if e["kind"] == "backtrack"]
    assert bt[0]["from"] == ["C1", "C2"] and bt[0]["to"] == ["C1"]
    expanded = [tuple(e["contacts"]) for e in events if e["kind"] == "node_expanded"]
    assert expanded == [("C1",), ("C1", "C2"), ("C1", "C3")]
    check_plan_shape(out, problem, solver)
    check_events(events, out, problem)


def test_greedy_solves_each_expansion_in_one_batch():
    problem = make_problem(arm_contacts(4), ["C1"], ["C4"])
    out, solver, _ = run_plan(problem, S2)
    # root call + one call per expansion with children
    assert len(solver.calls) == 1 + out["statistics"]["nodes_expanded"]
    # the root's children: the three transfers, solved together
    assert [r["contacts"] for r in solver.calls[1]] == [["C1", "C2"], ["C1", "C3"], ["C1", "C4"]]


def test_greedy_backtracks_several_levels():
    # a dead-end chain {C1}->{C1,C2}->{C2}->{C2,C3} (all looking good), real way {C1,C4}->{C4}
    table = {("C1",): (5.0, 0.0), ("C1", "C2"): (1.0, 0.0), ("C2",): (1.0, 0.0),
             ("C1", "C4"): (4.0, 0.0), ("C4",): (0.0, 0.0)}
    contacts = arm_contacts(4)
    problem = make_problem(contacts, ["C1"], ["C4"])
    out, solver, events = run_plan(problem, table)
    assert out["status"] == "goal_reached"
    assert seq(out) == [("C1",), ("C1", "C4"), ("C4",)]
    bt = [(tuple(e["from"]), tuple(e["to"])) for e in events if e["kind"] == "backtrack"]
    assert bt == [(("C2",), ("C1", "C2")), (("C1", "C2"), ("C1",))]
    check_plan_shape(out, problem, solver)
    check_events(events, out, problem)


# ---------------------------------------------------------------------------- optimal vs greedy
GREEDY_TRAP = {("C1",): (3.0, 0.0), ("C1", "C2"): (1.0, 0.0), ("C2",): (2.0, 2.0),
               ("C2", "C3"): (2.0, 2.0), ("C1", "C3"): (2.0, 1.0), ("C3",): (0.0, 0.0)}


def test_optimal_strictly_cheaper_than_greedy_when_greedy_is_trapped():
    contacts = arm_contacts(3)
    g_out, g_solver, _ = run_plan(make_problem(contacts, ["C1"], ["C3"], "greedy"), GREEDY_TRAP)
    o_problem = make_problem(contacts, ["C1"], ["C3"], "optimal")
    o_out, o_solver, o_events = run_plan(o_problem, GREEDY_TRAP)
    assert g_out["status"] == o_out["status"] == "goal_reached"
    assert seq(g_out) == [("C1",), ("C1", "C2"), ("C2",), ("C2", "C3"), ("C3",)]
    assert seq(o_out) == [("C1",), ("C1", "C3"), ("C3",)]
    g_cost = g_out["postures"][-1]["cumulative_cost"]
    o_cost = o_out["postures"][-1]["cumulative_cost"]
    assert o_cost == pytest.approx(5.0) and g_cost == pytest.approx(1 + 8 + 8 + 0)
    assert o_cost < g_cost
    check_plan_shape(o_out, o_problem, o_solver)
    check_events(o_events, o_out, o_problem)


class PathDependentFake(FakeSolver):
    """Feasibility/metric may depend on the parent (found through the warm start's joint value,
    which is the parent's solve number): ``by_parent[(parent, child)] = (x, torque)``."""

    def __init__(self, table, by_parent):
        super().__init__(table)
        self.by_parent = {(P(a), P(b)): v for (a, b), v in by_parent.items()}
        self.solved_contacts = {}

    def _solve(self, request):
        guess = request.get("initial_guess")
        parent = None
        if guess:
            parent = self.solved_contacts[int(guess["robot"]["joints"]["j1"])]
        key = (parent, P(request["contacts"]))
        saved = self.table.get(key[1])
        if key in self.by_parent:
            self.table[key[1]] = self.by_parent[key]
        result = super()._solve(request)
        if saved is not None:
            self.table[key[1]] = saved
        self.solved_contacts[int(result["entities"]["robot"]["joints"]["j1"])] = key[1]
        return result


def test_optimal_replaces_a_frontier_node_reached_more_cheaply():
    table = {("C1",): (3.0, 0.0), ("C1", "C2"): (1.0, 0.0), ("C1", "C3"): (1.0, 1.0)}
    by_parent = {(("C1", "C2"), ("C1", "C2", "C3")): (3.0, 1.0),   # g = 1 + 10 = 11
                 (("C1", "C3"), ("C1", "C2", "C3")): (1.0, 0.0)}   # g = 2 + 1 = 3
    problem = make_problem(arm_contacts(3), ["C1"], ["C1", "C2", "C3"], "optimal")
    solver = PathDependentFake(table, by_parent)
    events = []
    out = plan(problem, solver, events.append)
    assert out["status"] == "goal_reached"
    assert seq(out) == [("C1",), ("C1", "C3"), ("C1", "C2", "C3")]
    assert out["postures"][-1]["cumulative_cost"] == pytest.approx(3.0)
    solved_y = [e for e in events if e["kind"] == "child_solved"
                and e["contacts"] == ["C1", "C2", "C3"]]
    assert [e["parent"] for e in solved_y] == [["C1", "C2"], ["C1", "C3"]]
    check_plan_shape(out, problem, solver)
    check_events(events, out, problem)


def test_optimal_does_not_resolve_a_frontier_posture_it_cannot_improve():
    # {C1,C2,C3} waits in the frontier with g = 2 (via {C1,C2}, g 1); when {C1,C3} (g 2) is
    # expanded, g(parent) >= 2 so solving {C1,C2,C3} again cannot help: it is skipped
    table = {("C1",): (3.0, 0.0), ("C1", "C2"): (1.0, 0.0), ("C1", "C3"): (1.0, 1.0),
             ("C1", "C2", "C3"): (1.0, 0.0), ("C3",): (2.0, 2.0)}
    problem = make_problem(arm_contacts(3), ["C1"], ["C3"], "optimal")
    out, solver, _ = run_plan(problem, table)
    assert out["status"] == "goal_reached"
    assert [r["contacts"] for r in solver.requests].count(["C1", "C2", "C3"]) == 1


def test_optimal_with_tiny_node_budget_returns_partial_path():
    problem = make_problem(arm_contacts(4), ["C1"], ["C4"], "optimal",
                           budgets=Budgets(max_nodes=2))
    out, solver, events = run_plan(problem, S2)
    assert out["status"] == "budget_exhausted"
    assert out["statistics"]["nodes_expanded"] == 2
    assert [e["which"] for e in events if e["kind"] == "budget_exhausted"] == ["nodes"]
    # best partial: the stored node closest to the goal, reconstructed from the root
    assert seq(out) == [("C1",), ("C1", "C2"), ("C2",)]
    check_plan_shape(out, problem, solver)
    check_events(events, out, problem)


def test_posture_budget_is_never_exceeded():
    for strategy in ("greedy", "optimal"):
        problem = make_problem(arm_contacts(4), ["C1"], ["C4"], strategy,
                               budgets=Budgets(max_postures=6))
        out, solver, events = run_plan(problem, S2)
        assert out["status"] == "budget_exhausted"
        assert len(solver.requests) <= 6
        assert [e["which"] for e in events if e["kind"] == "budget_exhausted"] == ["postures"]
        assert out["postures"] and P(out["postures"][0]["contacts"]) == P(["C1"])
        check_plan_shape(out, problem, solver)
        check_events(events, out, problem)


def test_time_budget_with_a_fake_clock():
    ticks = itertools.count()
    clock = lambda: float(next(ticks))  # noqa: E731  every reading advances 1 s
    problem = make_problem(arm_contacts(4), ["C1"], ["C4"], "optimal",
                           budgets=Budgets(time_limit_s=12.0),
                           solver_options={"max_iterations": 50, "time_limit_s": 100.0})
    out, solver, events = run_plan(problem, S2, clock=clock)
    assert out["status"] == "budget_exhausted"
    assert [e["which"] for e in events if e["kind"] == "budget_exhausted"] == ["time"]
    # each request's time limit is capped by what remains of the search's
    assert all(0 < r["options"]["time_limit_s"] <= 12.0 for r in solver.requests)
    assert all(r["options"]["max_iterations"] == 50 for r in solver.requests)
    check_events(events, out, problem)


@pytest.mark.parametrize("strategy", ["greedy", "optimal"])
def test_unreachable_goal_is_no_plan(strategy):
    table = {k: v for k, v in S2.items() if k != ("C2", "C3")}  # the chain is broken
    problem = make_problem(arm_contacts(4), ["C1"], ["C4"], strategy)
    out, solver, events = run_plan(problem, table)
    assert out["status"] == "no_plan"
    assert out["postures"] and seq(out)[-1] == ("C2",)  # best partial path, closest to the goal
    check_plan_shape(out, problem, solver)
    check_events(events, out, problem)


@pytest.mark.parametrize("strategy", ["greedy", "optimal"])
def test_initial_infeasible(strategy):
    problem = make_problem(arm_contacts(2), ["C1"], ["C2"], strategy)
    out, solver, events = run_plan(problem, {("C2",): (0.0, 0.0)})
    assert out["status"] == "initial_infeasible"
    assert out["postures"] == []
    assert len(solver.requests) == 1
    root = solver.requests[0]
    assert "fixed_locations" not in root and "initial_guess" not in root
    assert [e["kind"] for e in events] == ["started", "child_solved", "initial_infeasible",
                                           "finished"]
    check_events(events, out, problem)


@pytest.mark.parametrize("strategy", ["greedy", "optimal"])
def test_initial_posture_already_goal(strategy):
    problem = make_problem(arm_contacts(2), ["C2"], ["C2"], strategy)
    out, solver, events = run_plan(problem, S1)
    assert out["status"] == "goal_reached" and seq(out) == [("C2",)]
    assert len(solver.requests) == 1
    check_events(events, out, problem)


# ---------------------------------------------------------------------------- requests
@pytest.mark.parametrize("strategy", ["greedy", "optimal"])
def test_memory_constraint_and_warm_start_in_child_requests(strategy):
    problem = make_problem(arm_contacts(2), ["C1"], ["C2"], strategy,
                           solver_options={"max_iterations": 77})
    out, solver, _ = run_plan(problem, S1)
    reqs = {tuple(r["contacts"]): r for r in solver.requests}
    root_result = out["postures"][0]["result"]
    both_result = out["postures"][1]["result"]

    both = reqs[("C1", "C2")]
    assert both["fixed_locations"] == {"C1": root_result["contacts"][0]["location"]}
    assert both["initial_guess"] == {name: {"joints": e["joints"], "base": e["base"]}
                                     for name, e in root_result["entities"].items()}
    c2 = reqs[("C2",)]
    loc_c2 = next(c["location"] for c in both_result["contacts"] if c["id"] == "C2")
    assert c2["fixed_locations"] == {"C2": loc_c2}
    assert c2["initial_guess"]["robot"]["joints"] == both_result["entities"]["robot"]["joints"]
    # the kept contact really did not move along the plan
    assert both_result["contacts"][0]["location"] == root_result["contacts"][0]["location"]
    for r in solver.requests:
        assert r["scenario"] == "fake_scenario" and "system" not in r
        assert r["goal"] == {"object": OBJ, "position": list(GOAL_POS)}
        assert r["weights"] == {"object_distance": 1.0, "torque": 1.0}
        assert r["options"] == {"max_iterations": 77}
        assert r["request_id"].startswith("req-1/")
    assert len({r["request_id"] for r in solver.requests}) == len(solver.requests)


def test_inline_system_is_passed_through():
    system = {"name": "inline", "entities": {}, "surfaces": {},
              "contacts": {"C1": {"surfaces": ["arm1", "stick_s1"]},
                           "C2": {"surfaces": ["arm2", "stick_s2"]}},
              "initial_posture": ["C1"], "final_posture": ["C2"],
              "goal": {"object": OBJ, "position": [0, 0, 0], "tolerance": 0.5},
              "weights": {"object_distance": 1.0, "torque": 1.0}}
    problem = PlanningProblem.from_dict({"system": system, "request_id": "r9",
                                         "strategy": "optimal"})
    assert problem.contacts == {"C1": ("arm1", "stick_s1"), "C2": ("arm2", "stick_s2")}
    assert problem.goal.tolerance == 0.5 and problem.initial_posture == P(["C1"])
    out, solver, _ = run_plan(problem, S1)
    assert out["status"] == "goal_reached" and seq(out) == [("C1",), ("C1", "C2"), ("C2",)]
    assert all(r["system"] is system and "scenario" not in r for r in solver.requests)


def test_request_builders_directly():
    parent = FakeSolver(S1)._solve({"contacts": ["C1", "C2"]})
    assert fixed_locations_from(parent, {"C2"}) == {"C2": parent["contacts"][1]["location"]}
    assert fixed_locations_from(parent, {"C3"}) == {}
    guess = initial_guess_from(parent)
    assert set(guess) == {"robot", OBJ} and set(guess["robot"]) == {"joints", "base"}
    req = build_child_request(scenario="s", system=None, parent_posture=P(["C1", "C2"]),
                              parent_result=parent, child_posture=P(["C2"]), goal=None,
                              weights=Weights(), options={}, request_id="x")
    assert req["contacts"] == ["C2"] and set(req["fixed_locations"]) == {"C2"}
    assert "goal" not in req and "options" not in req


# ---------------------------------------------------------------------------- postures
def test_adjacent_postures_transfer_transit_and_surface_uniqueness():
    contacts = {"C1": ("left", "stick_a"), "C2": ("right", "stick_b"),
                "C3": ("right", "stick_a"),  # shares a surface with C1 and with C2
                "C4": ("floor", "stick_c")}
    adj = list(adjacent_postures(P(["C1"]), contacts, n_min=0))
    assert [(tuple(sorted(c)), t, cid) for c, t, cid in adj] == [
        (("C1", "C2"), "transfer", "C2"), (("C1", "C4"), "transfer", "C4"),
        ((), "transit", "C1")]
    assert [a.child for a in adjacent_postures(P(["C1"]), contacts, n_min=1)] == [
        P(["C1", "C2"]), P(["C1", "C4"])]
    assert not is_valid_posture(P(["C1", "C3"]), contacts)
    assert all(is_valid_posture(a.child, contacts)
               for p in [P(), P(["C2"]), P(["C2", "C4"])]
               for a in adjacent_postures(p, contacts))
    # n_min = 2 drops transits down to one contact
    assert [a.transition for a in adjacent_postures(P(["C1", "C2"]), contacts, 2)] == [
        "transfer"]


@pytest.mark.parametrize("strategy", ["greedy", "optimal"])
def test_contact_on_a_taken_surface_is_never_proposed(strategy):
    contacts = {"C1": ("left", "stick_a"), "C2": ("right", "stick_b"),
                "C3": ("right", "stick_a")}
    table = {("C1",): (2.0, 0.0), ("C1", "C2"): (1.0, 0.0), ("C2",): (0.5, 0.0),
             ("C2", "C3"): (0.2, 0.0), ("C3",): (0.0, 0.0), ("C1", "C3"): (0.0, 0.0)}
    problem = make_problem(contacts, ["C1"], ["C3"], strategy)
    out, solver, _ = run_plan(problem, table)
    for r in solver.requests:
        assert is_valid_posture(r["contacts"], contacts)
    assert out["status"] == "no_plan"  # C3 needs both 'right' and 'stick_a': never with C1 or C2


# ---------------------------------------------------------------------------- metric / goal
def test_metric_and_goal_test():
    result = FakeSolver({("C1",): (3.0, 2.0)})._solve({"contacts": ["C1"]})
    goal = Goal(object=OBJ, position=(0.0, 4.0, 0.0), tolerance=5.0)
    assert metric(result, Weights(2.0, 0.5), goal) == pytest.approx(2.0 * 25.0 + 0.5 * 4.0)
    assert metric(result, Weights(2.0, 0.5), None) == pytest.approx(0.5 * 4.0)
    assert is_goal(P(["C1"]), result, P(["C1"]), goal)
    assert not is_goal(P(["C1"]), result, P(["C1"]), Goal(OBJ, (0.0, 4.0, 0.0), 4.9))
    assert not is_goal(P(["C1", "C2"]), result, P(["C1"]), goal)  # exact match by default
    assert is_goal(P(["C1", "C2"]), result, P(["C1"]), goal, "superset")


def test_goal_tolerance_blocks_a_posture_far_from_the_goal():
    # {C2} is the final posture but the object is 2 m away in the first {C2}: no goal
    table = {("C1",): (3.0, 0.0), ("C1", "C2"): (2.5, 0.0), ("C2",): (2.0, 0.0)}
    goal = Goal(object=OBJ, position=GOAL_POS, tolerance=0.1)
    problem = make_problem(arm_contacts(2), ["C1"], ["C2"], goal=goal)
    out, _, _ = run_plan(problem, table)
    assert out["status"] == "no_plan"
    out, _, _ = run_plan(problem, {**table, ("C2",): (0.05, 0.0)})
    assert out["status"] == "goal_reached"


def test_superset_final_match_stops_at_the_first_superset():
    problem = make_problem(arm_contacts(2), ["C1"], ["C2"], final_match="superset")
    out, _, _ = run_plan(problem, S1)
    assert out["status"] == "goal_reached" and seq(out) == [("C1",), ("C1", "C2")]


# ---------------------------------------------------------------------------- control
@pytest.mark.parametrize("strategy", ["greedy", "optimal"])
def test_cancel(strategy):
    polls = itertools.count()
    problem = make_problem(arm_contacts(4), ["C1"], ["C4"], strategy)
    out, solver, events = run_plan(problem, S2, cancel=lambda: next(polls) >= 3)
    assert out["status"] == "cancelled"
    assert len(solver.calls) == 3
    assert out["statistics"]["solver_calls"] == 3
    assert out["postures"]  # partial path
    assert [e["kind"] for e in events][-2:] == ["cancelled", "finished"]
    check_plan_shape(out, problem, solver)
    check_events(events, out, problem)


def test_cancel_before_anything():
    problem = make_problem(arm_contacts(2), ["C1"], ["C2"])
    out, solver, events = run_plan(problem, S1, cancel=lambda: True)
    assert out["status"] == "cancelled" and out["postures"] == [] and not solver.calls
    check_events(events, out, problem)


@pytest.mark.parametrize("strategy", ["greedy", "optimal"])
def test_solver_unavailable_is_solver_error(strategy):
    problem = make_problem(arm_contacts(4), ["C1"], ["C4"], strategy)
    solver = FakeSolver(S2, raise_on_call=3)
    events = []
    out = plan(problem, solver, events.append, lambda: False)
    assert out["status"] == "solver_error"
    assert "not available" in out["message"]
    assert out["statistics"]["solver_calls"] == 3 and len(solver.calls) == 2
    assert [e["kind"] for e in events][-2:] == ["solver_error", "finished"]
    check_events(events, out, problem)


def test_wrong_number_of_results_is_solver_error():
    class Short(FakeSolver):
        def solve_many(self, requests):
            return super().solve_many(requests)[:-1] if len(requests) > 1 else \
                super().solve_many(requests)
    problem = make_problem(arm_contacts(4), ["C1"], ["C4"])
    out = plan(problem, Short(S2))
    assert out["status"] == "solver_error"


def test_non_solved_statuses_and_malformed_results_are_infeasible():
    class Odd(FakeSolver):
        def _solve(self, request):
            r = super()._solve(request)
            if request["contacts"] == ["C1", "C3"]:
                r["status"] = "not_found"
            if request["contacts"] == ["C1", "C4"]:
                del r["entities"][OBJ]  # "solved" but unusable: no object pose
            return r
    table = dict(S3)
    table[("C1", "C3")] = (0.0, 0.0)
    problem = make_problem(arm_contacts(4), ["C1"], ["C4"])
    events = []
    out = plan(problem, Odd(table), events.append)
    assert out["status"] == "goal_reached"
    assert seq(out)[1] == ("C1", "C2")
    statuses = {tuple(e["contacts"]): e["status"] for e in events if e["kind"] == "child_solved"
                and e["parent"] == ["C1"]}
    assert statuses[("C1", "C3")] == "not_found"
    assert statuses[("C1", "C4")] == "invalid_result"


# ---------------------------------------------------------------------------- retries
class Stubborn(FakeSolver):
    """The table's postures in ``hard`` come back ``status`` (not solved, no proof) unless the
    request carries the retry budget (max_iterations >= 600), as a local solver's false
    negatives do; ``never`` ones stay refused even then."""

    def __init__(self, table, hard=(), never=(), status="not_found"):
        super().__init__(table)
        self.hard = {P(k) for k in hard}
        self.never = {P(k) for k in never}
        self.status = status

    def _solve(self, request):
        r = super()._solve(request)
        ids = P(request["contacts"])
        thorough = request.get("options", {}).get("max_iterations", 0) >= 600
        if ids in self.never or (ids in self.hard and not thorough):
            r["status"] = self.status
            r["message"] = f"no valid posture found ({self.status} in the fake)"
        return r


def retries(events):
    return [e for e in events if e["kind"] == "child_solved" and e.get("retry")]


@pytest.mark.parametrize("strategy", ["greedy", "optimal"])
@pytest.mark.parametrize("status", ["not_found", "infeasible", "time_limit", "solver_error"])
def test_a_child_refused_without_proof_is_retried_before_no_plan(strategy, status):
    """S2's chain, its one hand-over {C2, C3} a false negative at the default budget: without
    the retry the plan would end no_plan; with it, the search goes on from the retried child."""
    problem = make_problem(arm_contacts(4), ["C1"], ["C4"], strategy)
    solver = Stubborn(S2, hard=[("C2", "C3")], status=status)
    events = []
    out = plan(problem, solver, events.append)
    assert out["status"] == "goal_reached"
    assert seq(out) == [("C1",), ("C1", "C2"), ("C2",), ("C2", "C3"), ("C3",), ("C3", "C4"),
                        ("C4",)]
    (retry,) = retries(events)
    assert retry["contacts"] == ["C2", "C3"] and retry["status"] == "solved"
    first = [e for e in events if e["kind"] == "child_solved" and e["contacts"] == ["C2", "C3"]]
    assert first[0]["status"] == status and "message" in first[0]
    again = [r for r in solver.requests if r["contacts"] == ["C2", "C3"]][-1]
    assert again["options"]["max_iterations"] == 600 and again["options"]["restarts"] == 8
    assert again["fixed_locations"] == {  # the memory constraint holds for the retry too
        "C2": next(c["location"] for c in out["postures"][2]["result"]["contacts"])}
    st_ = out["statistics"]
    assert st_["retried"] == 1 and st_["retried_solved"] == 1
    assert st_["refused"][status if status != "solver_error" else "other"] >= 1
    check_plan_shape(out, problem, solver)
    check_events(events, out, problem)


@pytest.mark.parametrize("strategy", ["greedy", "optimal"])
def test_a_plan_through_retried_children_keeps_its_whole_path(strategy):
    """Every posture after the root refused at first: the retried children are stored under
    parents the search had already released, and the plan must still lead back to the root
    (the best partial node, which alone stays pinned, is the root here)."""
    table = {("C1",): (0.1, 0.0), ("C1", "C2"): (3.0, 0.0), ("C2",): (0.0, 0.0)}
    problem = make_problem(arm_contacts(2), ["C1"], ["C2"], strategy)
    solver = Stubborn(table, hard=[("C1", "C2"), ("C2",)])
    events = []
    out = plan(problem, solver, events.append)
    assert out["status"] == "goal_reached", out["message"]
    assert seq(out) == [("C1",), ("C1", "C2"), ("C2",)]
    assert [e["contacts"] for e in retries(events)] == [["C1", "C2"], ["C2"]]
    check_plan_shape(out, problem, solver)
    check_events(events, out, problem)


@pytest.mark.parametrize("strategy", ["greedy", "optimal"])
def test_no_plan_only_after_every_unproven_refusal_failed_its_retry(strategy):
    problem = make_problem(arm_contacts(4), ["C1"], ["C4"], strategy)
    solver = Stubborn(S2, never=[("C2", "C3")])
    events = []
    out = plan(problem, solver, events.append)
    assert out["status"] == "no_plan"
    assert [e["contacts"] for e in retries(events)] == [["C2", "C3"]]
    assert "1 of 1 not found again when retried" in out["message"]
    assert "proven unreachable" in out["message"]   # {C1, C3}, {C1, C4}, ... in the fake
    assert out["statistics"]["retried"] == 1 and out["statistics"]["retried_solved"] == 0
    check_plan_shape(out, problem, solver)
    check_events(events, out, problem)


@pytest.mark.parametrize("strategy", ["greedy", "optimal"])
def test_no_retry_when_a_plan_is_found_or_retries_are_off(strategy):
    # a goal reached by another route: the refused child is never solved again
    solver = Stubborn(S3, hard=[("C1", "C2")])
    out = plan(make_problem(arm_contacts(4), ["C1"], ["C4"], strategy), solver)
    assert out["status"] == "goal_reached" and out["statistics"]["retried"] == 0
    # retry_options None: the false negative ends the plan, and the message says why
    problem = make_problem(arm_contacts(4), ["C1"], ["C4"], strategy, retry_options=None)
    out = plan(problem, Stubborn(S2, hard=[("C2", "C3")]))
    assert out["status"] == "no_plan" and out["statistics"]["retried"] == 0
    assert "not retried (retry_options is off)" in out["message"]


@pytest.mark.parametrize("strategy", ["greedy", "optimal"])
def test_an_initial_posture_refused_without_proof_is_retried(strategy):
    problem = make_problem(arm_contacts(2), ["C1"], ["C2"], strategy)
    solver = Stubborn(S1, hard=[("C1",)])
    events = []
    out = plan(problem, solver, events.append)
    assert out["status"] == "goal_reached"
    assert [e["contacts"] for e in retries(events)] == [["C1"]]
    # refused again: initial_infeasible, with the generator's own sentence in the message
    out = plan(problem, Stubborn(S1, never=[("C1",)]))
    assert out["status"] == "initial_infeasible"
    assert "not_found in the fake" in out["message"]


@pytest.mark.parametrize("strategy", ["greedy", "optimal"])
def test_a_plan_cut_by_its_time_budget_is_budget_exhausted_not_no_plan(strategy):
    """The generator answers time_limit to children the plan's remaining time cut short; the
    plan must not call them infeasible: when its time is up it says budget_exhausted."""
    ticks = itertools.count()
    clock = lambda: float(next(ticks))  # noqa: E731  every reading advances 1 s
    problem = make_problem(arm_contacts(4), ["C1"], ["C4"], strategy,
                           budgets=Budgets(time_limit_s=12.0))
    solver = Stubborn(S2, never=[("C2", "C3")], status="time_limit")
    events = []
    out = plan(problem, solver, events.append, clock=clock)
    assert out["status"] == "budget_exhausted", out["message"]
    assert [e["which"] for e in events if e["kind"] == "budget_exhausted"] == ["time"]


def test_initial_locations_fix_the_first_posture_where_the_task_puts_it():
    where = {"x": 0.1, "y": -0.2, "theta": 0.3}
    problem = make_problem(arm_contacts(2), ["C1"], ["C2"], initial_locations={"C1": where})
    out, solver, _ = run_plan(problem, S1)
    assert out["status"] == "goal_reached"
    assert solver.requests[0]["fixed_locations"] == {"C1": where}
    with pytest.raises(ProblemError, match="initial_locations.C2"):
        make_problem(arm_contacts(2), ["C1"], ["C2"], initial_locations={"C2": where}).validate()


def test_bad_problems_are_rejected_before_any_event():
    contacts = arm_contacts(2)
    bad = [dict(strategy="astar"), dict(n_min=-1), dict(weights=Weights(-1.0, 1.0)),
           dict(budgets=Budgets(max_nodes=-3))]
    for kw in bad:
        kw = {"contacts": contacts, "initial_posture": P(["C1"]), "final_posture": P(["C2"]),
              "scenario": "s", **kw}
        with pytest.raises(ProblemError):
            plan(PlanningProblem(**kw), FakeSolver(S1), lambda e: pytest.fail("event"))
    shared = {"C1": ("a", "x"), "C2": ("b", "x")}
    with pytest.raises(ProblemError):
        PlanningProblem(contacts=shared, initial_posture=P(["C1", "C2"]),
                        final_posture=P(["C2"]), scenario="s").validate()
    with pytest.raises(ProblemError):
        PlanningProblem(contacts=contacts, initial_posture=P(["C9"]), final_posture=P(["C2"]),
                        scenario="s").validate()
    with pytest.raises(ProblemError):  # both scenario and system
        PlanningProblem(contacts=contacts, initial_posture=P(["C1"]), final_posture=P(["C2"]),
                        scenario="s", system={}).validate()
    with pytest.raises(ProblemError):
        PlanningProblem.from_dict({"scenario": "s", "contacts": {"C1": ["a", "b"]},
                                   "initial_posture": "C1", "final_posture": ["C1"]})


def test_from_dict_with_scenario_name():
    problem = PlanningProblem.from_dict({
        "scenario": "seed_s1_one_platform", "contacts": {"C1": ["l", "s1"], "C2": ["r", "s2"]},
        "initial_posture": ["C1"], "final_posture": ["C2"],
        "goal": {"object": OBJ, "position": [0, 0, 0], "tolerance": 0.05},
        "weights": {"object_distance": 1.0, "torque": 1.0}, "strategy": "greedy", "n_min": 1,
        "budgets": {"max_nodes": 100, "max_postures": 1000, "time_limit_s": 60},
        "options": {"max_iterations": 300}, "request_id": "abc"})
    assert problem.budgets == Budgets(100, 1000, 60.0)
    assert problem.solver_options == {"max_iterations": 300}
    assert problem.goal == Goal(OBJ, (0.0, 0.0, 0.0), 0.05)


# ---------------------------------------------------------------------------- memory
def test_node_store_drops_unneeded_nodes():
    store = NodeStore()
    root = store.add(posture=P(["a"]), parent=None, result={}, metric=1.0)
    child = store.add(posture=P(["a", "b"]), parent=root, result={}, metric=2.0)
    leaf = store.add(posture=P(["b"]), parent=child, result={}, metric=3.0)
    assert leaf.cost == 5.0 and leaf.depth == 2
    store.release(root)
    store.release(child)
    assert len(store) == 3  # the leaf still needs its ancestors
    store.pin(leaf)
    store.release(leaf)
    assert len(store) == 3
    store.unpin(leaf)
    assert len(store) == 0 and store.peak == 3


def test_peak_stored_nodes_bounded_on_a_larger_graph():
    # every valid posture over 6 contacts with separate surfaces is feasible; no goal reachable
    contacts = arm_contacts(6)
    table = {}
    for k in range(1, 4):
        for combo in itertools.combinations(sorted(contacts), k):
            table[combo] = (float(len(combo)), 0.1 * int(combo[0][1:]))
    for strategy in ("greedy", "optimal"):
        problem = make_problem(contacts, ["C1"], ["C6", "C5", "C4", "C3"], strategy)
        out, solver, events = run_plan(problem, table)
        assert out["status"] == "no_plan"
        st_ = out["statistics"]
        assert st_["peak_stored_nodes"] <= st_["feasible"] + 1
        check_plan_shape(out, problem, solver)
        check_events(events, out, problem)


# ---------------------------------------------------------------------------- property test
def brute_force(contacts, table, init, final, n_min, step=0.0, blocked=frozenset()):
    """Dijkstra over the fake's feasibility graph, without the ``blocked`` transitions (parent,
    child); cost = sum of (metric + step) after the root."""
    if P(init) not in table:
        return "infeasible", None
    dist = {P(init): 0.0}
    heap = [(0.0, tuple(sorted(init)))]
    while heap:
        d, key = heapq.heappop(heap)
        p = P(key)
        if d > dist[p]:
            continue
        if p == P(final):
            return "found", d
        for child, _, _ in adjacent_postures(p, contacts, n_min):
            if child not in table or (p, child) in blocked:
                continue
            nd = d + fake_metric(table[child]) + step
            if nd < dist.get(child, math.inf):
                dist[child] = nd
                heapq.heappush(heap, (nd, tuple(sorted(child))))
    return "none", None


@st.composite
def feasibility_graphs(draw):
    n = draw(st.integers(2, 5))
    pool = draw(st.integers(2, 5))  # few object surfaces: some contacts share one
    contacts = {f"C{i}": (f"arm{i}", f"obj{draw(st.integers(0, pool - 1))}")
                for i in range(1, n + 1)}
    postures = [P(c) for k in range(0, n + 1) for c in itertools.combinations(sorted(contacts), k)
                if is_valid_posture(c, contacts)]
    density = draw(st.integers(3, 9))  # feasible with probability density / 10
    table = {}
    for p in postures:
        if draw(st.integers(0, 9)) < density:
            table[p] = (float(draw(st.integers(0, 4))), float(draw(st.integers(0, 2))))
    init = draw(st.sampled_from(postures))
    if draw(st.integers(0, 9)) > 0:  # mostly a feasible start, sometimes not
        table.setdefault(init, (4.0, 1.0))
    others = [p for p in postures if p != init]
    final = draw(st.sampled_from(others)) if others and draw(st.integers(0, 9)) > 0 else init
    n_min = draw(st.integers(0, 2))
    contact_change = draw(st.sampled_from([0.0, 0.5, 3.0]))   # 0: uniform-cost, else A*
    return contacts, table, init, final, n_min, contact_change


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(feasibility_graphs())
def test_property_optimal_matches_brute_force_and_beats_greedy(graph):
    contacts, table, init, final, n_min, contact_change = graph
    expected, best = brute_force(contacts, table, init, final, n_min, contact_change)
    outs = {}
    for strategy in ("greedy", "optimal"):
        problem = make_problem(contacts, init, final, strategy, n_min=n_min,
                               contact_change=contact_change)
        out, solver, events = run_plan(problem, table)
        check_plan_shape(out, problem, solver)
        check_events(events, out, problem)
        if expected == "infeasible":
            assert out["status"] == "initial_infeasible"
        elif expected == "found":
            assert out["status"] == "goal_reached"  # both are complete on a finite graph
            assert P(out["postures"][-1]["contacts"]) == final
        else:
            assert out["status"] == "no_plan"
        for p in out["postures"][1:]:
            assert P(p["contacts"]) in table and len(p["contacts"]) >= n_min
        outs[strategy] = out
    if expected == "found":
        o_cost = outs["optimal"]["postures"][-1]["cumulative_cost"]
        g_cost = outs["greedy"]["postures"][-1]["cumulative_cost"]
        assert o_cost == pytest.approx(best)
        assert o_cost <= g_cost + 1e-9


# ---------------------------------------------------------------------------- contract schema
def test_requests_validate_against_the_request_schema():
    jsonschema = pytest.importorskip("jsonschema")
    referencing = pytest.importorskip("referencing")
    import json
    schema_dir = os.path.join(REPO, "msgs_schemas", "schemas")
    path = os.path.join(schema_dir, "solve_posture_request.schema.json")
    if not os.path.exists(path):
        pytest.skip("request schema not present")
    resources = []
    for name in os.listdir(schema_dir):
        if name.endswith(".json"):
            with open(os.path.join(schema_dir, name)) as f:
                doc = json.load(f)
            res = referencing.Resource.from_contents(doc)
            resources += [(name, res), (doc.get("$id", name), res)]
    registry = referencing.Registry().with_resources(resources)
    with open(path) as f:
        schema = json.load(f)
    validator = jsonschema.Draft202012Validator(schema, registry=registry)
    problem = make_problem(arm_contacts(4), ["C1"], ["C4"], "optimal",
                           goal=Goal(OBJ, GOAL_POS, 0.05, (0.0, 0.0, 0.0, 1.0)),
                           budgets=Budgets(time_limit_s=100.0),
                           solver_options={"max_iterations": 300, "tolerance": 1e-6})
    _, solver, _ = run_plan(problem, S2)
    assert solver.requests
    for request in solver.requests:
        errors = sorted(validator.iter_errors(json.loads(json.dumps(request))), key=str)
        assert not errors, [e.message for e in errors]


@pytest.mark.parametrize("strategy", ["greedy", "optimal"])
def test_kept_contacts_are_never_removed(strategy):
    """keep_contacts (feet that stay put): no child drops them, so a plan that would go
    through a posture without one of them takes another route (or finds none)."""
    contacts = {"L": ("left_sole", "floor_a"), "R": ("right_sole", "floor_b"),
                "C1": ("left_hand", "box_top"), "C2": ("right_hand", "box_side")}
    assert [a.contact_id for a in adjacent_postures(P(["L", "R", "C1"]), contacts, 1,
                                                    keep=P(["L", "R"]))] == ["C2", "C1"]
    # the cheap route lifts a foot; with both feet kept the search goes round it
    table = {("C1", "L", "R"): (3.0, 0.0), ("C1", "R"): (1.0, 0.0), ("C1", "C2", "R"): (0.5, 0.0),
             ("C2", "R"): (0.0, 0.0), ("C2", "L", "R"): (0.1, 0.0), ("C1", "C2", "L", "R"): (2.0, 0.0)}
    free = make_problem(contacts, ["L", "R", "C1"], ["C2", "L", "R"], strategy)
    out, _, _ = run_plan(free, table)
    assert out["status"] == "goal_reached" and any("L" not in p for p in seq(out))
    kept = make_problem(contacts, ["L", "R", "C1"], ["C2", "L", "R"], strategy,
                        keep_contacts=P(["L", "R"]))
    out, solver, _ = run_plan(kept, table)
    assert out["status"] == "goal_reached"
    assert seq(out) == [("C1", "L", "R"), ("C1", "C2", "L", "R"), ("C2", "L", "R")]
    assert all({"L", "R"} <= set(r["contacts"]) for r in solver.requests)


def test_kept_contacts_must_be_in_the_initial_posture():
    contacts = {"L": ("a", "b"), "C1": ("c", "d")}
    with pytest.raises(ProblemError) as info:
        make_problem(contacts, ["C1"], ["C1"], keep_contacts=P(["L"])).validate()
    assert info.value.field == "keep_contacts.L"
