"""An NLP of the posture's own size (issue 18, core/active.py): robots and free bodies that no
contact of the posture touches keep their configuration and contribute no variables, and
collision pairs that the link lengths keep apart are dropped when the scenario is loaded.

The chains of config/scenario_families.py, their waiting arms upright (joints 0, where gravity
loads no joint: an idle arm has no reason to move, so the two formulations have the same
optimum). Every solved posture is re-verified independently (tests/support/verify_posture.py).
Derivatives by the Python callbacks (compiled models off): the same numbers in every run,
whichever compiled models the machine's cache holds.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import coal
import numpy as np
import pinocchio as pin
import pytest

from contact_planner.core.metric import Goal, Weights, metric as planner_metric
from contact_planner.core.search import plan
from contact_planner.planning_service import PlanningService
from posture_generator.core import ModelLibrary, PostureGenerator, System
from posture_generator.core import system as system_module
from posture_generator.core.compiled import CompiledModels
from posture_generator.core.limits import Limits, scan_scenario
from tests.support.verify_posture import assert_posture_valid

CONFIG = Path(__file__).resolve().parents[2] / "config"
sys.path.insert(0, str(CONFIG))
import scenario_families  # noqa: E402

MODEL_DIRS = [str(CONFIG)]
PLATFORMS = ("platform1", "platform2", "platform3")


@pytest.fixture(scope="module")
def library():
    return ModelLibrary([CONFIG], [CONFIG / "scenarios"])


def generator_of(library, scenario):
    return PostureGenerator(System(scenario, library), compiled=CompiledModels(enabled=False))


def solve(generator, scenario, contacts, mode, **request):
    return generator.solve({"system": scenario, "contacts": contacts,
                            "options": {"idle_entities": mode}, **request})


def test_idle_platforms_keep_their_configuration_and_add_no_variables(library):
    """{C1} of a 3-platform chain: only platform 1 and the stick are variables; platforms 2 and
    3 are reported where the guess put them, with their gravity torques (the verifier recomputes
    the torques from the reported configuration)."""
    scenario = scenario_families.chain(3, waiting="upright")
    generator = generator_of(library, scenario)
    fixed = solve(generator, scenario, ["C1"], "fixed")
    whole = solve(generator, scenario, ["C1"], "variables")
    for result in (fixed, whole):
        assert result["status"] == "solved", result["message"]
        assert_posture_valid(result, MODEL_DIRS)
        assert list(result["entities"]) == list(scenario["entities"])
    assert fixed["solver"]["variables"] == ["platform1", "stick"]
    assert whole["solver"]["variables"] == [*PLATFORMS, "stick"]
    # 14 joints per idle platform fewer; pairs of the idle platforms with each other dropped
    assert whole["solver"]["nlp_variables"] - fixed["solver"]["nlp_variables"] == 28
    assert fixed["solver"]["collision_pairs_checked"] < whole["solver"]["collision_pairs_checked"]
    for name in PLATFORMS[1:]:
        assert all(v == 0.0 for v in fixed["entities"][name]["joints"].values())
        assert fixed["entities"][name]["base"] == whole["entities"][name]["base"]


def test_the_small_nlps_optimum_is_one_of_the_whole_nlp(library):
    """Solved again with every platform a variable, from the fixed-mode posture (its
    configuration the guess, its contact locations fixed): the whole NLP stays there (same
    planner metric within 1 %, the idle arms within 1 mrad): removing the idle platforms
    removed nothing the optimum depends on."""
    scenario = scenario_families.chain(3, waiting="upright")
    generator = generator_of(library, scenario)
    # {C6}: platform 1's left arm upright too (from the scenario's ready pose, loaded, the whole
    # NLP would move it to lower its gravity torques)
    upright = {"platform1": {"joints": {"left_a2": 0.0, "left_a4": 0.0, "left_a6": 0.0}}}
    for contacts, guess in ((["C1"], {}), (["C1", "C2"], {}), (["C6"], upright)):
        fixed = solve(generator, scenario, contacts, "fixed", initial_guess=guess)
        assert fixed["status"] == "solved", fixed["message"]
        whole = whole_from(generator, fixed)
        assert whole["status"] == "solved", whole["message"]
        assert_posture_valid(whole, MODEL_DIRS)
        assert metric(whole) == pytest.approx(metric(fixed), rel=0.01, abs=1e-3), contacts
        for name in PLATFORMS:
            if name not in fixed["solver"]["variables"]:
                before, after = (r["entities"][name]["joints"] for r in (fixed, whole))
                assert max(abs(after[j] - before[j]) for j in before) < 1e-3, (contacts, name)


def whole_from(generator, result):
    """`result`'s posture solved again with every entity a variable, starting there."""
    guess = {name: {"joints": e["joints"], "base": e["base"]}
             for name, e in result["entities"].items() if e["kind"] != "environment"}
    locations = {c["id"]: c["location"] for c in result["contacts"]}
    return generator.solve({"system": generator.system.scenario, "contacts": result["contact_ids"],
                            "initial_guess": guess, "fixed_locations": locations,
                            "options": {"idle_entities": "variables"}})


def test_the_result_is_translated_back_to_the_scene(library):
    """{C6}: the last platform (at y = -6.4) solves in a sub-system translated to the origin; its
    result stands where the scene puts it (the verifier recomputes the contact points from the
    reported base poses) and the stick meets the goal there."""
    scenario = scenario_families.chain(3, waiting="upright")
    scenario["initial_posture"] = ["C6"]
    generator = generator_of(library, scenario)
    result = solve(generator, scenario, ["C6"], "fixed")
    assert result["status"] == "solved", result["message"]
    assert result["solver"]["variables"] == ["platform3", "stick"]
    assert_posture_valid(result, MODEL_DIRS)
    assert result["entities"]["platform3"]["base"]["position"] == [0.0, -6.4, 0.0]
    stick = np.array(result["entities"]["stick"]["base"]["position"])
    assert np.linalg.norm(stick - scenario["goal"]["position"]) < scenario["goal"]["tolerance"]


def test_collision_pairs_out_of_reach_are_dropped_at_load_and_never_come_near(library,
                                                                              monkeypatch):
    """Every pair the reach bounds drop stays PRUNE_DISTANCE apart at random configurations, and
    the pairs kept grow linearly with the number of platforms (all pairs: quadratically)."""
    scenario = scenario_families.chain(3)
    system = System(scenario, library)
    kept = {pair for pair in system.collision_pairs([])}
    prune = system_module.PRUNE_DISTANCE
    monkeypatch.setattr(system_module, "PRUNE_DISTANCE", float("inf"))
    every = {pair for pair in System(scenario, library).collision_pairs([])}
    dropped = sorted(every - kept)
    assert kept < every and len(dropped) > len(kept)
    model, geometry = system.model, system.geometries
    rng = np.random.default_rng(0)
    low, high = model.lowerPositionLimit, model.upperPositionLimit
    # the arms' joints (the stick's free flyer stays put: no pair of it is ever dropped)
    bounded = [model.joints[j].idx_q for j in range(1, model.njoints) if model.joints[j].nq == 1]
    request, result = coal.DistanceRequest(), coal.DistanceResult()
    data = model.createData()
    for _ in range(20):
        q = system.q_default.copy()
        q[bounded] = rng.uniform(low[bounded], high[bounded])
        pin.forwardKinematics(model, data, q)
        placements = [data.oMi[g.joint_id] * g.placement for g in geometry]
        for i, k in dropped[::7]:
            result.clear()
            distance = coal.distance(
                geometry[i].shape, coal.Transform3s(placements[i].rotation, placements[i].translation),
                geometry[k].shape, coal.Transform3s(placements[k].rotation, placements[k].translation),
                request, result)
            assert distance >= prune, (geometry[i], geometry[k])
    monkeypatch.undo()
    counts = [len(System(scenario_families.chain(k), library).collision_pairs([]))
              for k in (2, 4, 8)]
    assert counts[2] - counts[1] <= 2.2 * (counts[1] - counts[0])   # linear, not quadratic


def test_the_size_cap_counts_only_pairs_within_reach(library):
    """The services' static count (limits.py, from the URDFs alone) stays an upper bound of the
    pairs System keeps, grows linearly with the chain, and lets K = 8 under the default cap."""
    counts = []
    for k in range(1, 9):
        scenario = scenario_families.chain(k)
        shape = scan_scenario(scenario, library, Limits())   # PROBLEM_TOO_LARGE would raise
        counts.append(shape.collision_pairs())
        assert counts[-1] >= len(System(scenario, library).collision_pairs([]))
    # each platform adds its own pairs and those with its neighbours (and with the floor while
    # the row is still over it): about the same number, not more the longer the row
    steps = np.diff(counts)
    assert steps.max() <= 1.1 * steps.min()
    assert counts[-1] <= Limits().max_collision_pairs


def test_a_motion_start_keeps_the_robot_that_leaves_a_contact_in_the_nlp(library):
    """Posture {C3} reached from {C2, C3}: platform 1 breaks C2 and moves away from the stick,
    so it stays a variable although no contact of {C3} touches it."""
    scenario = scenario_families.chain(3, waiting="upright")
    generator = generator_of(library, scenario)
    alone = generator._active.of([generator.system.contacts["C5"]],
                                 generator.system.q_default, 0.01)[0]
    leaving = generator._active.of([generator.system.contacts["C5"]],
                                   generator.system.q_default, 0.01, {"platform1"})[0]
    assert "platform1" not in alone and "platform1" in leaving


def test_an_unknown_idle_mode_is_refused(library):
    scenario = scenario_families.chain(1)
    generator = generator_of(library, scenario)
    with pytest.raises(Exception) as info:
        solve(generator, scenario, ["C1"], "frozen")
    assert "idle_entities" in str(info.value.args)


class InProcess:
    """The planner's posture solver: this process's PostureGenerator per scenario (what
    bench/bench_plan_ab.py does), every request and result kept."""

    def __init__(self, library):
        self.library, self.generators, self.log = library, {}, []

    def solve_many(self, requests):
        results = []
        for request in requests:
            scenario = request["system"]
            if scenario["name"] not in self.generators:
                self.generators[scenario["name"]] = generator_of(self.library, scenario)
            results.append(self.generators[scenario["name"]].solve(request))
        self.log += list(zip(requests, results))
        return results


def plan_chain(library, scenario, mode):
    service = PlanningService([CONFIG], [CONFIG / "scenarios"])
    problem = service.prepare(json.dumps({"system": scenario, "strategy": "greedy",
                                          "motions": False,
                                          "solver_options": {"idle_entities": mode}}))
    solver = InProcess(library)
    return plan(problem, solver), solver


@pytest.fixture(scope="module")
def chain_plans(library):
    scenario = scenario_families.chain(2, waiting="upright")
    return scenario, {mode: plan_chain(library, scenario, mode) for mode in ("fixed", "variables")}


def test_a_chain_plan_has_the_same_contact_sequence_either_way(chain_plans):
    scenario, plans = chain_plans
    sequences = {mode: [p["contacts"] for p in out["postures"]]
                 for mode, (out, _) in plans.items()}
    assert plans["fixed"][0]["status"] == plans["variables"][0]["status"] == "goal_reached"
    assert sequences["fixed"] == sequences["variables"]
    assert len(sequences["fixed"]) == 4 * 2 - 1
    for out, _ in plans.values():
        for posture in out["postures"]:
            assert_posture_valid(posture["result"], MODEL_DIRS)


def test_each_planned_posture_with_an_idle_platform_is_an_optimum_of_the_whole_nlp(chain_plans):
    """The fixed-mode plan's postures that left a platform out of the NLP ({C1}, {C1, C2},
    {C4}), solved again with every platform a variable from where the plan has them: the same
    planner metric within 1 %, from a smaller NLP. (The other postures were solved in the
    whole System in both modes: the same NLP.)"""
    scenario, plans = chain_plans
    out, solver = plans["fixed"]
    generator = next(iter(solver.generators.values()))
    reduced = [p["result"] for p in out["postures"] if len(p["result"]["solver"]["variables"]) < 3]
    assert [r["contact_ids"] for r in reduced] == [["C1"], ["C1", "C2"], ["C4"]]
    for result in reduced:
        whole = whole_from(generator, result)
        assert whole["status"] == "solved", whole["message"]
        assert metric(whole) == pytest.approx(metric(result), rel=0.01, abs=1e-3)
        assert result["solver"]["nlp_variables"] + 14 == whole["solver"]["nlp_variables"]
        assert (result["solver"]["collision_pairs_checked"]
                < whole["solver"]["collision_pairs_checked"])


def metric(result):
    """The planner's metric with the chain's weights and goal."""
    goal = result["goal"]
    return planner_metric(result, Weights(object_distance=100.0, torque=1e-5),
                          Goal(object=goal["object"], position=tuple(goal["position"])))


def _without_time(result):
    result = json.loads(json.dumps(result))
    del result["solver"]["time_s"]
    return result


def test_a_sub_systems_obstacles_are_placed_once_not_at_every_point(library):
    """The idle platforms' items are obstacles of the sub-system: Kinematics places the
    sub-system's own items at each point and appends the obstacles' placements, which are what
    pinocchio places them at with every item (bit for bit)."""
    from posture_generator.core.active import IdleEntities, Placements, SubSystem
    from posture_generator.core.kinematics import Kinematics
    whole = System(scenario_families.chain(4), library)
    sub = SubSystem(whole, {"platform1", "platform2", "stick"})
    placements = Placements(whole)
    IdleEntities(whole).place(placements, ["platform3", "platform4"], whole.q_default)
    sub.place_obstacles(placements)
    system = sub.system
    own_model, _ = system.kinematic_geometry
    assert system.obstacles and own_model.ngeoms == len(system.geometries) - len(system.obstacles)
    q = pin.randomConfiguration(system.model)
    kin = Kinematics(system, q, np.zeros(system.model.nv))
    pin.forwardKinematics(system.model, system.data, kin.q)
    pin.updateGeometryPlacements(system.model, system.data, system.geometry_model,
                                 system.geometry_data)
    assert len(kin.geometry_placements) == len(system.geometries)
    for ours, pinocchio_s in zip(kin.geometry_placements, system.geometry_data.oMg):
        assert ours.homogeneous.tobytes() == pinocchio_s.homogeneous.tobytes()
    # no pair of two obstacles is ever checked (neither moves)
    obstacles = set(system.obstacles)
    assert not [p for p in system.collision_pairs([]) if set(p) <= obstacles]


def test_idle_entities_are_computed_once_per_configuration(library):
    """A solve's idle platforms (their placements, gravity torques, pairs with each other and
    the world) are computed the first time they stand where they stand: the same request
    again evaluates no pair of theirs and builds no new state, with the same result, and the
    result is that of a generator that computes everything afresh."""
    scenario = scenario_families.chain(4)
    generator = generator_of(library, scenario)
    first = _without_time(solve(generator, scenario, ["C1"], "fixed"))
    assert first["status"] == "solved", first["message"]
    assert first["solver"]["variables"] == ["platform1", "stick"]
    states = dict(generator._idle._states)
    # the idle platforms, and the floor that the result reports from its own System too
    assert {name for name, _ in states} == {"platform2", "platform3", "platform4", "floor"}
    evaluated = []
    distances = generator._active._distances
    original = distances.closer_than
    distances.closer_than = lambda kin, pairs, threshold: (evaluated.append(len(pairs)),
                                                           original(kin, pairs, threshold))[1]
    again = _without_time(solve(generator, scenario, ["C1"], "fixed"))
    assert evaluated == []
    assert generator._idle._states == states
    assert again == first
    assert _without_time(solve(generator_of(library, scenario), scenario, ["C1"], "fixed")) == first
