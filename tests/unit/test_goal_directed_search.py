"""The search heads for the goal (issue 18): the contact-change cost and its A* heuristic, greedy's
pull towards the final contacts, and final contacts made (or re-made) at their targets.

Fake solvers as in test_search.py; the real scenarios' counterparts are in
tests/e2e/test_large_scenes.py.
"""

from __future__ import annotations

import heapq
import itertools

import pytest

from contact_planner.core import Goal
from contact_planner.core.metric import changes_to_final
from contact_planner.core.postures import adjacent_postures, is_valid_posture
from test_search import (P, FakeSolver, check_events, check_plan_shape, fake_metric,
                         make_problem, run_plan, seq)

STRATEGIES = ("greedy", "optimal")


# ---------------------------------------------------------------------------- A* heuristic
def decoy_graph(n_decoys=5):
    """Root {I}; the goal {I, F} costs 2.25 (x = 1.5) while every {I, D...} costs 0.25 (x = 0.5):
    a uniform-cost search expands every cheap decoy posture before the goal."""
    contacts = {"I": ("arm0", "obj0"), "F": ("armF", "objF")}
    contacts.update({f"D{i}": (f"arm{i}", f"obj{i}") for i in range(1, n_decoys + 1)})
    table = {P(["I"]): (0.0, 0.0), P(["I", "F"]): (1.5, 0.0)}
    decoys = sorted(c for c in contacts if c.startswith("D"))
    for k in range(1, n_decoys + 1):
        for combo in itertools.combinations(decoys, k):
            table[P(["I", *combo])] = (0.5, 0.0)
    return contacts, table


def optimal_costs(contacts, table, init, step):
    """g*(p) over the feasibility graph (Dijkstra, cost metric + step per posture)."""
    dist = {P(init): 0.0}
    heap = [(0.0, tuple(sorted(init)))]
    while heap:
        d, key = heapq.heappop(heap)
        if d > dist[P(key)]:
            continue
        for child, _, _ in adjacent_postures(P(key), contacts, 1):
            if child in table and d + fake_metric(table[child]) + step < dist.get(child, 1e18):
                dist[child] = d + fake_metric(table[child]) + step
                heapq.heappush(heap, (dist[child], tuple(sorted(child))))
    return dist


@pytest.mark.parametrize("step", [0.5, 1.0, 3.0])
def test_optimal_expands_only_postures_whose_cost_plus_heuristic_is_below_the_plan(step):
    contacts, table = decoy_graph()
    final = P(["I", "F"])
    problem = make_problem(contacts, ["I"], final, "optimal", contact_change=step)
    out, solver, events = run_plan(problem, table)
    check_plan_shape(out, problem, solver)
    check_events(events, out, problem)
    assert seq(out) == [("I",), ("F", "I")]
    best = optimal_costs(contacts, table, ["I"], step)
    plan_cost = out["postures"][-1]["cumulative_cost"]
    assert plan_cost == pytest.approx(best[final])
    expanded = [P(e["contacts"]) for e in events if e["kind"] == "node_expanded"]
    for p in expanded:   # A*: f = g* + h <= C* for every expanded posture
        assert best[p] + step * changes_to_final(p, final, "exact") <= plan_cost + 1e-9
    # ... which leaves out cheap decoys that a uniform-cost search expands (g* < C*)
    cheaper = [p for p, g in best.items() if g < plan_cost and p != final]
    assert len(expanded) < len(cheaper)


def test_without_contact_change_the_search_is_uniform_cost():
    contacts, table = decoy_graph()
    problem = make_problem(contacts, ["I"], ["I", "F"], "optimal", contact_change=0.0)
    out, _, events = run_plan(problem, table)
    best = optimal_costs(contacts, table, ["I"], 0.0)
    expanded = [P(e["contacts"]) for e in events if e["kind"] == "node_expanded"]
    # every posture cheaper than the plan is expanded before the goal
    plan_cost = out["postures"][-1]["cumulative_cost"]
    assert set(expanded) >= {p for p, g in best.items() if g < plan_cost}


# ---------------------------------------------------------------------------- greedy's pull
def pads_graph(m=4):
    """One arm holds the object on L; the other may grasp it on R1..Rm (one at a time), the
    final contact is Rm; every posture {L, Ri} costs about the same, {L, Rm} a little more,
    and every {Ri} alone is cheap, so a greedy by metric alone hands over to R1 and wanders."""
    contacts = {"L": ("left", "a")}
    contacts.update({f"R{i}": ("right", f"b{i}") for i in range(1, m + 1)})
    table = {P(["L"]): (2.0, 0.0)}
    for i in range(1, m + 1):
        table[P(["L", f"R{i}"])] = (2.0, 0.01 * i)
        table[P([f"R{i}"])] = (0.1, 0.0)
    return contacts, table


def test_greedy_heads_for_the_final_contact_among_near_equal_children():
    contacts, table = pads_graph()
    pulled = make_problem(contacts, ["L"], ["R4"], "greedy", contact_change=1.0)
    out, solver, events = run_plan(pulled, table)
    check_plan_shape(out, pulled, solver)
    assert out["status"] == "goal_reached"
    assert seq(out) == [("L",), ("L", "R4"), ("R4",)]
    assert out["statistics"]["backtracks"] == 0
    # the same graph by metric alone (the thesis's greedy) takes R1 first: dead ends
    thesis = make_problem(contacts, ["L"], ["R4"], "greedy", contact_change=0.0)
    out0, _, _ = run_plan(thesis, table)
    assert out0["status"] == "goal_reached" and out0["statistics"]["backtracks"] > 0
    assert out0["statistics"]["postures_solved"] > out["statistics"]["postures_solved"]


# ---------------------------------------------------------------------------- final targets
TARGET = {"x": 0.5, "y": 0.0, "theta": 0.0}
ELSEWHERE = {"x": -0.3, "y": 0.01, "theta": 0.2}


class TargetFake(FakeSolver):
    """C1 holds the object where it is; the final posture {C2} brings it to the goal only with
    C2 at TARGET (x = 0: at the goal), anywhere else it stops 1 m short. A free C2 lands at
    TARGET only when the request is {C2} alone (the final posture solved on its own); in a
    hand-over {C1, C2} it lands elsewhere, as the hand-over's own objective would put it."""

    def _solve(self, request):
        result = super()._solve(request)
        fixed = request.get("fixed_locations", {})
        for contact in result["contacts"]:
            if contact["id"] == "C2" and "C2" not in fixed:
                contact["location"] = dict(TARGET if request["contacts"] == ["C2"]
                                           else ELSEWHERE)
        c2 = next((c["location"] for c in result["contacts"] if c["id"] == "C2"), None)
        if request["contacts"] == ["C2"]:
            at_goal = c2 == TARGET
            result["entities"]["stick"]["base"]["position"] = [0.0 if at_goal else 1.0, 0.0, 0.0]
        return result


TARGET_TABLE = {P(["C1"]): (1.0, 0.0), P(["C1", "C2"]): (1.0, 0.0), P(["C2"]): (1.0, 0.0)}
TARGET_CONTACTS = {"C1": ("left", "a"), "C2": ("right", "b")}


def target_problem(strategy, **kw):
    return make_problem(TARGET_CONTACTS, kw.pop("init", ["C1"]), ["C2"], strategy,
                        goal=Goal(object="stick", position=(0.0, 0.0, 0.0), tolerance=0.15),
                        contact_change=1.0, final_match="superset", **kw)


def run_targets(problem):
    solver = TargetFake(TARGET_TABLE)
    events = []
    from contact_planner.core import plan
    out = plan(problem, solver, events.append)
    check_plan_shape(out, problem, solver)
    check_events(events, out, problem)
    return out, solver, events


@pytest.mark.parametrize("strategy", STRATEGIES)
def test_without_targets_a_final_contact_made_in_the_hand_over_misses_the_goal(strategy):
    out, _, _ = run_targets(target_problem(strategy, place_final_contacts=False))
    assert out["status"] == "no_plan"


@pytest.mark.parametrize("strategy", STRATEGIES)
def test_a_final_contact_is_made_at_its_target(strategy):
    out, solver, events = run_targets(target_problem(strategy))
    assert out["status"] == "goal_reached"
    assert seq(out) == [("C1",), ("C1", "C2"), ("C2",)]
    (targets,) = [e for e in events if e["kind"] == "final_targets"]
    assert targets["reaches_goal"] and targets["targets"] == {"C2": TARGET}
    assert out["statistics"]["target_solves"] == 1
    hand_over = out["postures"][1]["result"]
    assert next(c["location"] for c in hand_over["contacts"] if c["id"] == "C2") == TARGET
    # the thesis's search first (C2 free: no plan), then the second one, where the transfer is
    # offered free and at the target (fixed)
    asked = [r for r in solver.requests if r["contacts"] == ["C1", "C2"]]
    assert [r.get("fixed_locations", {}).get("C2") for r in asked] == [None, None, TARGET]
    kinds = [e["kind"] for e in events]
    assert "no_plan" not in kinds
    assert kinds.index("final_targets") > [i for i, e in enumerate(events)
                                           if e["kind"] == "child_solved"][2]


def test_a_plan_the_free_children_reach_pays_nothing_for_targets():
    table = dict(TARGET_TABLE)
    out, solver, events = run_targets(make_problem(
        TARGET_CONTACTS, ["C1"], ["C1", "C2"], "greedy", contact_change=1.0,
        goal=Goal(object="stick", position=(1.0, 0.0, 0.0), tolerance=0.15)))
    assert out["status"] == "goal_reached" and out["statistics"]["target_solves"] == 0
    assert all(e["kind"] != "final_targets" for e in events)
    assert len(solver.requests) == 2


@pytest.mark.parametrize("strategy", STRATEGIES)
def test_a_misplaced_final_contact_is_re_grasped_while_the_other_contact_holds(strategy):
    """The initial posture holds C2 elsewhere: release it (C1 holds the object), make it again
    at its target, then let C1 go: {C1, C2} -> {C1} -> {C1, C2 at target} -> {C2}."""
    problem = target_problem(strategy, init=["C1", "C2"],
                             initial_locations={"C2": ELSEWHERE})
    out, _, _ = run_targets(problem)
    assert out["status"] == "goal_reached"
    assert seq(out) == [("C1", "C2"), ("C1",), ("C1", "C2"), ("C2",)]
    locations = [next((c["location"] for c in p["result"]["contacts"] if c["id"] == "C2"), None)
                 for p in out["postures"]]
    assert locations == [ELSEWHERE, None, TARGET, TARGET]
    for prev, cur in zip(out["postures"], out["postures"][1:]):
        assert is_valid_posture(P(cur["contacts"]), TARGET_CONTACTS)
