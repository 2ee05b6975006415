"""Independent re-verification of a posture result (docs/contracts.md, "Posture result").

Everything here is recomputed from the numbers the result returns (joint values, base poses,
contact points and forces) and from the URDF models, with Pinocchio and coal called directly.
Nothing is imported from the product (`posture_generator`), so a bug there cannot hide itself.

    violations = verify_posture(result, model_dirs=[".../config"])
    assert_posture_valid(result, model_dirs)          # AssertionError listing the violations

Each violation is a human-readable line starting with a tag naming the check:
``[schema]``, ``[status]``, ``[finite]``, ``[pose]``, ``[model]``, ``[joints]``, ``[joint_limits]``,
``[contact]``, ``[friction]``, ``[equilibrium]``, ``[torque]``, ``[effort]``, ``[collision]``,
``[objective]``.

Conventions (docs/contracts.md and DESIGN.md "Physics conventions"): a reported force is the force
surface A applies on surface B, in world coordinates; B receives +f and A receives -f. Static
torques are tau = G(q) - sum_k J_k(q)^T f_k with f_k the forces the robot receives.

The schema helpers `load_schema` / `schema_validator` / `validate_json` live here too.
"""

from __future__ import annotations

import functools
import itertools
import json
import math
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any, Iterable

import coal
import jsonschema
import numpy as np
import pinocchio as pin
from referencing import Registry, Resource

__all__ = [
    "DEFAULT_TOLERANCES",
    "SCHEMA_DIR",
    "assert_posture_valid",
    "load_schema",
    "schema_validator",
    "validate_json",
    "verify_posture",
]

REPO_ROOT = Path(__file__).resolve().parents[2]
SCHEMA_DIR = REPO_ROOT / "msgs_schemas" / "schemas"

# --------------------------------------------------------------------------------------------
# JSON Schemas
# --------------------------------------------------------------------------------------------


def _schema_file(name: str) -> Path:
    """'scenario', 'scenario.schema.json' -> msgs_schemas/schemas/scenario.schema.json."""
    if not name.endswith(".json"):
        name = f"{name}.schema.json"
    return SCHEMA_DIR / name


@functools.lru_cache(maxsize=None)
def _registry() -> Registry:
    """All schema files, registered under their `$id` (so relative `$ref`s between them resolve)."""
    resources = []
    for path in sorted(SCHEMA_DIR.glob("*.schema.json")):
        contents = json.loads(path.read_text(encoding="utf-8"))
        resources.append((contents["$id"], Resource.from_contents(contents)))
    return Registry().with_resources(resources)


def load_schema(name: str) -> dict:
    """The schema `name` ('scenario', 'solve_posture_request', 'posture_result', or a file name)."""
    return json.loads(_schema_file(name).read_text(encoding="utf-8"))


def schema_validator(name: str) -> jsonschema.Draft202012Validator:
    """A draft 2020-12 validator for schema `name` whose `$ref`s to the sibling files resolve."""
    return jsonschema.Draft202012Validator(load_schema(name), registry=_registry())


def validate_json(instance: Any, schema_name: str) -> None:
    """Raise jsonschema.ValidationError if `instance` does not follow schema `schema_name`."""
    schema_validator(schema_name).validate(instance)


# --------------------------------------------------------------------------------------------
# Tolerances
# --------------------------------------------------------------------------------------------

DEFAULT_TOLERANCES: dict[str, float] = {
    "quaternion_norm": 1e-6,   # | |q| - 1 | of a reported base quaternion
    "joint_limit": 1e-6,       # rad or m beyond a URDF position limit
    "point": 1e-4,             # m, reported contact point vs. recomputed corner of A
    "plane": 1e-4,             # m, corner of A off B's plane
    "rectangle": 1e-4,         # m, corner of A outside B's rectangle
    "normal": 1e-4,            # |z_A + z_B|, |reported normal - z_A|
    "location": 1e-4,          # m, reported (x, y) vs. A's origin in B's frame
    "theta": 1e-3,             # rad, reported theta vs. recomputed (mod 2 pi)
    "friction": 1e-3,          # N, in mu (f_n + a/4) >= |f_t| and f_n + a/4 >= 0
    "equilibrium": 1e-3,       # N scaled by (1 + weight); N m scaled by (1 + weight)(1 + lever)
    "torque_abs": 1e-3,        # N m; allowed |tau_reported - tau| = abs + rel * |tau|
    "torque_rel": 1e-4,
    "effort": 1e-3,            # N m beyond the URDF effort limit
    "distance": 1e-4,          # m, reported vs. recomputed collision distance
    "margin": 1e-4,            # m, recomputed distance below the margin
    "objective_abs": 1e-6,     # objective terms: abs + rel * |value|
    "objective_rel": 1e-4,
}

_DYNAMIC_KINDS = ("object", "floating_robot")
_FREE_FLYER_KINDS = ("object", "floating_robot")
_KINDS = ("fixed_robot", "floating_robot", "object", "environment")


# --------------------------------------------------------------------------------------------
# Small helpers
# --------------------------------------------------------------------------------------------


def _vec(values, n: int, what: str) -> np.ndarray:
    arr = np.asarray(values, dtype=float).reshape(-1)
    if arr.shape != (n,):
        raise ValueError(f"{what}: expected {n} numbers, got {values!r}")
    return arr


def _pose_to_se3(pose: dict, what: str, tol: dict, violations: list[str]) -> pin.SE3:
    position = _vec(pose["position"], 3, f"{what}.position")
    quat = _vec(pose["quaternion"], 4, f"{what}.quaternion")  # [x, y, z, w]
    norm = float(np.linalg.norm(quat))
    if norm == 0.0:
        raise ValueError(f"{what}.quaternion is zero")
    if abs(norm - 1.0) > tol["quaternion_norm"]:
        violations.append(f"[pose] {what}.quaternion {quat.tolist()} is not unit (norm {norm:.9g})")
    quat = quat / norm
    rotation = pin.Quaternion(quat[3], quat[0], quat[1], quat[2]).toRotationMatrix()
    return pin.SE3(rotation, position)


def _wrap_angle(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def _non_finite_paths(value: Any, path: str = "result") -> Iterable[str]:
    if isinstance(value, float):
        if not math.isfinite(value):
            yield path
    elif isinstance(value, dict):
        for k, v in value.items():
            yield from _non_finite_paths(v, f"{path}.{k}")
    elif isinstance(value, (list, tuple)):
        for i, v in enumerate(value):
            yield from _non_finite_paths(v, f"{path}[{i}]")


def _resolve_model(model: Any, model_dirs: list[str]) -> tuple[str | None, str]:
    """(path or None, urdf xml). An inline model is {"urdf": "<xml>"}."""
    if isinstance(model, dict):
        return None, model["urdf"]
    candidate = Path(model)
    if candidate.is_absolute():
        if candidate.is_file():
            return str(candidate), candidate.read_text(encoding="utf-8")
        raise FileNotFoundError(f"model {model!r} does not exist")
    for directory in model_dirs:
        path = Path(directory) / model
        if path.is_file():
            return str(path), path.read_text(encoding="utf-8")
    raise FileNotFoundError(f"model {model!r} not found in model_dirs {list(model_dirs)}")


def _urdf_joint_limits(xml: str) -> dict[str, dict]:
    """URDF joints by name: type, lower, upper (None if unbounded), effort (None if absent or 0)."""
    root = ET.fromstring(xml)
    joints = {}
    for joint in root.iter("joint"):
        if joint.get("name") is None or joint.get("type") is None:
            continue  # e.g. <joint> inside a <transmission>
        jtype = joint.get("type")
        limit = joint.find("limit")
        lower = upper = effort = None
        if limit is not None:
            if jtype in ("revolute", "prismatic"):
                lower = float(limit.get("lower", 0.0))
                upper = float(limit.get("upper", 0.0))
            if limit.get("effort") is not None and float(limit.get("effort")) > 0.0:
                effort = float(limit.get("effort"))
        joints[joint.get("name")] = {"type": jtype, "lower": lower, "upper": upper, "effort": effort}
    return joints


# --------------------------------------------------------------------------------------------
# One entity: its model, its configuration and its world placements
# --------------------------------------------------------------------------------------------


class _Entity:
    def __init__(self, name: str, spec: dict, gravity: np.ndarray, model_dirs: list[str],
                 tol: dict, violations: list[str]):
        self.name = name
        self.kind = spec["kind"]
        if self.kind not in _KINDS:
            raise ValueError(f"unknown kind {self.kind!r}")
        self.spec = spec
        path, xml = _resolve_model(spec["model"], model_dirs)
        self.limits = _urdf_joint_limits(xml)
        self.floating = self.kind in _FREE_FLYER_KINDS
        if path is not None:
            self.model = (pin.buildModelFromUrdf(path, pin.JointModelFreeFlyer()) if self.floating
                          else pin.buildModelFromUrdf(path))
        else:
            self.model = (pin.buildModelFromXML(xml, pin.JointModelFreeFlyer()) if self.floating
                          else pin.buildModelFromXML(xml))
        self._geom_source = (path, xml)
        self._package_dirs = ([str(Path(path).parent)] if path else []) + list(model_dirs)
        self._geom_model = None
        self._hulls: dict = {}
        self.data = self.model.createData()
        self.base = _pose_to_se3(spec["base"], f"entities.{name}.base", tol, violations)
        # Joints: every model joint but the universe and the free-flyer root.
        first = 2 if self.floating else 1
        self.joint_ids = {self.model.names[j]: j for j in range(first, self.model.njoints)}
        # Configuration.
        q = pin.neutral(self.model)
        if self.floating:
            q[0:3] = self.base.translation
            quat = pin.Quaternion(self.base.rotation)
            q[3:7] = [quat.x, quat.y, quat.z, quat.w]
        # Locked joints (the scenario's locked_joints) are not variables but still set the pose.
        self.locked = dict(spec.get("locked_joints") or {})
        reported = {**self.locked, **spec.get("joints", {})}
        for jname, jid in self.joint_ids.items():
            if jname not in reported:
                continue
            joint = self.model.joints[jid]
            value = float(reported[jname])
            if joint.nq == 1 and joint.nv == 1:
                q[joint.idx_q] = value
            elif joint.nq == 2 and joint.nv == 1:  # continuous joint: (cos, sin)
                q[joint.idx_q:joint.idx_q + 2] = [math.cos(value), math.sin(value)]
            else:
                violations.append(f"[joints] {name}/{jname}: unsupported joint type {joint.shortname()}")
        self.q = q
        # Gravity in the model's root frame (for a fixed base, the base placement is applied by us).
        g_model = gravity if self.floating else self.base.rotation.T @ gravity
        self.model.gravity = pin.Motion(np.asarray(g_model, dtype=float), np.zeros(3))
        self.gravity = gravity
        pin.forwardKinematics(self.model, self.data, self.q)
        pin.updateFramePlacements(self.model, self.data)

    # world placements ---------------------------------------------------------------------
    def _to_world(self, placement: pin.SE3) -> pin.SE3:
        return placement if self.floating else self.base * placement

    def joint_world(self, jid: int) -> pin.SE3:
        return self._to_world(self.data.oMi[jid])

    def link_frame_id(self, link: str) -> int:
        if not self.model.existFrame(link, pin.BODY):
            raise KeyError(f"entity {self.name!r} has no link {link!r}")
        return self.model.getFrameId(link, pin.BODY)

    def link_world(self, link: str) -> pin.SE3:
        return self._to_world(self.data.oMf[self.link_frame_id(link)])

    def link_joint(self, link: str) -> int:
        return self.model.frames[self.link_frame_id(link)].parentJoint

    # mass ---------------------------------------------------------------------------------
    def total_mass(self) -> float:
        return float(pin.computeTotalMass(self.model))

    def com_world(self) -> np.ndarray:
        com = pin.centerOfMass(self.model, self.data, self.q)
        return self.base.act(com) if not self.floating else np.array(com)

    # statics ------------------------------------------------------------------------------
    def static_torques(self, received: list[tuple[str, np.ndarray, np.ndarray]]) -> np.ndarray:
        """tau = G(q) - sum J^T f for the world forces f received at world points p on links.

        Pinocchio's rnea with `fext` (forces on each joint, in the joint's LOCAL frame) computes
        M a + C v + G - sum J^T fext; with v = a = 0 this is the static torque.
        """
        fext = pin.StdVec_Force()
        for _ in range(self.model.njoints):
            fext.append(pin.Force.Zero())
        for link, point, force in received:
            jid = self.link_joint(link)
            oMi = self.joint_world(jid)
            rot, origin = oMi.rotation, oMi.translation
            f_local = rot.T @ force
            p_local = rot.T @ (point - origin)
            fext[jid] = fext[jid] + pin.Force(f_local, np.cross(p_local, f_local))
        zeros = np.zeros(self.model.nv)
        return np.array(pin.rnea(self.model, self.data, self.q, zeros, zeros, fext))

    # collision ----------------------------------------------------------------------------
    def geometry(self, link: str, index: int):
        """(coal shape, world placement) of the `index`-th <collision> of `link` (URDF order).

        Pinocchio names the objects `<link>_<k>` and attaches them to the link's BODY frame; the
        placement is relative to the parent joint.
        """
        if self._geom_model is None:
            path, xml = self._geom_source
            if path is not None:
                self._geom_model = pin.buildGeomFromUrdf(
                    self.model, path, pin.COLLISION, package_dirs=self._package_dirs)
            else:
                self._geom_model = pin.buildGeomFromUrdfString(
                    self.model, xml, pin.COLLISION, package_dirs=self._package_dirs)
        fid = self.link_frame_id(link)
        objects = [go for go in self._geom_model.geometryObjects if go.parentFrame == fid]
        if not 0 <= index < len(objects):
            raise KeyError(f"{self.name}/{link} has {len(objects)} collision elements, "
                           f"no index {index}")
        go = objects[index]
        if go.name != f"{link}_{index}":
            raise KeyError(f"{self.name}/{link}: collision object {index} is named {go.name!r}, "
                           f"expected '{link}_{index}'")
        shape = go.geometry
        if isinstance(shape, coal.Cylinder):
            # Contract: a URDF cylinder is a capsule of the same radius and cylinder length.
            # coal.Capsule(radius, lz) takes the full length of the cylindrical part.
            shape = coal.Capsule(shape.radius, 2.0 * shape.halfLength)
        elif isinstance(shape, coal.BVHModelBase):
            # Contract: a URDF mesh collides as its convex hull (coal's Qhull hull of its vertices).
            if go.name not in self._hulls:
                shape.buildConvexHull(True, "Qt")
                self._hulls[go.name] = shape.convex
            shape = self._hulls[go.name]
        world = self.joint_world(go.parentJoint) * go.placement
        return shape, world


def _distance(shape_a, pose_a: pin.SE3, shape_b, pose_b: pin.SE3) -> float:
    request = coal.DistanceRequest()
    result = coal.DistanceResult()
    ta = coal.Transform3s(pose_a.rotation, pose_a.translation)
    tb = coal.Transform3s(pose_b.rotation, pose_b.translation)
    return float(coal.distance(shape_a, ta, shape_b, tb, request, result))


# --------------------------------------------------------------------------------------------
# The verifier
# --------------------------------------------------------------------------------------------


def verify_posture(result: dict, model_dirs: list[str], tolerances: dict | None = None, *,
                   require_solved: bool = True, check_schema: bool = True) -> list[str]:
    """Re-verify a posture result from its numbers only; return the violations (empty = valid).

    model_dirs: directories the entities' relative model paths are resolved against (first hit).
    tolerances: overrides of DEFAULT_TOLERANCES.
    require_solved: report a status other than "solved" as a violation.
    check_schema: validate against msgs_schemas/schemas/posture_result.schema.json first.
    """
    tol = dict(DEFAULT_TOLERANCES)
    if tolerances:
        unknown = set(tolerances) - set(tol)
        if unknown:
            raise ValueError(f"unknown tolerance names {sorted(unknown)}")
        tol.update(tolerances)
    model_dirs = [str(d) for d in model_dirs]
    v: list[str] = []

    if check_schema:
        validator = schema_validator("posture_result")
        for error in sorted(validator.iter_errors(result), key=lambda e: list(e.absolute_path)):
            where = "/".join(str(p) for p in error.absolute_path) or "<root>"
            v.append(f"[schema] {where}: {error.message}")
    for path in _non_finite_paths(result):
        v.append(f"[finite] {path} is not finite")
    if require_solved and result.get("status") != "solved":
        v.append(f"[status] status is {result.get('status')!r}, not 'solved'")

    def guarded(tag: str, fn, *args):
        try:
            fn(*args)
        except Exception as exc:  # a malformed result must produce a violation, not a crash
            v.append(f"[{tag}] could not check: {type(exc).__name__}: {exc}")

    gravity = np.array([0.0, 0.0, -9.81])
    try:
        gravity = _vec(result["gravity"], 3, "gravity")
    except Exception as exc:
        v.append(f"[schema] gravity: {exc}")

    # Entities ---------------------------------------------------------------------------------
    entities: dict[str, _Entity] = {}
    for name, spec in (result.get("entities") or {}).items():
        try:
            entities[name] = _Entity(name, spec, gravity, model_dirs, tol, v)
        except Exception as exc:
            v.append(f"[model] entity {name!r}: {type(exc).__name__}: {exc}")

    for ent in entities.values():
        guarded("joints", _check_joints, ent, tol, v)

    # Contacts (geometry + friction) and the forces each entity receives -------------------------
    received: dict[str, list[tuple[str, np.ndarray, np.ndarray]]] = {n: [] for n in entities}
    contacts = result.get("contacts") or []
    contact_links: set[frozenset] = set()
    ids = [c.get("id") for c in contacts]
    if "contact_ids" in result and sorted(result["contact_ids"]) != sorted(ids):
        v.append(f"[contact] contact_ids {result['contact_ids']} differ from the contacts "
                 f"reported {ids}")
    for contact in contacts:
        guarded("contact", _check_contact, contact, entities, tol, v, received, contact_links)

    # Equilibrium, torques ------------------------------------------------------------------------
    for ent in entities.values():
        if ent.kind in _DYNAMIC_KINDS:
            guarded("equilibrium", _check_equilibrium, ent, received[ent.name], tol, v)
        if ent.kind != "environment":
            guarded("torque", _check_torques, ent, received[ent.name], tol, v)

    # Collision pairs ---------------------------------------------------------------------------
    guarded("collision", _check_collisions, result, entities, contact_links, tol, v)

    # Objective ---------------------------------------------------------------------------------
    guarded("objective", _check_objective, result, tol, v)
    return v


def assert_posture_valid(result: dict, model_dirs: list[str], tolerances: dict | None = None,
                         **kwargs) -> None:
    """AssertionError listing every violation of `verify_posture`."""
    violations = verify_posture(result, model_dirs, tolerances, **kwargs)
    if violations:
        raise AssertionError(f"posture result has {len(violations)} violation(s):\n  "
                             + "\n  ".join(violations))


# --------------------------------------------------------------------------------------------
# The checks
# --------------------------------------------------------------------------------------------


def _check_joints(ent: _Entity, tol: dict, v: list[str]) -> None:
    """1. reported joint set = model joints; URDF position limits hold."""
    reported = ent.spec.get("joints", {})
    expected = set(ent.joint_ids) - set(ent.locked)
    if set(ent.locked) & set(reported):
        v.append(f"[joints] {ent.name}: joints {sorted(set(ent.locked) & set(reported))} are "
                 "reported both as variables and as locked")
    if set(ent.locked) - set(ent.joint_ids):
        v.append(f"[joints] {ent.name}: locked joints {sorted(set(ent.locked) - set(ent.joint_ids))} "
                 "are not joints of the model")
    if set(reported) != expected:
        missing = sorted(expected - set(reported))
        extra = sorted(set(reported) - expected)
        v.append(f"[joints] {ent.name}: reported joints differ from the model's "
                 f"(missing {missing}, unknown {extra})")
    torques = ent.spec.get("torques", {})
    if set(torques) != expected:
        v.append(f"[joints] {ent.name}: reported torques {sorted(torques)} differ from the "
                 f"model's joints {sorted(expected)}")
    for jname, value in {**reported, **ent.locked}.items():
        lim = ent.limits.get(jname)
        if lim is None or lim["lower"] is None:
            continue
        value = float(value)
        if value < lim["lower"] - tol["joint_limit"] or value > lim["upper"] + tol["joint_limit"]:
            v.append(f"[joint_limits] {ent.name}/{jname} = {value:.6g} outside "
                     f"[{lim['lower']:.6g}, {lim['upper']:.6g}]")


def _surface_world(surface: dict, entities: dict[str, _Entity], tol: dict, v: list[str]):
    ent = entities[surface["entity"]]
    placement = _pose_to_se3(surface["placement"], f"surface {surface.get('name')}.placement", tol, v)
    return ent, ent.link_world(surface["link"]) * placement


def _check_contact(contact: dict, entities: dict[str, _Entity], tol: dict, v: list[str],
                   received: dict, contact_links: set) -> None:
    """2. surfaces coincide, points are A's corners, location; 3. friction cone with adhesion."""
    cid = contact["id"]
    surf_a, surf_b = contact["surfaces"]
    for s in (surf_a, surf_b):
        for key in ("entity", "link", "placement", "half_extents"):
            if key not in s:
                raise KeyError(f"contact {cid}: surface {s.get('name')!r} has no {key!r}")
    ent_a, T_a = _surface_world(surf_a, entities, tol, v)
    ent_b, T_b = _surface_world(surf_b, entities, tol, v)
    contact_links.add(frozenset({(surf_a["entity"], surf_a["link"]),
                                 (surf_b["entity"], surf_b["link"])}))
    R_a, p_a = T_a.rotation, T_a.translation
    R_b, p_b = T_b.rotation, T_b.translation
    hx_a, hy_a = _vec(surf_a["half_extents"], 2, "half_extents")
    hx_b, hy_b = _vec(surf_b["half_extents"], 2, "half_extents")
    z_a, z_b = R_a[:, 2], R_b[:, 2]

    # Corners of A (world) must lie on B's plane, inside B's rectangle.
    corners = [p_a + R_a @ np.array([sx * hx_a, sy * hy_a, 0.0])
               for sx, sy in ((1, 1), (1, -1), (-1, 1), (-1, -1))]
    for k, c in enumerate(corners):
        c_b = R_b.T @ (c - p_b)
        if abs(c_b[2]) > tol["plane"]:
            v.append(f"[contact] {cid}: corner {k} of A is {c_b[2]:+.6g} m off B's plane")
        if abs(c_b[0]) > hx_b + tol["rectangle"] or abs(c_b[1]) > hy_b + tol["rectangle"]:
            v.append(f"[contact] {cid}: corner {k} of A at ({c_b[0]:.6g}, {c_b[1]:.6g}) in B's "
                     f"frame is outside B's rectangle ({hx_b:.6g}, {hy_b:.6g})")
    if np.linalg.norm(z_a + z_b) > tol["normal"]:
        v.append(f"[contact] {cid}: normals not opposed (z_A {z_a.round(6).tolist()}, "
                 f"z_B {z_b.round(6).tolist()})")

    # Location (x, y, theta): A = B turned by theta about z_B then flipped about A's x.
    loc = contact["location"]
    o_b = R_b.T @ (p_a - p_b)
    if abs(o_b[0] - float(loc["x"])) > tol["location"] or abs(o_b[1] - float(loc["y"])) > tol["location"]:
        v.append(f"[contact] {cid}: location (x, y) = ({loc['x']:.6g}, {loc['y']:.6g}) but A's "
                 f"origin is at ({o_b[0]:.6g}, {o_b[1]:.6g}) in B's frame")
    x_in_b = R_b.T @ R_a[:, 0]
    theta = math.atan2(x_in_b[1], x_in_b[0])
    if abs(_wrap_angle(theta - float(loc["theta"]))) > tol["theta"]:
        v.append(f"[contact] {cid}: location theta = {loc['theta']:.6g} but A's x axis is at "
                 f"{theta:.6g} rad in B's frame")

    # Points: the four corners (matched by nearest), normal = z_A, friction cone.
    points = contact["points"]
    if len(points) != 4:
        v.append(f"[contact] {cid}: {len(points)} points reported, expected the 4 corners of A")
    positions = [_vec(pt["position"], 3, "position") for pt in points]
    if len(points) == 4:
        dist = np.array([[np.linalg.norm(p - c) for c in corners] for p in positions])
        best = min(itertools.permutations(range(4)),
                   key=lambda perm: max(dist[i, perm[i]] for i in range(4)))
        for i in range(4):
            if dist[i, best[i]] > tol["point"]:
                v.append(f"[contact] {cid}: point {i} at {np.round(positions[i], 6).tolist()} is "
                         f"{dist[i, best[i]]:.3g} m from A's corner "
                         f"{np.round(corners[best[i]], 6).tolist()}")
    mu = float(contact["mu"])
    adhesion_share = float(contact["adhesion"]) / 4.0
    for i, pt in enumerate(points):
        normal = _vec(pt["normal"], 3, "normal")
        force = _vec(pt["force"], 3, "force")
        if np.linalg.norm(normal - z_a) > tol["normal"]:
            v.append(f"[contact] {cid}: point {i} normal {normal.round(6).tolist()} is not A's "
                     f"outward normal {z_a.round(6).tolist()}")
        f_n = float(force @ z_a)
        f_t = float(np.linalg.norm(force - f_n * z_a))
        if f_n + adhesion_share < -tol["friction"]:
            v.append(f"[friction] {cid}: point {i} pulls: f_n = {f_n:.6g} N below -adhesion/4 = "
                     f"{-adhesion_share:.6g} N")
        if mu * (f_n + adhesion_share) < f_t - tol["friction"]:
            v.append(f"[friction] {cid}: point {i} outside the friction cone: |f_t| = {f_t:.6g} N "
                     f"> mu (f_n + adhesion/4) = {mu * (f_n + adhesion_share):.6g} N")
        # B receives +f, A receives -f.
        if surf_b["entity"] in received:
            received[surf_b["entity"]].append((surf_b["link"], positions[i], force))
        if surf_a["entity"] in received:
            received[surf_a["entity"]].append((surf_a["link"], positions[i], -force))


def _check_equilibrium(ent: _Entity, forces: list, tol: dict, v: list[str]) -> None:
    """4. sum of forces and of moments about the world origin vanish (objects, floating robots)."""
    mass = ent.total_mass()
    weight = mass * ent.gravity
    com = ent.com_world()
    total_f = weight.copy()
    total_m = np.cross(com, weight)
    lever = float(np.linalg.norm(com))
    for _link, point, force in forces:
        total_f += force
        total_m += np.cross(point, force)
        lever = max(lever, float(np.linalg.norm(point)))
    w = float(np.linalg.norm(weight))
    f_tol = tol["equilibrium"] * (1.0 + w)
    m_tol = tol["equilibrium"] * (1.0 + w) * (1.0 + lever)
    if np.linalg.norm(total_f) > f_tol:
        v.append(f"[equilibrium] {ent.name}: net force {total_f.round(6).tolist()} N "
                 f"(|.| = {np.linalg.norm(total_f):.3g} > {f_tol:.3g}); weight {w:.6g} N")
    if np.linalg.norm(total_m) > m_tol:
        v.append(f"[equilibrium] {ent.name}: net moment about the world origin "
                 f"{total_m.round(6).tolist()} N m (|.| = {np.linalg.norm(total_m):.3g} > {m_tol:.3g})")
    # The same balance by another algorithm: the free flyer's six rows of the static torques
    # (RNEA with the contact forces as external forces, in the base's frame) must vanish.
    base_rows = ent.static_torques(forces)[:6]
    base_lever = 1.0 + max((float(np.linalg.norm(p - ent.base.translation)) for _l, p, _f in forces),
                           default=0.0)
    if np.linalg.norm(base_rows[:3]) > f_tol or np.linalg.norm(base_rows[3:]) > f_tol * base_lever:
        v.append(f"[equilibrium] {ent.name}: torque on the free flyer's six dofs "
                 f"{base_rows.round(6).tolist()} (force rows N, moment rows N m) is not zero")


def _check_torques(ent: _Entity, forces: list, tol: dict, v: list[str]) -> None:
    """5. tau = G - sum J^T f against the reported torques and the URDF effort limits.

    Objects have no actuators: their internal joints (if any) must balance with tau = 0.
    """
    tau = ent.static_torques(forces)
    reported = ent.spec.get("torques", {})
    for jname, jid in ent.joint_ids.items():
        joint = ent.model.joints[jid]
        recomputed = float(tau[joint.idx_v])
        if ent.kind == "object":
            expected_reported = 0.0
            if abs(recomputed) > tol["torque_abs"] + tol["torque_rel"] * abs(recomputed):
                v.append(f"[torque] {ent.name}/{jname}: passive object joint not in equilibrium "
                         f"(needs {recomputed:.6g} N m)")
            if jname in reported and abs(float(reported[jname]) - expected_reported) > tol["torque_abs"]:
                v.append(f"[torque] {ent.name}/{jname}: object joint reports torque "
                         f"{reported[jname]:.6g} N m, expected 0")
            continue
        if jname not in reported:
            continue  # reported by _check_joints
        value = float(reported[jname])
        allowed = tol["torque_abs"] + tol["torque_rel"] * abs(recomputed)
        if abs(value - recomputed) > allowed:
            v.append(f"[torque] {ent.name}/{jname}: reported {value:.6g} N m, recomputed "
                     f"G - J^T f = {recomputed:.6g} N m")
        effort = ent.limits.get(jname, {}).get("effort")
        if effort is not None and max(abs(value), abs(recomputed)) > effort + tol["effort"]:
            v.append(f"[effort] {ent.name}/{jname}: torque {value:.6g} N m (recomputed "
                     f"{recomputed:.6g}) exceeds the effort limit {effort:.6g} N m")


def _check_collisions(result: dict, entities: dict[str, _Entity], contact_links: set,
                      tol: dict, v: list[str]) -> None:
    """6. each listed pair: recomputed distance = reported, >= margin; no pair inside a contact."""
    collision = result["collision"]
    margin = float(collision["margin"])
    for k, pair in enumerate(collision["pairs"]):
        a, b = pair["a"], pair["b"]
        label = f"{a['entity']}/{a['link']}#{a['geometry']} - {b['entity']}/{b['link']}#{b['geometry']}"
        key = frozenset({(a["entity"], a["link"]), (b["entity"], b["link"])})
        if (a["entity"], a["link"]) == (b["entity"], b["link"]):
            v.append(f"[collision] pair {k} ({label}) joins a body with itself")
            continue
        if key in contact_links:
            v.append(f"[collision] pair {k} ({label}) joins the two links of an active contact")
        try:
            shape_a, pose_a = entities[a["entity"]].geometry(a["link"], int(a["geometry"]))
            shape_b, pose_b = entities[b["entity"]].geometry(b["link"], int(b["geometry"]))
        except Exception as exc:
            v.append(f"[collision] pair {k} ({label}): {type(exc).__name__}: {exc}")
            continue
        d = _distance(shape_a, pose_a, shape_b, pose_b)
        reported = float(pair["distance"])
        if abs(d - reported) > tol["distance"]:
            v.append(f"[collision] pair {k} ({label}): reported distance {reported:.6g} m, "
                     f"recomputed {d:.6g} m")
        if d < margin - tol["margin"]:
            v.append(f"[collision] pair {k} ({label}): distance {d:.6g} m below the margin "
                     f"{margin:.6g} m")


def _check_objective(result: dict, tol: dict, v: list[str]) -> None:
    """7. object_distance = |p_object - goal|^2 (if the result carries its goal); torque = sum tau^2."""
    objective = result["objective"]

    def close(a: float, b: float) -> bool:
        return abs(a - b) <= tol["objective_abs"] + tol["objective_rel"] * max(abs(a), abs(b))

    torque_term = sum(float(t) ** 2 for ent in result["entities"].values()
                      for t in ent.get("torques", {}).values())
    if not close(float(objective["torque"]), torque_term):
        v.append(f"[objective] torque term {objective['torque']:.9g} != sum of squared torques "
                 f"{torque_term:.9g}")
    od_term = None
    goal = result.get("goal")
    if goal is not None:
        position = _vec(result["entities"][goal["object"]]["base"]["position"], 3, "position")
        od_term = float(np.sum((position - _vec(goal["position"], 3, "goal.position")) ** 2))
        if not close(float(objective["object_distance"]), od_term):
            v.append(f"[objective] object_distance term {objective['object_distance']:.9g} != "
                     f"|p_object - goal|^2 = {od_term:.9g}")
    weights = result.get("weights")
    if weights is not None:
        # every weighted term the result reports (the regularisation depends on the initial
        # guess, so only its share of the total is checked, not its value)
        total = sum(float(w) * float(objective[k]) for k, w in weights.items() if k in objective)
        if not close(float(objective["total"]), total):
            v.append(f"[objective] total {objective['total']:.9g} != weighted sum {total:.9g}")
