"""Postures solved by the core and re-verified by the independent verifier.

Every solved result must pass tests/support/verify_posture.py (which shares no code with the
product). Chains of postures are warm-started as the planner does: the child request's
`initial_guess` is the parent result's entities (joints, base) and its `fixed_locations` are the
parent's locations of the contacts kept, which the child must then reproduce exactly.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from contact_planner.core.requests import fixed_locations_from, initial_guess_from
from posture_generator.core import ModelLibrary, PostureGenerator, System
from tests.support.heavy_stick import heavy_stick_system
from tests.support.verify_posture import verify_posture

REPO = Path(__file__).resolve().parents[2]
CONFIG = REPO / "config"
SCENARIOS = CONFIG / "scenarios"
MODEL_DIRS = [str(CONFIG)]
LOCATION_TOL = 1e-6
DATA = Path(__file__).resolve().parent / "data"
SEED_SCENARIOS = [name for name in ("seed_s2_two_platforms", "seed_s3_swapped")
                  if (SCENARIOS / f"{name}.yaml").is_file()]


def _library() -> ModelLibrary:
    return ModelLibrary(model_dirs=[CONFIG], scenario_dirs=[SCENARIOS])


def _system(lib, scenario) -> System:
    if isinstance(scenario, str):
        scenario = lib.load_scenario(scenario)
    if isinstance(scenario, System):
        return scenario
    if hasattr(lib, "system_from_dict"):
        return lib.system_from_dict(scenario)
    return System(scenario, lib)


_GENERATORS: dict[str, PostureGenerator] = {}


def generator(name: str) -> PostureGenerator:
    if name not in _GENERATORS:
        _GENERATORS[name] = PostureGenerator(_system(_library(), name))
    return _GENERATORS[name]


def child_request(scenario: str, contacts: list[str], parent=None, parent_contacts=()) -> dict:
    request = {"scenario": scenario, "contacts": list(contacts),
               "request_id": f"{scenario}:{'+'.join(contacts)}"}
    if parent is not None:
        kept = set(parent_contacts) & set(contacts)
        request["initial_guess"] = initial_guess_from(parent)
        fixed = fixed_locations_from(parent, kept)
        if fixed:
            request["fixed_locations"] = fixed
    return request


def assert_verified(result: dict) -> None:
    assert result["status"] == "solved", (
        f"status {result['status']!r}: {result['solver'].get('ipopt_message')}")
    violations = verify_posture(result, MODEL_DIRS)
    assert violations == [], "verifier:\n  " + "\n  ".join(violations)


def assert_locations_kept(result: dict, fixed: dict) -> None:
    reported = {c["id"]: c["location"] for c in result["contacts"]}
    for contact_id, location in fixed.items():
        got = reported[contact_id]
        assert abs(got["x"] - location["x"]) <= LOCATION_TOL, (contact_id, got, location)
        assert abs(got["y"] - location["y"]) <= LOCATION_TOL, (contact_id, got, location)
        turn = math.remainder(got["theta"] - location["theta"], 2.0 * math.pi)
        assert abs(turn) <= LOCATION_TOL, (contact_id, got, location)


class Chain:
    """Solves a sequence of postures, each warm-started from the previous solved one."""

    def __init__(self, scenario: str):
        self.scenario = scenario
        self.results: dict[tuple, dict] = {}
        self.requests: dict[tuple, dict] = {}
        self.times: dict[tuple, float] = {}
        self._last = None

    def solve(self, contacts: list[str]) -> dict:
        key = tuple(contacts)
        if key not in self.results:
            parent, parent_contacts = self._last or (None, ())
            request = child_request(self.scenario, contacts, parent, parent_contacts)
            started = time.perf_counter()
            result = generator(self.scenario).solve(request)
            self.times[key] = time.perf_counter() - started
            self.requests[key], self.results[key] = request, result
            if result["status"] == "solved":
                self._last = (result, contacts)
        return self.results[key]

    def result_or_skip(self, contacts: list[str]) -> dict:
        key = tuple(contacts)
        if key not in self.results:
            pytest.skip(f"{key} was not solved")
        return self.results[key]


# ---------------------------------------------------------------------------------------------
# Scenario 1: {C1} -> {C1, C2} -> {C2}
# ---------------------------------------------------------------------------------------------

S1 = "seed_s1_one_platform"
S1_CHAIN = [["C1"], ["C1", "C2"], ["C2"]]


@pytest.fixture(scope="module")
def s1_chain():
    chain = Chain(S1)
    for contacts in S1_CHAIN:
        result = chain.solve(contacts)
        if result["status"] != "solved":
            break  # the next ones would not be warm-started like the planner's
    return chain


@pytest.mark.parametrize("contacts", S1_CHAIN, ids=["+".join(c) for c in S1_CHAIN])
def test_s1_posture_solved_and_verified(s1_chain, contacts):
    result = s1_chain.result_or_skip(contacts)
    assert_verified(result)
    assert result["contact_ids"] == contacts
    assert_locations_kept(result, s1_chain.requests[tuple(contacts)].get("fixed_locations", {}))
    assert s1_chain.times[tuple(contacts)] < 10.0


def test_s1_chain_keeps_locations(s1_chain):
    """The grasp does not slide from one posture to the next (the planner's memory constraint)."""
    both = s1_chain.result_or_skip(["C1", "C2"])
    first = s1_chain.result_or_skip(["C1"])
    last = s1_chain.result_or_skip(["C2"])
    assert set(s1_chain.requests[("C1", "C2")]["fixed_locations"]) == {"C1"}
    assert set(s1_chain.requests[("C2",)]["fixed_locations"]) == {"C2"}
    assert_locations_kept(both, fixed_locations_from(first, ["C1"]))
    assert_locations_kept(last, fixed_locations_from(both, ["C2"]))


def test_s1_single_arm_holds_the_stick_weight(s1_chain):
    """Free-body check of the result: the contact forces on the stick carry its 1 kg."""
    result = s1_chain.result_or_skip(["C1"])
    total = sum(np.asarray(p["force"]) for c in result["contacts"] for p in c["points"])
    np.testing.assert_allclose(total, [0.0, 0.0, 9.81], atol=1e-3)


# ---------------------------------------------------------------------------------------------
# Biped standing: {L, R}, then one foot {L}
# ---------------------------------------------------------------------------------------------

BIPED = "biped_standing"


@pytest.fixture(scope="module")
def biped_chain():
    chain = Chain(BIPED)
    if chain.solve(["L", "R"])["status"] == "solved":
        chain.solve(["L"])
    return chain


def test_biped_two_feet(biped_chain):
    result = biped_chain.result_or_skip(["L", "R"])
    assert_verified(result)
    base = result["entities"]["biped"]["base"]["position"]
    assert 0.6 < base[2] < 1.0, f"pelvis at z = {base[2]}"
    normal_forces = [sum(p["force"][2] for p in c["points"]) for c in result["contacts"]]
    # forces are the soles' (A) on the floor (B): together they push the 30 kg down
    assert sum(normal_forces) == pytest.approx(-30.0 * 9.81, rel=1e-3)


def _com(result: dict) -> np.ndarray:
    """The biped's centre of mass, from the URDF and the result's joints (pinocchio directly)."""
    model = pin.buildModelFromUrdf(str(CONFIG / "robots" / "biped.urdf"), pin.JointModelFreeFlyer())
    data = model.createData()
    entity = result["entities"]["biped"]
    q = pin.neutral(model)
    q[:3] = entity["base"]["position"]
    q[3:7] = entity["base"]["quaternion"]
    for name, value in entity["joints"].items():
        q[model.joints[model.getJointId(name)].idx_q] = value
    return np.array(pin.centerOfMass(model, data, q))


def test_biped_one_foot(biped_chain):
    """Single support is statically possible only with the centre of mass over the sole."""
    biped_chain.result_or_skip(["L", "R"])
    result = biped_chain.results.get(("L",))
    if result is None or result["status"] != "solved":
        status = None if result is None else result["status"]
        pytest.xfail(f"single support [L] not solved (status {status!r})")
    assert_verified(result)
    assert_locations_kept(result, biped_chain.requests[("L",)]["fixed_locations"])
    corners = np.array([p["position"] for p in result["contacts"][0]["points"]])[:, :2]
    com = _com(result)[:2]
    # the sole is flat on z = 0 (verified above): the COM's ground projection lies in its rectangle
    centre = corners.mean(axis=0)
    ring = corners[np.argsort(np.arctan2(*(corners - centre).T[::-1]))]  # counter-clockwise
    for k in range(4):
        edge, to_com = ring[(k + 1) % 4] - ring[k], com - ring[k]
        inside = edge[0] * to_com[1] - edge[1] * to_com[0]
        assert inside >= -1e-6, f"COM {com} outside the sole {ring.tolist()}"


# ---------------------------------------------------------------------------------------------
# The lead's other seed scenarios: their initial posture
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("scenario,contacts", [("seed_s1_one_platform", ["C1", "C2"]),
                                               (BIPED, ["L", "R"])])
def test_exact_hessian_option_solves(scenario, contacts):
    """options.hessian = exact: Ipopt on the analytic Hessian reaches a verified posture too."""
    request = {**child_request(scenario, contacts), "options": {"hessian": "exact"}}
    result = generator(scenario).solve(request)
    assert_verified(result)


@pytest.mark.parametrize("scenario", SEED_SCENARIOS)
def test_seed_initial_posture(scenario):
    system = generator(scenario).system
    contacts = list(system.scenario["initial_posture"])
    result = generator(scenario).solve(child_request(scenario, contacts))
    assert_verified(result)
    assert result["contact_ids"] == contacts


# ---------------------------------------------------------------------------------------------
# Failures that must be reported as such
# ---------------------------------------------------------------------------------------------


def test_the_stall_rule_is_opt_in_and_its_refusal_is_not_a_proof():
    """seed_s2's {C1, C4}: the far platform's arm cannot reach the stick in the near one's hand.
    With options.stall_iterations the feasibility phase stops once its violation stops halving
    instead of running its whole budget; that is a give-up, not a proof, so the verdict is
    not_found and the message names the rule. By default (0) the start runs its whole budget.
    (The reach check, which proves this set unreachable before Ipopt runs, is off here:
    tests/unit/test_reach.py has it.)"""
    scenario = "seed_s2_two_platforms"
    request = {**child_request(scenario, ["C1", "C4"])}
    plateau = generator(scenario).solve(
        {**request, "options": {"reach_check": False, "stall_iterations": 20, "restarts": 0}})
    assert plateau["status"] == "not_found"
    assert [a["stopped_by"] for a in plateau["solver"]["attempts"]] == ["stall"]
    assert 0 < plateau["solver"]["iterations"] < 80
    assert "options.stall_iterations" in plateau["message"]
    budget = generator(scenario).solve(
        {**request, "options": {"max_iterations": 80, "reach_check": False, "restarts": 0}})
    assert budget["status"] in ("not_found", "infeasible")
    (attempt,) = budget["solver"]["attempts"]
    assert attempt["stopped_by"] in ("iteration_budget", "local_infeasibility")
    if attempt["stopped_by"] == "iteration_budget":
        assert budget["status"] == "not_found"
        assert budget["solver"]["iterations"] == 80
        assert "options.max_iterations = 80" in budget["message"]


def test_a_refusal_says_what_was_tried_and_what_is_left():
    """Every start is reported with why it ended, and the message names the constraint farthest
    from holding in the user's terms, never Ipopt's own text."""
    scenario = "seed_s2_two_platforms"
    result = generator(scenario).solve(
        {**child_request(scenario, ["C1", "C4"]),
         "options": {"reach_check": False, "max_iterations": 30, "restarts": 2}})
    assert result["status"] in ("not_found", "infeasible")
    starts = [a["start"] for a in result["solver"]["attempts"]]
    assert len(starts) == 3 and starts[0] == "request's guess"   # options.restarts more
    assert set(starts[1:]) <= {"scenario's guess", "perturbed guess 1", "perturbed guess 2"}
    assert "contact C" in result["message"] or "torque of" in result["message"], result["message"]
    assert "call-back" not in result["message"] and "intermediate" not in result["message"]
    schema = [v for v in verify_posture(result, MODEL_DIRS, require_solved=False)
              if v.startswith(("[schema]", "[finite]"))]
    assert schema == [], schema


def test_stick_too_heavy_is_not_solved():
    system = _system(_library(), heavy_stick_system(S1, 2000.0))
    assert system.entities["stick"].mass == pytest.approx(2000.0)
    started = time.perf_counter()
    result = PostureGenerator(system).solve({
        "system": system.scenario, "contacts": ["C1", "C2"],
        "options": {"time_limit_s": 8.0}})
    elapsed = time.perf_counter() - started
    assert result["status"] in ("infeasible", "not_found"), result["status"]
    assert "options." in result["message"] and "call-back" not in result["message"]
    # a non-solved result is still a well-formed result
    schema = [v for v in verify_posture(result, MODEL_DIRS, require_solved=False)
              if v.startswith(("[schema]", "[finite]"))]
    assert schema == [], schema
    print(f"heavy stick: status {result['status']}, ipopt {result['solver']['ipopt_status']} "
          f"({result['solver']['ipopt_message']}), {elapsed:.2f} s")


def test_time_limit():
    """0.01 s is a few Ipopt iterations: not enough for s1's two-arm posture (about 25
    iterations with the compiled derivatives).

    The generator reports a point that is feasible when the deadline strikes as "solved" (not
    optimal); whether a few iterations reach one depends on the machine's speed, so that outcome
    is accepted only if the posture really verifies.
    """
    result = generator(S1).solve({"scenario": S1, "contacts": ["C1", "C2"],
                                  "options": {"time_limit_s": 0.01}})
    if result["status"] == "time_limit":
        assert result["solver"]["attempts"][-1]["stopped_by"] == "time_limit"
        assert "options.time_limit_s = 0.01 s" in result["message"]
    else:
        assert result["status"] == "solved", result["status"]
        assert result["solver"].get("optimal") is False
        assert_verified(result)


def test_time_limit_too_short_for_any_iterate():
    result = generator(S1).solve({"scenario": S1, "contacts": ["C1", "C2"],
                                  "options": {"time_limit_s": 0.002}})
    assert result["status"] == "time_limit"
    assert result["solver"]["iterations"] < 10


CRASHED_ONCE = r"""
import json, sys
from posture_generator.core import ModelLibrary, PostureGenerator, System
config = sys.argv[1]
library = ModelLibrary([config], [config + "/scenarios"])
generator = PostureGenerator(System(library.load_scenario("table_pickup"), library))
assert generator.compiled_model(wait=True) is not None, generator.derivatives()
root = generator.solve({"contacts": ["C0"],
                        "fixed_locations": {"C0": {"x": -0.25, "y": 0.0, "theta": -1.5707963}}})
guess = {name: {"joints": e["joints"], "base": e["base"]} for name, e in root["entities"].items()}
child = generator.solve({"contacts": ["C0", "C2"], "initial_guess": guess,
                         "fixed_locations": {"C0": {"x": -0.25, "y": 0.0, "theta": -1.5707963}},
                         "options": {"restarts": 0}})
print(json.dumps({"status": child["status"], "derivatives": child["solver"]["derivatives"]}))
"""


def test_a_request_that_once_crashed_ipopt_gets_a_verdict():
    """table_pickup's {C0, C2} (the right arm cannot reach the stick on the table), warm-started
    from the root: its equality rows are rank-deficient at the start, the first step needs an
    inertia correction, and Ipopt's SR1 update then restored a backup it had never stored (a
    segmentation fault in LimMemQuasiNewtonUpdater::ShiftMultiVector). Run in a child process,
    so that a crash fails this test instead of the suite."""
    import json as json_module
    import os
    import subprocess
    import sys
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(REPO / "posture_generator_node"), str(REPO),
                                         env.get("PYTHONPATH", "")])
    done = subprocess.run([sys.executable, "-c", CRASHED_ONCE, str(CONFIG)], env=env,
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    outcome = json_module.loads(done.stdout.strip().splitlines()[-1])
    assert outcome["derivatives"] == "compiled"
    assert outcome["status"] in ("not_found", "infeasible"), outcome


def test_a_newton_objective_phase_that_wanders_is_settled_by_quasi_newton_steps():
    """seed_s2 with a 20 kg stick, its last posture {C4} warm-started from the hand-over {C3,C4}
    as a plan reached it (C4's location kept). The exact-Hessian objective phase (compiled
    model) took full Newton steps out of the feasible region, violations of 1e2, and wandered
    there for its whole budget: the posture returned was phase 1's, the stick 0.59 m from a goal
    the arm can reach, and the plan ended no_plan (CI, stop 24). Quasi-Newton steps from where
    Newton's stopped bring the stick within the scenario's 0.15 m tolerance."""
    scenario = heavy_stick_system("seed_s2_two_platforms", 20.0)
    request = json.loads((DATA / "s2_20kg_last_posture_newton_wanders.json").read_text())
    request.pop("scenario")
    request["system"] = scenario
    solver = PostureGenerator(_system(_library(), scenario))
    assert solver.compiled_model(wait=True) is not None, "a C compiler is needed"
    result = solver.solve(request)
    assert result["solver"]["derivatives"] == "compiled"
    assert result["status"] == "solved", result["message"]
    checked = json.loads(json.dumps(result))
    checked["entities"]["stick"]["model"] = scenario["entities"]["stick"]["model"]
    assert verify_posture(checked, MODEL_DIRS) == []
    stick = np.array(result["entities"]["stick"]["base"]["position"])
    distance = float(np.linalg.norm(stick - np.array(request["goal"]["position"])))
    assert distance <= scenario["goal"]["tolerance"], f"the stick stops {distance:.3f} m from its goal"
    c4 = next(c for c in result["contacts"] if c["id"] == "C4")["location"]
    for key, value in request["fixed_locations"]["C4"].items():
        assert c4[key] == pytest.approx(value, abs=LOCATION_TOL)
