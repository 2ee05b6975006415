"""Scenario files: errors that name the file, the line and the key; robots with meshes and
package:// URIs (issue 5).

Broken copies of config/scenarios/panda_ur5_box_handover.yaml are written into tmp_path and
loaded through ModelLibrary.load_scenario (what both nodes do for a named scenario) and through
the posture service without ROS (what a SolvePosture caller sees in `message`).
"""
from __future__ import annotations

import filecmp
import json
import os
import re
import sysconfig
from pathlib import Path

import coal
import pytest
import yaml

from posture_generator.core import ModelLibrary, RequestError, System
from posture_generator.core import errors
from posture_generator.core import system as system_module
from posture_generator.core.scenario_errors import ScenarioFileError
from posture_generator.service_core import PostureService

REPO = Path(__file__).resolve().parents[2]
CONFIG = REPO / "config"
SCENARIOS = CONFIG / "scenarios"
HANDOVER = SCENARIOS / "panda_ur5_box_handover.yaml"
ERD = CONFIG / "example-robot-data"
PANDA = "example-robot-data/robots/panda_description/urdf/panda.urdf"
UR5 = "example-robot-data/robots/ur_description/urdf/ur5_robot.urdf"


def write_broken(tmp_path, old: str, new: str, name="broken") -> Path:
    """A copy of the hand-over scenario named `name` with `old` replaced by `new` (once)."""
    text = HANDOVER.read_text(encoding="utf-8")
    assert text.count(old) == 1, f"{old!r} must occur once in {HANDOVER}"
    text = text.replace(old, new).replace("name: panda_ur5_box_handover", f"name: {name}")
    path = tmp_path / f"{name}.yaml"
    path.write_text(text, encoding="utf-8")
    return path


def line_of(path: Path, needle: str, after: str | None = None) -> int:
    """1-based line of the first line containing `needle` (after the line containing `after`)."""
    lines = path.read_text(encoding="utf-8").splitlines()
    start = 0
    if after is not None:
        start = next(i for i, line in enumerate(lines) if after in line) + 1
    return next(i + 1 for i in range(start, len(lines)) if needle in lines[i])


def load_error(tmp_path, name="broken") -> ScenarioFileError:
    library = ModelLibrary(model_dirs=[CONFIG], scenario_dirs=[tmp_path])
    with pytest.raises(ScenarioFileError) as info:
        library.load_scenario(name)
    return info.value


def service_message(tmp_path, name="broken") -> tuple[str, str]:
    service = PostureService([CONFIG], [tmp_path])
    success, code, message, _ = service.handle(json.dumps({"scenario": name, "contacts": ["C1"]}))
    assert not success
    return code, message


def assert_names(error: ScenarioFileError, path: Path, line: int, key: str):
    assert error.path == str(path)
    assert error.line == line, f"{error}: expected line {line}"
    assert error.key == key
    assert error.field == f"{path}:{line}: {key}"
    assert str(error).startswith(f"{path}:{line}: {key}: ")


# --------------------------------------------------------------------------------------------
# The four kinds of mistakes the issue names
# --------------------------------------------------------------------------------------------
def test_missing_key_names_file_line_and_key(tmp_path):
    path = write_broken(tmp_path, "    half_extents: [0.025, 0.025]\n", "")  # ur5_pad
    error = load_error(tmp_path)
    assert error.code == errors.SCHEMA_VIOLATION
    assert_names(error, path, line_of(path, "ur5_pad:"), "surfaces/ur5_pad/half_extents")
    assert "missing key 'half_extents'" in error.message
    code, message = service_message(tmp_path)
    assert code == errors.SCHEMA_VIOLATION
    assert message.startswith(f"{path}:{line_of(path, 'ur5_pad:')}: surfaces/ur5_pad/half_extents:")


def test_missing_top_level_key(tmp_path):
    text = HANDOVER.read_text(encoding="utf-8")
    start = text.index("contacts:\n  C1:")
    end = text.index("collision:")
    path = tmp_path / "broken.yaml"
    path.write_text(text[:start] + text[end:], encoding="utf-8")
    error = load_error(tmp_path)
    assert error.code == errors.SCHEMA_VIOLATION
    assert_names(error, path, 1, "contacts")
    assert "missing key 'contacts'" in error.message


@pytest.mark.parametrize("old, new, needle, key", [
    ("    mu: 0.8\n    adhesion: 100.0\n  ur5_pad:", "    mu: 0.8 N\n    adhesion: 100.0\n  ur5_pad:",
     "mu: 0.8 N", "surfaces/panda_pad/mu"),
    ("    half_extents: [0.025, 0.025]", "    half_extents: [2.5cm, 0.025]",
     "half_extents: [2.5cm", "surfaces/ur5_pad/half_extents/0"),
    ("  tolerance: 0.05", "  tolerance: five centimetres", "tolerance:", "goal/tolerance"),
    ("margin: 0.01", "margin: [0.01]", "margin:", "collision/margin"),
], ids=["unit_text", "unit_in_list", "word", "list_for_number"])
def test_wrong_unit_type_names_file_line_and_key(tmp_path, old, new, needle, key):
    path = write_broken(tmp_path, old, new)
    error = load_error(tmp_path)
    assert error.code == errors.SCHEMA_VIOLATION
    assert_names(error, path, line_of(path, needle), key)
    assert "expected a number" in error.message
    if key.endswith("mu") or key.endswith("/0"):
        assert "SI units" in error.message  # "0.8 N", "2.5cm": a number written with its unit


def test_unknown_link_names_file_line_and_key(tmp_path):
    path = write_broken(tmp_path, "    link: tool0\n", "    link: tool_0\n")
    error = load_error(tmp_path)
    assert error.code == errors.UNKNOWN_LINK
    assert_names(error, path, line_of(path, "link: tool_0"), "surfaces/ur5_pad/link")
    assert "'tool_0'" in error.message and "tool0" in error.message  # the known links are listed
    code, message = service_message(tmp_path)
    assert code == errors.UNKNOWN_LINK
    assert message.startswith(f"{path}:{line_of(path, 'link: tool_0')}: surfaces/ur5_pad/link:")


def test_surface_off_the_link_names_file_line_and_key(tmp_path):
    # 0.5 m out of the flange instead of 2 mm (metres, not millimetres)
    path = write_broken(tmp_path, "placement: {position: [0.0, 0.0, 0.002]",
                        "placement: {position: [0.0, 0.0, 0.5]")
    error = load_error(tmp_path)
    assert error.code == errors.INVALID_SCENARIO
    assert_names(error, path, line_of(path, "position: [0.0, 0.0, 0.5]"),
                 "surfaces/ur5_pad/placement")
    assert "ur5_pad" in error.message and "off its link" in error.message
    # tool0 has no geometry of its own: measured against the body it is fixed to (wrist_3_link)
    assert "rigid body" in error.message


def test_surface_slightly_off_the_geometry_is_accepted(tmp_path):
    # 4 cm beyond the flange is still "on" it (SURFACE_TOLERANCE = 0.05 m)
    write_broken(tmp_path, "placement: {position: [0.0, 0.0, 0.002]",
                 "placement: {position: [0.0, 0.0, 0.04]")
    ModelLibrary(model_dirs=[CONFIG], scenario_dirs=[tmp_path]).load_scenario("broken")


# --------------------------------------------------------------------------------------------
# Other mistakes
# --------------------------------------------------------------------------------------------
def test_unknown_key_is_named_with_its_line(tmp_path):
    path = write_broken(tmp_path, "    adhesion: 100.0\n  ur5_pad:", "    adhesoin: 100.0\n  ur5_pad:")
    error = load_error(tmp_path)
    assert error.code == errors.SCHEMA_VIOLATION
    assert_names(error, path, line_of(path, "adhesoin"), "surfaces/panda_pad/adhesoin")
    assert "adhesion" in error.message  # the allowed keys are listed


def test_key_written_twice(tmp_path):
    path = write_broken(tmp_path, "  tolerance: 0.05\n", "  tolerance: 0.05\n  tolerance: 0.5\n")
    error = load_error(tmp_path)
    assert error.code == errors.INVALID_SCENARIO
    assert_names(error, path, line_of(path, "tolerance: 0.5"), "goal/tolerance")
    assert "twice" in error.message


def test_yaml_syntax_error_names_the_line(tmp_path):
    path = write_broken(tmp_path, "  tolerance: 0.05\n", "  tolerance: [0.05\n")
    error = load_error(tmp_path)
    assert error.code == errors.INVALID_SCENARIO
    assert error.path == str(path) and error.line >= line_of(path, "tolerance: [0.05")
    assert "not valid YAML" in error.message


def test_not_finite_number_is_named(tmp_path):
    path = write_broken(tmp_path, "margin: 0.01", "margin: .nan")
    error = load_error(tmp_path)
    assert error.code == errors.NOT_FINITE
    assert_names(error, path, line_of(path, "margin: .nan"), "collision/margin")


def test_unknown_contact_surface_and_entity_are_located(tmp_path):
    path = write_broken(tmp_path, "C2: {surfaces: [ur5_pad, box_bottom]}",
                        "C2: {surfaces: [ur5_pad, box_botom]}")
    error = load_error(tmp_path)
    assert error.code == errors.UNKNOWN_SURFACE
    assert_names(error, path, line_of(path, "box_botom"), "contacts/C2/surfaces/1")

    path = write_broken(tmp_path, "    entity: ur5\n", "    entity: ur10\n", name="broken2")
    error = load_error(tmp_path, "broken2")
    assert error.code == errors.UNKNOWN_ENTITY
    assert_names(error, path, line_of(path, "entity: ur10"), "surfaces/ur5_pad/entity")


def test_unknown_joint_in_initial_joints_is_located(tmp_path):
    path = write_broken(tmp_path, "wrist_3_joint: -0.613}", "wrist3_joint: -0.613}")
    error = load_error(tmp_path)
    assert error.code == errors.UNKNOWN_JOINT
    assert error.key == "entities/ur5/initial_joints/wrist3_joint"
    assert error.line == line_of(path, "wrist3_joint")


def test_model_outside_the_model_dirs_is_located(tmp_path):
    path = write_broken(tmp_path, "model: objects/box.urdf", "model: ../config/objects/box.urdf")
    error = load_error(tmp_path)
    assert error.code == errors.PATH_NOT_ALLOWED
    assert_names(error, path, line_of(path, "../config/objects/box.urdf"), "entities/box/model")


def test_every_scenario_in_config_is_valid():
    library = ModelLibrary(model_dirs=[CONFIG], scenario_dirs=[SCENARIOS])
    names = library.scenario_names()
    assert "panda_ur5_box_handover" in names
    for name in names:
        scenario = library.load_scenario(name)
        assert scenario["name"] == name


def test_inline_system_errors_keep_their_plain_key():
    """Only files get file:line; an inline system (a request's `system`) keeps its key path."""
    scenario = yaml.safe_load(HANDOVER.read_text(encoding="utf-8"))
    scenario["surfaces"]["ur5_pad"]["link"] = "tool_0"
    library = ModelLibrary(model_dirs=[CONFIG], scenario_dirs=[SCENARIOS])
    with pytest.raises(RequestError) as info:
        System(scenario, library)
    assert not isinstance(info.value, ScenarioFileError)
    assert info.value.code == errors.UNKNOWN_LINK and info.value.field == "surfaces/ur5_pad/link"


# --------------------------------------------------------------------------------------------
# Meshes and package:// URIs
# --------------------------------------------------------------------------------------------
def test_robot_meshes_become_cached_convex_hulls():
    library = ModelLibrary(model_dirs=[CONFIG], scenario_dirs=[SCENARIOS])
    scenario = library.load_scenario("panda_ur5_box_handover")
    first = System(scenario, library)
    meshes = [g for g in first.geometries if isinstance(g.shape, coal.Convex)]
    links = {(g.entity, g.link) for g in meshes}
    assert {("panda", f"panda_link{i}") for i in range(8)} | {("panda", "panda_hand")} <= links
    assert {("ur5", n) for n in ("base_link", "shoulder_link", "upper_arm_link", "forearm_link",
                                 "wrist_1_link", "wrist_2_link", "wrist_3_link")} <= links
    assert all(g.shape.num_points >= 4 for g in meshes)
    second = System(scenario, library)  # the hulls come from the cache: the same objects
    by_key = {(g.entity, g.link, g.index): g.shape for g in first.geometries}
    for item in second.geometries:
        if isinstance(item.shape, coal.Convex):
            assert item.shape is by_key[(item.entity, item.link, item.index)]
    assert len(system_module._HULLS) >= len(meshes)


def test_resolved_urdf_names_the_vetted_mesh_files():
    library = ModelLibrary(model_dirs=[CONFIG], scenario_dirs=[])
    _, xml, _ = library.resolve_model(PANDA, "entities/panda/model")
    collision = re.findall(r'filename="([^"]*collision[^"]*)"', xml)
    assert len(collision) == 9  # link0..link7 and the hand (the fingers are boxes)
    for path in collision:
        assert Path(path).is_absolute() and Path(path).is_file()
        assert Path(path).resolve().is_relative_to(CONFIG.resolve())
    # visual meshes are not in the repository (never read): left as they were
    assert "package://example-robot-data/robots/panda_description/meshes/visual/link0.dae" in xml


def _package_tree(tmp_path, mesh_target: Path | None = None):
    """models/my_robot/urdf/r.urdf naming package://my_robot/meshes/m.stl."""
    models = tmp_path / "models"
    (models / "my_robot" / "urdf").mkdir(parents=True)
    (models / "my_robot" / "meshes").mkdir()
    stl = ERD / "robots/panda_description/meshes/collision/hand.stl"
    if mesh_target is None:
        (models / "my_robot" / "meshes" / "m.stl").write_bytes(stl.read_bytes())
    else:
        mesh_target.parent.mkdir(parents=True, exist_ok=True)
        mesh_target.write_bytes(stl.read_bytes())
        os.symlink(mesh_target, models / "my_robot" / "meshes" / "m.stl")
    urdf = """<robot name="r"><link name="l"><inertial><mass value="1"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
      <collision><geometry><mesh filename="package://my_robot/meshes/m.stl"/></geometry></collision>
      </link></robot>"""
    (models / "my_robot" / "urdf" / "r.urdf").write_text(urdf)
    return models, urdf


def test_package_uri_resolves_to_the_enclosing_package_folder(tmp_path):
    models, _ = _package_tree(tmp_path)
    library = ModelLibrary(model_dirs=[models], scenario_dirs=[])
    _, xml, _ = library.resolve_model("my_robot/urdf/r.urdf", "entities/r/model")
    assert str((models / "my_robot" / "meshes" / "m.stl").resolve()) in xml


def test_package_uri_from_a_model_dir_and_inline(tmp_path):
    models, urdf = _package_tree(tmp_path)
    library = ModelLibrary(model_dirs=[models], scenario_dirs=[])
    # an inline URDF may name meshes as package://, found under a package directory
    _, xml, _ = library.resolve_model({"urdf": urdf}, "system/entities/r/model")
    assert str((models / "my_robot" / "meshes" / "m.stl").resolve()) in xml
    # but not by a relative path (nothing to be relative to)
    with pytest.raises(RequestError) as info:
        library.resolve_model({"urdf": urdf.replace("package://my_robot/", "")}, "m")
    assert info.value.code == errors.PATH_NOT_ALLOWED


def test_package_dirs_must_be_inside_the_model_dirs(tmp_path):
    models, urdf = _package_tree(tmp_path)
    with pytest.raises(RequestError) as info:
        ModelLibrary(model_dirs=[models], scenario_dirs=[], package_dirs=[tmp_path])
    assert info.value.code == errors.PATH_NOT_ALLOWED
    library = ModelLibrary(model_dirs=[models], scenario_dirs=[], package_dirs=[models])
    _, xml, _ = library.resolve_model({"urdf": urdf}, "m")
    assert "package://" not in xml


@pytest.mark.parametrize("uri", [
    "package://my_robot/../../outside.stl",
    "package://../outside.stl",
    "package:///etc/passwd",
    "package://my_robot/meshes/../../../outside.stl",
    "file:///etc/passwd",
    "http://example.com/m.stl",
    "/etc/passwd",
    "../outside.stl",
])
def test_mesh_uris_out_of_the_model_dirs_are_refused(tmp_path, uri):
    models, urdf = _package_tree(tmp_path)
    library = ModelLibrary(model_dirs=[models], scenario_dirs=[])
    path = models / "my_robot" / "urdf" / "r.urdf"
    path.write_text(urdf.replace("package://my_robot/meshes/m.stl", uri))
    with pytest.raises(RequestError) as info:
        library.resolve_model("my_robot/urdf/r.urdf", "entities/r/model")
    assert info.value.code == errors.PATH_NOT_ALLOWED, info.value


def test_package_mesh_symlinked_out_of_the_model_dirs_is_refused(tmp_path):
    models, _ = _package_tree(tmp_path, mesh_target=tmp_path / "outside" / "m.stl")
    library = ModelLibrary(model_dirs=[models], scenario_dirs=[])
    with pytest.raises(RequestError) as info:
        library.resolve_model("my_robot/urdf/r.urdf", "entities/r/model")
    assert info.value.code == errors.PATH_NOT_ALLOWED
    assert "outside the model directories" in info.value.message


def test_package_folder_symlinked_out_of_the_model_dirs_is_refused(tmp_path):
    """A model dir whose `example-robot-data` is a symlink to the installed wheel is refused:
    the copy in config/ is what keeps the meshes inside the model directories."""
    models = tmp_path / "models"
    models.mkdir()
    os.symlink(ERD, models / "example-robot-data")
    library = ModelLibrary(model_dirs=[models], scenario_dirs=[])
    with pytest.raises(RequestError) as info:
        library.resolve_model(PANDA, "entities/panda/model")
    assert info.value.code == errors.PATH_NOT_ALLOWED


def test_missing_collision_mesh_is_an_invalid_model(tmp_path):
    models, urdf = _package_tree(tmp_path)
    (models / "my_robot" / "meshes" / "m.stl").unlink()
    library = ModelLibrary(model_dirs=[models], scenario_dirs=[])
    with pytest.raises(RequestError) as info:
        library.resolve_model("my_robot/urdf/r.urdf", "entities/r/model")
    assert info.value.code == errors.INVALID_MODEL
    assert "not found" in info.value.message


# --------------------------------------------------------------------------------------------
# Where the robots come from
# --------------------------------------------------------------------------------------------
def test_robot_files_are_the_wheels_own():
    """config/example-robot-data holds byte-identical copies of the installed
    example-robot-data wheel's files (pinned in requirements.txt)."""
    wheel = Path(sysconfig.get_paths()["purelib"]) / "cmeel.prefix" / "share" / "example-robot-data"
    if not wheel.is_dir():
        pytest.skip("example-robot-data is not installed")
    copies = [p for p in ERD.rglob("*") if p.is_file() and p.name != "update_from_wheel.py"
              and p.name != "NOTICE.md"]
    assert copies
    for copy in copies:
        relative = copy.relative_to(ERD)
        assert filecmp.cmp(copy, wheel / relative, shallow=False), relative
    # only what the posture generator reads: URDFs, SRDFs, collision meshes (2.4 MB with
    # Talos and Baxter, of which Baxter's torso mesh is 0.7 MB), no visual meshes (tens of MB)
    assert sum(p.stat().st_size for p in copies) < 3_000_000


def test_continuous_joint_is_refused_with_advice(tmp_path):
    models = tmp_path / "models"
    (models / "robots").mkdir(parents=True)
    inertial = ('<inertial><mass value="1"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" '
                'iyz="0" izz="0.01"/></inertial>')
    (models / "robots" / "wheel.urdf").write_text(
        f'<robot name="w"><link name="a">{inertial}</link><link name="b">{inertial}</link>'
        '<joint name="spin" type="continuous"><parent link="a"/><child link="b"/>'
        '<axis xyz="0 0 1"/></joint></robot>')
    scenario = {"name": "w", "entities": {"w": {"kind": "fixed_robot", "model": "robots/wheel.urdf",
                                                "base": {"position": [0, 0, 0],
                                                         "quaternion": [0, 0, 0, 1]}}},
                "surfaces": {}, "contacts": {}}
    with pytest.raises(RequestError) as info:
        System(scenario, ModelLibrary(model_dirs=[models], scenario_dirs=[]))
    assert info.value.code == errors.INVALID_MODEL and "revolute" in info.value.message


def test_command_line_checker(tmp_path, capsys):
    from posture_generator.core.scenario_errors import main
    assert main([str(HANDOVER)]) == 0
    assert capsys.readouterr().out.startswith("ok ")
    path = write_broken(tmp_path, "    link: tool0\n", "    link: tool_0\n")
    assert main([str(path), "--model-dir", str(CONFIG)]) == 1
    err = capsys.readouterr().err
    assert err.startswith(f"UNKNOWN_LINK {path}:{line_of(path, 'link: tool_0')}: surfaces/ur5_pad/link:")
