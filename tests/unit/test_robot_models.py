"""Humanoids and dual-arm robots by configuration (issue 17): locked joints, an SRDF's disabled
collision pairs, link patterns in collision.exclude, per-contact adhesion, a scenario's own
solver options, and the support proof (a free body that no contact holds cannot balance).

Talos and Baxter come from example-robot-data (config/example-robot-data/); every solved posture
is re-verified by tests/support/verify_posture.py, which rebuilds the full URDF models itself.
"""
from __future__ import annotations

import copy
import json
from pathlib import Path

import pytest
import yaml

from posture_generator.core import ModelLibrary, PostureGenerator, RequestError, System
from posture_generator.core import errors
from posture_generator.core.constraints import PairDistances
from posture_generator.core.kinematics import Kinematics
from posture_generator.core.limits import Limits, scan_scenario
from posture_generator.core.scenario_errors import ScenarioFileError
from tests.support.verify_posture import verify_posture

REPO = Path(__file__).resolve().parents[2]
CONFIG = REPO / "config"
SCENARIOS = CONFIG / "scenarios"
FEET = {"L": {"x": 0.0, "y": 0.085, "theta": 0.0}, "R": {"x": 0.0, "y": -0.085, "theta": 0.0}}


@pytest.fixture(scope="module")
def library():
    return ModelLibrary([CONFIG], [SCENARIOS])


def scenario(name):
    return yaml.safe_load((SCENARIOS / f"{name}.yaml").read_text(encoding="utf-8"))


def write(tmp_path, data, name="variant"):
    data = copy.deepcopy(data)
    data["name"] = name
    (tmp_path / f"{name}.yaml").write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
    return ModelLibrary([CONFIG], [tmp_path])


def pair_names(system):
    return {frozenset([(system.geometries[i].entity, system.geometries[i].link),
                       (system.geometries[k].entity, system.geometries[k].link)])
            for i, k in system.collision_pairs([])}


def talos_pair(a, b):
    return frozenset([("talos", a), ("talos", b)])


# --------------------------------------------------------------------------------------------
# locked_joints
# --------------------------------------------------------------------------------------------
def test_locked_joints_are_no_longer_variables(library):
    data = scenario("talos_one_step")
    locked = System(data, library)
    free = copy.deepcopy(data)
    del free["entities"]["talos"]["locked_joints"]
    unlocked = System(free, library)
    talos = locked.entities["talos"]
    assert locked.model.nv == 6 + 28 and unlocked.model.nv == 6 + 32
    assert set(talos.locked_joints) == {"head_1_joint", "head_2_joint", "gripper_left_joint",
                                        "gripper_right_joint"}
    assert not {name for name, _ in talos.actuated_joints} & set(talos.locked_joints)
    # the gripper's fingers joined the palm's rigid body: their pairs with it are gone
    assert len(locked.geometries) == len(unlocked.geometries)
    fingers = {g.joint_id for g in locked.geometries if g.link.startswith("gripper_left_")}
    assert len(fingers) == 1


@pytest.fixture(scope="module")
def standing(library):
    """Talos standing on both feet, solved."""
    system = System(scenario("talos_one_step"), library)
    result = PostureGenerator(system).solve({"contacts": ["L", "R"], "fixed_locations": FEET})
    assert result["status"] == "solved", result["message"]
    return result


def test_the_verifier_recomputes_the_floating_base_s_six_torques(standing):
    """Zero torque on the free flyer's dofs, recomputed by RNEA from the reported forces: a
    foot force shifted by 5 N leaves the base unbalanced."""
    assert verify_posture(standing, [CONFIG]) == []
    pushed = copy.deepcopy(standing)
    pushed["contacts"][0]["points"][0]["force"][0] += 5.0
    violations = verify_posture(pushed, [CONFIG])
    assert any(v.startswith("[equilibrium] talos: torque on the free flyer's six dofs")
               for v in violations), violations


def test_a_posture_with_locked_joints_reports_them_and_verifies(standing):
    result = standing
    talos = result["entities"]["talos"]
    assert talos["locked_joints"] == {"head_1_joint": 0.0, "head_2_joint": 0.0,
                                      "gripper_left_joint": 0.0, "gripper_right_joint": 0.0}
    assert "head_1_joint" not in talos["joints"] and "head_1_joint" not in talos["torques"]
    assert verify_posture(result, [CONFIG]) == []
    # the verifier builds the full model: a locked joint reported at another value moves the
    # fingers, whose weight then loads the arm otherwise than the torques say; a locked joint
    # left out of the report is a missing joint
    moved = copy.deepcopy(result)
    moved["entities"]["talos"]["locked_joints"]["gripper_left_joint"] = -1.0
    assert any(v.startswith("[torque] talos/arm_left") for v in verify_posture(moved, [CONFIG]))
    dropped = copy.deepcopy(result)
    del dropped["entities"]["talos"]["locked_joints"]
    assert any(v.startswith("[joints]") for v in verify_posture(dropped, [CONFIG]))


@pytest.mark.parametrize("locked, code, key", [
    ({"head_3_joint": 0.0}, errors.UNKNOWN_JOINT, "entities/talos/locked_joints/head_3_joint"),
    ({"head_1_joint": 2.0}, errors.INVALID_SCENARIO, "entities/talos/locked_joints/head_1_joint"),
])
def test_a_wrong_locked_joint_is_named_with_its_line(tmp_path, locked, code, key):
    data = scenario("talos_one_step")
    data["entities"]["talos"]["locked_joints"] = locked
    with pytest.raises(ScenarioFileError) as info:
        write(tmp_path, data).load_scenario("variant")
    assert info.value.code == code
    assert info.value.key == key and info.value.line > 0, str(info.value)


def test_locked_joints_merge_rigid_bodies_in_the_static_checks(library):
    """Two surfaces across a locked joint are on one rigid body: a contact between them can
    never be made, which the planner's static scan says before any solve."""
    data = scenario("baxter_box_handover")
    data["surfaces"]["fingertip"] = {"entity": "baxter", "link": "r_gripper_l_finger_tip",
                                     "placement": {"position": [0, 0, 0],
                                                   "quaternion": [0, 0, 0, 1]},
                                     "half_extents": [0.005, 0.005], "mu": 0.5}
    data["contacts"]["F"] = {"surfaces": ["fingertip", "right_grip"]}
    shape = scan_scenario(data, library, Limits())
    assert [cid for cid, _ in shape.same_body_contacts(data)] == ["F"]
    unlocked = copy.deepcopy(data)
    del unlocked["entities"]["baxter"]["locked_joints"]
    assert list(scan_scenario(unlocked, library, Limits()).same_body_contacts(unlocked)) == []


# --------------------------------------------------------------------------------------------
# srdf: disabled collision pairs
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name, entity, link_a, link_b", [
    ("talos_one_step", "talos", "leg_left_1_link", "leg_left_3_link"),
    ("baxter_box_handover", "baxter", "left_upper_shoulder", "left_upper_elbow"),
])
def test_srdf_pairs_are_never_checked(library, name, entity, link_a, link_b):
    """Without the SRDF these pairs overlap in the scenario's starting configuration (so no
    posture could keep the margin); with it they are not among the checked pairs."""
    data = scenario(name)
    with_srdf = System(data, library)
    plain = copy.deepcopy(data)
    del plain["entities"][entity]["srdf"]
    without = System(plain, library)
    key = frozenset([(entity, link_a), (entity, link_b)])
    assert key not in pair_names(with_srdf) and key in pair_names(without)
    kin = Kinematics(without, without.q_default, 0.0 * without.q_default[:without.model.nv])
    pairs = [p for p in without.collision_pairs([])
             if frozenset([(without.geometries[p[0]].entity, without.geometries[p[0]].link),
                           (without.geometries[p[1]].entity, without.geometries[p[1]].link)])
             == key]
    assert min(PairDistances(without).distances(kin, pairs)) < 0.0
    assert len(with_srdf.collision_pairs([])) < len(without.collision_pairs([]))


@pytest.mark.parametrize("srdf, code", [
    ("/etc/passwd", errors.PATH_NOT_ALLOWED),
    ("../config/x.srdf", errors.PATH_NOT_ALLOWED),
    ("example-robot-data/robots/talos_data/srdf/missing.srdf", errors.INVALID_MODEL),
    ("objects/box.urdf", None),          # XML with a <robot> root and no pairs: accepted
])
def test_srdf_follows_the_model_path_rules(tmp_path, srdf, code):
    data = scenario("talos_one_step")
    data["entities"]["talos"]["srdf"] = srdf
    library = write(tmp_path, data)
    if code is None:
        library.load_scenario("variant")
        return
    with pytest.raises(RequestError) as info:
        library.load_scenario("variant")
    assert info.value.code == code
    assert "entities/talos/srdf" in info.value.field


def test_an_srdf_that_is_not_xml_is_an_invalid_model(tmp_path):
    bad = tmp_path / "models"
    (bad / "robots").mkdir(parents=True)
    (bad / "robots" / "bad.srdf").write_text("<robot name='x'><disable_collisions", "utf-8")
    data = scenario("talos_one_step")
    data["entities"]["talos"]["srdf"] = "robots/bad.srdf"
    data["name"] = "variant"
    library = ModelLibrary([CONFIG, bad], [tmp_path])
    with pytest.raises(RequestError) as info:
        System(data, library)
    assert info.value.code == errors.INVALID_MODEL and "not a valid SRDF" in info.value.message


# --------------------------------------------------------------------------------------------
# collision.exclude with link patterns
# --------------------------------------------------------------------------------------------
def test_exclude_patterns_match_links_by_shell_pattern(library):
    data = scenario("panda_ur5_box_handover")
    explicit = System(data, library)
    patterned = copy.deepcopy(data)
    patterned["collision"]["exclude"] = [["panda/panda_*finger", "box/box"],
                                         ["panda/panda_leftfinger", "panda/panda_rightfinger"]]
    assert pair_names(System(patterned, library)) == pair_names(explicit)
    wider = copy.deepcopy(data)
    wider["collision"]["exclude"] = [["panda/panda_link[67]", "ur5/*"]]
    names = pair_names(System(wider, library))
    assert not any(("panda", "panda_link6") in key and any(e == "ur5" for e, _ in key)
                   for key in names)


def test_an_exclude_pattern_that_matches_nothing_is_refused(tmp_path):
    data = scenario("panda_ur5_box_handover")
    data["collision"]["exclude"] = [["panda/panda_fingers", "box/box"]]
    with pytest.raises(ScenarioFileError) as info:
        write(tmp_path, data).load_scenario("variant")
    assert info.value.code == errors.UNKNOWN_LINK
    assert info.value.key == "collision/exclude/0/0"
    assert "panda_leftfinger" in info.value.message


# --------------------------------------------------------------------------------------------
# per-contact adhesion, a scenario's solver options
# --------------------------------------------------------------------------------------------
def test_a_contact_adhesion_overrides_the_surface(library):
    system = System(scenario("talos_lean_and_reach"), library)
    assert system.surfaces["left_hand"].adhesion == 0.0
    assert system.contacts["C1"].adhesion == 100.0     # the grip
    assert system.contacts["H"].adhesion == 0.0        # the same kind of hand, leaning


def test_a_scenario_s_solver_options_apply_unless_the_request_overrides_them(tmp_path):
    data = scenario("talos_one_step")
    data["solver_options"] = {"max_iterations": 1, "restarts": 0}
    generator = PostureGenerator(System(data, write(tmp_path, data)))
    starved = generator.solve({"contacts": ["L"], "fixed_locations": {"L": FEET["L"]}})
    assert starved["status"] == "not_found"
    assert [a["iterations"] for a in starved["solver"]["attempts"]] == [1]
    given = generator.solve({"contacts": ["L"], "fixed_locations": {"L": FEET["L"]},
                             "options": {"max_iterations": 150}})
    assert given["status"] == "solved", given["message"]


# --------------------------------------------------------------------------------------------
# support: a free body that no contact holds
# --------------------------------------------------------------------------------------------
def test_a_dropped_box_is_refused_without_ipopt(library):
    system = System(scenario("talos_box_handover"), library)
    result = PostureGenerator(system).solve({"contacts": ["L", "R"], "fixed_locations": FEET})
    assert result["status"] == "unreachable"
    assert result["solver"]["iterations"] == 0
    assert "'box' rests on no contact" in result["solver"]["unreachable"]
    assert "Ipopt was not run" in result["message"]


def test_a_group_of_free_bodies_without_support_is_refused(library):
    system = System(scenario("talos_box_handover"), library)
    generator = PostureGenerator(system)
    floating = generator._reach.unsupported([system.contacts["C1"], system.contacts["C2"]])
    assert floating.startswith("'talos' and 'box' rest on no contact")
    assert generator._reach.unsupported([system.contacts[c] for c in ("L", "C1")]) is None
    assert generator._reach.unsupported([system.contacts["C0"]]) is not None  # talos floats


def test_without_gravity_nothing_needs_support(tmp_path):
    data = scenario("talos_box_handover")
    data["gravity"] = [0.0, 0.0, 0.0]
    system = System(data, write(tmp_path, data))
    generator = PostureGenerator(system)
    assert generator._reach.unsupported([system.contacts["L"]]) is None


def test_planner_requests_carry_the_scenario_s_task_settings():
    from contact_planner.planning_service import PlanningService
    service = PlanningService([CONFIG], [SCENARIOS])
    problem = service.prepare(json.dumps({"scenario": "talos_box_handover"}))
    assert problem.keep_contacts == {"L", "R"} and problem.final_match == "exact"
    # the scenario's motions: false (motions for a floating base are not found yet), unless the
    # request asks for them
    assert problem.motions is False
    assert service.prepare(json.dumps({"scenario": "talos_box_handover",
                                       "motions": True})).motions is True
    assert service.prepare(json.dumps({"scenario": "seed_s1_one_platform"})).motions is True
    lean = service.prepare(json.dumps({"scenario": "talos_lean_and_reach"}))
    assert lean.solver_options["optimization_iterations"] == 300
    asked = service.prepare(json.dumps({"scenario": "talos_lean_and_reach", "keep_contacts": [],
                                        "final_match": "superset",
                                        "solver_options": {"optimization_iterations": 80}}))
    assert asked.keep_contacts == frozenset() and asked.final_match == "superset"
    assert asked.solver_options["optimization_iterations"] == 80
    with pytest.raises(RequestError) as info:
        service.prepare(json.dumps({"scenario": "talos_box_handover", "keep_contacts": ["C1"]}))
    assert info.value.code == errors.SCHEMA_VIOLATION and info.value.field == "keep_contacts/C1"
