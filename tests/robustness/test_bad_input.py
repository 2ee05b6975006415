"""Bad input on the wire, both services (issue 4, items 1 and 2).

Every category of bad request gets success=false, a specific error code and a message that
starts with the offending field, from the posture generator (SolvePosture) and from the planner
(PlanContacts) alike; the nodes keep serving. Path escapes are tried one by one (absolute paths,
`..`, symlinks out of a model or scenario directory, file:// and package:// URIs in inline models
and in model files). Problem-size caps answer PROBLEM_TOO_LARGE naming the quantity, and the time
limit of a solve is clamped to the node's max_solve_time_s.
"""
from __future__ import annotations

import copy
import json
import os

import pytest

from tests.robustness.helpers import plan, scenario_dict, solve
from tests.support.ros_harness import (REPO, contact_planner_process, posture_generator_process,
                                       started)
from tests.support.verify_posture import validate_json

GEN = "/posture_generator/solve_posture"
PLAN = "/contact_planner/plan_contacts"
S1 = "seed_s1_one_platform"
SECRET = "robustness-secret-model"
PARAMS_GIVEN: dict = {}  # node -> the parameters the module's nodes were given on top of the file


# --------------------------------------------------------------------------------------------
# Directories with escape hatches, and the nodes that use them
# --------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def dirs(tmp_path_factory):
    """models/ and scenarios/ (configured) with symlinks into outside/ (not configured)."""
    root = tmp_path_factory.mktemp("escape")
    outside, models, scenarios = root / "outside", root / "models", root / "scenarios"
    for d in (outside, models, scenarios):
        d.mkdir()
    floor = (REPO / "config" / "environment" / "floor.urdf").read_text(encoding="utf-8")
    # a valid URDF: were it read, the request would succeed instead of being refused
    (outside / "secret.urdf").write_text(floor.replace('name="floor"', f'name="{SECRET}"', 1))
    (outside / "secret.stl").write_bytes(b"solid x\nendsolid x\n")
    (outside / "evil.yaml").write_text(
        (REPO / "config" / "scenarios" / f"{S1}.yaml").read_text(encoding="utf-8"))
    os.symlink(outside / "secret.urdf", models / "escape.urdf")          # file symlink out
    os.symlink(outside, models / "evilpkg")                              # directory symlink out
    os.symlink(outside / "evil.yaml", scenarios / "evil.yaml")           # scenario symlink out
    mesh_urdf = floor.replace('<geometry><box size="6 6 0.1"/></geometry>',
                              '<geometry><mesh filename="evilpkg/secret.stl"/></geometry>')
    (models / "mesh_through_symlink.urdf").write_text(mesh_urdf)
    (models / "mesh_dotdot.urdf").write_text(mesh_urdf.replace("evilpkg/secret.stl",
                                                               "../outside/secret.stl"))
    (models / "mesh_absolute.urdf").write_text(mesh_urdf.replace("evilpkg/secret.stl",
                                                                 str(outside / "secret.stl")))
    (models / "mesh_package.urdf").write_text(mesh_urdf.replace("evilpkg/secret.stl",
                                                                "package://evilpkg/secret.stl"))
    return {"root": root, "outside": outside, "models": models, "scenarios": scenarios}


@pytest.fixture(scope="module")
def bad_input_nodes(ros_client, ros_log_dir, dirs):
    from contact_planning_interfaces.srv import PlanContacts, SolvePosture
    overrides = {"model_dirs": ["config", str(dirs["models"])],
                 "scenario_dirs": ["config/scenarios", str(dirs["scenarios"])]}
    generator = posture_generator_process(ros_log_dir, overrides=overrides)
    planner_overrides = {**overrides, "posture_services": [GEN], "max_solve_time_s": 5.0,
                         "posture_call_timeout_s": 60.0}
    planner = contact_planner_process(ros_log_dir, overrides=planner_overrides)
    started([generator, planner], ros_client, [(SolvePosture, GEN), (PlanContacts, PLAN)])
    PARAMS_GIVEN.update({"posture_generator": overrides, "contact_planner": planner_overrides})
    yield {"generator": generator, "planner": planner}
    for process in (generator, planner):
        process.stop()


# --------------------------------------------------------------------------------------------
# Requests
# --------------------------------------------------------------------------------------------
def s1(mutate=None) -> dict:
    system = scenario_dict(S1)
    system["name"] = "s1_bad_input"
    if mutate:
        mutate(system)
    return system


def chain_urdf(name, n_joints, joint_type="revolute", collisions=False) -> str:
    """A chain of n_joints + 1 links."""
    collision = ('<collision><geometry><box size="0.05 0.05 0.05"/></geometry></collision>'
                 if collisions else "")
    inertial = ('<inertial><mass value="0.1"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" '
                'iyz="0" izz="1e-4"/></inertial>')
    parts = [f'<robot name="{name}">']
    for i in range(n_joints + 1):
        parts.append(f'<link name="l{i}">{inertial}{collision}</link>')
    limit = '<limit lower="-1" upper="1" effort="10" velocity="1"/>'
    for i in range(n_joints):
        parts.append(f'<joint name="j{i}" type="{joint_type}"><parent link="l{i}"/>'
                     f'<child link="l{i + 1}"/><origin xyz="0 0 0.1"/><axis xyz="0 0 1"/>'
                     f'{limit if joint_type != "fixed" else ""}</joint>')
    parts.append("</robot>")
    return "".join(parts)


def add_entity(system, name, model, kind="fixed_robot"):
    system["entities"][name] = {"kind": kind, "model": model,
                                "base": {"position": [5.0, 5.0, 0.0],
                                         "quaternion": [0.0, 0.0, 0.0, 1.0]}}


def surface(entity, link):
    return {"entity": entity, "link": link, "mu": 0.5, "half_extents": [0.1, 0.1],
            "placement": {"position": [0.0, 0.0, 0.0], "quaternion": [0.0, 0.0, 0.0, 1.0]}}


def floor_model(model):
    return lambda s: s["entities"]["floor"].__setitem__("model", model)


def inline_mesh_urdf(filename):
    floor = (REPO / "config" / "environment" / "floor.urdf").read_text(encoding="utf-8")
    return floor.replace('<geometry><box size="6 6 0.1"/></geometry>',
                         f'<geometry><mesh filename="{filename}"/></geometry>')


def _same_body(system):
    system["surfaces"]["left_pad_2"] = copy.deepcopy(system["surfaces"]["left_pad"])
    system["contacts"]["C9"] = {"surfaces": ["left_pad", "left_pad_2"]}


def _world_fixed(system):
    add_entity(system, "table", "environment/table.urdf", kind="environment")
    system["surfaces"]["floor_spot"] = surface("floor", "floor")
    system["surfaces"]["table_leg"] = surface("table", "table")
    system["contacts"]["C9"] = {"surfaces": ["table_leg", "floor_spot"]}


def _robot_base_on_floor(system):
    system["surfaces"]["floor_spot"] = surface("floor", "floor")
    system["surfaces"]["platform_base"] = surface("platform", "base")
    system["contacts"]["C9"] = {"surfaces": ["platform_base", "floor_spot"]}


def _many_entities(system):
    for i in range(16):
        add_entity(system, f"stick{i}", "objects/stick.urdf", kind="object")


def _many_contacts(system):
    for i in range(101):
        system["contacts"][f"X{i}"] = {"surfaces": ["left_pad", "stick_top_a"]}


def _reuse(system):
    system["contacts"]["C3"] = {"surfaces": ["left_pad", "stick_top_b"]}


def gen(system_or_name, contacts, **extra) -> dict:
    request = ({"scenario": system_or_name} if isinstance(system_or_name, str)
               else {"system": system_or_name})
    request["contacts"] = contacts
    request.update(extra)
    return request


def pln(system_or_name, **extra) -> dict:
    request = ({"scenario": system_or_name} if isinstance(system_or_name, str)
               else {"system": system_or_name})
    request.update(extra)
    return request


TOO_LARGE_TEXT = json.dumps({"scenario": S1, "contacts": ["C1"]}) + " " * 4_000_001
DEEP = '{"scenario": "seed_s1_one_platform", "contacts": ["C1"], "goal": ' + "[" * 40 + \
    "]" * 40 + "}"


# (id, SolvePosture problem (dict or text; None: not applicable), its code, its field,
#      PlanContacts request (dict or text; None: not applicable), its code, its field)
CASES = [
    ("not_json", '{"scenario": "seed_s1_one_platform", "contacts": [C1]', "INVALID_JSON",
     "problem_json", "{scenario: seed_s1_one_platform}", "INVALID_JSON", "request_json"),
    ("empty", "", "INVALID_JSON", "problem_json", "  ", "INVALID_JSON", "request_json"),
    ("array_not_object", "[1, 2]", "SCHEMA_VIOLATION", "(root)", '["seed_s1_one_platform"]',
     "SCHEMA_VIOLATION", "(root)"),
    ("unknown_field", gen(S1, ["C1"], colour="red"), "SCHEMA_VIOLATION", "(root)",
     pln(S1, colour="red"), "SCHEMA_VIOLATION", "(root)"),
    ("wrong_type", gen(S1, "C1"), "SCHEMA_VIOLATION", "contacts",
     pln(S1, strategy=3), "SCHEMA_VIOLATION", "strategy"),
    ("wrong_type_nested", gen(S1, ["C1"], options={"max_iterations": "many"}),
     "SCHEMA_VIOLATION", "options/max_iterations",
     pln(S1, budgets={"max_nodes": "10"}), "SCHEMA_VIOLATION", "budgets/max_nodes"),
    ("nan", '{"scenario": "seed_s1_one_platform", "contacts": ["C1"], '
            '"weights": {"object_distance": 1.0, "torque": NaN}}', "NOT_FINITE", "weights/torque",
     '{"scenario": "seed_s1_one_platform", "weights": {"torque": NaN}}', "NOT_FINITE",
     "weights/torque"),
    ("infinity", '{"scenario": "seed_s1_one_platform", "contacts": ["C1"], '
                 '"goal": {"object": "stick", "position": [0.5, -Infinity, 0.4]}}',
     "NOT_FINITE", "goal/position/1",
     '{"scenario": "seed_s1_one_platform", "goal": {"object": "stick", '
     '"position": [0.5, Infinity, 0.4]}}', "NOT_FINITE", "goal/position/1"),
    ("overflow_1e400", '{"scenario": "seed_s1_one_platform", "contacts": ["C1"], '
                       '"options": {"time_limit_s": 1e400}}', "NOT_FINITE",
     "options/time_limit_s",
     '{"scenario": "seed_s1_one_platform", "budgets": {"time_limit_s": 1e400}}', "NOT_FINITE",
     "budgets/time_limit_s"),
    ("huge_integer", '{"scenario": "seed_s1_one_platform", "contacts": ["C1"], '
                     '"options": {"max_iterations": 1' + "0" * 400 + "}}", "NOT_FINITE",
     "options/max_iterations",
     '{"scenario": "seed_s1_one_platform", "budgets": {"max_nodes": 1' + "0" * 400 + "}}",
     "NOT_FINITE", "budgets/max_nodes"),
    ("out_of_range", gen(S1, ["C1"], options={"time_limit_s": -1.0}), "SCHEMA_VIOLATION",
     "options/time_limit_s", pln(S1, n_min=-1), "SCHEMA_VIOLATION", "n_min"),
    ("out_of_range_2", gen(S1, ["C1"], options={"max_iterations": 10 ** 7}),
     "SCHEMA_VIOLATION", "options/max_iterations",
     pln(S1, budgets={"time_limit_s": 1e5}), "SCHEMA_VIOLATION", "budgets/time_limit_s"),
    ("huge_but_finite", gen(S1, ["C1"], goal={"object": "stick", "position": [1e300, 0, 0]}),
     "SCHEMA_VIOLATION", "goal/position/0",
     pln(S1, weights={"torque": 1e200}), "SCHEMA_VIOLATION", "weights/torque"),
    ("huge_in_inline_system",
     gen(s1(lambda s: s.__setitem__("gravity", [0.0, 0.0, -1e300])), ["C1"]),
     "SCHEMA_VIOLATION", "system/gravity/2",
     pln(s1(lambda s: s["surfaces"]["left_pad"].__setitem__("adhesion", 1e12))),
     "SCHEMA_VIOLATION", "system/surfaces/left_pad/adhesion"),
    ("zero_quaternion",
     gen(S1, ["C1"], initial_guess={"stick": {"base": {"position": [0, 0, 1],
                                                       "quaternion": [0, 0, 0, 0]}}}),
     "SCHEMA_VIOLATION", "initial_guess/stick/base/quaternion",
     pln(S1, goal={"object": "stick", "position": [0, 0, 1], "quaternion": [0, 0, 0, 0]}),
     "SCHEMA_VIOLATION", "goal/quaternion"),
    ("unknown_scenario", gen("no_such_scenario", ["C1"]), "UNKNOWN_SCENARIO", "scenario",
     pln("no_such_scenario"), "UNKNOWN_SCENARIO", "scenario"),
    ("scenario_path", gen("../../etc/passwd", ["C1"]), "UNKNOWN_SCENARIO", "scenario",
     pln("../../etc/passwd"), "UNKNOWN_SCENARIO", "scenario"),
    ("unknown_entity", gen(S1, ["C1"], initial_guess={"robot": {"joints": {"a1": 0.1}}}),
     "UNKNOWN_ENTITY", "initial_guess/robot",
     pln(S1, goal={"object": "ball", "position": [0, 0, 1]}), "UNKNOWN_ENTITY", "goal/object"),
    ("unknown_entity_inline",
     gen(s1(lambda s: s["surfaces"]["left_pad"].__setitem__("entity", "ghost")), ["C1"]),
     "UNKNOWN_ENTITY", "system/surfaces/left_pad/entity",
     pln(s1(lambda s: s["surfaces"]["left_pad"].__setitem__("entity", "ghost"))),
     "UNKNOWN_ENTITY", "system/surfaces/left_pad/entity"),
    ("unknown_surface",
     gen(s1(lambda s: s["contacts"]["C2"]["surfaces"].__setitem__(0, "no_such_pad")), ["C1"]),
     "UNKNOWN_SURFACE", "system/contacts/C2/surfaces/0",
     pln(s1(lambda s: s["contacts"]["C2"]["surfaces"].__setitem__(0, "no_such_pad"))),
     "UNKNOWN_SURFACE", "system/contacts/C2/surfaces/0"),
    ("unknown_link",
     gen(s1(lambda s: s["surfaces"]["left_pad"].__setitem__("link", "no_link")), ["C1"]),
     "UNKNOWN_LINK", "system/surfaces/left_pad/link",
     pln(s1(lambda s: s["surfaces"]["left_pad"].__setitem__("link", "no_link"))),
     "UNKNOWN_LINK", "system/surfaces/left_pad/link"),
    ("unknown_contact", gen(S1, ["C1", "C9"]), "UNKNOWN_CONTACT", "contacts/1",
     pln(S1, final_posture=["C2", "C9"]), "UNKNOWN_CONTACT", "final_posture/1"),
    ("unknown_contact_initial", None, None, None,
     pln(S1, initial_posture=["C7"]), "UNKNOWN_CONTACT", "initial_posture/0"),
    ("unknown_joint", gen(S1, ["C1"], initial_guess={"platform": {"joints": {"elbow": 0.1}}}),
     "UNKNOWN_JOINT", "initial_guess/platform/joints/elbow", None, None, None),
    ("surface_reused", gen(s1(_reuse), ["C1", "C3"]), "SURFACE_REUSED", "contacts/1",
     pln(s1(_reuse), final_posture=["C1", "C3"]), "SURFACE_REUSED", "final_posture"),
    ("contradictory_same_body", gen(s1(_same_body), ["C9"]), "CONTRADICTORY_POSTURE",
     "contacts/0", pln(s1(_same_body), final_posture=["C9"]), "CONTRADICTORY_POSTURE",
     "final_posture/0"),
    ("same_body_candidate", gen(s1(_same_body), ["C1"]), "INVALID_SCENARIO",
     "system/contacts/C9", pln(s1(_same_body)), "INVALID_SCENARIO", "system/contacts/C9"),
    ("contradictory_world_fixed", gen(s1(_world_fixed), ["C1", "C9"]), "CONTRADICTORY_POSTURE",
     "contacts/1", pln(s1(_world_fixed), final_posture=["C2", "C9"]), "CONTRADICTORY_POSTURE",
     "final_posture/1"),
    ("contradictory_robot_base", gen(s1(_robot_base_on_floor), ["C9"]),
     "CONTRADICTORY_POSTURE", "contacts/0",
     pln(s1(_robot_base_on_floor), initial_posture=["C9"]), "CONTRADICTORY_POSTURE",
     "initial_posture/0"),
    ("urdf_not_xml", gen(s1(floor_model({"urdf": "<robot name='x'><link"})), ["C1"]),
     "INVALID_MODEL", "system/entities/floor/model",
     pln(s1(floor_model({"urdf": "<robot name='x'><link"}))), "INVALID_MODEL",
     "system/entities/floor/model"),
    ("urdf_not_robot", gen(s1(floor_model({"urdf": "<html><body/></html>"})), ["C1"]),
     "INVALID_MODEL", "system/entities/floor/model",
     pln(s1(floor_model({"urdf": "<html><body/></html>"}))), "INVALID_MODEL",
     "system/entities/floor/model"),
    ("urdf_dangling_joint",
     gen(s1(floor_model({"urdf": "<robot name='x'><link name='floor'/><joint name='j' "
                                 "type='revolute'><parent link='floor'/><child link='nowhere'/>"
                                 "</joint></robot>"})), ["C1"]),
     "INVALID_MODEL", "system/entities/floor/model",
     pln(s1(floor_model({"urdf": "<robot name='x'><link name='floor'/><link name='b'/>"
                                 "</robot>"}))), "INVALID_MODEL", "system/entities/floor/model"),
    ("urdf_entities",
     gen(s1(floor_model({"urdf": '<!DOCTYPE r [<!ENTITY a "aaaa">]><robot name="&a;">'
                                 '<link name="floor"/></robot>'})), ["C1"]),
     "INVALID_MODEL", "system/entities/floor/model",
     pln(s1(floor_model({"urdf": '<!DOCTYPE r [<!ENTITY a "aaaa">]><robot name="&a;">'
                                 '<link name="floor"/></robot>'}))),
     "INVALID_MODEL", "system/entities/floor/model"),
    ("too_large_bytes", TOO_LARGE_TEXT, "REQUEST_TOO_LARGE", "problem_json", TOO_LARGE_TEXT,
     "REQUEST_TOO_LARGE", "request_json"),
    # the first container deeper than 32 levels: the root is level 1, `goal` level 2
    ("too_deep", DEEP, "REQUEST_TOO_LARGE", "goal" + "/0" * 31,
     DEEP.replace('"contacts": ["C1"], ', ""), "REQUEST_TOO_LARGE", "goal" + "/0" * 31),
    ("too_many_entities", gen(s1(_many_entities), ["C1"]), "PROBLEM_TOO_LARGE",
     "system/entities", pln(s1(_many_entities)), "PROBLEM_TOO_LARGE", "system/entities"),
    ("too_many_contacts", gen(s1(_many_contacts), ["C1"]), "PROBLEM_TOO_LARGE",
     "system/contacts", pln(s1(_many_contacts)), "PROBLEM_TOO_LARGE", "system/contacts"),
    ("too_many_links",
     gen(s1(lambda s: add_entity(s, "rack", {"urdf": chain_urdf("rack", 500, "fixed")})),
         ["C1"]), "PROBLEM_TOO_LARGE", "system/entities",
     pln(s1(lambda s: add_entity(s, "rack", {"urdf": chain_urdf("rack", 500, "fixed")}))),
     "PROBLEM_TOO_LARGE", "system/entities"),
    ("too_many_joints",
     gen(s1(lambda s: add_entity(s, "snake", {"urdf": chain_urdf("snake", 201)})), ["C1"]),
     "PROBLEM_TOO_LARGE", "system/entities",
     pln(s1(lambda s: add_entity(s, "snake", {"urdf": chain_urdf("snake", 201)}))),
     "PROBLEM_TOO_LARGE", "system/entities"),
    ("too_many_collision_pairs",
     gen(s1(lambda s: add_entity(s, "snake", {"urdf": chain_urdf("snake", 150, collisions=True)})),
         ["C1"]), "PROBLEM_TOO_LARGE", "system/entities",
     pln(s1(lambda s: add_entity(s, "snake", {"urdf": chain_urdf("snake", 150,
                                                                 collisions=True)}))),
     "PROBLEM_TOO_LARGE", "system/entities"),
]

EXPECTED_WORDS = {  # what the message must mention besides the field
    "contradictory_same_body": "same rigid body",
    "contradictory_world_fixed": "fixed in the world",
    "contradictory_robot_base": "fixed in the world",
    "too_many_entities": "max_entities",
    "too_many_contacts": "max_contacts",
    "too_many_links": "max_links",
    "too_many_joints": "max_joints",
    "too_many_collision_pairs": "max_collision_pairs",
    "too_deep": "max_json_depth",
}


def _text(request):
    return request if isinstance(request, str) else json.dumps(request)


def _check_refusal(response, code, field, payload_field, node, case_id):
    assert not response.success, f"{case_id}: accepted"
    assert response.error_code == code, f"{case_id}: {response.error_code}: {response.message}"
    assert response.message.startswith(field + ":"), f"{case_id}: {response.message}"
    assert getattr(response, payload_field) == ""
    assert len(response.message) <= 2000
    word = EXPECTED_WORDS.get(case_id)
    assert word is None or word in response.message, response.message
    assert node.alive(), node.describe()


@pytest.mark.parametrize("case", [pytest.param(c, id=c[0]) for c in CASES if c[1] is not None])
def test_solve_posture_refuses(ros_client, bad_input_nodes, case):
    case_id, problem, code, field = case[:4]
    response = solve(ros_client, GEN, _text(problem))
    _check_refusal(response, code, field, "result_json", bad_input_nodes["generator"], case_id)


@pytest.mark.parametrize("case", [pytest.param(c, id=c[0]) for c in CASES if c[4] is not None])
def test_plan_contacts_refuses(ros_client, bad_input_nodes, case):
    from contact_planning_interfaces.srv import PlanContacts
    case_id, request, code, field = case[0], case[4], case[5], case[6]
    msg = PlanContacts.Request()
    msg.request_json = _text(request)
    response = ros_client.call(PlanContacts, PLAN, msg, timeout=60)
    _check_refusal(response, code, field, "plan_json", bad_input_nodes["planner"], case_id)


# --------------------------------------------------------------------------------------------
# Path escapes (each attempt, on both services)
# --------------------------------------------------------------------------------------------
def _escapes(dirs):
    outside = dirs["outside"]
    return [
        ("absolute_path", str(outside / "secret.urdf")),
        ("absolute_path_config", str(REPO / "config" / "environment" / "floor.urdf")),
        ("dotdot", "../outside/secret.urdf"),
        ("dotdot_inside_config", "environment/../environment/floor.urdf"),
        ("file_uri_model", f"file://{outside / 'secret.urdf'}"),
        ("package_uri_model", "package://evilpkg/secret.urdf"),
        ("symlink_file_out", "escape.urdf"),
        ("symlink_dir_out", "evilpkg/secret.urdf"),
        ("mesh_through_symlink", "mesh_through_symlink.urdf"),
        ("mesh_dotdot", "mesh_dotdot.urdf"),
        ("mesh_absolute", "mesh_absolute.urdf"),
        ("mesh_package_symlink", "mesh_package.urdf"),
        ("inline_file_uri", {"urdf": inline_mesh_urdf(f"file://{outside / 'secret.stl'}")}),
        ("inline_absolute", {"urdf": inline_mesh_urdf(str(outside / "secret.stl"))}),
        ("inline_relative", {"urdf": inline_mesh_urdf("secret.stl")}),
        ("inline_package_dotdot", {"urdf": inline_mesh_urdf(
            "package://example-robot-data/../../outside/secret.stl")}),
        ("inline_package_symlink", {"urdf": inline_mesh_urdf("package://evilpkg/secret.stl")}),
        ("inline_http", {"urdf": inline_mesh_urdf("http://example.com/secret.stl")}),
    ]


ESCAPE_IDS = ["absolute_path", "absolute_path_config", "dotdot", "dotdot_inside_config",
              "file_uri_model", "package_uri_model", "symlink_file_out", "symlink_dir_out",
              "mesh_through_symlink", "mesh_dotdot", "mesh_absolute", "mesh_package_symlink",
              "inline_file_uri", "inline_absolute", "inline_relative", "inline_package_dotdot",
              "inline_package_symlink", "inline_http"]


@pytest.mark.parametrize("service", ["SolvePosture", "PlanContacts"])
@pytest.mark.parametrize("escape", ESCAPE_IDS)
def test_path_escape_is_refused(ros_client, bad_input_nodes, dirs, escape, service):
    model = dict(_escapes(dirs))[escape]
    system = s1(floor_model(model))
    if service == "SolvePosture":
        response = solve(ros_client, GEN, gen(system, ["C1"]))
        payload = response.result_json
        node = bad_input_nodes["generator"]
    else:
        response, _ = plan(ros_client, PLAN, pln(system), timeout=60)
        payload = response.plan_json
        node = bad_input_nodes["planner"]
    assert not response.success, f"{escape}: accepted"
    assert response.error_code == "PATH_NOT_ALLOWED", response.message
    assert response.message.startswith("system/entities/floor/model:"), response.message
    assert SECRET not in response.message and payload == ""
    assert node.alive()


@pytest.mark.parametrize("service", ["SolvePosture", "PlanContacts"])
def test_scenario_symlinked_out_is_not_found(ros_client, bad_input_nodes, service):
    if service == "SolvePosture":
        response = solve(ros_client, GEN, gen("evil", ["C1"]))
    else:
        response, _ = plan(ros_client, PLAN, pln("evil"), timeout=60)
    assert not response.success
    assert response.error_code == "UNKNOWN_SCENARIO", response.message
    assert response.message.startswith("scenario:")


def test_a_model_inside_the_extra_directory_is_accepted(ros_client, bad_input_nodes, dirs):
    """The same directories serve a legitimate model (the refusals above are not blanket)."""
    import shutil
    shutil.copy(REPO / "config" / "environment" / "floor.urdf", dirs["models"] / "floor_copy.urdf")
    response = solve(ros_client, GEN, gen(s1(floor_model("floor_copy.urdf")), ["C1"],
                                          options={"time_limit_s": 5.0}))
    assert response.success, f"{response.error_code}: {response.message}"


# --------------------------------------------------------------------------------------------
# Limits that clamp, and the nodes keep serving
# --------------------------------------------------------------------------------------------
def test_solve_time_limit_is_clamped(ros_client, bad_input_nodes, ros_log_dir):
    """A generator with max_solve_time_s = 0.05: a request asking 30 s stops at the cap."""
    from contact_planning_interfaces.srv import SolvePosture
    name = "posture_generator_clamp"
    generator = posture_generator_process(ros_log_dir, name=name,
                                          overrides={"max_solve_time_s": 0.05})
    started([generator], ros_client, [(SolvePosture, f"/{name}/solve_posture")])
    try:
        response = solve(ros_client, f"/{name}/solve_posture",
                         gen("seed_s2_two_platforms", ["C1", "C4"],   # Ipopt decides it
                             options={"time_limit_s": 30.0, "max_iterations": 100000,
                                      "reach_check": False}))
        assert response.success, f"{response.error_code}: {response.message}"
        assert "clamped to max_solve_time_s = 0.05" in response.message
        result = json.loads(response.result_json)
        validate_json(result, "posture_result")
        assert result["status"] == "time_limit"
        assert result["solver"]["time_s"] < 5.0  # far from the 30 s asked
    finally:
        generator.stop()


def test_plan_budgets_are_clamped(ros_client, bad_input_nodes, ros_log_dir):
    from contact_planning_interfaces.srv import PlanContacts
    name = "contact_planner_caps"
    planner = contact_planner_process(ros_log_dir, name=name, overrides={
        "posture_services": [GEN], "max_plan_nodes": 1, "max_plan_time_s": 100.0,
        "max_solve_time_s": 5.0})
    started([planner], ros_client, [(PlanContacts, f"/{name}/plan_contacts")])
    try:
        response, plan_dict = plan(ros_client, f"/{name}/plan_contacts",
                                   pln("seed_s2_two_platforms", request_id="caps",
                                       budgets={"max_nodes": 50, "time_limit_s": 600.0},
                                       solver_options={"time_limit_s": 30.0}), timeout=120)
        assert response.success, response.message
        validate_json(plan_dict, "plan")
        assert plan_dict["status"] == "budget_exhausted", plan_dict["message"]
        assert plan_dict["statistics"]["nodes_expanded"] == 1
        for note in ("budgets/max_nodes 50 clamped to max_plan_nodes = 1",
                     "budgets/time_limit_s 600 clamped to max_plan_time_s = 100",
                     "solver_options/time_limit_s 30 clamped to max_solve_time_s = 5"):
            assert note in plan_dict["message"], plan_dict["message"]
    finally:
        planner.stop()


def test_nodes_still_serve_after_bad_input(ros_client, bad_input_nodes):
    response = solve(ros_client, GEN, gen(S1, ["C1"], request_id="after-bad"))
    assert response.success, f"{response.error_code}: {response.message}"
    response, plan_dict = plan(ros_client, PLAN, pln(S1, request_id="after-bad-plan"))
    assert response.success and plan_dict["status"] == "goal_reached", response.message
    assert all(p.alive() for p in bad_input_nodes.values())


# --------------------------------------------------------------------------------------------
# The caps are parameters with descriptions and ranges, their defaults in config/params
# --------------------------------------------------------------------------------------------
LIMIT_NAMES = ["max_json_depth", "max_entities", "max_links", "max_joints", "max_contacts",
               "max_collision_pairs", "max_solve_time_s", "max_request_bytes",
               "service_queue_depth"]
GENERATOR_ONLY = ["max_queued_requests"]
PLANNER_ONLY = ["max_plan_time_s", "max_plan_nodes", "max_plan_postures",
                "max_concurrent_plans", "max_queued_plans", "posture_call_timeout_s",
                "posture_quarantine_s", "posture_discovery_timeout_s",
                "posture_health_interval_s", "posture_health_timeout_s"]


@pytest.mark.parametrize("node, names", [("posture_generator", LIMIT_NAMES + GENERATOR_ONLY),
                                         ("contact_planner", LIMIT_NAMES + PLANNER_ONLY)])
def test_limits_are_described_parameters_with_file_defaults(ros_client, bad_input_nodes, node,
                                                            names):
    import yaml
    from rcl_interfaces.msg import ParameterType
    from rcl_interfaces.srv import DescribeParameters, GetParameters
    request = DescribeParameters.Request(names=names)
    described = ros_client.call(DescribeParameters, f"/{node}/describe_parameters",
                                request).descriptors
    assert [d.name for d in described] == names
    for d in described:
        assert d.description and d.read_only, d.name
        assert d.integer_range or d.floating_point_range, f"{d.name} has no range"
    values = ros_client.call(GetParameters, f"/{node}/get_parameters",
                             GetParameters.Request(names=names)).values
    defaults = yaml.safe_load((REPO / "config" / "params" / f"{node}.yaml").read_text())
    defaults = {**defaults[node]["ros__parameters"], **PARAMS_GIVEN[node]}
    for name, value in zip(names, values):
        got = (value.integer_value if value.type == ParameterType.PARAMETER_INTEGER
               else value.double_value)
        assert got == defaults[name], name
