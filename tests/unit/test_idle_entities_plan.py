"""A chain's plan is the same whether idle platforms are in the NLP or not (issue 18).

config/scenario_families.py's chain(K, waiting="upright"): every arm but the one that holds the
stick starts upright (joints 0, where gravity loads no joint), so an idle arm has no reason to
move. Planned at library level, as bench/bench_scale.py's CHILD does (PostureGenerator,
PlanningService.prepare, contact_planner.core.search.plan, no motions), once with
`solver_options.idle_entities: "fixed"` (idle platforms keep their configuration, no variables)
and once with "variables" (every platform's joints in every NLP). Both plans must reach the goal
with the same contact sequence and cumulative costs within 1 %, every posture re-verified by the
independent verifier (tests/support/verify_posture.py). Derivatives by the Python callbacks
(compiled models off, as in test_active_entities.py): the same numbers in every run, whichever
compiled models the machine's cache holds. About 45 s for K = 2 (both strategies) and as much
for K = 3 (greedy: a chain's search has one child per step, optimal plans the same sequence).

The costs are not within 1 % today (xfail, strict: it fails loudly once they are). Greedy, at
64cd6c0: K = 2 cumulative cost 2273.9 with idle platforms fixed against 2057.0 with them
variables (+10.5 %), K = 3 13738.1 against 14504.3 (-5.3 %, the other way round). No waiting
(upright) arm moves in either mode (test_the_waiting_arms_stay_upright_either_way); the
difference is where Ipopt ends in postures whose NLPs differ by the idle platforms' variables,
and these postures leave it choices the objective barely sees. K = 2: the root {C1} ends at
mirrored locations (y = -0.005 and +0.005, the patch's edges, objective 1224.331 both); in the
{C1, C2} NLP the objective hardly depends on where C2 grasps half b (C1 holds the stick), so
the two NLPs end at different C2 locations (x = -0.19 fixed, +0.21 variables, objectives
1223.185 and 1223.172); the plan keeps that location for {C2}, from which the stick's centre
comes 0.3 m less close to the goal in fixed mode (object-distance term 501 against 374), and
the rest of the plan follows. K = 3: already the root {C1} ends in different local optima (4472
against 4879). The postures whose NLPs are the same in both modes are solved the same from the
same request (test_a_posture_depends_on_the_mode_only_through_its_nlp).
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

from contact_planner.core.metric import Goal, Weights, metric as planner_metric
from contact_planner.core.search import plan
from contact_planner.planning_service import PlanningService
from posture_generator.core import ModelLibrary, PostureGenerator, System
from posture_generator.core.compiled import CompiledModels
from tests.support.verify_posture import assert_posture_valid

CONFIG = Path(__file__).resolve().parents[2] / "config"
sys.path.insert(0, str(CONFIG))
import scenario_families  # noqa: E402

MODEL_DIRS = [str(CONFIG)]
MODES = ("fixed", "variables")
CASES = [pytest.param(2, "greedy", id="K2-greedy"), pytest.param(2, "optimal", id="K2-optimal"),
         pytest.param(3, "greedy", id="K3-greedy")]
pytestmark = pytest.mark.slow


class Logged:
    """The planner's posture solver: one PostureGenerator, every request and result kept."""

    def __init__(self, generator):
        self.generator, self.log = generator, []

    def solve_many(self, requests):
        results = [self.generator.solve(request) for request in requests]
        self.log += list(zip(requests, results))
        return results


@pytest.fixture(scope="module")
def planned():
    """planned(k, strategy) -> {mode: (plan result, Logged solver)}, each plan made once."""
    library = ModelLibrary([CONFIG], [CONFIG / "scenarios"])
    service = PlanningService([CONFIG], [CONFIG / "scenarios"])
    plans = {}

    def get(k, strategy):
        if (k, strategy) not in plans:
            scenario = scenario_families.chain(k, waiting="upright")
            generator = PostureGenerator(System(scenario, library),
                                         compiled=CompiledModels(enabled=False))
            plans[k, strategy] = {}
            for mode in MODES:
                problem = service.prepare(json.dumps({
                    "system": scenario, "strategy": strategy, "motions": False,
                    "solver_options": {"idle_entities": mode}}))
                solver = Logged(generator)
                plans[k, strategy][mode] = (plan(problem, solver), solver)
        return plans[k, strategy]
    return get


def sequence(out):
    return [p["contacts"] for p in out["postures"]]


@pytest.mark.parametrize("k,strategy", CASES)
def test_the_same_contact_sequence_either_way(planned, k, strategy):
    plans = planned(k, strategy)
    for mode in MODES:
        assert plans[mode][0]["status"] == "goal_reached", (mode, plans[mode][0]["message"])
    assert sequence(plans["fixed"][0]) == sequence(plans["variables"][0])
    assert len(sequence(plans["fixed"][0])) == 4 * k - 1


@pytest.mark.parametrize("k,strategy", CASES)
def test_every_posture_of_both_plans_is_verified(planned, k, strategy):
    for mode, (out, _) in planned(k, strategy).items():
        for posture in out["postures"]:
            assert_posture_valid(posture["result"], MODEL_DIRS)


@pytest.mark.xfail(strict=True, reason=(
    "Ipopt ends in different local optima where the NLPs differ by the idle platforms' "
    "variables (K = 2: C2's grasp location in {C1, C2}, which the objective leaves free): "
    "2273.9 fixed vs 2057.0 variables at K = 2, 13738.1 vs 14504.3 at K = 3 (module docstring)"))
@pytest.mark.parametrize("k,strategy", CASES)
def test_the_cumulative_costs_within_1_percent_either_way(planned, k, strategy):
    plans = planned(k, strategy)
    fixed, variables = (plans[mode][0]["postures"][-1]["cumulative_cost"] for mode in MODES)
    assert fixed == pytest.approx(variables, rel=0.01)


@pytest.mark.parametrize("k,strategy", CASES)
def test_the_waiting_arms_stay_upright_either_way(planned, k, strategy):
    """A platform none of whose contacts has been made yet keeps its arms upright (joints 0) in
    every posture of both plans: idle, the whole NLP has no reason to move it."""
    for mode, (out, _) in planned(k, strategy).items():
        touched = set()
        for posture in out["postures"]:
            touched |= {platform_of(k, c) for c in posture["contacts"]}
            for i in range(1, k + 1):
                if f"platform{i}" not in touched:
                    joints = posture["result"]["entities"][f"platform{i}"]["joints"]
                    assert max(map(abs, joints.values())) < 1e-6, (mode, posture["contacts"], i)


def platform_of(k, contact):
    """C(2i-1) and C(2i) are platform i's."""
    return f"platform{(int(contact[1:]) + 1) // 2}"


def test_a_posture_depends_on_the_mode_only_through_its_nlp(planned):
    """K = 2: {C2} is solved with the same variables in both modes (platforms 1 and 2, the
    stick), and each mode's request, solved in the other mode, gives the same posture; {C1, C2},
    whose NLPs differ by platform 2, reaches the same metric in both (C2 grasped elsewhere)."""
    plans = planned(2, "greedy")
    goal = Goal(object="stick", position=tuple(scenario_families.chain(2)["goal"]["position"]))
    weights = Weights(object_distance=100.0, torque=1e-5)
    metrics = []
    for mode in MODES:
        solver = plans[mode][1]
        request, result = solved(solver, ("C2",))
        assert result["solver"]["variables"] == ["platform1", "platform2", "stick"]
        other = json.loads(json.dumps(request))
        other["options"]["idle_entities"] = "variables" if mode == "fixed" else "fixed"
        again = solver.generator.solve(other)
        assert again["solver"]["variables"] == result["solver"]["variables"]
        assert planner_metric(again, weights, goal) == pytest.approx(
            planner_metric(result, weights, goal), rel=1e-6)
        metrics.append(planner_metric(solved(solver, ("C1", "C2"))[1], weights, goal))
    assert metrics[0] == pytest.approx(metrics[1], rel=0.01)


def solved(solver, contacts):
    """The (request, result) of the solver's last solve of that contact set."""
    return [(q, r) for q, r in solver.log if tuple(sorted(q["contacts"])) == contacts][-1]
