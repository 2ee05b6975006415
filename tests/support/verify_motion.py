"""Independent re-verification of a motion between two postures (docs/contracts.md, "Motions").

Nothing is imported from the product: the motion is resampled and every check recomputed here,
from the URDF models, with Pinocchio, coal and scipy called directly (the entity models and
static torques of verify_posture.py, itself independent of the product).

    violations = verify_motion(motion, parent_result, child_result, scenario, model_dirs)

The motion is resampled so that no collision item moves more than `resolution` (1 cm) between
two samples; between two waypoints the robots' joints are interpolated linearly and each free
body's position linearly, its orientation by slerp (the contract's interpolation). At every
sample:
  * joint limits (URDF);
  * every held contact: A's four corners within `drift` (1 mm) of where the contact's location
    puts them on B; a contact being made is approached, a contact being broken is left, along
    B's normal: over the approach (retreat) phase A's corners stay within `drift` of the
    location lifted along B's normal by a height between 0 and the approach distance;
  * a force LP (scipy HiGHS): forces at the corners of the contacts that carry the load at both
    ends of the gap, inside a 16-facet pyramid inscribed in each (adhesive) friction cone, every
    free body in equilibrium (forces and moments), every robot joint's static torque within its
    effort limit;
  * every pair of collision items that the scenario's rules check (not on one rigid body, which
    locked joints join, nor on two joined by one joint; not excluded by the scenario's
    collision.exclude patterns or the entity's SRDF) and that is not in contact (held, or being
    made or broken in that phase) at least the margin apart (less `margin_tol`);
and over the whole motion: the ends are the two postures, the time stamps increase and no
joint moves faster than velocity_scale times its URDF velocity limit. Each violation is a line
starting with a tag: [schema] [status] [ends] [time] [velocity] [joint_limits] [contact]
[approach] [stability] [collision].
"""

from __future__ import annotations

import fnmatch
import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass

import coal
import numpy as np
import pinocchio as pin
from scipy.optimize import linprog

from tests.support.verify_posture import _Entity, _resolve_model, schema_validator

TOLERANCES = {"resolution": 0.01, "drift": 1e-3, "margin_tol": 1e-4, "joint_limit": 1e-6,
              "velocity": 1e-6, "ends": 1e-6, "stability": 1e-6}
FACETS = 16


@dataclass
class _Item:
    entity: str
    link: str
    joint: int                 # parent joint in the entity's own model
    placement: pin.SE3         # in that joint's frame
    shape: object
    radius: float              # bounding sphere around the placement's origin


def _velocity_limits(xml: str) -> dict:
    out = {}
    for joint in ET.fromstring(xml).iter("joint"):
        limit = joint.find("limit")
        if joint.get("name") and limit is not None and limit.get("velocity") is not None:
            out[joint.get("name")] = float(limit.get("velocity"))
    return out


def _radius(shape) -> float:
    if isinstance(shape, coal.Box):
        return float(np.linalg.norm(shape.halfSide))
    if isinstance(shape, coal.Sphere):
        return float(shape.radius)
    if isinstance(shape, coal.Capsule):
        return float(shape.radius + shape.halfLength)
    return float(np.max(np.linalg.norm(np.asarray(shape.points()), axis=1)))


class _Scene:
    """The entities of a result, re-posed sample by sample."""

    def __init__(self, result: dict, scenario: dict, model_dirs):
        violations: list = []
        tol = {"quaternion_norm": 1e-6}
        self.gravity = np.asarray(result.get("gravity", [0, 0, -9.81]), float)
        self.entities = {name: _Entity(name, spec, self.gravity, model_dirs, tol, violations)
                         for name, spec in result["entities"].items()}
        self.velocity = {}
        for name, spec in result["entities"].items():
            _path, xml = _resolve_model(spec["model"], model_dirs)
            self.velocity[name] = _velocity_limits(xml)
        self.items = []
        for name, ent in self.entities.items():
            for link_frame in [f for f in ent.model.frames if f.type == pin.BODY]:
                k = 0
                while True:
                    try:
                        shape, _world = ent.geometry(link_frame.name, k)
                    except KeyError:
                        break
                    go = [g for g in ent._geom_model.geometryObjects
                          if g.name == f"{link_frame.name}_{k}"][0]
                    self.items.append(_Item(name, link_frame.name, go.parentJoint, go.placement,
                                            shape, _radius(shape)))
                    k += 1
        excluded = _excluded_pairs(scenario, self.entities, model_dirs)
        self.pairs = []
        for i, a in enumerate(self.items):
            for k in range(i + 1, len(self.items)):
                b = self.items[k]
                fixed_a = a.joint == 0 and self.entities[a.entity].kind in ("fixed_robot", "environment")
                fixed_b = b.joint == 0 and self.entities[b.entity].kind in ("fixed_robot", "environment")
                if fixed_a and fixed_b:
                    continue
                if a.entity == b.entity:
                    # bodies joined by locked joints are one rigid body
                    ent = self.entities[a.entity]
                    ja, jb = _moving_joint(ent, a.joint), _moving_joint(ent, b.joint)
                    if ja == jb or _moving_joint(ent, ent.model.parents[ja]) == jb \
                            or _moving_joint(ent, ent.model.parents[jb]) == ja:
                        continue
                if frozenset([(a.entity, a.link), (b.entity, b.link)]) in excluded:
                    continue
                self.pairs.append((i, k))
        self.margin = float(result["collision"]["margin"])

    # --- posing -------------------------------------------------------------------------------
    def pose(self, joints: dict, bases: dict):
        for name, ent in self.entities.items():
            q = ent.q.copy()
            for jname, value in joints.get(name, {}).items():
                joint = ent.model.joints[ent.joint_ids[jname]]
                q[joint.idx_q] = value
            if ent.floating and name in bases:
                position, quat = bases[name]
                q[0:3], q[3:7] = position, quat
            ent.q = q
            pin.forwardKinematics(ent.model, ent.data, q)
            pin.updateFramePlacements(ent.model, ent.data)

    def item_world(self, item: _Item) -> pin.SE3:
        return self.entities[item.entity].joint_world(item.joint) * item.placement

    def surface_world(self, surface: dict) -> pin.SE3:
        ent = self.entities[surface["entity"]]
        x, y, z, w = surface["placement"]["quaternion"]
        local = pin.SE3(pin.Quaternion(w, x, y, z).normalized().toRotationMatrix(),
                        np.asarray(surface["placement"]["position"], float))
        return ent.link_world(surface["link"]) * local

    def body_of(self, entity: str, link: str):
        ent = self.entities[entity]
        joint = ent.link_joint(link)
        fixed = joint == 0 and ent.kind in ("fixed_robot", "environment")
        return ("world", 0) if fixed else (entity, joint)


def _moving_joint(ent, joint: int) -> int:
    """The joint that moves `joint`'s body: itself, or its first ancestor that is not locked."""
    while joint and ent.model.names[joint] in ent.locked:
        joint = ent.model.parents[joint]
    return joint


def _excluded_pairs(scenario: dict, entities: dict, model_dirs) -> set:
    """frozensets of two (entity, link) never checked: the scenario's collision.exclude (a link
    may be a shell pattern) and the pairs each entity's SRDF disables (<disable_collisions>),
    both read here from the files."""
    def links(name):
        return [f.name for f in entities[name].model.frames if f.type == pin.BODY]

    def matching(item):
        entity, _, pattern = str(item).partition("/")
        return [(entity, link) for link in links(entity) if fnmatch.fnmatchcase(link, pattern)] \
            if entity in entities else []

    excluded = set()
    for pair in (scenario.get("collision", {}) or {}).get("exclude", []):
        first, second = (matching(item) for item in pair)
        excluded.update(frozenset([a, b]) for a in first for b in second if a != b)
    for name, spec in scenario.get("entities", {}).items():
        if not spec.get("srdf") or name not in entities:
            continue
        _path, xml = _resolve_model(spec["srdf"], model_dirs)
        for element in ET.fromstring(xml).iter("disable_collisions"):
            excluded.add(frozenset([(name, element.get("link1")), (name, element.get("link2"))]))
    return excluded


def _interpolate_quaternion(a, b, t):
    qa = pin.Quaternion(a[3], a[0], a[1], a[2])
    qb = pin.Quaternion(b[3], b[0], b[1], b[2])
    q = qa.slerp(t, qb)
    return np.array([q.x, q.y, q.z, q.w])


def verify_motion(motion: dict, parent: dict, child: dict, scenario: dict, model_dirs,
                  tolerances: dict | None = None, check_schema: bool = True) -> list:
    """The violations of `motion` (the child result's `motion`), empty when it is valid."""
    tol = {**TOLERANCES, **(tolerances or {})}
    v: list = []
    if check_schema:
        for error in schema_validator("motion").iter_errors(motion):
            v.append(f"[schema] {'/'.join(map(str, error.absolute_path))}: {error.message}")
    if motion.get("status") != "found":
        v.append(f"[status] motion status {motion.get('status')!r}: {motion.get('message')}")
        return v
    scene = _Scene(child, scenario, [str(d) for d in model_dirs])
    contacts = {c["id"]: c for c in parent["contacts"] + child["contacts"]}
    held = sorted(set(c["id"] for c in parent["contacts"]) & set(c["id"] for c in child["contacts"]))
    made = sorted(set(c["id"] for c in child["contacts"]) - set(c["id"] for c in parent["contacts"]))
    broken = sorted(set(c["id"] for c in parent["contacts"]) - set(c["id"] for c in child["contacts"]))
    approach = float(motion["options"].get("approach_distance", 0.05))
    scale = float(motion["options"].get("velocity_scale", 0.25))
    waypoints = motion["waypoints"]
    n = len(waypoints)
    trajectories = {t["entity"]: t for t in motion["trajectories"]}
    for traj in trajectories.values():
        if len(traj["points"]) != n:
            v.append(f"[schema] {traj['entity']}: {len(traj['points'])} points for {n} waypoints")
            return v
    free = {b["entity"]: b["poses"] for b in motion["free_bodies"]}

    # a robot without a trajectory keeps its joints: the same in both postures
    still = {name: dict(entity.get("joints") or {}) for name, entity in parent["entities"].items()
             if name not in trajectories and entity.get("joints")}
    for name, joints in still.items():
        if child["entities"][name].get("joints") != joints:
            v.append(f"[ends] {name} has no trajectory but its joints differ between the postures")

    def joints_at(k):
        return {**still, **{e: dict(zip(t["joint_names"], t["points"][k]["positions"]))
                            for e, t in trajectories.items()}}

    def bases_at(k):
        return {e: (np.asarray(p[k]["position"], float), np.asarray(p[k]["quaternion"], float))
                for e, p in free.items()}

    _check_ends(v, tol, joints_at(0), bases_at(0), parent, "first")
    _check_ends(v, tol, joints_at(n - 1), bases_at(n - 1), child, "last")
    _check_timing(v, tol, trajectories, scene, scale)

    def sample(k, t):
        a, b = joints_at(k), joints_at(k + 1)
        joints = {e: {j: (1 - t) * a[e][j] + t * b[e][j] for j in a[e]} for e in a}
        ba, bb = bases_at(k), bases_at(k + 1)
        bases = {e: ((1 - t) * ba[e][0] + t * bb[e][0],
                     _interpolate_quaternion(ba[e][1], bb[e][1], t)) for e in ba}
        return joints, bases

    previous = None
    worst = {"drift": 0.0, "distance": math.inf, "samples": 0}
    for k in range(n - 1):
        # as many samples as keep every item's motion within the resolution
        scene.pose(*sample(k, 0.0))
        start = [scene.item_world(i) for i in scene.items]
        scene.pose(*sample(k, 1.0))
        end = [scene.item_world(i) for i in scene.items]
        moved = max((np.linalg.norm(e.translation - s.translation)
                     + np.linalg.norm(pin.log3(s.rotation.T @ e.rotation)) * item.radius)
                    for s, e, item in zip(start, end, scene.items)) if scene.items else 0.0
        count = max(1, int(math.ceil(moved / tol["resolution"])))
        load = sorted(set(waypoints[k]["contacts"]) & set(waypoints[k + 1]["contacts"]))
        # a gap belongs to the phase of its start where two phases meet (the end of the motion
        # towards the approach's first point is still that motion)
        phase = waypoints[k]["phase"]
        for step in range(count + (1 if k == n - 2 else 0)):
            t = step / count
            joints, bases = sample(k, t)
            scene.pose(joints, bases)
            where = f"gap {k} at {t:.2f}"
            worst["samples"] += 1
            _check_limits(v, tol, scene, where)
            touching = set(held)
            if phase == "approach" and made:
                touching |= set(made)
            if phase == "retreat" and broken:
                touching |= set(broken)
            if k == 0 and step == 0:
                touching |= set(c["id"] for c in parent["contacts"])
            if k == n - 2 and t == 1.0:
                touching |= set(c["id"] for c in child["contacts"])
            worst["drift"] = max(worst["drift"], _check_contacts(
                v, tol, scene, contacts, held, made if phase == "approach" else broken
                if phase == "retreat" else [], approach, where))
            worst["distance"] = min(worst["distance"], _check_collisions(
                v, tol, scene, contacts, touching, where))
            previous = _check_stability(v, tol, scene, contacts,
                                        load if 0 < t < 1 else waypoints[k + (t == 1.0)]["contacts"],
                                        where)
            if len(v) > 20:
                v.append("[...] stopped after 20 violations")
                return v
    del previous
    verify_motion.last_figures = worst
    return v


def _check_ends(v, tol, joints, bases, result, which):
    for name, entity in result["entities"].items():
        for jname, value in (entity.get("joints") or {}).items():
            mine = joints.get(name, {}).get(jname)
            if mine is None or abs(mine - value) > tol["ends"]:
                v.append(f"[ends] {which} point: {name}/{jname} = {mine} but the posture has {value}")
        if name in bases:
            position = np.asarray(entity["base"]["position"], float)
            if np.linalg.norm(bases[name][0] - position) > tol["ends"]:
                v.append(f"[ends] {which} point: {name}'s base is not the posture's")


def _check_timing(v, tol, trajectories, scene, scale):
    for name, traj in trajectories.items():
        times = [p["time_from_start"]["sec"] + 1e-9 * p["time_from_start"]["nanosec"]
                 for p in traj["points"]]
        if any(b <= a for a, b in zip(times, times[1:])):
            v.append(f"[time] {name}: time_from_start does not increase")
            continue
        limits = scene.velocity[name]
        for k in range(len(times) - 1):
            dt = times[k + 1] - times[k]
            for j, jname in enumerate(traj["joint_names"]):
                speed = abs(traj["points"][k + 1]["positions"][j] - traj["points"][k]["positions"][j]) / dt
                limit = limits.get(jname)
                if limit and speed > scale * limit * (1 + 1e-6) + tol["velocity"]:
                    v.append(f"[velocity] {name}/{jname}: {speed:.4g} rad/s between points {k} "
                             f"and {k + 1}, above {scale} x {limit:.4g}")


def _check_limits(v, tol, scene, where):
    for name, ent in scene.entities.items():
        for jname, jid in ent.joint_ids.items():
            lim = ent.limits.get(jname)
            if not lim or lim["lower"] is None:
                continue
            value = ent.q[ent.model.joints[jid].idx_q]
            if value < lim["lower"] - tol["joint_limit"] or value > lim["upper"] + tol["joint_limit"]:
                v.append(f"[joint_limits] {where}: {name}/{jname} = {value:.6g} outside "
                         f"[{lim['lower']:.6g}, {lim['upper']:.6g}]")


def _corners(scene, surface):
    placement = scene.surface_world(surface)
    hx, hy = surface["half_extents"]
    local = np.array([[sx * hx, sy * hy, 0.0] for sx, sy in ((1, 1), (-1, 1), (-1, -1), (1, -1))])
    return local @ placement.rotation.T + placement.translation, placement


def _wanted_corners(scene, contact, height):
    """Where A's corners belong: at the location on B, lifted `height` along B's normal."""
    a, b = contact["surfaces"]
    tb = scene.surface_world(b)
    loc = contact["location"]
    c, s = math.cos(loc["theta"]), math.sin(loc["theta"])
    rotation = tb.rotation @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]) @ np.diag([1, -1, -1])
    origin = tb.translation + tb.rotation @ np.array([loc["x"], loc["y"], height])
    hx, hy = a["half_extents"]
    local = np.array([[sx * hx, sy * hy, 0.0] for sx, sy in ((1, 1), (-1, 1), (-1, -1), (1, -1))])
    return local @ rotation.T + origin, tb


def _check_contacts(v, tol, scene, contacts, held, lifted, approach, where) -> float:
    worst = 0.0
    for cid in held:
        actual, _ = _corners(scene, contacts[cid]["surfaces"][0])
        wanted, _ = _wanted_corners(scene, contacts[cid], 0.0)
        drift = float(np.max(np.linalg.norm(actual - wanted, axis=1)))
        worst = max(worst, drift)
        if drift > tol["drift"]:
            v.append(f"[contact] {where}: held contact {cid} drifts {drift * 1e3:.3f} mm")
    for cid in lifted:
        actual, _ = _corners(scene, contacts[cid]["surfaces"][0])
        _, tb = _wanted_corners(scene, contacts[cid], 0.0)
        height = float(np.mean((actual - tb.translation) @ tb.rotation[:, 2]))
        height = min(max(height, 0.0), approach)
        wanted, _ = _wanted_corners(scene, contacts[cid], height)
        off = float(np.max(np.linalg.norm(actual - wanted, axis=1)))
        if off > tol["drift"]:
            v.append(f"[approach] {where}: contact {cid}'s pad is {off * 1e3:.2f} mm off the "
                     "line along B's normal")
    return worst


def _check_collisions(v, tol, scene, contacts, touching, where) -> float:
    bodies_in_contact = set()
    for cid in touching:
        a, b = contacts[cid]["surfaces"]
        bodies_in_contact.add(frozenset([scene.body_of(a["entity"], a["link"]),
                                         scene.body_of(b["entity"], b["link"])]))
    placements = [scene.item_world(i) for i in scene.items]
    centres = np.array([p.translation for p in placements])
    radii = np.array([i.radius for i in scene.items])
    request, result = coal.DistanceRequest(), coal.DistanceResult()
    smallest = math.inf
    for i, k in scene.pairs:
        gap = np.linalg.norm(centres[i] - centres[k]) - radii[i] - radii[k]
        if gap > scene.margin:
            continue
        a, b = scene.items[i], scene.items[k]
        key = frozenset([scene.body_of(a.entity, a.link), scene.body_of(b.entity, b.link)])
        if key in bodies_in_contact:
            continue
        result.clear()
        d = coal.distance(a.shape, coal.Transform3s(placements[i].rotation, placements[i].translation),
                          b.shape, coal.Transform3s(placements[k].rotation, placements[k].translation),
                          request, result)
        smallest = min(smallest, d)
        if d < scene.margin - tol["margin_tol"]:
            v.append(f"[collision] {where}: {a.entity}/{a.link} and {b.entity}/{b.link} are "
                     f"{d * 1e3:.2f} mm apart (margin {scene.margin * 1e3:.1f} mm)")
    return smallest


def _check_stability(v, tol, scene, contacts, load, where):
    """A force LP: equilibrium of free bodies, effort limits, inscribed friction pyramids."""
    columns = []            # (contact id, corner, point, A's entity/link, B's entity/link)
    for cid in load:
        a, b = contacts[cid]["surfaces"]
        points, placement = _corners(scene, a)
        for corner, point in enumerate(points):
            columns.append((cid, point, placement.rotation[:, 2], a, b))
    nf = 3 * len(columns)
    eq_rows, eq_rhs, ub_rows, ub_rhs = [], [], [], []
    for name, ent in scene.entities.items():
        if ent.kind == "environment":
            continue
        base = ent.static_torques([])
        unit = []
        for col, (_cid, point, _n, a, b) in enumerate(columns):
            for axis in range(3):
                f = np.zeros(3)
                f[axis] = 1.0
                received = []
                if b["entity"] == name:
                    received.append((b["link"], point, f))
                if a["entity"] == name:
                    received.append((a["link"], point, -f))
                unit.append(ent.static_torques(received) - base if received
                            else np.zeros(ent.model.nv))
        matrix = np.array(unit).T if unit else np.zeros((ent.model.nv, 0))
        first = 6 if ent.floating else 0
        if ent.floating:    # free body: the root's six torques vanish (equilibrium)
            eq_rows += list(matrix[:6])
            eq_rhs += list(-base[:6])
        if ent.kind == "object":
            eq_rows += list(matrix[first:])
            eq_rhs += list(-base[first:])
            continue
        for jname, jid in ent.joint_ids.items():
            effort = ent.limits.get(jname, {}).get("effort")
            if effort is None:
                continue
            row = ent.model.joints[jid].idx_v
            ub_rows += [matrix[row], -matrix[row]]
            ub_rhs += [effort - base[row], effort + base[row]]
    angles = 2 * np.pi * np.arange(FACETS) / FACETS
    cos_half = math.cos(math.pi / FACETS)
    for col, (cid, _point, normal, _a, _b) in enumerate(columns):
        mu = float(contacts[cid]["mu"])
        share = float(contacts[cid]["adhesion"]) / 4.0
        t1 = np.cross(normal, [0.0, 0.0, 1.0])
        if np.linalg.norm(t1) < 0.3:
            t1 = np.cross(normal, [1.0, 0.0, 0.0])
        t1 /= np.linalg.norm(t1)
        t2 = np.cross(normal, t1)
        for phi in angles:
            row = np.zeros(nf)
            row[3 * col:3 * col + 3] = math.cos(phi) * t1 + math.sin(phi) * t2 - mu * cos_half * normal
            ub_rows.append(row)
            ub_rhs.append(mu * cos_half * share)
    if not eq_rows and not ub_rows:
        return None
    if nf == 0:   # no contact carries anything: only what gravity alone leaves must hold
        unbalanced = [r for r in eq_rhs if abs(r) > 1e-9]
        over = [r for r in ub_rhs if r < -tol["stability"]]
        if unbalanced or over:
            v.append(f"[stability] {where}: no contact carries the load, and gravity alone "
                     "leaves a free body out of equilibrium or a joint beyond its effort")
        return None
    res = linprog(np.zeros(nf), A_ub=np.array(ub_rows) if ub_rows else None,
                  b_ub=np.array(ub_rhs) + tol["stability"] if ub_rows else None,
                  A_eq=np.array(eq_rows) if eq_rows else None,
                  b_eq=np.array(eq_rhs) if eq_rows else None,
                  bounds=[(None, None)] * nf, method="highs")
    if res.status != 0:
        v.append(f"[stability] {where}: no contact forces on {{{', '.join(load) or 'nothing'}}} "
                 f"hold every free body within the cones and effort limits ({res.message})")
    return res
