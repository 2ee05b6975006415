"""The independent posture verifier (tests/support/verify_posture.py) and the JSON Schemas.

The verifier is only worth something if it can fail: each test below builds a correct result by
hand (geometry and forces from plain numpy; torques from finite differences of the potential
energy plus explicit J^T f), checks that the verifier accepts it, then breaks one quantity and
checks that the matching violation is reported.
"""

from __future__ import annotations

import ast
import copy
import math
import sys
from pathlib import Path

import coal
import jsonschema
import numpy as np
import pinocchio as pin
import pytest
import yaml

REPO = Path(__file__).resolve().parents[2]
if str(REPO) not in sys.path:  # `tests` is a namespace package rooted at the repository
    sys.path.insert(0, str(REPO))

from tests.support.verify_posture import (  # noqa: E402
    SCHEMA_DIR,
    assert_posture_valid,
    load_schema,
    schema_validator,
    validate_json,
    verify_posture,
)

G = np.array([0.0, 0.0, -9.81])

# ---------------------------------------------------------------------------------------------
# Plain-numpy geometry (independent of pinocchio)
# ---------------------------------------------------------------------------------------------


def rot_x(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def rot_y(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def rot_z(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def quat_xyzw(R):
    """Rotation matrix -> [x, y, z, w] (Shepperd)."""
    tr = np.trace(R)
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        w, x, y, z = 0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2]) * 2
        w, x, y, z = (R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s
    elif R[1, 1] > R[2, 2]:
        s = math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2]) * 2
        w, x, y, z = (R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s
    else:
        s = math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1]) * 2
        w, x, y, z = (R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s
    return [float(x), float(y), float(z), float(w)]


def pose(p, R=None):
    return {"position": [float(c) for c in p], "quaternion": quat_xyzw(np.eye(3) if R is None else R)}


FLIP = rot_x(math.pi)  # a surface placement whose normal is the link's -z
SIGNS = ((1, 1), (1, -1), (-1, 1), (-1, -1))


def surface_from_location(R_b, p_b, x, y, theta):
    """World frame of A from B's frame and a location (contract: turn by theta, then flip)."""
    R_a = R_b @ rot_z(theta) @ FLIP
    return R_a, p_b + R_b @ np.array([x, y, 0.0])


def corners(R_a, p_a, hx, hy):
    return [p_a + R_a @ np.array([sx * hx, sy * hy, 0.0]) for sx, sy in SIGNS]


def point_box_distance(point, R, c, half):
    local = R.T @ (point - c)
    return float(np.linalg.norm(local - np.clip(local, -half, half)))


def point_segment_distance(point, a, b):
    t = np.clip(np.dot(point - a, b - a) / np.dot(b - a, b - a), 0.0, 1.0)
    return float(np.linalg.norm(point - (a + t * (b - a))))


def solver_block():
    return {"iterations": 10, "time_s": 0.01, "max_constraint_violation": 1e-10,
            "ipopt_status": 0, "ipopt_message": "Optimal Solution Found"}


def surface(name, entity, link, placement, half_extents, mu):
    return {"name": name, "entity": entity, "link": link, "placement": placement,
            "half_extents": list(half_extents), "mu": mu}


def messages(violations, tag):
    return [m for m in violations if m.startswith(f"[{tag}]")]


INERTIA = '<inertia ixx="{i}" iyy="{i}" izz="{i}" ixy="0" ixz="0" iyz="0"/>'

BOX_URDF = f"""<robot name="box">
  <link name="box">
    <inertial><origin xyz="0 0 0"/><mass value="1.0"/>{INERTIA.format(i=0.004)}</inertial>
    <collision><geometry><box size="0.2 0.2 0.1"/></geometry></collision>
  </link>
</robot>"""

SLAB_URDF = f"""<robot name="slab">
  <link name="slab">
    <inertial><origin xyz="0 0 -0.05"/><mass value="1.0"/>{INERTIA.format(i=1.0)}</inertial>
    <collision><origin xyz="0 0 -0.05"/><geometry><box size="4 4 0.1"/></geometry></collision>
  </link>
</robot>"""

POST_URDF = """<robot name="post">
  <link name="post"><collision><geometry><sphere radius="0.05"/></geometry></collision></link>
</robot>"""

# A 2-link arm pitching about y, with a pad on a fixed joint at the tip.
ARM_URDF = f"""<robot name="arm">
  <link name="base">
    <inertial><origin xyz="0 0 0.05"/><mass value="5.0"/>{INERTIA.format(i=0.01)}</inertial>
    <collision><origin xyz="0 0 0.05"/><geometry><box size="0.1 0.1 0.1"/></geometry></collision>
  </link>
  <joint name="j1" type="revolute">
    <parent link="base"/><child link="link1"/><origin xyz="0 0 0.1"/><axis xyz="0 1 0"/>
    <limit lower="-2.0" upper="2.0" effort="50" velocity="1"/>
  </joint>
  <link name="link1">
    <inertial><origin xyz="0.2 0 0"/><mass value="2.0"/>{INERTIA.format(i=0.02)}</inertial>
  </link>
  <joint name="j2" type="revolute">
    <parent link="link1"/><child link="link2"/><origin xyz="0.4 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-2.5" upper="2.5" effort="30" velocity="1"/>
  </joint>
  <link name="link2">
    <inertial><origin xyz="0.15 0 0"/><mass value="1.0"/>{INERTIA.format(i=0.01)}</inertial>
    <collision><origin xyz="0.15 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.02" length="0.3"/></geometry></collision>
  </link>
  <joint name="pad_joint" type="fixed">
    <parent link="link2"/><child link="pad"/><origin xyz="0.3 0 0"/>
  </joint>
  <link name="pad">
    <inertial><origin xyz="0 0 0"/><mass value="0.2"/>{INERTIA.format(i=0.001)}</inertial>
    <collision><geometry><box size="0.02 0.06 0.06"/></geometry></collision>
    <collision><origin xyz="0.005 0 0"/><geometry><sphere radius="0.01"/></geometry></collision>
  </link>
</robot>"""

# A floating robot: a 10 kg trunk (sole = bottom face) with a 2 kg arm on top.
WALKER_URDF = f"""<robot name="walker">
  <link name="trunk">
    <inertial><origin xyz="0 0 0"/><mass value="10.0"/>{INERTIA.format(i=0.05)}</inertial>
    <collision><geometry><box size="0.4 0.2 0.1"/></geometry></collision>
  </link>
  <joint name="shoulder" type="revolute">
    <parent link="trunk"/><child link="arm"/><origin xyz="0.1 0 0.05"/><axis xyz="0 1 0"/>
    <limit lower="-3.0" upper="3.0" effort="40" velocity="1"/>
  </joint>
  <link name="arm">
    <inertial><origin xyz="0.2 0 0"/><mass value="2.0"/>{INERTIA.format(i=0.02)}</inertial>
  </link>
</robot>"""


@pytest.fixture
def models(tmp_path):
    for name, text in (("box", BOX_URDF), ("slab", SLAB_URDF), ("post", POST_URDF),
                       ("arm", ARM_URDF), ("walker", WALKER_URDF)):
        (tmp_path / f"{name}.urdf").write_text(text)
    return [str(tmp_path)]


# ---------------------------------------------------------------------------------------------
# Case 1: a 1 kg box resting on a slab, four corner forces m g / 4
# ---------------------------------------------------------------------------------------------

BOX_HALF = np.array([0.1, 0.1, 0.05])


def box_on_slab(post_offset=(0.25, 0.0, 0.02), location=(0.3, 0.1, 0.4)):
    R_b = rot_z(0.3)
    p_b = np.array([0.5, -0.2, 0.0])
    x, y, theta = location
    R_a, p_a = surface_from_location(R_b, p_b, x, y, theta)
    # Box link = A's frame composed with the inverse of the placement (FLIP, (0, 0, -0.05)).
    R_box = R_a @ FLIP.T
    p_box = p_a - R_box @ np.array([0.0, 0.0, -0.05])
    pts = corners(R_a, p_a, 0.1, 0.1)
    f = 1.0 * G / 4.0  # A (the box) presses on B with its weight
    post = p_box + R_box @ np.array(post_offset)
    d = point_box_distance(post, R_box, p_box, BOX_HALF) - 0.05
    goal = np.array([0.6, 0.0, 0.05])
    od = float(np.sum((p_box - goal) ** 2))
    return {
        "status": "solved", "message": "", "request_id": "t1", "scenario": "box_on_slab", "contact_ids": ["C1"],
        "gravity": G.tolist(),
        "entities": {
            "slab": {"kind": "environment", "model": "slab.urdf", "base": pose(p_b, R_b),
                     "joints": {}, "torques": {}},
            "box": {"kind": "object", "model": "box.urdf", "base": pose(p_box, R_box),
                    "joints": {}, "torques": {}},
            "post": {"kind": "environment", "model": "post.urdf", "base": pose(post),
                     "joints": {}, "torques": {}},
        },
        "contacts": [{
            "id": "C1", "mu": 0.5, "adhesion": 0.0,
            "surfaces": [surface("box_bottom", "box", "box", pose([0, 0, -0.05], FLIP), (0.1, 0.1), 0.8),
                         surface("slab_top", "slab", "slab", pose([0, 0, 0]), (2.0, 2.0), 0.5)],
            "location": {"x": x, "y": y, "theta": theta},
            "points": [{"position": p.tolist(), "normal": R_a[:, 2].tolist(), "force": f.tolist()}
                       for p in pts],
        }],
        "collision": {"margin": 0.01, "pairs": [
            {"a": {"entity": "box", "link": "box", "geometry": 0},
             "b": {"entity": "post", "link": "post", "geometry": 0}, "distance": d}]},
        "objective": {"total": od, "object_distance": od, "torque": 0.0},
        "solver": solver_block(),
        "goal": {"object": "box", "position": goal.tolist()},
        "weights": {"object_distance": 1.0, "torque": 1e-4},
    }


def test_box_on_slab_is_valid(models):
    result = box_on_slab()
    assert verify_posture(result, models) == []
    assert_posture_valid(result, models)
    validate_json(result, "posture_result")


def _points(r):
    return r["contacts"][0]["points"]


def _scale_force(r):
    _points(r)[0]["force"] = (1.5 * np.array(_points(r)[0]["force"])).tolist()


def _unbalanced_moment(r):
    # Same total, shifted towards the +x corners of A: the moment no longer vanishes.
    for pt, share in zip(_points(r), (0.3, 0.3, 0.2, 0.2)):
        pt["force"] = (1.0 * G * share).tolist()


def _outside_cone(r):
    # +t and -t along A's x axis at two corners on the same A-x line: no net force or moment,
    # but |f_t| = 1.5 mu f_n at those two points.
    c = r["contacts"][0]
    R_a = surface_from_location(rot_z(0.3), np.zeros(3), 0, 0, c["location"]["theta"])[0]
    t = 1.5 * c["mu"] * 9.81 / 4.0 * R_a[:, 0]
    _points(r)[0]["force"] = (np.array(_points(r)[0]["force"]) + t).tolist()
    _points(r)[2]["force"] = (np.array(_points(r)[2]["force"]) - t).tolist()


def _move_box(dx, dz):
    def mutate(r):
        r["entities"]["box"]["base"]["position"][0] += dx
        r["entities"]["box"]["base"]["position"][2] += dz
    return mutate


def _wrong_theta(r):
    r["contacts"][0]["location"]["theta"] += 0.01


def _wrong_xy(r):
    r["contacts"][0]["location"]["y"] += 0.001


def _flip_normal(r):
    _points(r)[1]["normal"] = (-np.array(_points(r)[1]["normal"])).tolist()


def _small_slab(r):
    r["contacts"][0]["surfaces"][1]["half_extents"] = [0.3, 0.3]


def _swap_surfaces_force_sign(r):
    for pt in _points(r):
        pt["force"] = (-np.array(pt["force"])).tolist()  # B pulled up into A: a tensile contact


def _distance_mismatch(r):
    r["collision"]["pairs"][0]["distance"] += 0.001


def _contact_pair_listed(r):
    r["collision"]["pairs"].append({"a": {"entity": "slab", "link": "slab", "geometry": 0},
                                    "b": {"entity": "box", "link": "box", "geometry": 0},
                                    "distance": 0.0})


def _bad_geometry_index(r):
    r["collision"]["pairs"][0]["b"]["geometry"] = 1


def _wrong_objective(r):
    r["objective"]["object_distance"] += 0.1


def _wrong_torque_term(r):
    r["objective"]["torque"] = 1.0


def _wrong_total(r):
    r["objective"]["total"] *= 2.0


def _extra_joint(r):
    r["entities"]["box"]["joints"]["bogus"] = 0.0


def _not_solved(r):
    r["status"] = "iteration_limit"


def _nan_force(r):
    _points(r)[0]["force"][2] = float("nan")


def _no_solver(r):
    del r["solver"]


def _missing_model(r):
    r["entities"]["post"]["model"] = "nowhere/post.urdf"


def _unit_quaternion(r):
    r["entities"]["box"]["base"]["quaternion"] = [2 * c for c in r["entities"]["box"]["base"]["quaternion"]]


def _three_points(r):
    r["contacts"][0]["points"].pop()


def _wrong_contact_ids(r):
    r["contact_ids"] = ["C1", "C2"]


def _unknown_link(r):
    r["contacts"][0]["surfaces"][0]["link"] = "lid"


@pytest.mark.parametrize("mutate, tag, text", [
    (_scale_force, "equilibrium", "net force"),
    (_unbalanced_moment, "equilibrium", "net moment"),
    (_outside_cone, "friction", "outside the friction cone"),
    (_move_box(0.002, 0.0), "contact", "from A's corner"),
    (_move_box(0.0, 0.001), "contact", "off B's plane"),
    (_wrong_theta, "contact", "location theta"),
    (_wrong_xy, "contact", "location (x, y)"),
    (_flip_normal, "contact", "not A's outward normal"),
    (_small_slab, "contact", "outside B's rectangle"),
    (_swap_surfaces_force_sign, "friction", "pulls"),
    (_distance_mismatch, "collision", "reported distance"),
    (_contact_pair_listed, "collision", "active contact"),
    (_bad_geometry_index, "collision", "no index 1"),
    (_wrong_objective, "objective", "object_distance"),
    (_wrong_torque_term, "objective", "torque term"),
    (_wrong_total, "objective", "total"),
    (_extra_joint, "joints", "bogus"),
    (_not_solved, "status", "iteration_limit"),
    (_nan_force, "finite", "force"),
    (_no_solver, "schema", "solver"),
    (_missing_model, "model", "post"),
    (_unit_quaternion, "pose", "not unit"),
    (_three_points, "contact", "3 points"),
    (_wrong_contact_ids, "contact", "contact_ids"),
    (_unknown_link, "contact", "no link 'lid'"),
])
def test_box_on_slab_violations(models, mutate, tag, text):
    result = box_on_slab()
    mutate(result)
    violations = verify_posture(result, models)
    hits = [m for m in messages(violations, tag) if text in m]
    assert hits, f"expected a [{tag}] violation mentioning {text!r}, got {violations}"
    with pytest.raises(AssertionError):
        assert_posture_valid(result, models)


def test_clean_perturbations_report_only_their_check(models):
    """The cone and moment perturbations keep everything else exact: nothing else is reported."""
    for mutate, tag in ((_outside_cone, "friction"), (_unbalanced_moment, "equilibrium"),
                        (_wrong_theta, "contact"), (_distance_mismatch, "collision")):
        result = box_on_slab()
        mutate(result)
        violations = verify_posture(result, models)
        assert violations and all(m.startswith(f"[{tag}]") for m in violations), violations


def test_penetrating_pair_is_reported(models):
    # The sphere (r = 0.05) centre 0.02 outside the box's +x face: signed distance -0.03.
    result = box_on_slab(post_offset=(0.12, 0.0, 0.0))
    assert result["collision"]["pairs"][0]["distance"] == pytest.approx(-0.03)
    violations = verify_posture(result, models)
    assert any("below the margin" in m for m in messages(violations, "collision")), violations
    assert not any("reported distance" in m for m in violations), violations  # coal agrees
    # Just above the margin is fine.
    result = box_on_slab(post_offset=(0.1 + 0.05 + 0.0101, 0.0, 0.0))
    assert verify_posture(result, models) == []


def test_tolerances_can_be_overridden(models):
    result = box_on_slab()
    _wrong_xy(result)  # 1 mm
    assert verify_posture(result, models, tolerances={"location": 2e-3}) == []
    with pytest.raises(ValueError):
        verify_posture(result, models, tolerances={"no_such_tolerance": 1.0})


def test_theta_is_compared_modulo_two_pi(models):
    result = box_on_slab()
    result["contacts"][0]["location"]["theta"] += 2 * math.pi
    assert verify_posture(result, models) == []


def test_absolute_and_inline_models(models):
    result = box_on_slab()
    result["entities"]["box"]["model"] = str(Path(models[0]) / "box.urdf")
    result["entities"]["post"]["model"] = {"urdf": POST_URDF}
    assert verify_posture(result, models) == []


# ---------------------------------------------------------------------------------------------
# Case 2: a box hanging under a slab by adhesion (tensile normal forces)
# ---------------------------------------------------------------------------------------------


def box_under_slab(adhesion):
    # Slab turned upside down at z = 1 (its surface = the link's top face, normal now -z).
    R_b = rot_x(math.pi)
    p_b = np.array([0.0, 0.0, 1.0])
    R_a, p_a = surface_from_location(R_b, p_b, 0.0, 0.0, 0.0)  # A = the box's top face (+z)
    R_box, p_box = R_a, p_a - R_a @ np.array([0.0, 0.0, 0.05])
    f = 1.0 * G / 4.0  # the box's weight hangs on B: A pulls B down (f . n_A < 0)
    result = box_on_slab()
    result["entities"] = {
        "slab": {"kind": "environment", "model": "slab.urdf", "base": pose(p_b, R_b),
                 "joints": {}, "torques": {}},
        "box": {"kind": "object", "model": "box.urdf", "base": pose(p_box, R_box),
                "joints": {}, "torques": {}},
    }
    result["contacts"] = [{
        "id": "C1", "mu": 0.5, "adhesion": adhesion,
        "surfaces": [surface("box_top", "box", "box", pose([0, 0, 0.05]), (0.1, 0.1), 0.8),
                     surface("slab_top", "slab", "slab", pose([0, 0, 0]), (2.0, 2.0), 0.5)],
        "location": {"x": 0.0, "y": 0.0, "theta": 0.0},
        "points": [{"position": p.tolist(), "normal": R_a[:, 2].tolist(), "force": f.tolist()}
                   for p in corners(R_a, p_a, 0.1, 0.1)],
    }]
    result["collision"]["pairs"] = []
    del result["goal"], result["weights"]
    return result


def test_adhesion_holds_a_hanging_box(models):
    assert verify_posture(box_under_slab(adhesion=2 * 9.81), models) == []
    assert verify_posture(box_under_slab(adhesion=9.81), models) == []  # exactly enough
    for adhesion in (0.0, 0.9 * 9.81):
        violations = verify_posture(box_under_slab(adhesion=adhesion), models)
        assert violations and all("pulls" in m or "friction cone" in m
                                  for m in violations), violations
        assert any("pulls" in m for m in violations)


# ---------------------------------------------------------------------------------------------
# Case 3: a fixed 2-link arm pressing its pad on an environment plate
# Torques from an independent formula: G = dV/dq (finite differences of the potential energy
# from a hand-written forward kinematics) and tau = G - sum J_k^T f_k, J_k by finite differences.
# ---------------------------------------------------------------------------------------------

ARM_BASE_R = rot_z(0.5) @ rot_x(0.2)  # tilted: gravity is not along the base's z
ARM_BASE_P = np.array([0.1, 0.2, 0.3])
PAD_PLACEMENT_R = rot_y(math.pi / 2)  # pad normal = link x
PAD_PLACEMENT_P = np.array([0.01, 0.0, 0.0])
PAD_HALF = (0.02, 0.03)


def arm_fk(q):
    """World frames of joint 2 and of the pad, and the link masses' positions."""
    R1 = ARM_BASE_R @ rot_y(q[0])
    p1 = ARM_BASE_P + ARM_BASE_R @ np.array([0, 0, 0.1])
    R2 = R1 @ rot_y(q[1])
    p2 = p1 + R1 @ np.array([0.4, 0, 0])
    p_pad = p2 + R2 @ np.array([0.3, 0, 0])
    masses = [(2.0, p1 + R1 @ np.array([0.2, 0, 0])), (1.0, p2 + R2 @ np.array([0.15, 0, 0])),
              (0.2, p_pad)]
    return R2, p2, R2, p_pad, masses


def arm_surface(q):
    _, _, R_pad, p_pad, _ = arm_fk(q)
    return R_pad @ PAD_PLACEMENT_R, p_pad + R_pad @ PAD_PLACEMENT_P


def arm_corners(q):
    R_a, p_a = arm_surface(q)
    return corners(R_a, p_a, *PAD_HALF)


def potential(q):
    return -sum(m * float(G @ c) for m, c in arm_fk(q)[4])


def numeric_static_torques(q, forces_on_b, sign=-1.0):
    """tau = G(q) + sign * sum_k J_k^T f_robot,k with f_robot = -f (the robot is surface A).

    sign = -1 is the contract (tau = G - sum J^T f_received); +1 is the wrong convention.
    """
    h = 1e-6
    n = len(q)
    grav = np.zeros(n)
    jac_t_f = np.zeros(n)
    for i in range(n):
        dq = np.zeros(n)
        dq[i] = h
        grav[i] = (potential(q + dq) - potential(q - dq)) / (2 * h)
        plus, minus = arm_corners(q + dq), arm_corners(q - dq)
        for k, f in enumerate(forces_on_b):
            jac_t_f[i] += ((plus[k] - minus[k]) / (2 * h)) @ (-f)
    return grav + sign * jac_t_f


ARM_POST_LOCAL = np.array([0.4, 0.0, 0.03])  # in link2's frame: past the capsule's end


def arm_pressing(q=(0.4, -0.9), location=(0.05, -0.02, 0.7), force_scale=1.0, sign=-1.0):
    q = np.array(q, dtype=float)
    R_a, p_a = arm_surface(q)
    x, y, theta = location
    # B (plate) such that A sits at `location` on it: R_a = R_b Rz(theta) FLIP.
    R_b = R_a @ FLIP.T @ rot_z(theta).T
    p_b = p_a - R_b @ np.array([x, y, 0.0])
    pts = arm_corners(q)
    mu = 0.6
    n_a = R_a[:, 2]
    rng = np.random.default_rng(3)
    forces = []
    for fn in (3.0, 5.0, 2.0, 4.0):
        t = rng.normal(size=3)
        t -= (t @ n_a) * n_a
        t *= 0.7 * mu * fn / np.linalg.norm(t)
        forces.append(force_scale * (fn * n_a + t))  # A pushes on B
    tau = numeric_static_torques(q, forces, sign)
    R2, p2, _, _, _ = arm_fk(q)
    post = p2 + R2 @ ARM_POST_LOCAL
    # Capsule = segment from link2 x = 0 to 0.3, radius 0.02; sphere radius 0.05.
    d = point_segment_distance(post, p2, p2 + R2 @ np.array([0.3, 0, 0])) - 0.02 - 0.05
    torque_term = float(np.sum(tau ** 2))
    return {
        "status": "solved", "message": "", "request_id": "t3", "scenario": "arm_pressing", "contact_ids": ["P"],
        "gravity": G.tolist(),
        "entities": {
            "arm": {"kind": "fixed_robot", "model": "arm.urdf", "base": pose(ARM_BASE_P, ARM_BASE_R),
                    "joints": {"j1": float(q[0]), "j2": float(q[1])},
                    "torques": {"j1": float(tau[0]), "j2": float(tau[1])}},
            "plate": {"kind": "environment", "model": "slab.urdf", "base": pose(p_b, R_b),
                      "joints": {}, "torques": {}},
            "post": {"kind": "environment", "model": "post.urdf", "base": pose(post),
                     "joints": {}, "torques": {}},
        },
        "contacts": [{
            "id": "P", "mu": mu, "adhesion": 0.0,
            "surfaces": [surface("pad", "arm", "pad", pose(PAD_PLACEMENT_P, PAD_PLACEMENT_R), PAD_HALF, mu),
                         surface("plate", "plate", "slab", pose([0, 0, 0]), (0.5, 0.5), 1.0)],
            "location": {"x": x, "y": y, "theta": theta},
            "points": [{"position": p.tolist(), "normal": n_a.tolist(), "force": f.tolist()}
                       for p, f in zip(pts, forces)],
        }],
        "collision": {"margin": 0.01, "pairs": [
            {"a": {"entity": "arm", "link": "link2", "geometry": 0},
             "b": {"entity": "post", "link": "post", "geometry": 0}, "distance": d}]},
        "objective": {"total": 1e-4 * torque_term, "object_distance": 0.0, "torque": torque_term},
        "solver": solver_block(),
    }


def test_fixed_arm_torques_follow_the_contract_sign(models):
    result = arm_pressing()
    assert verify_posture(result, models) == []
    # The same posture with tau = G + sum J^T f_received (wrong sign) must be rejected.
    wrong = arm_pressing(sign=+1.0)
    violations = verify_posture(wrong, models)
    assert messages(violations, "torque"), violations
    assert all(m.startswith(("[torque]", "[objective]")) for m in violations), violations


def test_fixed_arm_gravity_only_torques_are_rejected(models):
    """Forgetting the contact forces (tau = G) is caught."""
    result = arm_pressing()
    grav = numeric_static_torques(np.array([0.4, -0.9]), [np.zeros(3)] * 4)
    result["entities"]["arm"]["torques"] = {"j1": float(grav[0]), "j2": float(grav[1])}
    assert messages(verify_posture(result, models), "torque")


def test_fixed_arm_violations(models):
    r = arm_pressing()
    r["entities"]["arm"]["torques"]["j2"] += 0.01
    assert any("j2" in m for m in messages(verify_posture(r, models), "torque"))

    r = arm_pressing()
    r["entities"]["arm"]["joints"]["j2"] = 2.6  # limit 2.5
    assert any("j2" in m for m in messages(verify_posture(r, models), "joint_limits"))

    r = arm_pressing()
    del r["entities"]["arm"]["joints"]["j1"]
    assert any("missing ['j1']" in m for m in messages(verify_posture(r, models), "joints"))

    # 20x the forces: consistent torques, but beyond the effort limits.
    r = arm_pressing(force_scale=20.0)
    v = verify_posture(r, models)
    assert messages(v, "effort") and not messages(v, "torque"), v

    # The pad (a fixed-joint child link) against the plate it touches must not be a pair.
    r = arm_pressing()
    r["collision"]["pairs"].append({"a": {"entity": "arm", "link": "pad", "geometry": 1},
                                    "b": {"entity": "plate", "link": "slab", "geometry": 0},
                                    "distance": 0.0})
    assert any("active contact" in m for m in messages(verify_posture(r, models), "collision"))


def test_cylinder_is_a_capsule_of_the_cylinder_length(models):
    """The sphere sits past the cylinder's end and off its axis: box-cap, flat-cap and
    half-length readings all give other distances than the contract's capsule."""
    r = arm_pressing()
    d = r["collision"]["pairs"][0]["distance"]
    assert d == pytest.approx(math.hypot(0.1, 0.03) - 0.07)
    assert verify_posture(r, models) == []
    flat_cap = math.hypot(0.1 - 0.05, 0.0)  # distance a plain cylinder would give (> 0.05)
    r["collision"]["pairs"][0]["distance"] = flat_cap
    assert messages(verify_posture(r, models), "collision")


# ---------------------------------------------------------------------------------------------
# Case 4: a floating robot standing on a slab
# ---------------------------------------------------------------------------------------------


def walker_standing(shoulder=0.6):
    theta = 0.2
    R_b, p_b = np.eye(3), np.zeros(3)
    R_a, p_a = surface_from_location(R_b, p_b, 0.2, -0.1, theta)
    R_trunk = R_a @ FLIP.T
    p_trunk = p_a - R_trunk @ np.array([0, 0, -0.05])
    R_arm = R_trunk @ rot_y(shoulder)
    p_joint = p_trunk + R_trunk @ np.array([0.1, 0, 0.05])
    arm_com = p_joint + R_arm @ np.array([0.2, 0, 0])
    com = (10.0 * p_trunk + 2.0 * arm_com) / 12.0
    pts = corners(R_a, p_a, 0.2, 0.1)
    # Vertical support forces balancing the weight and its moment (minimum norm).
    A = np.array([[1.0] * 4, [p[0] for p in pts], [p[1] for p in pts]])
    weight = 12.0 * 9.81
    lam = np.linalg.lstsq(A, weight * np.array([1.0, com[0], com[1]]), rcond=None)[0]
    assert np.all(lam > 0)
    forces = [np.array([0.0, 0.0, -li]) for li in lam]  # A (sole) presses down on the slab
    # Shoulder torque: the arm's weight about the shoulder axis (contacts are on the trunk).
    h = 1e-6
    def arm_potential(s):
        return -2.0 * float(G @ (p_joint + R_trunk @ rot_y(s) @ np.array([0.2, 0, 0])))
    tau = (arm_potential(shoulder + h) - arm_potential(shoulder - h)) / (2 * h)
    return {
        "status": "solved", "message": "", "request_id": "t4", "scenario": "walker", "contact_ids": ["S"],
        "gravity": G.tolist(),
        "entities": {
            "walker": {"kind": "floating_robot", "model": "walker.urdf",
                       "base": pose(p_trunk, R_trunk), "joints": {"shoulder": shoulder},
                       "torques": {"shoulder": tau}},
            "slab": {"kind": "environment", "model": "slab.urdf", "base": pose(p_b, R_b),
                     "joints": {}, "torques": {}},
        },
        "contacts": [{
            "id": "S", "mu": 0.7, "adhesion": 0.0,
            "surfaces": [surface("sole", "walker", "trunk", pose([0, 0, -0.05], FLIP), (0.2, 0.1), 0.7),
                         surface("slab_top", "slab", "slab", pose([0, 0, 0]), (2.0, 2.0), 0.7)],
            "location": {"x": 0.2, "y": -0.1, "theta": theta},
            "points": [{"position": p.tolist(), "normal": R_a[:, 2].tolist(), "force": f.tolist()}
                       for p, f in zip(pts, forces)],
        }],
        "collision": {"margin": 0.01, "pairs": []},
        "objective": {"total": 1e-4 * tau ** 2, "object_distance": 0.0, "torque": tau ** 2},
        "solver": solver_block(),
    }


def test_floating_robot_equilibrium_and_torques(models):
    result = walker_standing()
    assert verify_posture(result, models) == []
    # Raising the arm without changing the forces: the COM moves, the shoulder torque changes.
    result["entities"]["walker"]["joints"]["shoulder"] += 0.3
    violations = verify_posture(result, models)
    assert any("net moment" in m for m in messages(violations, "equilibrium")), violations
    assert messages(violations, "torque"), violations
    # Forces for a trunk alone (the arm's 2 kg forgotten) break the force balance.
    result = walker_standing()
    for pt in result["contacts"][0]["points"]:
        pt["force"] = (np.array(pt["force"]) * 10.0 / 12.0).tolist()
    assert any("net force" in m for m in messages(verify_posture(result, models), "equilibrium"))


# ---------------------------------------------------------------------------------------------
# The repository's own models (written by config/robots/generate_models.py), if present
# ---------------------------------------------------------------------------------------------

CONFIG = REPO / "config"


@pytest.mark.skipif(not (CONFIG / "objects/stick.urdf").is_file()
                    or not (CONFIG / "environment/floor.urdf").is_file(),
                    reason="config/objects/stick.urdf or config/environment/floor.urdf missing")
def test_repo_stick_resting_on_floor():
    # The stick (1 kg, box 1 x 0.05 x 0.05) lies on its bottom face (z = -0.025) on the floor
    # (top face at z = 0 of the floor link). A = the stick's bottom half-face under each end.
    R_b, p_b = np.eye(3), np.zeros(3)
    result = {
        "status": "solved", "message": "", "request_id": "", "scenario": "stick_on_floor", "contact_ids": ["F"],
        "gravity": G.tolist(), "entities": {}, "contacts": [],
        "collision": {"margin": 0.01, "pairs": []},
        "objective": {"total": 0.0, "object_distance": 0.0, "torque": 0.0},
        "solver": solver_block(),
    }
    R_a, p_a = surface_from_location(R_b, p_b, 0.6, 0.4, 0.0)
    R_stick = R_a @ FLIP.T
    p_stick = p_a + np.array([0.0, 0.0, 0.025])
    result["entities"] = {
        "floor": {"kind": "environment", "model": "environment/floor.urdf", "base": pose(p_b),
                  "joints": {}, "torques": {}},
        "stick": {"kind": "object", "model": "objects/stick.urdf", "base": pose(p_stick, R_stick),
                  "joints": {}, "torques": {}},
    }
    result["contacts"] = [{
        "id": "F", "mu": 0.5, "adhesion": 0.0,
        "surfaces": [surface("stick_bottom", "stick", "stick", pose([0, 0, -0.025], FLIP), (0.5, 0.025), 0.5),
                     surface("floor_top", "floor", "floor", pose([0, 0, 0]), (3.0, 3.0), 0.5)],
        "location": {"x": 0.6, "y": 0.4, "theta": 0.0},
        "points": [{"position": p.tolist(), "normal": R_a[:, 2].tolist(), "force": (G / 4).tolist()}
                   for p in corners(R_a, p_a, 0.5, 0.025)],
    }]
    assert verify_posture(result, [str(CONFIG)]) == []
    result["entities"]["stick"]["base"]["position"][2] += 0.001
    assert messages(verify_posture(result, [str(CONFIG)]), "contact")


# ---------------------------------------------------------------------------------------------
# What the verifier relies on in pinocchio and coal
# ---------------------------------------------------------------------------------------------


def test_pinocchio_rnea_fext_sign_and_frame(models):
    """rnea(q, 0, 0, fext) = G(q) - J^T fext with fext in each joint's LOCAL frame."""
    model = pin.buildModelFromUrdf(str(Path(models[0]) / "arm.urdf"))
    data = model.createData()
    q = np.array([0.3, -0.5])
    grav = pin.computeGeneralizedGravity(model, data, q).copy()
    wrench_local = np.array([1.0, -2.0, 3.0, 0.1, 0.2, -0.3])
    fext = pin.StdVec_Force()
    for _ in range(model.njoints):
        fext.append(pin.Force.Zero())
    fext[2] = pin.Force(wrench_local[:3], wrench_local[3:])
    tau = pin.rnea(model, data, q, np.zeros(2), np.zeros(2), fext)
    pin.computeJointJacobians(model, data, q)
    J = pin.getJointJacobian(model, data, 2, pin.LOCAL)
    np.testing.assert_allclose(tau, grav - J.T @ wrench_local, atol=1e-10)


def test_pinocchio_geometry_naming_and_coal_capsule(models):
    model = pin.buildModelFromUrdf(str(Path(models[0]) / "arm.urdf"))
    geoms = pin.buildGeomFromUrdf(model, str(Path(models[0]) / "arm.urdf"), pin.COLLISION)
    named = [(g.name, model.frames[g.parentFrame].name) for g in geoms.geometryObjects]
    assert named == [("base_0", "base"), ("link2_0", "link2"), ("pad_0", "pad"), ("pad_1", "pad")]
    cylinder = geoms.geometryObjects[1].geometry
    assert isinstance(cylinder, coal.Cylinder)
    assert (cylinder.radius, cylinder.halfLength) == pytest.approx((0.02, 0.15))
    capsule = coal.Capsule(0.02, 0.3)  # (radius, full length of the cylindrical part)
    assert capsule.halfLength == pytest.approx(0.15)


def test_verifier_does_not_import_the_product():
    source = (REPO / "tests/support/verify_posture.py").read_text()
    imported = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            imported.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            imported.add(node.module.split(".")[0])
    assert not imported & {"posture_generator", "contact_planner"}, imported


# ---------------------------------------------------------------------------------------------
# JSON Schemas
# ---------------------------------------------------------------------------------------------

SCENARIO = {
    "name": "seed_s1_one_platform",
    "description": "Example from docs/contracts.md.",
    "gravity": [0.0, 0.0, -9.81],
    "entities": {
        "platform": {"kind": "fixed_robot", "model": "robots/iiwa_platform.urdf",
                     "base": {"position": [0, 0, 0], "quaternion": [0, 0, 0, 1]},
                     "initial_joints": {"left_a2": 0.5}},
        "stick": {"kind": "object", "model": "objects/stick.urdf",
                  "base": {"position": [0.6, 0.4, 0.9], "quaternion": [0, 0, 0, 1]}},
    },
    "surfaces": {
        "left_pad": {"entity": "platform", "link": "left_pad",
                     "placement": {"position": [0, 0, 0.005], "quaternion": [0, 0, 0, 1]},
                     "half_extents": [0.03, 0.03], "mu": 0.8, "adhesion": 300.0},
        "stick_half_a": {"entity": "stick", "link": "stick",
                         "placement": {"position": [0.25, 0, 0.025], "quaternion": [0, 0, 0, 1]},
                         "half_extents": [0.25, 0.025], "mu": 0.6},
    },
    "contacts": {"C1": {"surfaces": ["left_pad", "stick_half_a"]},
                 "C2": {"surfaces": ["left_pad", "stick_half_a"], "mu": 0.5}},
    "collision": {"margin": 0.01, "exclude": [["platform/left_a1", "stick/stick"]]},
    "initial_posture": ["C1"],
    "final_posture": ["C2"],
    "goal": {"object": "stick", "position": [0.6, -0.4, 0.9], "tolerance": 0.05},
    "weights": {"object_distance": 1.0, "torque": 1.0e-4},
}

REQUEST = {
    "scenario": "seed_s1_one_platform",
    "contacts": ["C1", "C2"],
    "fixed_locations": {"C1": {"x": 0.1, "y": 0.0, "theta": 0.0}},
    "initial_guess": {"platform": {"joints": {"left_a1": 0.2}},
                      "stick": {"base": {"position": [0.6, 0.0, 0.9], "quaternion": [0, 0, 0, 1]}}},
    "goal": {"object": "stick", "position": [0.6, -0.4, 0.9]},
    "weights": {"object_distance": 1.0, "torque": 1e-4},
    "options": {"max_iterations": 300, "time_limit_s": 10.0, "collision_margin": 0.01,
                "tolerance": 1e-6},
    "request_id": "any string",
}


@pytest.mark.parametrize("name", ["scenario", "solve_posture_request", "posture_result"])
def test_schemas_are_valid_draft_2020_12(name):
    schema = load_schema(name)
    jsonschema.Draft202012Validator.check_schema(schema)
    assert schema["$id"] == f"https://contact-planning.example/schemas/{name}.schema.json"
    assert load_schema(f"{name}.schema.json") == schema


def test_contract_examples_validate():
    validate_json(SCENARIO, "scenario")
    validate_json(REQUEST, "solve_posture_request")
    validate_json({"scenario": "s", "contacts": []}, "solve_posture_request")
    inline = copy.deepcopy(SCENARIO)
    inline["entities"]["stick"]["model"] = {"urdf": BOX_URDF}
    validate_json({"system": inline, "contacts": ["C1"]}, "solve_posture_request")
    # initial_guess accepts the entities of a previous result.
    previous = box_on_slab()["entities"]
    validate_json({"scenario": "s", "contacts": [], "initial_guess": previous}, "solve_posture_request")


def _set(path, value):
    def mutate(d):
        *head, last = path
        for key in head:
            d = d[key]
        if value is DELETE:
            del d[last]
        else:
            d[last] = value
    return mutate


DELETE = object()


@pytest.mark.parametrize("mutate", [
    _set(["entities", "stick", "kind"], "robot"),
    _set(["entities", "stick", "model"], {"path": "x.urdf"}),
    _set(["entities", "stick", "base", "position"], [0, 0]),
    _set(["entities", "stick", "colour"], "red"),
    _set(["surfaces", "left_pad", "half_extents"], [0.03, 0.0]),
    _set(["surfaces", "left_pad", "half_extents"], [0.03, 0.03, 0.03]),
    _set(["surfaces", "left_pad", "mu"], -0.1),
    _set(["surfaces", "left_pad", "adhesion"], -1.0),
    _set(["surfaces", "left_pad", "placement", "quaternion"], [0, 0, 1]),
    _set(["contacts", "C-3"], {"surfaces": ["left_pad", "stick_half_a"]}),
    _set(["contacts", "C1", "surfaces"], ["left_pad"]),
    _set(["contacts", "C1", "mu"], -0.5),
    _set(["collision", "margin"], -0.01),
    _set(["goal", "tolerance"], 0.0),
    _set(["goal", "position"], [0.6, -0.4]),
    _set(["weights", "torque"], -1.0),
    _set(["gravity"], [0, 0, "down"]),
    _set(["initial_posture"], ["C1", "C1"]),
    _set(["name"], DELETE),
    _set(["surprise"], 1),
])
def test_scenario_schema_rejects(mutate):
    bad = copy.deepcopy(SCENARIO)
    mutate(bad)
    with pytest.raises(jsonschema.ValidationError):
        validate_json(bad, "scenario")


@pytest.mark.parametrize("mutate", [
    _set(["contacts"], DELETE),
    _set(["scenario"], DELETE),
    _set(["system"], SCENARIO),  # both scenario and system
    _set(["contacts"], ["C1", "C1"]),
    _set(["contacts"], ["C 1"]),
    _set(["fixed_locations", "C1"], {"x": 0.1, "y": 0.0}),
    _set(["initial_guess", "platform", "joints", "left_a1"], "0.2"),
    _set(["initial_guess", "stick", "velocity"], [0, 0, 0]),
    _set(["options", "max_iterations"], 0),
    _set(["options", "max_iterations"], 100001),
    _set(["options", "max_iterations"], 2.5),
    _set(["options", "time_limit_s"], 0),
    _set(["options", "time_limit_s"], 3601),
    _set(["options", "collision_margin"], 1.5),
    _set(["options", "tolerance"], 0.0),
    _set(["options", "verbose"], True),
    _set(["request_id"], "x" * 201),
    _set(["goal"], {"position": [0, 0, 0]}),
    _set(["extra"], 1),
])
def test_request_schema_rejects(mutate):
    bad = copy.deepcopy(REQUEST)
    mutate(bad)
    with pytest.raises(jsonschema.ValidationError):
        validate_json(bad, "solve_posture_request")


def test_request_system_is_checked_against_the_scenario_schema():
    bad = copy.deepcopy(SCENARIO)
    bad["entities"]["stick"]["kind"] = "robot"
    with pytest.raises(jsonschema.ValidationError):
        validate_json({"system": bad, "contacts": []}, "solve_posture_request")


@pytest.mark.parametrize("mutate", [
    _set(["status"], "ok"),
    _set(["objective"], DELETE),
    _set(["entities", "box", "torques"], DELETE),
    _set(["entities", "box", "joints", "j"], None),
    _set(["contacts", 0, "points", 0, "force"], [0, 0]),
    _set(["contacts", 0, "location", "theta"], DELETE),
    _set(["collision", "pairs", 0, "a", "geometry"], -1),
    _set(["collision", "pairs", 0, "distance"], DELETE),
    _set(["solver", "iterations"], 1.5),
    _set(["extra"], 1),
])
def test_result_schema_rejects(mutate):
    bad = box_on_slab()
    mutate(bad)
    with pytest.raises(jsonschema.ValidationError):
        validate_json(bad, "posture_result")
    assert schema_validator("posture_result").is_valid(box_on_slab())


SCENARIO_FILES = sorted((REPO / "config" / "scenarios").glob("*.yaml"))


@pytest.mark.skipif(not SCENARIO_FILES, reason="no config/scenarios/*.yaml yet")
@pytest.mark.parametrize("path", SCENARIO_FILES, ids=[p.stem for p in SCENARIO_FILES])
def test_repository_scenarios_follow_the_schema(path):
    validate_json(yaml.safe_load(path.read_text()), "scenario")


def test_schema_dir_holds_the_three_schemas():
    names = {p.name for p in SCHEMA_DIR.glob("*.schema.json")}
    assert {"posture_result.schema.json", "scenario.schema.json",
            "solve_posture_request.schema.json"} <= names
