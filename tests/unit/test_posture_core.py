"""Unit tests of the posture core: NLP derivatives, the System and the input checks.

Derivatives: the analytic Jacobian of every constraint block and the objective gradient, taken
exactly as Ipopt receives them (PostureNLP's sparse rows/cols/jac_values, q-columns already mapped
by dq_dx), are compared with central finite differences of `g` and `f` at seeded random points.
Finite-difference nonzeros must also stay inside the declared sparsity structure.
"""

from __future__ import annotations

import copy
import math
import os
from pathlib import Path

import numpy as np
import pytest
import yaml

from posture_generator.core import ModelLibrary, PostureGenerator, RequestError, System
from posture_generator.core import errors
from posture_generator.core.nlp import PostureNLP
from posture_generator.core.schemas import validate

REPO = Path(__file__).resolve().parents[2]
CONFIG = REPO / "config"
SCENARIOS = CONFIG / "scenarios"

BLOCK_KINDS = ("ContactPose", "PatchInside", "FrictionCones", "StaticTorques", "CollisionMargins")
N_POINTS = 3
RTOL = 1e-5           # |J_fd - J| <= RTOL * (1 + max |J| of the row)
FD_STEP = 1e-6        # relative to max(1, |x_i|)
FD_ZERO = 1e-9        # a finite-difference entry above this is a structural nonzero


def library() -> ModelLibrary:
    return ModelLibrary(model_dirs=[CONFIG], scenario_dirs=[SCENARIOS])


def build_system(lib: ModelLibrary, scenario) -> System:
    """A System from a scenario name or dict, through whichever API the core offers."""
    if isinstance(scenario, str):
        scenario = lib.load_scenario(scenario)
    if isinstance(scenario, System):
        return scenario
    if hasattr(lib, "system_from_dict"):
        return lib.system_from_dict(scenario)
    return System(scenario, lib)


def s1_dict() -> dict:
    with open(SCENARIOS / "seed_s1_one_platform.yaml", encoding="utf-8") as stream:
        return yaml.safe_load(stream)


# ---------------------------------------------------------------------------------------------
# Derivatives
# ---------------------------------------------------------------------------------------------

CASES = {
    # robot-object contacts, free-flyer object, object goal in the objective
    "s1_C1_C2": ("seed_s1_one_platform", ["C1", "C2"]),
    # floating robot on the environment, torque-only objective
    "biped_L_R": ("biped_standing", ["L", "R"]),
}


class Probe:
    """One NLP and, at each of N_POINTS random points, its analytic and finite-difference data."""

    def __init__(self, scenario: str, contact_ids: list[str], seed: int):
        lib = library()
        system = build_system(lib, scenario)
        contacts = [system.contacts[c] for c in contact_ids]
        goal_spec = system.scenario.get("goal")
        goal = None
        if goal_spec:
            goal = (system.entities[goal_spec["object"]].root_joint_id,
                    np.asarray(goal_spec["position"], float))
        pairs = system.collision_pairs(contacts)   # every candidate pair, near or not
        assert pairs, "the derivative test needs collision pairs"
        self.nlp = nlp = PostureNLP(system, contacts, system.q_default.copy(), {}, goal,
                                    system.scenario.get("weights", {}), pairs, system.margin)
        self.kinds = np.concatenate([[type(b).__name__] * b.size for b in nlp.blocks])
        self.structure = np.zeros((nlp.m, nlp.n), bool)
        self.structure[nlp.rows, nlp.cols] = True
        rng = np.random.default_rng(seed)
        self.points = []
        while len(self.points) < N_POINTS:
            x = self._random_point(rng, contacts)
            if self._near_log_singularity(x):
                continue
            self.points.append(self._measure(x))

    def _random_point(self, rng, contacts):
        nlp = self.nlp
        nv = nlp.layout.nv
        x = np.zeros(nlp.n)
        x[:nv] = rng.normal(0.0, 0.2, nv)
        for contact in contacts:
            x[nlp.layout.location(contact.id)] = rng.uniform(-0.05, 0.05, 3)
            x[nlp.layout.forces(contact.id)] = rng.normal(0.0, 30.0, 12)
        return x

    def _near_log_singularity(self, x) -> bool:
        """log3 is not differentiable at a rotation by pi: keep the points away from it."""
        nlp = self.nlp
        nlp._cached_key = None
        nlp._evaluate(x)
        start = 0
        for block in nlp.blocks:
            if type(block).__name__ == "ContactPose":
                if np.linalg.norm(nlp.g[start + 3:start + 6]) > 2.8:
                    return True
            start += block.size
        return False

    def _measure(self, x):
        nlp = self.nlp
        nlp._cached_key = None
        nlp._evaluate(x)
        jac = np.zeros((nlp.m, nlp.n))
        jac[nlp.rows, nlp.cols] = nlp.jac_values
        grad = np.array(nlp.grad, float)
        jac_fd = np.zeros_like(jac)
        grad_fd = np.zeros(nlp.n)
        for i in range(nlp.n):
            h = FD_STEP * max(1.0, abs(x[i]))
            xp, xm = x.copy(), x.copy()
            xp[i] += h
            xm[i] -= h
            nlp._evaluate(xp)
            gp, fp = nlp.g.copy(), float(nlp.f)
            nlp._evaluate(xm)
            gm, fm = nlp.g.copy(), float(nlp.f)
            jac_fd[:, i] = (gp - gm) / (2.0 * h)
            grad_fd[i] = (fp - fm) / (2.0 * h)
        return {"x": x, "jac": jac, "jac_fd": jac_fd, "grad": grad, "grad_fd": grad_fd}


@pytest.fixture(scope="module", params=sorted(CASES))
def probe(request):
    scenario, contact_ids = CASES[request.param]
    return Probe(scenario, contact_ids, seed=20240 + len(request.param))


def test_structure_is_consistent(probe):
    nlp = probe.nlp
    assert nlp.structure.shape == (nlp.m, nlp.n)
    assert len(nlp.rows) == len(nlp.cols)
    assert len(nlp.cl) == len(nlp.cu) == nlp.m
    assert set(probe.kinds) == set(BLOCK_KINDS)
    for point in probe.points:
        assert len(point["jac"][nlp.rows, nlp.cols]) == len(nlp.rows)
        assert np.all(np.isfinite(point["jac"]))


@pytest.mark.parametrize("kind", BLOCK_KINDS)
def test_block_jacobian_matches_finite_differences(probe, kind):
    rows = probe.kinds == kind
    assert rows.any()
    for index, point in enumerate(probe.points):
        jac, jac_fd = point["jac"][rows], point["jac_fd"][rows]
        scale = 1.0 + np.abs(jac).max(axis=1, keepdims=True)
        error = np.abs(jac - jac_fd) / scale
        if error.max() > RTOL:
            r, c = np.unravel_index(np.argmax(error), error.shape)
            row = np.nonzero(rows)[0][r]
            pytest.fail(f"{kind} at point {index}: row {row}, column {c}: analytic "
                        f"{jac[r, c]:.9g}, finite differences {jac_fd[r, c]:.9g} "
                        f"(relative error {error.max():.2e})")


@pytest.mark.parametrize("kind", BLOCK_KINDS)
def test_finite_difference_nonzeros_inside_structure(probe, kind):
    rows = probe.kinds == kind
    for index, point in enumerate(probe.points):
        outside = (np.abs(point["jac_fd"]) > FD_ZERO) & ~probe.structure
        outside &= rows[:, None]
        if outside.any():
            r, c = np.argwhere(outside)[0]
            pytest.fail(f"{kind} at point {index}: {outside.sum()} nonzero(s) outside the "
                        f"declared structure, e.g. row {r}, column {c} "
                        f"(d g/dx = {point['jac_fd'][r, c]:.3g})")


def test_objective_gradient_matches_finite_differences(probe):
    for index, point in enumerate(probe.points):
        grad, grad_fd = point["grad"], point["grad_fd"]
        error = np.abs(grad - grad_fd) / (1.0 + np.abs(grad).max())
        assert error.max() <= RTOL, (
            f"objective gradient at point {index}, variable {int(np.argmax(error))}: analytic "
            f"{grad[np.argmax(error)]:.9g}, finite differences {grad_fd[np.argmax(error)]:.9g}")


HESSIAN_RTOL = 1e-4   # |H_fd - H| <= HESSIAN_RTOL * (1 + max |H|); gravity is itself differenced


def _lagrangian_gradient(nlp, x, multipliers, objective_factor):
    nlp._cached_key = None
    nlp._evaluate(x)
    return objective_factor * nlp.grad + np.bincount(
        nlp.cols, weights=nlp.jac_values * multipliers[nlp.rows], minlength=nlp.n)


@pytest.mark.parametrize("part", ["objective"] + [k for k in BLOCK_KINDS if k != "CollisionMargins"])
def test_lagrangian_hessian_matches_finite_differences(probe, part):
    """The exact Hessian (option hessian: exact), one part of the Lagrangian at a time, against
    central differences of the analytic gradient and Jacobian. Collision rows are left out: their
    curvature is the fixed-core-point approximation (constraints.CollisionMargins.add_hessian)."""
    nlp = probe.nlp
    rng = np.random.default_rng(7)
    for index, point in enumerate(probe.points):
        x = point["x"]
        multipliers = np.where(probe.kinds == part, rng.normal(size=nlp.m), 0.0)
        objective_factor = 0.7 if part == "objective" else 0.0
        nlp._cached_key = None
        hessian = nlp.lagrangian_hessian(x, multipliers, objective_factor)
        hessian_fd = np.zeros_like(hessian)
        for i in range(nlp.n):
            h = FD_STEP * max(1.0, abs(x[i]))
            xp, xm = x.copy(), x.copy()
            xp[i] += h
            xm[i] -= h
            hessian_fd[:, i] = (_lagrangian_gradient(nlp, xp, multipliers, objective_factor)
                                - _lagrangian_gradient(nlp, xm, multipliers, objective_factor)) / (2 * h)
        hessian_fd = 0.5 * (hessian_fd + hessian_fd.T)
        error = np.abs(hessian - hessian_fd) / (1.0 + np.abs(hessian_fd).max())
        r, c = np.unravel_index(np.argmax(error), error.shape)
        assert error.max() <= HESSIAN_RTOL, (
            f"{part} at point {index}: entry ({r}, {c}) analytic {hessian[r, c]:.9g}, finite "
            f"differences {hessian_fd[r, c]:.9g} (relative error {error.max():.2e})")
        assert np.abs(hessian_fd).max() > 1e-6, f"{part}: the check saw no curvature at all"


def test_hessian_structure_is_the_lower_triangle(probe):
    nlp = probe.nlp
    rows, cols = nlp.hessianstructure()
    assert len(rows) == nlp.n * (nlp.n + 1) // 2 and np.all(rows >= cols)
    values = nlp.hessian(probe.points[0]["x"], np.ones(nlp.m), 1.0)
    assert values.shape == rows.shape and np.all(np.isfinite(values))


def test_objective_has_its_terms(probe):
    """The s1 probe exercises the object-distance term, both exercise the torque term."""
    nlp = probe.nlp
    nlp._cached_key = None
    nlp._evaluate(probe.points[0]["x"])
    assert nlp.terms["torque"] > 0.0
    if nlp.goal is not None:
        assert nlp.terms["object_distance"] > 0.0


# ---------------------------------------------------------------------------------------------
# System: collision pairs
# ---------------------------------------------------------------------------------------------


def _pair_names(system, pairs):
    names = set()
    for i, k in pairs:
        a, b = system.geometries[i], system.geometries[k]
        names.add(frozenset([f"{a.entity}/{a.link}", f"{b.entity}/{b.link}"]))
    return names


def _pair(a, b):
    return frozenset([a, b])


@pytest.fixture(scope="module")
def s1_system():
    return build_system(library(), "seed_s1_one_platform")


@pytest.fixture(scope="module")
def biped_system():
    return build_system(library(), "biped_standing")


def test_collision_pairs_adjacent_links_excluded(s1_system):
    names = _pair_names(s1_system, s1_system.collision_pairs([]))
    assert _pair("platform/left_link3", "platform/left_link4") not in names      # one joint apart
    assert _pair("platform/left_link7", "platform/left_pad") not in names        # same body
    assert _pair("platform/base", "platform/left_link0") not in names            # both fixed
    assert _pair("platform/left_link3", "platform/left_link5") in names          # two joints apart


def test_collision_pairs_distinct_arms_included(s1_system):
    names = _pair_names(s1_system, s1_system.collision_pairs([]))
    assert _pair("platform/left_link4", "platform/right_link4") in names
    assert _pair("platform/left_pad", "platform/right_pad") in names
    assert _pair("platform/left_link5", "stick/stick") in names
    assert _pair("platform/left_link4", "floor/floor") in names


def test_collision_pairs_active_contact_bodies_excluded(s1_system):
    system = s1_system
    c1, c2 = system.contacts["C1"], system.contacts["C2"]
    free = _pair_names(system, system.collision_pairs([]))
    with_c1 = _pair_names(system, system.collision_pairs([c1]))
    with_c2 = _pair_names(system, system.collision_pairs([c2]))
    left, right = _pair("platform/left_pad", "stick/stick"), _pair("platform/right_pad", "stick/stick")
    assert left in free and right in free
    assert left not in with_c1 and right in with_c1
    assert right not in with_c2 and left in with_c2
    # the whole body that carries the pad touches the stick, not only the pad's own geometry
    assert _pair("platform/left_link7", "stick/stick") not in with_c1
    assert _pair("platform/left_link6", "stick/stick") in with_c1


def test_collision_pairs_floating_robot_on_environment(biped_system):
    system = biped_system
    free = _pair_names(system, system.collision_pairs([]))
    standing = _pair_names(system, system.collision_pairs(
        [system.contacts["L"], system.contacts["R"]]))
    for side in ("left", "right"):
        assert _pair(f"biped/{side}_foot", "floor/floor") in free
        assert _pair(f"biped/{side}_foot", "floor/floor") not in standing
        assert _pair(f"biped/{side}_thigh", f"biped/{side}_shin") not in free   # knee: adjacent
        assert _pair("biped/pelvis", f"biped/{side}_thigh") in free             # three joints
        assert _pair(f"biped/{side}_shin", "floor/floor") in standing
    assert _pair("biped/left_foot", "biped/right_foot") in standing
    assert _pair("biped/left_shin", "biped/right_shin") in standing


@pytest.mark.parametrize("scenario", ["seed_s2_two_platforms", "biped_standing",
                                      "panda_ur5_box_handover"])
def test_pairs_closer_than_a_threshold_are_the_ones_coal_finds(scenario):
    """The bounding-sphere shortcut must not change which pairs count as close: at random
    configurations (boxes, capsules and mesh hulls, near and penetrating), the pairs it keeps
    are exactly those whose coal distance is below each threshold."""
    from posture_generator.core.constraints import PairDistances
    from posture_generator.core.kinematics import Kinematics
    system = build_system(library(), scenario)
    pairs = system.collision_pairs([])
    distances = PairDistances(system)
    rng = np.random.default_rng(7)
    model = system.model
    lower = np.maximum(model.lowerPositionLimit, -np.pi)
    upper = np.minimum(model.upperPositionLimit, np.pi)
    checked = 0
    for _ in range(5):
        dq = np.zeros(model.nv)
        for joint_id in range(1, model.njoints):
            joint = model.joints[joint_id]
            if joint.nq == 1:
                target = rng.uniform(lower[joint.idx_q], upper[joint.idx_q])
                dq[joint.idx_v] = target - system.q_default[joint.idx_q]
            else:   # a free body: moved and turned by up to 0.3 m / 0.5 rad
                dq[joint.idx_v:joint.idx_v + 3] = rng.uniform(-0.3, 0.3, 3)
                dq[joint.idx_v + 3:joint.idx_v + 6] = rng.uniform(-0.5, 0.5, 3)
        kin = Kinematics(system, system.q_default, dq)
        exact = PairDistances(system).distances(kin, pairs)
        for threshold in (-0.02, 0.0, system.margin, system.margin + 0.15, 0.5):
            expected = [p for p, d in zip(pairs, exact) if d < threshold]
            assert distances.closer_than(kin, pairs, threshold) == expected
            checked += len(expected)
    assert checked > 0   # the configurations bring some pairs close


def test_collision_pairs_scenario_exclusions():
    scenario = s1_dict()
    scenario["collision"]["exclude"] = [["platform/left_link4", "platform/right_link4"]]
    system = build_system(library(), scenario)
    names = _pair_names(system, system.collision_pairs([]))
    assert _pair("platform/left_link4", "platform/right_link4") not in names
    assert _pair("platform/left_link5", "platform/right_link4") in names


# ---------------------------------------------------------------------------------------------
# System: posture validation
# ---------------------------------------------------------------------------------------------


def test_unknown_contact(s1_system):
    with pytest.raises(RequestError) as info:
        s1_system.check_posture(["C1", "C9"], "contacts")
    assert info.value.code == errors.UNKNOWN_CONTACT
    assert info.value.field == "contacts/1"
    with pytest.raises(RequestError) as info:
        PostureGenerator(s1_system).solve({"scenario": "seed_s1_one_platform", "contacts": ["C9"]})
    assert info.value.code == errors.UNKNOWN_CONTACT
    assert info.value.field == "contacts/0"


def test_unknown_contact_in_scenario_posture():
    scenario = s1_dict()
    scenario["final_posture"] = ["C7"]
    with pytest.raises(RequestError) as info:
        build_system(library(), scenario)
    assert info.value.code == errors.UNKNOWN_CONTACT
    assert info.value.field == "final_posture/0"


def test_surface_reused():
    scenario = s1_dict()
    scenario["contacts"]["C3"] = {"surfaces": ["left_pad", "stick_top_b"]}   # left_pad again
    system = build_system(library(), scenario)
    system.check_posture(["C1", "C2"])                                       # fine
    with pytest.raises(RequestError) as info:
        system.check_posture(["C1", "C3"], "contacts")
    assert info.value.code == errors.SURFACE_REUSED
    assert info.value.field == "contacts/1"
    with pytest.raises(RequestError) as info:
        PostureGenerator(system).solve({"scenario": "x", "contacts": ["C2", "C3"]})  # stick_top_b
    assert info.value.code == errors.SURFACE_REUSED


def test_fixed_location_of_a_contact_not_requested(s1_system):
    with pytest.raises(RequestError) as info:
        PostureGenerator(s1_system).solve({
            "scenario": "seed_s1_one_platform", "contacts": ["C1"],
            "fixed_locations": {"C2": {"x": 0.0, "y": 0.0, "theta": 0.0}}})
    assert info.value.code == errors.UNKNOWN_CONTACT
    assert info.value.field == "fixed_locations/C2"


# ---------------------------------------------------------------------------------------------
# ModelLibrary: where models and scenarios may come from
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("path", [
    str(CONFIG / "objects" / "stick.urdf"),                # absolute (and existing)
    "/etc/passwd",
    "../config/objects/stick.urdf",
    "objects/../objects/stick.urdf",
    "file:///etc/passwd",
    "file://objects/stick.urdf",
])
def test_model_path_not_allowed(path):
    with pytest.raises(RequestError) as info:
        library().resolve_model(path, "entities/stick/model")
    assert info.value.code == errors.PATH_NOT_ALLOWED
    assert info.value.field == "entities/stick/model"


def test_model_path_not_allowed_through_a_scenario():
    scenario = s1_dict()
    scenario["entities"]["stick"]["model"] = "../config/objects/stick.urdf"
    with pytest.raises(RequestError) as info:
        build_system(library(), scenario)
    assert info.value.code == errors.PATH_NOT_ALLOWED
    assert info.value.field == "entities/stick/model"


def test_symlink_out_of_the_model_dir(tmp_path):
    outside = tmp_path / "outside"
    outside.mkdir()
    (outside / "stick.urdf").write_text((CONFIG / "objects" / "stick.urdf").read_text())
    models = tmp_path / "models"
    (models / "objects").mkdir(parents=True)
    os.symlink(outside / "stick.urdf", models / "objects" / "stick.urdf")
    os.symlink(outside, models / "elsewhere")
    lib = ModelLibrary(model_dirs=[models], scenario_dirs=[])
    for path in ("objects/stick.urdf", "elsewhere/stick.urdf"):
        with pytest.raises(RequestError) as info:
            lib.resolve_model(path, "entities/stick/model")
        assert info.value.code == errors.PATH_NOT_ALLOWED, path


def test_symlink_inside_the_model_dir_is_fine(tmp_path):
    models = tmp_path / "models"
    (models / "objects").mkdir(parents=True)
    (models / "objects" / "real.urdf").write_text((CONFIG / "objects" / "stick.urdf").read_text())
    os.symlink(models / "objects" / "real.urdf", models / "objects" / "stick.urdf")
    label, xml, _ = ModelLibrary(model_dirs=[models], scenario_dirs=[]).resolve_model(
        "objects/stick.urdf", "entities/stick/model")
    assert label == "objects/stick.urdf" and "<robot" in xml


def test_mesh_reference_out_of_the_model_dir():
    xml = (CONFIG / "objects" / "stick.urdf").read_text().replace(
        '<box size="1 0.05 0.05"/>', '<mesh filename="file:///etc/stick.stl"/>')
    with pytest.raises(RequestError) as info:
        library().resolve_model({"urdf": xml}, "entities/stick/model")
    assert info.value.code == errors.PATH_NOT_ALLOWED


@pytest.mark.parametrize("name", ["no_such_scenario", "../scenarios/seed_s1_one_platform",
                                  "/etc/passwd", "seed_s1_one_platform.yaml", ""])
def test_unknown_scenario(name):
    with pytest.raises(RequestError) as info:
        library().load_scenario(name)
    assert info.value.code == errors.UNKNOWN_SCENARIO
    assert info.value.field == "scenario"


def test_scenarios_in_config_load():
    lib = library()
    assert {"seed_s1_one_platform", "biped_standing"} <= set(lib.scenario_names())
    for name in lib.scenario_names():
        system = build_system(lib, name)
        assert system.contacts


def test_inline_urdf_not_xml():
    scenario = s1_dict()
    scenario["entities"]["stick"]["model"] = {"urdf": "<robot name='stick'><link name='stick'>"}
    with pytest.raises(RequestError) as info:
        build_system(library(), scenario)
    assert info.value.code == errors.INVALID_MODEL
    assert info.value.field == "entities/stick/model"


def test_inline_urdf_is_accepted():
    scenario = s1_dict()
    scenario["entities"]["stick"]["model"] = {
        "urdf": (CONFIG / "objects" / "stick.urdf").read_text()}
    system = build_system(library(), scenario)
    assert system.entities["stick"].model_label == "inline"
    assert math.isclose(system.entities["stick"].mass, 1.0)


# ---------------------------------------------------------------------------------------------
# Request validation
# ---------------------------------------------------------------------------------------------


def _request():
    return {"scenario": "seed_s1_one_platform", "contacts": ["C1"],
            "fixed_locations": {"C1": {"x": 0.1, "y": 0.0, "theta": 0.0}},
            "options": {"time_limit_s": 5.0}}


def test_valid_request_passes():
    validate(_request(), "solve_posture_request")


@pytest.mark.parametrize("where", ["fixed_locations", "options", "goal"])
@pytest.mark.parametrize("value", [float("nan"), float("inf"), -float("inf")])
def test_non_finite_request(where, value):
    request = copy.deepcopy(_request())
    if where == "fixed_locations":
        request["fixed_locations"]["C1"]["y"] = value
        field = "fixed_locations/C1/y"
    elif where == "options":
        request["options"]["time_limit_s"] = value
        field = "options/time_limit_s"
    else:
        request["goal"] = {"object": "stick", "position": [0.5, value, 0.4]}
        field = "goal/position/1"
    with pytest.raises(RequestError) as info:
        validate(request, "solve_posture_request")
    assert info.value.code == errors.NOT_FINITE
    assert field in info.value.field


def test_schema_violation_names_the_field():
    request = _request()
    request["contacts"] = "C1"
    with pytest.raises(RequestError) as info:
        validate(request, "solve_posture_request")
    assert info.value.code == errors.SCHEMA_VIOLATION
    assert "contacts" in info.value.field
