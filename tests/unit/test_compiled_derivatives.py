"""The compiled derivatives (core/symbolic.py, compiled.py, compiled_parts.py) against Pinocchio,
against the Python callbacks they replace, and against finite differences.

Compiled models come from the machine's cache (scripts/setup.sh builds the shipped scenarios'
models); a test that needs a build of its own uses a small inline robot, which compiles in a few
seconds, and a cache directory of its own.
"""
from __future__ import annotations

import copy
import os
from pathlib import Path

import numpy as np
import pytest

from posture_generator.core import ModelLibrary, PostureGenerator, System
from posture_generator.core import compiled as compiled_module
from posture_generator.core.compiled import CompiledModels, ModelView, model_spec, spec_key
from posture_generator.core.constraints import PairDistances
from posture_generator.core.kinematics import Kinematics
from posture_generator.core.nlp import PostureNLP
from posture_generator.core.symbolic import SymbolicModel

REPO = Path(__file__).resolve().parents[2]
CONFIG = REPO / "config"
SCENARIOS = sorted(p.stem for p in (CONFIG / "scenarios").glob("*.yaml"))
CASES = {"s1_C1_C2": ("seed_s1_one_platform", ["C1", "C2"]),
         "s2_C2_C3": ("seed_s2_two_platforms", ["C2", "C3"]),
         "biped_L_R": ("biped_standing", ["L", "R"]),
         # a reduced model (locked joints) on a free flyer: Talos's feet and a hand on the box,
         # its step (the goal on the robot's own base), Baxter's two grippers on the box
         "talos_C0_L_R": ("talos_box_handover", ["C0", "L", "R"]),
         "talos_step_L": ("talos_one_step", ["L"]),
         "baxter_C0_C1": ("baxter_box_handover", ["C0", "C1"])}
FD_STEP = 1e-6


def library():
    return ModelLibrary([CONFIG], [CONFIG / "scenarios"])


_SYSTEMS = {}


def system_of(name):
    if name not in _SYSTEMS:
        lib = library()
        _SYSTEMS[name] = System(lib.load_scenario(name), lib)
    return _SYSTEMS[name]


_MODELS = CompiledModels()   # the machine's cache, whatever CONTACT_PLANNING_DERIVATIVES says


def compiled_of(system):
    spec = model_spec(system)
    model = _MODELS.wait(spec, spec_key(spec))
    assert model is not None, _MODELS.failure(spec_key(spec))
    return model.fresh()


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_symbolic_kinematics_match_pinocchio(scenario):
    """Placements, world joint columns and gravity torques of every joint kind the scenarios
    use (revolute about x/y/z and unaligned axes, prismatic along y and an unaligned axis, free
    flyers) at random configurations, against Pinocchio's own algorithms."""
    system = system_of(scenario)
    SymbolicModel(system.model).check(ModelView(model_spec(system)), points=4, tolerance=1e-10)


def test_symbolic_check_refuses_a_model_it_does_not_reproduce():
    system = system_of("seed_s1_one_platform")
    view = ModelView(model_spec(system))
    symbolic = SymbolicModel(view.model)
    symbolic.translations[3] = symbolic.translations[3] + 1e-6   # a wrong placement
    with pytest.raises(ValueError, match="placements"):
        symbolic.check(view)


class Pair:
    """The Python and the compiled NLP of one contact set, with the near collision pairs."""

    def __init__(self, scenario, contact_ids, seed=3):
        system = self.system = system_of(scenario)
        contacts = [system.contacts[c] for c in contact_ids]
        goal_spec = system.scenario.get("goal")
        goal = None if not goal_spec else (system.entities[goal_spec["object"]].root_joint_id,
                                          np.asarray(goal_spec["position"], float))
        kin = Kinematics(system, system.q_default, np.zeros(system.model.nv))
        pairs = PairDistances(system).closer_than(kin, system.collision_pairs(contacts),
                                                  system.margin + 0.3)
        assert pairs
        args = (system, contacts, system.q_default.copy(), {}, goal,
                system.scenario.get("weights", {}), pairs, system.margin)
        self.python = PostureNLP(*args)
        self.compiled = PostureNLP(*args, compiled=compiled_of(system))
        rng = np.random.default_rng(seed)
        self.points = []
        nlp = self.python
        while len(self.points) < 3:
            x = np.zeros(nlp.n)
            x[:nlp.layout.nv] = rng.normal(0.0, 0.2, nlp.layout.nv)
            for contact in contacts:
                x[nlp.layout.location(contact.id)] = rng.uniform(-0.05, 0.05, 3)
                x[nlp.layout.forces(contact.id)] = rng.normal(0.0, 30.0, 12)
            if not self._near_log_singularity(x):
                self.points.append(x)
        self.multipliers = rng.normal(size=nlp.m)

    def _near_log_singularity(self, x):
        nlp = self.python
        nlp._cached_key = None
        nlp._evaluate(x)
        rows = np.arange(nlp.m)
        pose = np.concatenate([rows[18 * k + 3:18 * k + 6] for k in range(len(nlp.contacts))])
        return np.abs(nlp.g[pose]).max() > 2.8

    @property
    def smooth_rows(self):
        return self.compiled.m - self.compiled.collisions.size


def central_differences(function, x):
    """Columns (f(x + h e_i) - f(x - h e_i)) / 2h of a vector function."""
    columns = []
    for i in range(len(x)):
        h = FD_STEP * max(1.0, abs(x[i]))
        xp, xm = x.copy(), x.copy()
        xp[i] += h
        xm[i] -= h
        columns.append((function(xp) - function(xm)) / (2 * h))
    return np.column_stack(columns)


def constraint_values(nlp):
    def values(x):
        nlp._cached_key = None
        nlp._evaluate(x)
        return nlp.g.copy()
    return values


def dense_jacobian(nlp, x):
    nlp._cached_key = None
    nlp._evaluate(x)
    jac = np.zeros((nlp.m, nlp.n))
    jac[nlp.rows, nlp.cols] = nlp.jac_values
    return jac


def lagrangian_gradient(nlp, x, multipliers, objective_factor):
    nlp._cached_key = None
    nlp._evaluate(x)
    return objective_factor * nlp.grad + np.bincount(
        nlp.cols, weights=nlp.jac_values * multipliers[nlp.rows], minlength=nlp.n)


@pytest.fixture(scope="module", params=sorted(CASES))
def pair(request):
    return Pair(*CASES[request.param])


def test_compiled_rows_and_jacobian_match_the_python_callbacks(pair):
    for x in pair.points:
        python_jac, compiled_jac = dense_jacobian(pair.python, x), dense_jacobian(pair.compiled, x)
        scale = 1.0 + np.abs(python_jac).max()
        assert np.abs(pair.python.g - pair.compiled.g).max() <= 1e-10 * (1 + np.abs(pair.python.g).max())
        assert abs(pair.python.f - pair.compiled.f) <= 1e-12 * (1 + abs(pair.python.f))
        assert np.abs(pair.python.grad - pair.compiled.grad).max() <= 1e-10 * (
            1 + np.abs(pair.python.grad).max())
        assert np.abs(python_jac - compiled_jac).max() <= 1e-12 * scale
        assert np.allclose(pair.python.torque, pair.compiled.torque, atol=1e-10)


def test_compiled_jacobian_against_finite_differences(pair):
    nlp = pair.compiled
    for x in pair.points:
        jac = dense_jacobian(nlp, x)
        fd = central_differences(constraint_values(nlp), x)
        rows = slice(0, pair.smooth_rows)
        error = np.abs(jac[rows] - fd[rows]) / (1.0 + np.abs(jac[rows]).max(axis=1, keepdims=True))
        assert error.max() <= 1e-5
        structure = np.zeros((nlp.m, nlp.n), bool)
        structure[nlp.rows, nlp.cols] = True
        assert not np.any((np.abs(fd) > 1e-9) & ~structure), "a nonzero outside the structure"


def test_compiled_structures_are_the_true_sparsity(pair):
    """Fewer Jacobian entries than the Python blocks declare, and a sparse Hessian (the Python
    exact Hessian is declared dense)."""
    python, compiled = pair.python, pair.compiled
    assert len(compiled.rows) < len(python.rows)
    assert len(compiled.hessian_rows) < python.n * (python.n + 1) // 2
    assert np.all(compiled.hessian_rows >= compiled.hessian_cols)


@pytest.mark.parametrize("part", ["objective", "constraints"])
def test_compiled_hessian_of_the_smooth_part_against_finite_differences(pair, part):
    """sigma Hess f + sum lambda_i Hess g_i over the smooth rows, exact: central differences of
    the compiled gradient and Jacobian."""
    nlp = pair.compiled
    multipliers = pair.multipliers.copy()
    multipliers[pair.smooth_rows:] = 0.0
    if part == "objective":
        multipliers[:] = 0.0
    sigma = 0.7 if part == "objective" else 0.0
    for x in pair.points:
        nlp._cached_key = None
        hessian = nlp.lagrangian_hessian(x, multipliers, sigma)
        fd = central_differences(lambda y: lagrangian_gradient(nlp, y, multipliers, sigma), x)
        fd = 0.5 * (fd + fd.T)
        error = np.abs(hessian - fd) / (1.0 + np.abs(fd).max())
        assert error.max() <= 1e-6, f"relative error {error.max():.2e}"
        assert np.abs(fd).max() > 1e-6


def test_compiled_hessian_matches_the_python_hessian(pair):
    """Smooth part to the Python Hessian's own precision (its gravity part is differenced)."""
    multipliers = pair.multipliers.copy()
    multipliers[pair.smooth_rows:] = 0.0
    for x in pair.points:
        python = pair.python.lagrangian_hessian(x, multipliers, 0.7)
        compiled = pair.compiled.lagrangian_hessian(x, multipliers, 0.7)
        assert np.abs(python - compiled).max() <= 1e-6 * (1 + np.abs(python).max())


def test_compiled_collision_curvature_is_the_fixed_core_point_model(pair, monkeypatch):
    """The collision rows' Hessian: the distance |c2 - c1| - r1 - r2 (capsules, spheres) or
    n . (p2 - p1) (boxes) between witness cores held fixed on their bodies, differenced twice
    through Pinocchio's forward kinematics."""
    import pinocchio as pin

    import posture_generator.core.constraints as constraints
    monkeypatch.setattr(constraints, "CURVATURE_DISTANCE", 10.0)   # every pair counts
    nlp, system = pair.compiled, pair.system
    start = pair.smooth_rows
    multipliers = np.zeros(nlp.m)
    multipliers[start:] = pair.multipliers[start:]
    x = pair.points[0]
    nlp._cached_key = None
    hessian = nlp.lagrangian_hessian(x, multipliers, 0.0)[:nlp.layout.nv, :nlp.layout.nv]
    lam, normals, core1, core2, radii, index = nlp.collisions.near_cores(multipliers[start:])
    kin, collisions = nlp.kin, nlp.collisions
    first, second = collisions.joint_first[index], collisions.joint_second[index]

    def local(points, joints):
        return [kin.joint_placements[int(j)].actInv(p) if j else p for p, j in zip(points, joints)]
    local1, local2 = local(core1, first), local(core2, second)
    data = system.model.createData()

    def distance_model(dq):
        pin.forwardKinematics(system.model, data, pin.integrate(system.model, nlp.q_ref, dq))
        total = 0.0
        for k in range(len(index)):
            p1 = data.oMi[int(first[k])].act(local1[k]) if first[k] else local1[k]
            p2 = data.oMi[int(second[k])].act(local2[k]) if second[k] else local2[k]
            total += lam[k] * (np.linalg.norm(p2 - p1) if radii[k] > 0 else normals[k] @ (p2 - p1))
        return total
    nv, h = nlp.layout.nv, 1e-4
    dq = x[:nv]
    expected = np.zeros((nv, nv))
    steps = np.eye(nv) * h
    for i in range(nv):
        for j in range(i + 1):
            expected[i, j] = expected[j, i] = (
                distance_model(dq + steps[i] + steps[j]) - distance_model(dq + steps[i] - steps[j])
                - distance_model(dq - steps[i] + steps[j])
                + distance_model(dq - steps[i] - steps[j])) / (4 * h * h)
    assert np.abs(hessian - expected).max() <= 1e-5 * (1 + np.abs(expected).max())
    assert np.abs(expected).max() > 1e-3


# --- the cache and the background build --------------------------------------------------------
TINY_ROBOT = """<robot name="tiny">
  <link name="base"><collision><geometry><box size="0.2 0.2 0.1"/></geometry></collision></link>
  <link name="arm"><inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin xyz="0 0 0.25"/><geometry><cylinder radius="0.04" length="0.5"/></geometry></collision></link>
  <link name="tip"><inertial><mass value="0.5"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin xyz="0 0 0.2"/><geometry><cylinder radius="0.03" length="0.4"/></geometry></collision></link>
  <joint name="j1" type="revolute"><parent link="base"/><child link="arm"/><axis xyz="0 1 0"/>
    <limit lower="-2" upper="2" effort="100" velocity="1"/></joint>
  <joint name="j2" type="prismatic"><parent link="arm"/><child link="tip"/><origin xyz="0 0 0.5"/>
    <axis xyz="0 0 1"/><limit lower="0" upper="0.3" effort="100" velocity="1"/></joint>
</robot>"""
TINY_BOX = """<robot name="box"><link name="box"><inertial><mass value="0.3"/>
  <inertia ixx="0.001" iyy="0.001" izz="0.001" ixy="0" ixz="0" iyz="0"/></inertial>
  <collision><geometry><box size="0.1 0.1 0.1"/></geometry></collision></link></robot>"""


def tiny_scenario(box_mass="0.3"):
    return {"name": "tiny",
            "entities": {"robot": {"kind": "fixed_robot", "model": {"urdf": TINY_ROBOT},
                                   "base": {"position": [0.0, 0.0, 0.0], "quaternion": [0.0, 0.0, 0.0, 1.0]}},
                         "box": {"kind": "object", "model": {"urdf": TINY_BOX.replace("0.3", box_mass)},
                                 "base": {"position": [0.0, 0.0, 1.0], "quaternion": [0.0, 0.0, 0.0, 1.0]}}},
            "surfaces": {"tip": {"entity": "robot", "link": "tip", "half_extents": [0.02, 0.02],
                                 "placement": {"position": [0.0, 0.0, 0.4], "quaternion": [0.0, 0.0, 0.0, 1.0]},
                                 "mu": 0.8},
                         "bottom": {"entity": "box", "link": "box", "half_extents": [0.05, 0.05],
                                    "mu": 0.8,
                                    "placement": {"position": [0.0, 0.0, -0.05],
                                                  "quaternion": [1.0, 0.0, 0.0, 0.0]}}},
            "contacts": {"C1": {"surfaces": ["tip", "bottom"]}},
            "goal": {"object": "box", "position": [0.3, 0.0, 0.9], "tolerance": 0.05}}


def test_the_key_follows_the_model_content():
    lib = library()
    first, again = System(tiny_scenario(), lib), System(tiny_scenario(), lib)
    heavier = System(tiny_scenario(box_mass="0.4"), lib)
    assert spec_key(model_spec(first)) == spec_key(model_spec(again))
    assert spec_key(model_spec(first)) != spec_key(model_spec(heavier))


def test_a_solve_never_waits_for_a_build(tmp_path):
    """The first solve of a new model runs on the Python callbacks while the model compiles in
    another process; once built (and from then on, from the cache in a new process too) the
    solves use it, and the results agree."""
    lib = library()
    models = CompiledModels(tmp_path)
    generator = PostureGenerator(System(tiny_scenario(), lib), compiled=models)
    request = {"contacts": ["C1"]}
    first = generator.solve(copy.deepcopy(request))
    assert first["solver"]["derivatives"] == "python (compiled model not built yet)"
    assert generator.compiled_model(wait=True) is not None
    second = generator.solve(copy.deepcopy(request))
    assert second["solver"]["derivatives"] == "compiled"
    assert first["status"] == second["status"] == "solved"
    # a new process (a new CompiledModels) finds it in the cache at once
    again = PostureGenerator(System(tiny_scenario(), lib), compiled=CompiledModels(tmp_path))
    assert again.solve(copy.deepcopy(request))["solver"]["derivatives"] == "compiled"
    assert [p.name for p in tmp_path.iterdir() if p.is_dir()] == [spec_key(model_spec(again.system))]


def test_a_failed_compile_leaves_the_python_callbacks_with_a_reason(tmp_path, monkeypatch):
    lib = library()
    models = CompiledModels(tmp_path)
    models.cc = "/bin/false"   # a compiler that always fails
    generator = PostureGenerator(System(tiny_scenario(), lib), compiled=models)
    assert generator.compiled_model(wait=True) is None
    result = generator.solve({"contacts": ["C1"]})
    assert result["status"] == "solved"
    assert result["solver"]["derivatives"].startswith("python (the compile failed")
    assert "/bin/false exited with 1" in result["solver"]["derivatives"]
    assert not any(p.is_dir() for p in tmp_path.iterdir()), "a half-built model was left"


def test_without_a_compiler_the_message_says_so(tmp_path, monkeypatch):
    monkeypatch.setenv("PATH", str(tmp_path))
    monkeypatch.delenv("CC", raising=False)
    models = CompiledModels(tmp_path)
    assert models.cc is None and "no C compiler" in models.status
    generator = PostureGenerator(System(tiny_scenario(), library()), compiled=models)
    result = generator.solve({"contacts": ["C1"]})
    assert result["status"] == "solved"
    assert "no C compiler" in result["solver"]["derivatives"]


def test_the_service_compiles_a_scenario_at_once_and_an_inline_system_when_it_comes_back(
        monkeypatch, tmp_path):
    import json

    from posture_generator import service_core
    asked = []

    class Recording(CompiledModels):
        def request(self, spec, key, name=""):
            asked.append(name)
            return None
    monkeypatch.setattr(compiled_module, "_SHARED", Recording(tmp_path))
    service = service_core.PostureService([CONFIG], [CONFIG / "scenarios"])
    inline = {"system": tiny_scenario(), "contacts": ["C1"]}
    for count in range(1, service_core.INLINE_COMPILE_AFTER + 1):
        # another seed each time: the same request again would be answered from the results
        success, code, message, _ = service.handle(json.dumps(dict(inline,
                                                                   options={"seed": count})))
        assert success, message
        assert asked == ([] if count < service_core.INLINE_COMPILE_AFTER else ["tiny"])
    service.handle(json.dumps({"scenario": "seed_s1_one_platform", "contacts": ["C1"]}))
    assert asked == ["tiny", "seed_s1_one_platform"]
